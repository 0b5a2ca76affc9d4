"""One path for every case: every built-in suite, at a small resolution, gives the same
results through ``--jobs 1``, ``--jobs 2`` and a Dask cluster of two worker processes.

Same case ids in the same order, every non-timing value bit for bit (metrics, sequences,
counters, diagnostics), and the same artifact files. A runner adds only where the work
happens; what a case is, and how it is rendered, scored and written, is one code path
(``harness.run.case`` and ``harness.run.animation``).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tomllib
from importlib import resources
from pathlib import Path

import pytest

from shadowproof.harness import cli
from shadowproof.scenes import builtin_suite_names

distributed_pkg = (
    pytest.importorskip("distributed")
    if os.environ.get("CI") != "true"
    else __import__("distributed")
)

#: The camera resolution every scene is run at: small enough for the whole matrix to run
#: in minutes, large enough that every scene keeps scored pixels under every light.
SMALL_RESOLUTION = (96, 72)
#: What differs between two runs of the same cases by design.
RUN_DEPENDENT = {"timing", "reference_cache"}


@pytest.fixture(scope="module")
def small_scenes(tmp_path_factory):
    """The built-in scenes and suites at :data:`SMALL_RESOLUTION`, beside their meshes."""
    root = tmp_path_factory.mktemp("small")
    package = resources.files("shadowproof.scenes")
    shutil.copytree(package / "meshes", root / "meshes")
    (root / "builtin").mkdir()
    width, height = SMALL_RESOLUTION
    for path in (package / "builtin").iterdir():
        if path.name.endswith(".toml"):
            text, count = re.subn(
                r"(?m)^resolution = \[\d+, \d+\]",
                f"resolution = [{width}, {height}]",
                path.read_text(),
            )
            assert count == 1, path.name
            (root / "builtin" / path.name).write_text(text)
    (root / "suites").mkdir()
    for name in builtin_suite_names():
        text = (package / "suites" / f"{name}.toml").read_text()
        scene_names = tomllib.loads(text)["scenes"]
        paths = ", ".join(f'"../builtin/{s}.toml"' for s in scene_names)
        text = re.sub(r"(?m)^scenes = \[.*\]$", f"scenes = [{paths}]", text)
        (root / "suites" / f"{name}.toml").write_text(text)
    return root


@pytest.fixture(scope="module")
def scheduler():
    """A scheduler and two worker processes (each with its own GL context)."""
    from distributed import LocalCluster

    from shadowproof.harness.run.distributed import close_local_cluster

    cluster = LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=50
    )
    try:
        yield cluster.scheduler_address
    finally:  # a worker slow to exit under load is no failure of these tests
        close_local_cluster(cluster)


def _run(suite: Path, out: Path, *where) -> dict:
    assert (
        cli.main(
            [
                "run",
                str(suite),
                "--repetitions",
                "1",
                "--no-cache",
                "--allow-outside-paths",
                "-o",
                str(out),
                *where,
            ]
        )
        == 0
    )
    return json.loads((out / "results.json").read_text())


def _comparable(value):
    """``value`` without what differs between runs by design (timings, cache status)."""
    if isinstance(value, dict):
        return {k: _comparable(v) for k, v in value.items() if k not in RUN_DEPENDENT}
    if isinstance(value, list):
        return [_comparable(v) for v in value]
    if isinstance(value, float) and value != value:
        return "NaN"  # NaN == NaN for the comparison
    return value


def _artifact_files(out: Path) -> list[str]:
    return sorted(
        str(p.relative_to(out)) for p in out.rglob("*") if p.is_file() and p.name != "results.json"
    )


@pytest.mark.slow
@pytest.mark.parametrize("suite", builtin_suite_names())
def test_every_runner_gives_the_same_cases_metrics_and_artifacts(
    small_scenes, scheduler, tmp_path, suite
):
    path = small_scenes / "suites" / f"{suite}.toml"
    runs = {
        "--jobs 1": _run(path, tmp_path / "jobs1"),
        "--jobs 2": _run(path, tmp_path / "jobs2", "--jobs", "2"),
        "--scheduler": _run(path, tmp_path / "cluster", "--scheduler", scheduler),
    }
    local = runs["--jobs 1"]
    assert local["cases"], suite
    for where, results in runs.items():
        assert [c["id"] for c in results["cases"]] == [c["id"] for c in local["cases"]], where
        for mine, theirs in zip(results["cases"], local["cases"]):
            assert _comparable(mine) == _comparable(theirs), (where, mine["id"])
    files = _artifact_files(tmp_path / "jobs1")
    assert _artifact_files(tmp_path / "jobs2") == files
    assert _artifact_files(tmp_path / "cluster") == files
    if suite == "animated":  # every animated case scored as a sequence, on every runner
        for results in runs.values():
            assert all(
                c["sequence"]["frames"] > 1 and "flicker_rate" in c["metrics"]
                for c in results["cases"]
            )
