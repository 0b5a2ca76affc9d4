"""What the commands show while they work (``harness/cli/progress.py``): a bar on a
terminal; elsewhere lines (a run) or nothing (the report)."""

from __future__ import annotations

import io

from shadowproof.harness.cli.progress import RunProgress
from shadowproof.reports.progress import StageProgress


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_stage_progress_is_a_bar_on_a_terminal_and_silent_elsewhere():
    for stream, shown in ((io.StringIO(), False), (_Terminal(), True)):
        bar = StageProgress(stream)
        bar("stage", ("plots", 2))
        bar("step", "agreement")
        bar("step", "iou")
        bar("stage", ("cases", 1))
        bar("step", "box/light0/shadow_map-0")
        bar.close()
        written = stream.getvalue()
        assert bool(written) == shown
        if shown:
            assert "plots" in written and "cases" in written
            assert written.endswith("\r")  # each bar cleared when its stage ends


def test_an_animated_reference_shows_its_frames():
    """A run's ``("frame", (scene, k, frames))`` events: one line a frame off a terminal,
    the reference bar's note on one."""
    lines = io.StringIO()
    shown = RunProgress(lines)
    shown("reference", "sunset")
    shown("frame", ("sunset", 1, 3))
    shown("frame", ("sunset", 2, 3))
    assert lines.getvalue().splitlines() == [
        "reference sunset",
        "reference sunset frame 1/3",
        "reference sunset frame 2/3",
    ]
    terminal = _Terminal()
    shown = RunProgress(terminal)
    shown("scenes", 1)
    shown("reference", "sunset")
    shown("frame", ("sunset", 3, 3))
    assert "sunset frame 3/3" in terminal.getvalue()
    shown.close()
