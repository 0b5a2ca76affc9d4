"""Nothing already written is lost or left half-written: interrupted runs, atomic files."""

from __future__ import annotations

import json

import pytest
from helpers import SMALL_SCENE

from shadowproof.harness import cli
from shadowproof.harness.records.results import ResultsError, read_results, write_results
from shadowproof.harness.run import runner


@pytest.fixture
def scene_file(tmp_path):
    path = tmp_path / "small_box.toml"
    path.write_text(SMALL_SCENE)
    return path


def test_ctrl_c_leaves_the_old_results_intact_and_the_next_run_resumes(
    capsys, tmp_path, scene_file, monkeypatch
):
    out, cache = tmp_path / "out", tmp_path / "cache"
    args = [
        "run",
        str(scene_file),
        "-o",
        str(out),
        "--cache-dir",
        str(cache),
        "--repetitions",
        "1",
        "-t",
        "shadow_map:resolution=128|256",
    ]
    assert cli.main(args) == 0
    before = (out / "results.json").read_text()
    old_images = sorted(p.relative_to(out) for p in (out / "cases").rglob("*") if p.is_file())
    args.append("--replace")  # the reruns below replace this run

    real_run_case, calls = runner.run_case, []

    def interrupted(task):
        calls.append(task)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_run_case(task)

    monkeypatch.setattr(runner, "run_case", interrupted)
    (cache / "reference").mkdir(exist_ok=True)
    for entry in (cache / "reference").glob("*.npz"):
        entry.unlink()  # the interrupted run must trace (and cache) afresh
    assert cli.main(args) == 130
    err = capsys.readouterr().err
    assert "interrupted" in err and "Traceback" not in err
    assert (out / "results.json").read_text() == before  # untouched, not half-written
    assert not list(out.glob(".results-*"))
    # --replace set the old run's images aside, and put them back when the run stopped.
    assert sorted(p.relative_to(out) for p in (out / "cases").rglob("*") if p.is_file()) == (
        old_images
    )
    assert not list(out.glob(".replaced-*"))
    assert list((cache / "reference").glob("*.npz"))  # the traced reference survived

    monkeypatch.setattr(runner, "run_case", real_run_case)
    assert cli.main(args) == 0
    resumed = json.loads((out / "results.json").read_text())
    assert resumed["scenes"]["small_box"]["reference_cache"] == "hit"


def test_write_results_is_atomic_when_serialising_fails(tmp_path):
    path = tmp_path / "results.json"
    write_results(path, {"schema_version": 1, "cases": []})
    with pytest.raises(ValueError, match="not JSON compliant"):
        write_results(path, {"schema_version": 1, "cases": [float("nan")]})
    assert read_results(path) == {"schema_version": 1, "cases": []}
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]


@pytest.mark.parametrize(
    "content, message",
    [
        ("{not json", "corrupted results"),
        ('{"cases": []}', "schema_version: missing"),
        ('{"schema_version": 0, "cases": []}', "schema_version: 0 is not supported"),
        ('{"schema_version": 1, "cases": 3}', "cases: expected a list"),
        ("", "corrupted results"),
    ],
)
def test_corrupted_or_old_results_are_clear_errors(tmp_path, content, message):
    (tmp_path / "results.json").write_text(content)
    with pytest.raises(ResultsError, match=message):
        read_results(tmp_path)
