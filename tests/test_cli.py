"""The command line as a user runs it: exit codes, results.json, artifacts, the cache."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from helpers import SMALL_SCENE

from shadowproof.harness import cli
from shadowproof.harness.command import Command
from shadowproof.harness.records.images import read_image
from shadowproof.harness.scoring.error_classes import ERROR_CLASS_COLOURS
from shadowproof.harness.scoring.metrics import HARD_SHADOW_METRIC_NAMES


@pytest.fixture
def scene_file(tmp_path):
    path = tmp_path / "small_box.toml"
    path.write_text(SMALL_SCENE)
    return path


def _run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_run_writes_results_and_artifacts(capsys, tmp_path, scene_file):
    out = tmp_path / "out"
    code, stdout, _ = _run(
        capsys,
        "run",
        scene_file,
        "-o",
        out,
        "-t",
        "shadow_map:resolution=256|1024",
        "--repetitions",
        "2",
    )
    assert code == 0
    assert "results.json" in stdout
    results = json.loads((out / "results.json").read_text())
    assert results["schema_version"] == 1
    assert {"gl_renderer", "gl_version", "embree", "python", "cpu"} <= set(results["environment"])
    cases = results["cases"]
    assert len(cases) == 4  # 2 lights x 2 resolutions
    assert {c["params"]["resolution"] for c in cases} == {256, 1024}
    ids = [c["id"] for c in cases]
    assert len(set(ids)) == 4 and ids[0].startswith("small_box/light0/shadow_map-")
    for case in cases:
        assert set(HARD_SHADOW_METRIC_NAMES) <= set(case["metrics"])
        assert case["timing"]["repetitions"] == 2
        assert case["timing"]["technique_gpu_ms"] > 0
        assert case["counters"]["primary_rays"] == 96 * 72
        assert case["counters"]["reflection_rays"] == 0
        ref = read_image(out / case["artifacts"]["reference_visibility"])
        tech = read_image(out / case["artifacts"]["technique_visibility"])
        pos = read_image(out / case["artifacts"]["reference_position"])
        assert ref.shape == tech.shape == (72, 96, 1) and pos.shape == (72, 96, 3)
        assert np.isnan(ref[0, 0, 0])  # the sky: the top-left primary ray misses
        assert np.isnan(pos[0, 0]).all()
        classes = read_image(out / case["artifacts"]["error_classes"])
        colours = {tuple(c) for c in np.round(classes.reshape(-1, 3) * 255).astype(int)}
        assert colours <= set(ERROR_CLASS_COLOURS.values())
    assert not list(out.glob(".results-*"))  # no temporary file left behind


def test_sweep_from_the_command_line_in_order(capsys, tmp_path, scene_file):
    code, _, _ = _run(
        capsys,
        "run",
        scene_file,
        "-o",
        tmp_path / "o",
        "-t",
        "shadow_map:pcf=1|3,resolution=128",
        "--repetitions",
        "1",
    )
    assert code == 0
    cases = json.loads((tmp_path / "o" / "results.json").read_text())["cases"]
    assert [c["params"]["pcf"] for c in cases if c["light"] == 0] == [1, 3]


def test_second_run_reads_the_cache_and_no_cache_does_not(capsys, tmp_path, scene_file):
    args = [
        "run",
        scene_file,
        "-t",
        "shadow_map:resolution=256",
        "--repetitions",
        "1",
        "--cache-dir",
        tmp_path / "cache",
    ]
    assert _run(capsys, *args, "-o", tmp_path / "a")[0] == 0
    assert _run(capsys, *args, "-o", tmp_path / "b")[0] == 0
    assert _run(capsys, *args, "-o", tmp_path / "c", "--no-cache")[0] == 0
    status = {
        run: json.loads((tmp_path / run / "results.json").read_text())["scenes"]["small_box"][
            "reference_cache"
        ]
        for run in "abc"
    }
    assert status == {"a": "miss", "b": "hit", "c": "off"}
    same = [
        json.loads((tmp_path / run / "results.json").read_text())["cases"][0]["metrics"]
        for run in "abc"
    ]
    assert same[0] == same[1] == same[2]


def test_corrupted_cache_entry_is_detected_and_recomputed(capsys, tmp_path, scene_file):
    args = [
        "run",
        scene_file,
        "-t",
        "shadow_map:resolution=256",
        "--repetitions",
        "1",
        "--cache-dir",
        tmp_path / "cache",
    ]
    assert _run(capsys, *args, "-o", tmp_path / "a")[0] == 0
    (entry,) = (tmp_path / "cache" / "reference").glob("*.npz")
    data = bytearray(entry.read_bytes())
    data[len(data) // 2] ^= 0xFF
    entry.write_bytes(bytes(data))
    assert _run(capsys, *args, "-o", tmp_path / "b")[0] == 0
    results = [json.loads((tmp_path / r / "results.json").read_text()) for r in "ab"]
    assert results[1]["scenes"]["small_box"]["reference_cache"] == "corrupt"
    assert results[0]["cases"][0]["metrics"] == results[1]["cases"][0]["metrics"]
    assert _run(capsys, *args, "-o", tmp_path / "c")[0] == 0  # rewritten: a hit again
    again = json.loads((tmp_path / "c" / "results.json").read_text())
    assert again["scenes"]["small_box"]["reference_cache"] == "hit"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "no_such_scene"], "no_such_scene"),
        (["run", "contact_box", "-t", "shadow_map:resolution=abc"], "resolution"),
        (["run", "contact_box", "-t", "shadow_map:pcf=2"], "odd"),
        (["run", "contact_box", "-t", "shadow_map:bias=1"], "unknown parameter 'bias'"),
        (["run", "contact_box", "-t", "shadow_mop"], "unknown technique 'shadow_mop'"),
        (["run", "contact_box", "-t", "shadow_map:depth_format=depth16"], "depth24, depth32f"),
        (["run", "contact_box", "--jobs", "0"], "--jobs"),
    ],
)
def test_bad_usage_is_one_line_and_exit_2(capsys, tmp_path, argv, message):
    code, _, err = _run(capsys, *argv, "-o", tmp_path / "o")
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("shadowproof: error: ")
    assert message in lines[0]
    assert not (tmp_path / "o" / "results.json").exists()


def test_bad_scene_file_names_file_and_key(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(SMALL_SCENE.replace("resolution = [96, 72]", "resolution = [96, 72]\nfov = 45"))
    code, _, err = _run(capsys, "run", bad, "-o", tmp_path / "o")
    assert code == 2
    assert str(bad) in err and "camera.fov" in err and "Traceback" not in err


def test_no_gl_context_exits_3_with_what_to_install(capsys, tmp_path, scene_file, monkeypatch):
    from shadowproof.raster.context import GLUnavailableError

    def no_gl():
        raise GLUnavailableError(
            "cannot create a headless OpenGL 3.3 context through EGL; install an EGL driver"
        )

    monkeypatch.setattr("shadowproof.harness.run.runner.get_context", no_gl)
    code, _, err = _run(capsys, "run", scene_file, "-o", tmp_path / "o")
    assert code == 3 and "install" in err


def test_a_gl_timer_that_never_reads_right_is_kept_apart_and_the_run_completes(
    capsys, tmp_path, scene_file, monkeypatch
):
    """A GL timer reading longer than the wall clock around it, every try (as llvmpipe's
    32-bit reading of a long pass was), never ends a run: exit 0, the case's metrics as
    ever, its GPU time null and marked unreliable with the reason, its wall clock kept, and
    one warning line for the run."""
    from shadowproof.raster import gpu_scene

    class Broken:
        elapsed = 2**32 - 1  # ns: 4294.967 ms, more than any of these passes takes

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            pass

    monkeypatch.setattr(gpu_scene, "_timer_query", lambda ctx: Broken())
    code, out, err = _run(capsys, "run", scene_file, "-o", tmp_path / "o")
    assert code == 0 and "Traceback" not in err, err
    results = json.loads((tmp_path / "o" / "results.json").read_text())
    for case in results["cases"]:
        timing = case["timing"]
        assert timing["gpu_timing_reliable"] is False
        assert "4294.967 ms" in timing["gpu_timing_note"]
        assert timing["technique_gpu_ms"] is None and timing["technique_cpu_ms"] > 0.0
        assert case["metrics"]["agreement"] > 0.9
    warnings = [line for line in out.splitlines() if "GL timer read implausibly" in line]
    n = len(results["cases"])
    assert n > 1 and len(warnings) == 1 and f"in {n} cases (" in warnings[0]


def test_scenes_and_techniques_list_what_exists(capsys):
    code, out, _ = _run(capsys, "scenes")
    assert code == 0 and "contact_box" in out and "suites: animated, default" in out
    code, out, _ = _run(capsys, "techniques")
    assert code == 0 and "shadow_map" in out and "depth_format" in out and "depth32f" in out


def test_console_script_runs_without_traceback(tmp_path):
    """The installed entry point itself, in a fresh process, on bad input."""
    proc = subprocess.run(
        [sys.executable, "-m", "shadowproof.harness.cli", "run", str(tmp_path / "x.toml")],
        capture_output=True,
        text=True,
        cwd=Path(__file__).parents[1],
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("shadowproof: error: ") and "Traceback" not in proc.stderr


def test_two_scenes_with_one_name_are_refused(capsys, tmp_path, scene_file):
    other = tmp_path / "copy" / "small_box.toml"
    other.parent.mkdir()
    other.write_text(SMALL_SCENE.replace("[3.2, -3.6, 2.4]", "[3.0, -3.0, 2.0]"))
    code, _, err = _run(capsys, "run", scene_file, other, "-o", tmp_path / "o")
    assert code == 2 and "'small_box' is also the name of" in err and str(other) in err
    assert not (tmp_path / "o").exists()


def test_an_output_path_under_a_file_is_refused_before_any_work(capsys, tmp_path, scene_file):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    code, _, err = _run(capsys, "run", scene_file, "-o", blocker / "out")
    assert code == 2 and "is a file, not a directory" in err and "Traceback" not in err


def test_missing_embree_exits_3_with_what_to_install(capsys, tmp_path, scene_file, monkeypatch):
    import sys as _sys

    monkeypatch.setitem(_sys.modules, "embreex", None)  # import embreex now fails
    code, _, err = _run(capsys, "run", scene_file, "-o", tmp_path / "o")
    assert code == 3 and "pip install embreex" in err and "Traceback" not in err


def test_each_case_reports_as_it_finishes(tmp_path, scene_file, monkeypatch):
    """--jobs 1 runs one case at a time: each progress line comes before the next case."""
    from shadowproof.harness.run import runner
    from shadowproof.harness.run.suite import make_plan

    events, real = [], runner.run_case

    def traced(task):
        events.append("start")
        return real(task)

    monkeypatch.setattr(runner, "run_case", traced)
    plan = make_plan([str(scene_file)], ["shadow_map:resolution=64"])
    runner.run(
        plan,
        tmp_path / "o",
        repetitions=1,
        progress=lambda kind, payload: events.append(kind) if kind == "case" else None,
    )
    assert events == ["start", "case", "start", "case"]


def test_effects_decide_what_is_traced(capsys, tmp_path):
    """A scene that lists no hard_shadows traces no shadow rays for its hard lights."""
    path = tmp_path / "listed.toml"
    path.write_text(
        SMALL_SCENE.replace('description = "test"', 'description = "test"\neffects = []')
    )
    from shadowproof import scenes
    from shadowproof.reference import Reference

    frame = Reference(cache=None).frame(scenes.load_scene(path))
    assert frame.shadow_rays == 0 and all(lv is None for lv in frame.lights)
    assert frame.reflection_rays == 0


def test_the_report_verb_comes_through_its_entry_point():
    """The CLI never imports reports: ``report`` is found in ``shadowproof.commands``."""
    from shadowproof.reports.command import Report

    names = [c.name for c in cli.commands()]
    assert names == [
        "run",
        "scenes",
        "techniques",
        "gate",
        "score",
        "export",
        "pareto",
        "scale",
        "bias",
        "report",
    ]
    assert cli.commands()[-1] is Report


def test_a_verb_claimed_twice_is_an_error_naming_both(monkeypatch):
    class OtherGate(Command):
        name = "gate"

    fake = SimpleNamespace(name="gate", value="elsewhere:OtherGate", load=lambda: OtherGate)
    monkeypatch.setattr(metadata, "entry_points", lambda group: [fake])
    with pytest.raises(
        cli.CommandConflictError,
        match="'gate' is defined twice: by shadowproof.harness.cli.gate and by elsewhere:OtherGate",
    ):
        cli.commands()
