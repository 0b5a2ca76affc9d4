"""Two processes at one output folder: one writer at a time, and a report never mixes runs.

``run`` and ``score`` hold ``OUT/.shadowproof.lock`` while they write
(:mod:`harness.records.lock`): a second writer is refused with one line naming the
holder's process id, ``report`` refuses a folder being written, and the lock of a dead
process is taken over.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import SMALL_SCENE

from shadowproof.harness import cli
from shadowproof.harness.records.lock import LOCK_NAME, writing

#: Rounds of each race (issue 28: 20).
ROUNDS = 20
#: Seconds a child run may take on a loaded machine.
RUN_TIMEOUT_S = 600
SCRIPT = Path(sys.executable).with_name("shadowproof")


@pytest.fixture
def scene(tmp_path):
    path = tmp_path / "small_box.toml"
    path.write_text(SMALL_SCENE)
    return path


def test_a_second_writer_is_refused_naming_the_holder(tmp_path, scene, capsys):
    out = tmp_path / "out"
    with writing(out):
        code = cli.main(
            ["run", str(scene), "-t", "shadow_map", "--repetitions", "1", "-o", str(out)]
        )
        err = capsys.readouterr().err
        assert code == 2 and f"(pid {os.getpid()}) is writing this folder" in err
        assert len(err.strip().splitlines()) == 1
        assert not (out / "results.json").exists()
        code = cli.main(["report", str(out)])
        assert code == 2 and f"process {os.getpid()} is writing this run" in capsys.readouterr().err
    assert not (out / LOCK_NAME).exists()


def test_the_lock_of_a_dead_process_is_taken_over(tmp_path, scene):
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_NAME).write_text("999999\n")  # what a `kill -9` leaves: a file, no lock
    assert (
        cli.main(["run", str(scene), "-t", "shadow_map", "--repetitions", "1", "-o", str(out)]) == 0
    )
    assert (out / "results.json").exists() and not (out / LOCK_NAME).exists()


def test_a_refused_input_leaves_no_folder_behind(tmp_path):
    out = tmp_path / "new"
    assert cli.main(["run", str(tmp_path / "missing.toml"), "-o", str(out)]) == 2
    assert not out.exists()


def _start_run(scene, out, technique):
    return subprocess.Popen(
        [str(SCRIPT), "run", str(scene), "-t", technique, "--repetitions", "1", "-o", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _consistent(out: Path) -> set:
    """The techniques of the one run results.json holds; every artifact it names exists,
    and every case folder is one of its cases'."""
    results = json.loads((out / "results.json").read_text())
    techniques = {c["technique"] for c in results["cases"]}
    named = set()
    for case in results["cases"]:
        for path in case["artifacts"].values():
            if isinstance(path, str):
                assert (out / path).is_file(), path
                named.add(Path(path).parent)
    folders = {p.relative_to(out) for p in out.glob("cases/*/light*/*") if p.is_dir()}
    assert folders <= named, folders - named
    return techniques


@pytest.mark.slow
def test_two_runs_into_one_folder_never_mix(tmp_path, scene):
    """Two runs started together into one -o, 20 rounds: one writes, the other is refused
    (it found the lock, or the first run's results.json); results.json always holds one
    run's cases, with that run's images and no other's."""
    for k in range(ROUNDS):
        out = tmp_path / f"out{k}"
        first = _start_run(scene, out, "shadow_map")
        time.sleep(0.05 * (k % 5))  # offsets from 0 to 0.2 s
        second = _start_run(scene, out, "shadow_volume")
        codes = []
        for process in (first, second):
            _, err = process.communicate(timeout=RUN_TIMEOUT_S)
            codes.append(process.returncode)
            assert "Traceback" not in err
        assert sorted(codes) == [0, 2], (k, codes)
        winner = "shadow_map" if codes[0] == 0 else "shadow_volume"
        assert _consistent(out) == {winner}, k
        assert not (out / LOCK_NAME).exists()


@pytest.mark.slow
def test_a_report_during_a_run_is_refused_or_of_one_run(tmp_path, scene):
    """``report`` while a run writes the folder, 20 rounds: refused (exit 2, naming the
    writer) while it writes; once it is done, a report of that run alone."""
    base = tmp_path / "base"
    assert (
        cli.main(["run", str(scene), "-t", "shadow_map", "--repetitions", "1", "-o", str(base)])
        == 0
    )
    for k in range(ROUNDS):
        out = tmp_path / f"out{k}"
        run = subprocess.Popen(
            [
                str(SCRIPT),
                "run",
                str(scene),
                "-t",
                "shadow_volume",
                "--repetitions",
                "1",
                "-o",
                str(out),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        time.sleep(0.1 * (k % 10))
        report = subprocess.run(
            [str(SCRIPT), "report", str(out)],
            capture_output=True,
            text=True,
            timeout=RUN_TIMEOUT_S,
        )
        run.communicate(timeout=RUN_TIMEOUT_S)
        assert run.returncode == 0, k
        assert "Traceback" not in report.stderr
        if report.returncode == 0:
            assert "shadow_volume" in (out / "report" / "index.html").read_text()
        else:
            assert report.returncode == 2, (k, report.stderr)
            assert any(
                words in report.stderr
                for words in ("is writing this run", "no such", "changed while")
            ), report.stderr
        assert _consistent(out) == {"shadow_volume"}
