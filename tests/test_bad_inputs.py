"""Every malformed or hostile scene file and flag of tests/data/bad_inputs (issue 12, items
6-8), through the command line: exit 2 with one line naming the file and key (or the flag)
and nothing written to ``-o``, or, for the valid ones, exit 0 and finite metrics.

The data folder is written by tests/make_bad_inputs.py; the first test proves it is what
that script writes today, so the counts below are of real files.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys

import make_bad_inputs
import pytest

from shadowproof.harness import cli
from shadowproof.harness.cli import arguments as cli_arguments
from shadowproof.scenes import limits

DATA = make_bad_inputs.FOLDER
INDEX = json.loads((DATA / "cases.json").read_text())
SCENES = {case["id"]: case for case in INDEX["scenes"]}
FLAGS = {case["id"]: case for case in INDEX["flags"]}
#: What every scene case runs with: one small technique, one repetition.
RUN_ARGS = ["-t", "shadow_map:resolution=64", "--repetitions", "1"]


def _main(argv) -> int:
    """``cli.main`` in this process; argparse's refusals exit through SystemExit."""
    try:
        return cli.main([str(a) for a in argv])
    except SystemExit as exc:
        return exc.code


def _one_line(capsys, argv) -> tuple[int, str]:
    """Exit code and the error line: the last line on stderr, the only one that is an
    error (a scene refused after its reference is traced follows that progress line)."""
    code = _main(argv)
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err, err
    lines = err.strip().splitlines()
    errors = [line for line in lines if line.startswith("shadowproof: error: ")]
    if code == 0:
        return code, err
    assert len(errors) == 1 and lines[-1] == errors[0], err
    assert all(line.startswith("reference ") for line in lines[:-1]), err
    return code, errors[0]


@pytest.fixture
def data(tmp_path):
    """A copy of the data folder (a run must never write into the repository)."""
    copy = tmp_path / "bad_inputs"
    shutil.copytree(DATA, copy)
    return copy


def test_data_folder_is_what_the_generator_writes(tmp_path):
    make_bad_inputs.write_all(tmp_path / "fresh")
    assert make_bad_inputs.differences(DATA, tmp_path / "fresh") == []


def test_counts_of_bad_inputs():
    """The issue's tester had 129 scenes and 42 flags; every one is kept here."""
    expects = [case["expect"] for case in SCENES.values()]
    assert len(SCENES) >= 129 and len(FLAGS) >= 42
    assert expects.count("ok") == 3 and expects.count("error") == len(SCENES) - 3
    assert len(list((DATA / "scenes").glob("*.toml"))) == len(SCENES)


@pytest.mark.parametrize("case_id", sorted(SCENES))
def test_bad_scene_through_run(capsys, tmp_path, data, case_id):
    case = SCENES[case_id]
    path = data / case["file"]
    out = tmp_path / "out"
    code, line = _one_line(
        capsys, ["run", path, "-o", out, "--cache-dir", tmp_path / "cache", *RUN_ARGS]
    )
    if case["expect"] == "ok":
        assert code == 0, line
        results = json.loads((out / "results.json").read_text())
        assert results["cases"], results
        for record in results["cases"]:
            assert record["metrics"]["scored_pixels"] > 0
            assert all(
                v is None or math.isfinite(v)
                for v in record["metrics"].values()
                if isinstance(v, float)
            )
        return
    assert code == 2, line
    assert line.startswith("shadowproof: error: "), line
    where = f"{path}: {case['key']}: " if case["key"] else f"{path}: "
    assert re.search(re.escape(where) + ".*" + re.escape(case["fragment"]), line), line
    assert not out.exists()


@pytest.mark.parametrize("case_id", sorted(FLAGS))
def test_bad_flag_through_run(capsys, tmp_path, data, case_id):
    case = FLAGS[case_id]
    out = tmp_path / "out"
    argv = [
        a.replace("{scene}", str(data / "valid_small.toml")).replace("{out}", str(out))
        for a in case["argv"]
    ]
    code, line = _one_line(capsys, ["run", *argv, "--cache-dir", tmp_path / "cache"])
    assert code == 2, line
    assert line.startswith("shadowproof: error: ") and case["flag"] in line, line
    assert case["fragment"] in line, line
    assert not out.exists()


@pytest.mark.parametrize(
    "case_id",
    [
        "hostile-random-bytes",
        "hostile-arrays-nested-5000",
        "hostile-obj-vertex-1e308",
        "hostile-far-1e308",
    ],
)
def test_a_sample_in_a_fresh_process_has_no_traceback(tmp_path, data, case_id):
    """The in-process runs above catch SystemExit; a real process proves the exit code."""
    path = data / SCENES[case_id]["file"]
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "shadowproof.harness.cli",
            "run",
            str(path),
            "-o",
            str(tmp_path / "out"),
            *RUN_ARGS,
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert proc.stderr.startswith(f"shadowproof: error: {path}: "), proc.stderr
    assert not (tmp_path / "out").exists()


def test_flag_sample_in_a_fresh_process(tmp_path, data):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "shadowproof.harness.cli",
            "run",
            str(data / "valid_small.toml"),
            "--jobs",
            "100000",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"shadowproof: error: run: argument --jobs: 100000 is more than {cli_arguments.MAX_JOBS}, the "
        "CPUs of this machine (see `shadowproof run --help`)"
    ]


def test_scene_file_over_the_size_bound(capsys, tmp_path):
    path = tmp_path / "big.toml"
    with open(path, "wb") as f:
        f.write((make_bad_inputs.scene_text() + "#").encode())
        f.write(b" " * limits.MAX_SCENE_FILE_BYTES)
    code, line = _one_line(capsys, ["run", path, "-o", tmp_path / "out"])
    assert code == 2
    assert line == (
        f"shadowproof: error: {path}: the file is larger than 16777216 bytes "
        "(16 MiB), the most a scene file may hold"
    )


def test_mesh_file_over_the_size_bound_is_refused_unread(capsys, tmp_path):
    """A sparse file: its size is what counts, and it is never read."""
    mesh = tmp_path / "huge.obj"
    with open(mesh, "wb") as f:
        f.truncate(limits.MAX_MESH_FILE_BYTES + 1)
    path = tmp_path / "scene.toml"
    path.write_text(make_bad_inputs.obj_scene("huge.obj"))
    code, line = _one_line(capsys, ["run", path, "-o", tmp_path / "out"])
    assert code == 2
    assert (
        f"{path}: objects[0].mesh.file: 'huge.obj' is {limits.MAX_MESH_FILE_BYTES + 1} "
        "bytes; a mesh file may be at most 134217728 bytes" in line
    )


def test_suite_file_of_invalid_utf8_is_a_scene_error(capsys, tmp_path):
    """is_suite_file read it as text and raised UnicodeDecodeError (issue 12, item 7)."""
    path = tmp_path / "suite.toml"
    path.write_bytes(b'scenes = ["caf\xe9"]\n')
    code, line = _one_line(capsys, ["run", path, "-o", tmp_path / "out"])
    assert code == 2 and f"{path}: not a text file: byte 14 is not valid UTF-8" in line


@pytest.mark.parametrize("techniques", ["[]", '"shadow_map"', "{}"])
def test_a_suite_whose_techniques_are_not_a_non_empty_array_is_refused(
    capsys, tmp_path, techniques
):
    """``techniques = []`` ran nothing and exited 0 with an empty results.json."""
    path = tmp_path / "suite.toml"
    path.write_text(f'scenes = ["contact_box"]\ntechniques = {techniques}\n')
    code, line = _one_line(capsys, ["run", path, "-o", tmp_path / "out"])
    assert code == 2
    assert f"{path}: techniques: expected a non-empty array of tables" in line
    assert not (tmp_path / "out").exists()
