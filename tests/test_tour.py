"""The README's short tour runs as written: each of its lines in a fresh folder that holds
the files the line reads (a run in ``out/``, ``baseline.json``, an export, images), typed
as a user types it (the console script, in that folder), exit 0.

The lines that read a file only the user has (``my_scene.toml``: the scene of
docs/scene-format.md; ``mine.exr``: a renderer's visibility) get one made the way the tour
implies: the docs' scene, and the ray-traced visibility of a run of the same scene. The
few lines left out are named in :data:`NOT_RUN`, each with why; every other line runs, so
a new line of the tour is run unless it is named there.
"""

from __future__ import annotations

import shlex
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from helpers import CONSOLE_SCRIPT, docs_block

from shadowproof.harness import cli
from shadowproof.harness.records import images

#: Seconds one tour line may take here.
LINE_TIMEOUT_S = 900

#: Tour lines (by their start) not run by this test, and why.
NOT_RUN = {
    "shadowproof run my_suite.toml --jobs 2": "the suite of docs/suites.md: 21 cases at full "
    "resolution (tests/test_docs_scene_format.py loads it; --jobs 2 is tested by "
    "tests/test_runner_matrix.py)",
    "shadowproof run my_suite.toml --scheduler local:4": "four worker processes on a 2-core "
    "machine (--scheduler local:N is tested by tests/test_cluster_interrupt.py)",
    "shadowproof run animated": "three animated scenes of 16 frames, two configurations: "
    "minutes (animated cases run in tests/test_runner_matrix.py)",
    "shadowproof scale": "every scaling family at default sizes: 3 min quiet, 10 loaded "
    "(benchmarks/loaded_commands.py runs it)",
}


def _tour() -> list[str]:
    """The tour's command lines, comments removed."""
    block = docs_block("README.md", "## A short tour", "sh")
    lines = [line.partition("  #")[0].strip() for line in block.splitlines()]
    return [line for line in lines if line.startswith("shadowproof")]


TOUR = _tour()
#: The lines this test runs.
RUN = [line for line in TOUR if not any(line.startswith(start) for start in NOT_RUN)]


def _main(*argv: str) -> None:
    assert cli.main([*argv]) == 0, argv


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> Path:
    """What the tour's lines read, made once: runs, a baseline, an export, images."""
    root = tmp_path_factory.mktemp("tour-inputs")
    scene = docs_block("docs/scene-format.md", "<!-- example: loads -->", "toml")
    (root / "my_scene.toml").write_text(scene)
    quick = ["--repetitions", "1"]
    _main("run", "contact_box", "-t", "shadow_map:resolution=256", "-o", str(root / "out"), *quick)
    _main("gate", str(root / "out"), "--baseline", str(root / "baseline.json"), "--update-baseline")
    shutil.copytree(root / "out", root / "maps")
    _main("run", "contact_box", "-t", "shadow_volume", "-o", str(root / "volumes"), *quick)
    lightmap = ["-t", "lightmap:texels_per_unit=8", "-o", str(root / "lm")]
    _main("run", "box_stack", *lightmap, *quick)
    _main("export", "--scene", "contact_box", "-o", str(root / "exported"))
    # A renderer that got every pixel right: the reference's visibility, 0 where it missed.
    light = root / "out" / "cases" / "contact_box" / "light0"
    truth = np.nan_to_num(images.read_image(light / "reference_visibility.exr")[..., 0], nan=0.0)
    images.write_exr(root / "mine.exr", truth)
    unshadowed = np.full((*truth.shape, 3), 200, np.uint8)
    images.write_png(root / "off.png", unshadowed)
    images.write_png(root / "on.png", np.round(unshadowed * truth[..., None]).astype(np.uint8))
    return root


def _inputs(argv: list[str]) -> list[str]:
    """The names ``argv`` reads that :func:`made` makes: every word but an output's
    (``-o X``), unless ``--replace`` says X holds a run already."""
    outputs = {argv[i + 1] for i, word in enumerate(argv[:-1]) if word in ("-o", "--out")}
    if "--replace" in argv:
        outputs = set()
    return [word for word in argv if word not in outputs]


def test_the_tour_lines_left_out_are_few_and_still_in_the_tour():
    assert len(TOUR) >= 20 and len(RUN) >= len(TOUR) - len(NOT_RUN)
    for start in NOT_RUN:
        assert any(line.startswith(start) for line in TOUR), start


@pytest.mark.slow
@pytest.mark.parametrize("line", RUN, ids=[" ".join(line.split()[1:4]) for line in RUN])
def test_a_tour_line_runs_as_written(line, made, tmp_path):
    argv = shlex.split(line)
    for word in _inputs(argv[1:]):
        source = made / word.rstrip("/")
        if word and source.exists():
            copy = shutil.copytree if source.is_dir() else shutil.copy2
            copy(source, tmp_path / word.rstrip("/"))
    done = subprocess.run(
        [str(CONSOLE_SCRIPT), *argv[1:]],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=LINE_TIMEOUT_S,
    )
    assert done.returncode == 0, (line, done.stdout[-2000:], done.stderr[-2000:])
