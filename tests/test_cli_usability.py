"""What a new user met on the command line (issue 26): a missing baseline, a sweep gated
by id, a run into a folder holding another run, ``--version``, plurals, listings that
misalign, summary rates over different pixel sets, and ``pareto`` over several runs."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from importlib import metadata
from pathlib import Path

import pytest
from helpers import cube_scene_toml

from shadowproof import scenes
from shadowproof.harness import cli
from shadowproof.harness.cli import progress
from shadowproof.harness.compare import gate, pareto
from shadowproof.harness.run import runner

SCENE = cube_scene_toml("usable_box")
#: Two resolution sweeps of one scene light that share no case id.
BASE_SWEEP = "shadow_map:resolution=512|1024"
OTHER_SWEEP = "shadow_map:resolution=256|2048"


def _main(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """``base`` and ``sweep``: the two sweeps, each printed output kept."""
    root = tmp_path_factory.mktemp("usability")
    (root / "usable_box.toml").write_text(SCENE)
    printed = {}
    for name, sweep in (("base", BASE_SWEEP), ("sweep", OTHER_SWEEP)):
        argv = [*_run_args(root), "-t", sweep, "-o", str(root / name)]
        done = subprocess.run(
            [sys.executable, "-m", "shadowproof.harness.cli", *argv],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert done.returncode == 0, done.stderr
        printed[name] = done.stdout
    return root, printed


def _run_args(root: Path) -> list[str]:
    return [
        "run",
        str(root / "usable_box.toml"),
        "--repetitions",
        "1",
        "--cache-dir",
        str(root / "cache"),
    ]


# --- item 1: a baseline that does not exist yet --------------------------------------------


def test_a_missing_baseline_names_the_command_that_writes_it(capsys, runs, tmp_path):
    root, _ = runs
    baseline = tmp_path / "baseline.json"
    code, out, err = _main(capsys, "gate", root / "sweep", "--baseline", baseline)
    assert code == cli.EXIT_USAGE and out == ""
    assert err.splitlines() == [
        f"shadowproof: error: {baseline}: no such results file; write this run as the "
        f"baseline with `shadowproof gate {root / 'sweep'} --baseline {baseline} "
        "--update-baseline` (or give an earlier run's folder as --baseline)"
    ]
    # The command it names works, and then the gate runs against it.
    code, out, _ = _main(
        capsys, "gate", root / "sweep", "--baseline", baseline, "--update-baseline"
    )
    assert code == cli.EXIT_OK and out.splitlines()[-1] == f"wrote baseline {baseline} (2 cases)"
    assert _main(capsys, "gate", root / "sweep", "--baseline", baseline)[0] == cli.EXIT_OK


# --- item 2: a sweep gated by id against other parameters ----------------------------------


def test_a_sweep_gated_by_id_says_which_match_mode_pairs_it(capsys, runs, tmp_path):
    root, _ = runs
    junit = tmp_path / "gate.xml"
    code, out, _ = _main(
        capsys, "gate", root / "sweep", "--baseline", root / "base", "--junit", junit
    )
    assert code == cli.EXIT_REGRESSION  # the baseline's cases are still missing
    hint = (
        "no case pairs by case id, but 2 of the baseline's 2 cases share scene, light and "
        "technique with cases of the run (their parameters differ); to gate those, pair "
        f"them with `shadowproof gate {root / 'sweep'} --baseline {root / 'base'} "
        "--match technique`"
    )
    lines = out.splitlines()
    assert f"note: {hint}" in lines
    assert lines[-3:] == [
        "0 cases compared: 0 metrics worse, 0 better, 0 timings slower; 2 cases missing, 2 new",
        "result: REGRESSION",
        f"wrote {junit}",
    ]
    assert sum(line.startswith("WORSE") and "missing" in line for line in lines) == 2
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite.find("system-out").text == hint
    # Paired as the note says: both cases compared, and no hint.
    code, out, _ = _main(
        capsys, "gate", root / "sweep", "--baseline", root / "base", "--match", "technique"
    )
    assert "2 cases compared" in out and "0 cases missing, 0 new" in out
    assert "no case pairs" not in out


def _case(cid, technique="shadow_map", light=0, scene="s"):
    return {
        "id": cid,
        "scene": scene,
        "light": light,
        "technique": technique,
        "params": {},
        "metrics": {},
        "timing": {},
    }


def test_the_hint_says_when_no_mode_pairs_and_keeps_quiet_when_one_case_pairs():
    volumes = {"cases": [_case("s/light0/shadow_volume-1", "shadow_volume")]}
    maps = {"cases": [_case("s/light0/shadow_map-1"), _case("s/light0/shadow_map-2")]}
    report = gate.compare(maps, volumes, match="technique")
    assert report.regression and report.notes == [
        "no case pairs by any --match mode (id, technique): the runs share 1 scene light "
        "(s/light0) but no technique on them"
    ]
    assert report.notes[0] in gate.format_table(report).splitlines()[-4]
    # One case pairs by id: the rest are missing and new as usual, with no hint.
    some = {"cases": [_case("s/light0/shadow_map-1"), _case("s/light0/shadow_map-3")]}
    assert gate.compare(maps, some).notes == []
    # No scene light in common: nothing to say.
    elsewhere = {"cases": [_case("t/light0/shadow_map-1", scene="t")]}
    assert gate.compare(maps, elsewhere).notes == []


# --- item 3: a run into a folder that holds another run ------------------------------------


def _files(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def test_a_run_into_a_folder_holding_a_run_is_refused_and_replace_replaces_it(
    capsys, runs, tmp_path
):
    root, _ = runs
    out = tmp_path / "out"
    shutil.copytree(root / "base", out)
    (out / "report").mkdir()
    (out / "report" / "index.html").write_text("<html>the old run's report</html>")
    (out / "notes.txt").write_text("mine")
    before = _files(out)
    args = [*_run_args(root), "-t", "shadow_map:resolution=128", "-o", out]

    code, printed, err = _main(capsys, *args)
    assert code == cli.EXIT_USAGE and printed == ""
    assert err.splitlines() == [
        f"shadowproof: error: -o/--out: {out} already holds a run ({out / 'results.json'}); "
        "give --replace to replace it (its cases/, report/ and results.json) or choose a "
        "fresh folder"
    ]
    assert _files(out) == before  # refused before anything was written

    code, printed, _ = _main(capsys, *args, "--replace")
    assert code == cli.EXIT_OK
    results = json.loads((out / "results.json").read_text())
    (case,) = results["cases"]
    assert case["params"]["resolution"] == 128
    cases = out / "cases" / "usable_box" / "light0"
    assert sorted(p.name for p in cases.iterdir()) == [
        "reference_shading.exr",
        "reference_visibility.exr",
        case["id"].rsplit("/", 1)[1],
    ]  # none of the old run's case folders is left beside the new one
    assert not (out / "report").exists()
    assert (out / "notes.txt").read_text() == "mine"  # not shadowproof's: kept
    assert not list(out.glob(".replaced-*"))


def test_a_replacing_run_that_fails_puts_the_old_run_back(capsys, runs, tmp_path, monkeypatch):
    root, _ = runs
    out = tmp_path / "out"
    shutil.copytree(root / "base", out)
    before = _files(out)

    def broken(task):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(runner, "run_case", broken)
    code, _, err = _main(capsys, *_run_args(root), "-t", "shadow_volume", "-o", out, "--replace")
    assert code == cli.EXIT_INTERNAL and "ZeroDivisionError" in err
    assert _files(out) == before  # results.json and every image of the old run


# --- item 4: --version ----------------------------------------------------------------------


def test_version_prints_the_installed_version_and_exits_0():
    done = subprocess.run(
        [sys.executable, "-m", "shadowproof.harness.cli", "--version"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout == f"shadowproof {metadata.version('shadowproof')}\n"
    assert done.stdout.split()[1].count(".") == 2  # X.Y.Z


# --- item 5: plurals, help, listings --------------------------------------------------------


def test_one_case_is_one_case(tmp_path):
    env = {"gl_renderer": "NVIDIA H100 80GB HBM3/PCIe/SSE2"}
    for n, words in ((0, "0 cases"), (1, "1 case"), (2, "2 cases")):
        lines = progress.closing_lines({"environment": env, "cases": [{}] * n}, tmp_path)
        assert lines == [f"wrote {tmp_path / 'results.json'} ({words})"]


def test_pareto_and_the_timing_warning_count_one_case_in_the_singular():
    cases = [
        {
            "id": f"s/light0/t-{k}",
            "scene": "s",
            "light": 0,
            "technique": "t",
            "params": {"k": k},
            "metrics": {"agreement": 0.99},
            "timing": {"technique_gpu_ms": None if k == 0 else 1.0, "gpu_timing_reliable": k != 0},
        }
        for k in range(2)
    ]
    text = pareto.format_fronts(pareto.pareto_fronts({"cases": cases}))
    assert "(s/light0: 1 case with no agreement or no reliable GPU time left out)" in text
    note = progress.unreliable_timing_note(cases)
    assert "in 1 case (s/light0/t-0)" in note


def test_the_run_prints_its_one_case_in_the_singular(capsys, runs, tmp_path):
    root, _ = runs
    out = tmp_path / "one"
    code, printed, _ = _main(capsys, *_run_args(root), "-t", "shadow_volume", "-o", out)
    assert code == cli.EXIT_OK
    assert f"wrote {out / 'results.json'} (1 case)" in printed.splitlines()
    baseline = tmp_path / "one.json"
    code, printed, _ = _main(capsys, "gate", out, "--baseline", baseline, "--update-baseline")
    assert printed.splitlines()[-1] == f"wrote baseline {baseline} (1 case)"


def test_the_gate_help_says_what_the_default_tolerances_are(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["gate", "--help"])
    assert exit_.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps the help
    assert "tolerances TOML (default: the built-in tolerances of docs/gating.md)" in text
    assert "None" not in text


def test_the_scenes_listing_sizes_its_columns_to_the_longest_name(capsys):
    code, out, _ = _main(capsys, "scenes")
    assert code == cli.EXIT_OK
    names = scenes.builtin_scene_names()
    lines = out.splitlines()[: len(names)]
    longest = max(len(n) for n in names)
    assert longest == len("hard_light_near_parallel_up")  # 27: wider than the old 24
    for name, line in zip(names, lines):
        assert line.startswith(name + " ")
    # Every column starts where it does on every line: tris, lights and description.
    assert len({line.index(" tris") for line in lines}) == 1
    assert len({line.index("[") for line in lines}) == 1
    starts = {line.index(scenes.load_builtin(n).description) for n, line in zip(names, lines)}
    assert starts == {max(line.index("]") + 1 for line in lines) + 2}


def test_the_techniques_listing_aligns_every_parameter_column(capsys):
    from shadowproof.raster import registry

    code, out, _ = _main(capsys, "techniques")
    assert code == cli.EXIT_OK
    params = [p for cls in registry.techniques().values() for p in cls.params]
    lines = [line for line in out.splitlines() if line.startswith("    ") and " default " in line]
    assert len(lines) == len(params)
    longest = max(len(p.name) for p in params)
    assert longest == len("pcf_receiver_plane")  # 18: wider than the old 14
    assert {line.index(" default ") for line in lines} == {4 + longest + 1 + len("float")}
    docs = {line.index(p.doc) for p, line in zip(params, lines)}
    assert len(docs) == 1  # every description starts in one column


# --- item 7: rates of different pixel sets --------------------------------------------------

#: The fence under vsm as issue 26 measured it: 0.70 % leak, 0.54 % aliasing.
FENCE_VSM = {
    "id": "fence/light0/vsm-6f46b9",
    "effect": "hard_shadows",
    "technique": "vsm",
    "params": {},
    "timing": {"technique_gpu_ms": 56.65},
    "metrics": {
        "scored_pixels": 231532,
        "error_pixels": 1308,
        "reference_lit_pixels": 226547,
        "reference_shadow_pixels": 4985,
        "agreement": 230224 / 231532,
        "iou": 0.7617,
        "shadow_recall": 0.8389,
        "acne_rate": 17 / 226547,
        "acne_pixels": 17,
        "peter_panning_rate": 0.0,
        "peter_panning_pixels": 0,
        "light_leak_rate": 35 / 4985,
        "light_leak_pixels": 35,
        "aliasing_rate": 1256 / 231532,
        "aliasing_pixels": 1256,
        "misregistration_rate": 0.0,
        "misregistration_pixels": 0,
    },
}


def test_each_rate_names_its_pixel_set_and_shows_its_pixels():
    lines = progress.summary_table([FENCE_VSM]).splitlines()
    assert lines[0].split() == [
        "case", "scored", "agree", "iou", "recall", "acne", "p-pan", "leak", "alias", "misreg",
        "gpu", "ms",
    ]  # fmt: skip
    assert lines[1].split() == ["%", "of", "S", "D|Dr", "D", "L", "D", "D", "S", "S"]
    row, pixels = lines[3], lines[4]
    assert row.split()[1:] == [
        "231532", "99.44", "76.17", "83.89", "0.01", "0.00", "0.70", "0.54", "0.00", "56.65",
    ]  # fmt: skip
    assert pixels.split() == ["pixels", "230224", "17", "0", "35", "1256", "0"]
    # Each "% of" symbol and each count stands under its rate's column.
    header = lines[0]
    for column, symbol, count in (("leak", "D", "35"), ("alias", "S", "1256"), ("acne", "L", "17")):
        end = header.index(column) + len(column)
        assert lines[1][:end].endswith(symbol) and pixels[:end].endswith(count)
    assert lines[-1] == (
        "(% of: S scored pixels, L reference-lit pixels, D reference-shadowed pixels, D|Dr "
        "pixels either shadow covers; a case's second line: the pixels each rate counts)"
    )


def test_reflection_rates_name_the_reflected_points_sets():
    case = {
        "id": "mirror_floor/light0/planar_reflection-1",
        "effect": "planar_reflections",
        "technique": "planar_reflection",
        "params": {},
        "timing": {"technique_gpu_ms": 2.0},
        "metrics": {
            "reflection_pixels": 5000,
            "reflected_geometry_mismatch_pixels": 50,
            "reflected_geometry_mismatch_rate": 0.01,
            "reflected_scored_pixels": 4800,
            "reflected_error_pixels": 48,
            "reflected_agreement": 0.99,
            "reflected_reference_lit_pixels": 4000,
            "reflected_acne_pixels": 8,
            "reflected_acne_rate": 0.002,
            "reflected_light_leak_pixels": 0,
            "reflected_light_leak_rate": 0.0,
        },
    }
    lines = progress.summary_table([case]).splitlines()
    assert lines[1].split() == ["%", "of", "M", "S'", "L'", "D'"]
    assert lines[4].split() == ["pixels", "50", "4752", "8", "0"]


def test_a_run_prints_the_pixel_sets_and_counts(runs):
    _, printed = runs
    lines = printed["base"].splitlines()
    assert lines[1].split()[:4] == ["%", "of", "S", "D|Dr"]
    assert [line.split()[0] for line in lines[3:7]] == [
        "usable_box/light0/shadow_map-cb2444",
        "pixels",
        "usable_box/light0/shadow_map-0b8e87",
        "pixels",
    ]


# --- item 7: pareto over several runs -------------------------------------------------------


def test_pareto_merges_the_cases_of_several_runs(capsys, runs):
    root, _ = runs
    code, out, _ = _main(capsys, "pareto", root / "base", root / "sweep")
    assert code == cli.EXIT_OK
    merged = pareto.merge_runs(
        [
            (name, json.loads((root / name / "results.json").read_text()))
            for name in ("base", "sweep")
        ]
    )
    (front,) = pareto.pareto_fronts(merged)
    resolutions = sorted(int(p.label.split("=")[1]) for p in front.points)
    assert resolutions == [256, 512, 1024, 2048]  # all four configurations, one front
    for p in front.front:
        assert p.label in out


def test_pareto_refuses_a_case_in_two_runs_naming_both(capsys, runs, tmp_path):
    root, _ = runs
    again = tmp_path / "again"
    shutil.copytree(root / "base", again)
    code, out, err = _main(capsys, "pareto", root / "base", root / "sweep", again)
    first = json.loads((root / "base" / "results.json").read_text())["cases"][0]["id"]
    assert code == cli.EXIT_USAGE and out == ""
    assert err.splitlines() == [
        f"shadowproof: error: case {first!r} is in both {root / 'base'} and {again}; give "
        "runs of different cases (the same case twice has no one point)"
    ]


def test_animated_cases_show_flicker_and_shimmer_in_the_summary():
    """issue 26 item 7: an animated case's row has flicker and shimmer, as shares of the
    frame pairs (and of the pairs near a shadow edge), with the pairs counted."""
    animated = {
        **FENCE_VSM,
        "id": "anim_sunset/light0/vsm-6f46b9",
        "metrics": {
            **FENCE_VSM["metrics"],
            "flicker_rate": 708 / 770000,
            "flicker_pairs": 708,
            "shimmer_rate": 708 / 14360,
            "shimmer_pairs": 708,
        },
    }
    lines = progress.summary_table([animated]).splitlines()
    assert lines[0].split()[-4:] == ["flick", "shim", "gpu", "ms"]
    assert lines[1].split()[-2:] == ["P", "Pe"]
    row = lines[3].split()
    assert row[-3:-1] == ["0.09", "4.93"]
    assert lines[4].split()[-2:] == ["708", "708"]
    assert "P pixel pairs of consecutive frames" in lines[-1]
    # A still case's table has no such columns.
    assert "flick" not in progress.summary_table([FENCE_VSM]).splitlines()[0]
