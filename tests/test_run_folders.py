"""Malformed and hostile run folders (issue 12, items 1, 9, 10, 12, 13) through every reader.

Each folder of tests/data/bad_results (written by tests/make_bad_results.py, checked
below to be what it writes) goes through ``report``, ``gate`` as the run and as the
baseline, and ``pareto``: exit 2 with one line naming the file and the key, or, where
``cases.json`` says ``ok``, exit 0 and the reader's output. Folders with a FIFO, a device
or a sparse file of gigabytes run in a child process under a timeout, so a reader that
blocked or read them would fail the test instead of hanging it.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import make_bad_results
import numpy as np
import pytest

from shadowproof.harness import cli
from shadowproof.harness.records import images, results

DATA = make_bad_results.FOLDER
INDEX = json.loads((DATA / "cases.json").read_text())
CASES = {case["id"]: case for case in INDEX}
#: Setup steps that make a file no reader may open or read in full.
BOUNDED_OPS = ("fifo", "sparse")
#: Seconds a child process gets for all four readers of one folder.
CHILD_TIMEOUT_S = 120


def _needs_child(case) -> bool:
    return any(
        step["op"] in BOUNDED_OPS or step.get("to", "").startswith("/dev/")
        for step in case["setup"]
    )


def _write_images(run_dir: Path) -> None:
    """Small images at every path of the valid document's artifacts."""
    w, h = make_bad_results.IMAGE_SIZE
    ramp = np.linspace(0, 1, w * h, dtype=np.float32).reshape(h, w)
    arts = make_bad_results.ARTIFACTS
    images.write_exr(run_dir / arts["reference_visibility"], (ramp > 0.3).astype(np.float32))
    images.write_exr(run_dir / arts["reference_position"], np.dstack([ramp] * 3))
    images.write_exr(run_dir / arts["technique_visibility"], (ramp > 0.35).astype(np.float32))
    images.write_png(
        run_dir / arts["error_classes"], np.dstack([(ramp * 255).astype(np.uint8)] * 3)
    )


def _setup(run_dir: Path, steps) -> None:
    for step in steps:
        path = run_dir / step["path"]
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)
        path.parent.mkdir(parents=True, exist_ok=True)
        if step["op"] == "symlink":
            path.symlink_to(step["to"])
        elif step["op"] == "fifo":
            os.mkfifo(path)
        elif step["op"] == "folder":
            path.mkdir()
        elif step["op"] == "sparse":
            with open(path, "wb") as fh:
                fh.truncate(step["bytes"])


def _folder(root: Path, cid: str) -> Path:
    """A copy of the case's folder with the valid document's images and its setup done."""
    run_dir = root / cid
    shutil.copytree(DATA / cid, run_dir)
    (run_dir / ".keep").unlink(missing_ok=True)
    _write_images(run_dir)
    _setup(run_dir, CASES[cid]["setup"])
    return run_dir


def _argv(reader: str, run_dir: Path, good: Path, out: Path) -> list[str]:
    return {
        "report": ["report", str(run_dir), "-o", str(out / "report")],
        "gate_run": ["gate", str(run_dir), "--baseline", str(good)],
        "gate_baseline": ["gate", str(good), "--baseline", str(run_dir)],
        "pareto": ["pareto", str(run_dir)],
    }[reader]


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    return _folder(tmp_path_factory.mktemp("good"), "valid")


def _in_process(capsys, argv) -> tuple[int, str, str]:
    try:
        code = cli.main(argv)
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


_CHILD = """
import contextlib, io, json, sys
from shadowproof.harness import cli
outcomes = []
for argv in json.loads(sys.argv[1]):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(argv)
    outcomes.append([code, out.getvalue(), err.getvalue()])
print(json.dumps(outcomes))
"""


def _check(reader, expect, fragment, run_dir, code, out, err):
    assert "Traceback" not in out + err
    if expect == "ok":
        assert code == 0, err
        return
    assert code == cli.EXIT_USAGE, (reader, code, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("shadowproof: error: "), err
    assert fragment[reader] in lines[0], (reader, lines[0])
    assert str(run_dir) in lines[0]  # names the file (or the artifact) of the bad folder


def test_data_folder_is_what_the_generator_writes():
    assert make_bad_results.main(["--check"]) == 0


def test_counts_of_bad_run_folders():
    """77 folders: one valid, 76 malformed or hostile; 4 readers each (score reads none)."""
    outcomes = [
        (r, c["expect"][r]) for c in INDEX if c["id"] != "valid" for r in make_bad_results.READERS
    ]
    assert len(INDEX) == 77 and len(outcomes) == 76 * 4
    assert sum(1 for _, e in outcomes if e == "error") == 292
    ok = sorted(
        {
            c["id"]
            for c in INDEX
            for r in c["expect"]
            if c["expect"][r] == "ok" and c["id"] != "valid"
        }
    )
    # Readers that open no image run correctly on a folder without (some of) its images.
    assert ok == [
        "artifact-key-missing",
        "artifact-missing-file",
        "artifacts-missing",
        "baseline-file",
    ]
    assert sum(map(_needs_child, INDEX)) == 6


@pytest.mark.parametrize("cid", [c for c in CASES if not _needs_child(CASES[c])])
def test_bad_run_folder_through_every_reader(capsys, tmp_path, good, cid):
    case = CASES[cid]
    run_dir = _folder(tmp_path, cid)
    for reader in make_bad_results.READERS:
        code, out, err = _in_process(capsys, _argv(reader, run_dir, good, tmp_path))
        _check(reader, case["expect"][reader], case["fragment"], run_dir, code, out, err)
        if reader == "report" and case["expect"][reader] == "error":
            assert not (tmp_path / "report" / "img" / "c0-errors.png").exists()
        if reader.startswith("gate") and case["expect"][reader] == "ok":
            assert "result: no regression" in out


@pytest.mark.parametrize("cid", [c for c in CASES if _needs_child(CASES[c])])
def test_special_file_run_folder_in_a_child_process(tmp_path, good, cid):
    """FIFOs, devices and gigabyte files: refused from their stat, never opened or read."""
    case = CASES[cid]
    run_dir = _folder(tmp_path, cid)
    argvs = [_argv(r, run_dir, good, tmp_path) for r in make_bad_results.READERS]
    child = subprocess.run(
        [sys.executable, "-c", _CHILD, json.dumps(argvs)],
        capture_output=True,
        text=True,
        timeout=CHILD_TIMEOUT_S,
    )
    assert child.returncode == 0, child.stderr
    for reader, (code, out, err) in zip(make_bad_results.READERS, json.loads(child.stdout)):
        _check(reader, case["expect"][reader], case["fragment"], run_dir, code, out, err)


def test_report_never_copies_what_a_symlink_names(capsys, tmp_path, good):
    """Issue 12, item 1: the password-hash file came out as a world-readable copy."""
    secret = tmp_path / "secret"
    secret.write_text("root:$6$hash\n")
    secret.chmod(0o640)
    run_dir = _folder(tmp_path, "valid")
    _setup(
        run_dir,
        [{"op": "symlink", "path": make_bad_results.ARTIFACTS["error_classes"], "to": str(secret)}],
    )
    code, _, err = _in_process(capsys, ["report", str(run_dir)])
    assert code == 2 and "error_classes.png: a symlink" in err
    copies = [
        p
        for p in run_dir.rglob("*")
        if p.is_file() and not p.is_symlink() and p.read_bytes() == secret.read_bytes()
    ]
    assert copies == []
    assert not (run_dir / "report").exists()  # refused before the report folder was made


def test_artifact_path_stays_inside_the_run_folder(tmp_path):
    run_dir = tmp_path / "run"
    (run_dir / "cases").mkdir(parents=True)
    (run_dir / "cases" / "a.png").write_bytes(b"x")
    assert results.artifact_path(run_dir, "cases/a.png") == run_dir / "cases" / "a.png"
    for bad, message in (
        ("../x", "points outside"),
        ("/etc/passwd", "points outside"),
        ("cases/missing.png", "no such artifact"),
        ("", "is not a path"),
    ):
        with pytest.raises(results.ResultsError, match=message):
            results.artifact_path(run_dir, bad)
    assert results.artifact_path(run_dir, "cases/missing.png", missing_ok=True) is None
    with pytest.raises(results.ResultsError, match="more than the 0 bytes"):
        results.artifact_path(run_dir, "cases/a.png", max_bytes=0)


def test_read_run_folder_gives_the_folder_and_its_checked_results(tmp_path, good):
    assert results.read_run_folder(good) == (good, results.read_results(good))
    assert results.read_run_folder(good / "results.json")[0] == good
    with pytest.raises(results.ResultsError, match="no such results file"):
        results.read_run_folder(tmp_path)


def test_gate_fails_a_metric_it_cannot_compare():
    """Issue 12, item 10: a non-numeric metric was 'not compared' and passed."""
    from shadowproof.harness.compare import gate

    base = make_bad_results.VALID
    run = json.loads(json.dumps(base))
    run["cases"][0]["metrics"]["acne_rate"] = "0.01"  # built in code, never loaded
    report = gate.compare(base, run)
    (finding,) = [f for f in report.cases[0].metrics if f.metric == "acne_rate"]
    assert finding.verdict == "worse" and "cannot be compared" in finding.detail
    assert report.regression


# --------------------------------------------------------------------------- output folders


def _scene(tmp_path) -> Path:
    from helpers import SMALL_SCENE

    path = tmp_path / "small_box.toml"
    path.write_text(SMALL_SCENE)
    return path


RUN = ["-t", "shadow_map:resolution=64", "--repetitions", "1"]


def test_symlinked_folder_inside_the_output_is_refused(capsys, tmp_path):
    """Issue 12, item 12: ``cases/<scene>`` pointing elsewhere sent writes outside -o."""
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = tmp_path / "out"
    (out / "cases").mkdir(parents=True)
    (out / "cases" / "small_box").symlink_to(elsewhere)
    code, _, err = _in_process(capsys, ["run", str(_scene(tmp_path)), "-o", str(out), *RUN])
    assert code == 2
    assert f"{out / 'cases' / 'small_box'}: a symlink inside the output folder" in err
    assert list(elsewhere.iterdir()) == []
    assert not (out / "results.json").exists()


def test_symlinked_report_img_is_refused(capsys, tmp_path, good):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    report = tmp_path / "report"
    report.mkdir()
    (report / "img").symlink_to(elsewhere)
    code, _, err = _in_process(capsys, ["report", str(good), "-o", str(report)])
    assert code == 2 and f"{report / 'img'}: a symlink inside the output folder" in err
    assert list(elsewhere.iterdir()) == []


def test_output_files_get_the_umask_permissions(capsys, tmp_path):
    """Issue 12, item 13: mkstemp made results.json, the EXRs and PNGs 0600."""
    out = tmp_path / "out"
    old = os.umask(0o022)
    try:
        code, _, _ = _in_process(capsys, ["run", str(_scene(tmp_path)), "-o", str(out), *RUN])
        assert code == 0
        modes = {p.suffix: stat.S_IMODE(p.stat().st_mode) for p in out.rglob("*") if p.is_file()}
        assert modes == {".json": 0o644, ".exr": 0o644, ".png": 0o644}
        os.umask(0o077)
        code, _, _ = _in_process(
            capsys, ["run", str(_scene(tmp_path)), "-o", str(out), "--replace", *RUN]
        )
        assert code == 0
        assert stat.S_IMODE((out / "results.json").stat().st_mode) == 0o600
    finally:
        os.umask(old)


def test_edited_scene_rerun_into_the_same_folder_rewrites_its_reference(capsys, tmp_path):
    """Issue 12, item 4: the old reference EXRs were kept because they existed."""
    from helpers import LIGHT_POINT, cube_scene_toml

    scene = tmp_path / "box.toml"
    out = tmp_path / "out"
    scene.write_text(cube_scene_toml("box"))
    assert _in_process(capsys, ["run", str(scene), "-o", str(out), *RUN])[0] == 0
    scene.write_text(cube_scene_toml("box", lights=(LIGHT_POINT,)))  # same name, edited
    assert _in_process(capsys, ["run", str(scene), "-o", str(out), "--replace", *RUN])[0] == 0
    fresh = tmp_path / "fresh"
    assert _in_process(capsys, ["run", str(scene), "-o", str(fresh), *RUN])[0] == 0
    case = json.loads((out / "results.json").read_text())["cases"][0]
    for key in ("reference_visibility", "reference_position"):
        rerun = images.read_image(out / case["artifacts"][key])
        new = images.read_image(fresh / case["artifacts"][key])
        assert np.array_equal(rerun, new, equal_nan=True), key
