"""The regression gate: real runs against each other, JUnit XML, tolerances, timing rule."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import pytest
from helpers import cube_scene_toml

from shadowproof.harness import cli
from shadowproof.harness.compare import gate
from shadowproof.harness.records import results

SMALL_SCENE = cube_scene_toml("gate_box", resolution=(128, 96))

NO_BIAS = "shadow_map:slope_bias=0,normal_offset=0,depth_bias=0"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A baseline run with default shadow-map parameters and one with every bias at zero."""
    root = tmp_path_factory.mktemp("gate")
    scene = root / "gate_box.toml"
    scene.write_text(SMALL_SCENE)
    common = ["--cache-dir", str(root / "cache"), "--repetitions", "3"]
    assert cli.main(["run", str(scene), "-t", "shadow_map", "-o", str(root / "base"), *common]) == 0
    assert cli.main(["run", str(scene), "-t", NO_BIAS, "-o", str(root / "nobias"), *common]) == 0
    return root


def _gate(capsys, *argv):
    code = cli.main(["gate", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def _testcases(path):
    return ET.parse(path).getroot().findall("./testsuite/testcase")


def test_run_against_itself_passes(capsys, runs, tmp_path):
    junit = tmp_path / "self.xml"
    code, out, _ = _gate(capsys, runs / "base", "--baseline", runs / "base", "--junit", junit)
    assert code == cli.EXIT_OK
    assert "result: no regression" in out
    cases = _testcases(junit)
    # One testcase for the case and one for its timing check (same environment, 3 reps).
    assert [tc.get("name") for tc in cases] == [
        cases[0].get("name"),
        f"{cases[0].get('name')} [timing technique_gpu_ms]",
    ]
    assert cases[0].get("name").startswith("gate_box/light0/shadow_map-")
    assert not ET.parse(junit).getroot().findall(".//failure")


def _no_timing(tmp_path):
    """Tolerances that leave timing out: these runs are timed on a shared, noisy machine,
    and a test of metric gating must not fail on a slow moment (timing rules have their
    own tests on recorded numbers)."""
    path = tmp_path / "no_timing.toml"
    path.write_text("[timing]\nenabled = false\n")
    return path


def test_zero_bias_is_a_regression_naming_case_and_metric(capsys, runs, tmp_path):
    junit = tmp_path / "bias.xml"
    code, out, _ = _gate(
        capsys,
        runs / "nobias",
        "--baseline",
        runs / "base",
        "--match",
        "technique",
        "--junit",
        junit,
        "--tolerances",
        _no_timing(tmp_path),
    )
    assert code == cli.EXIT_REGRESSION
    assert "result: REGRESSION" in out
    acne_row = next(line for line in out.splitlines() if " acne_rate " in line)
    assert acne_row.startswith("WORSE")
    assert "slope_bias 1.5 -> 0.0" in out  # the pairing note says what changed
    (failure,) = ET.parse(junit).getroot().findall(".//failure")
    run_case = json.loads((runs / "nobias" / "results.json").read_text())["cases"][0]
    base_case = json.loads((runs / "base" / "results.json").read_text())["cases"][0]
    assert run_case["id"] in failure.get("message") and "acne_rate" in failure.get("message")
    old, new = base_case["metrics"]["acne_rate"], run_case["metrics"]["acne_rate"]
    assert new > old + 0.05  # zero bias: the cube's and ground's lit faces shadow themselves
    assert f"acne_rate: baseline {gate._fmt(old)}, run {gate._fmt(new)}" in failure.text


def test_by_id_the_changed_parameters_are_a_missing_and_a_new_case(capsys, runs):
    code, out, _ = _gate(capsys, runs / "nobias", "--baseline", runs / "base")
    assert code == cli.EXIT_REGRESSION
    assert "1 case missing, 1 new" in out


def test_a_disappeared_case_fails(capsys, runs, tmp_path):
    """The baseline gains a second case that the run lacks (a sweep value dropped)."""
    base = json.loads((runs / "base" / "results.json").read_text())
    extra = json.loads((runs / "nobias" / "results.json").read_text())["cases"][0]
    base["cases"].append(extra)
    (tmp_path / "two").mkdir()
    (tmp_path / "two" / "results.json").write_text(json.dumps(base))
    junit = tmp_path / "gone.xml"
    code, out, _ = _gate(capsys, runs / "base", "--baseline", tmp_path / "two", "--junit", junit)
    assert code == cli.EXIT_REGRESSION
    (failure,) = ET.parse(junit).getroot().findall(".//failure")
    assert failure.get("type") == "missing_case" and extra["id"] in failure.get("message")
    # The other way round, the extra case is new: a note, not a failure.
    code, out, _ = _gate(capsys, tmp_path / "two", "--baseline", runs / "base")
    assert code == cli.EXIT_OK and "0 cases missing, 1 new" in out


def test_baseline_file_round_trip(capsys, runs, tmp_path):
    baseline = tmp_path / "baseline.json"
    code, out, _ = _gate(capsys, runs / "base", "--baseline", baseline, "--update-baseline")
    assert code == cli.EXIT_OK and "wrote baseline" in out
    data = json.loads(baseline.read_text())
    assert data["kind"] == results.BASELINE_KIND and data["schema_version"] == 1
    assert set(data["cases"][0]) <= {
        "id",
        "scene",
        "light",
        "effect",
        "technique",
        "params",
        "metrics",
        "timing",
    }
    assert _gate(capsys, runs / "base", "--baseline", baseline)[0] == cli.EXIT_OK
    code, _, _ = _gate(capsys, runs / "nobias", "--baseline", baseline, "--match", "technique")
    assert code == cli.EXIT_REGRESSION
    # Refuses to overwrite a run directory with a baseline file.
    code, _, err = _gate(capsys, runs / "base", "--baseline", runs / "base", "--update-baseline")
    assert code == cli.EXIT_USAGE and "--baseline" in err


def test_tolerances_file_can_loosen_a_metric_per_scene(capsys, runs, tmp_path):
    tolerances = tmp_path / "tol.toml"
    names = [
        "acne_rate",
        "agreement",
        "aliasing_rate",
        "boundary_hausdorff_px",
        "boundary_mean_px",
        "boundary_p95_px",
        "false_shadow_rate",
        "iou",
    ]
    tolerances.write_text(
        "[timing]\nenabled = false\n"
        + "".join(f"[scenes.gate_box.metrics.{n}]\ngate = false\n" for n in names)
    )
    code, out, _ = _gate(
        capsys,
        runs / "nobias",
        "--baseline",
        runs / "base",
        "--match",
        "technique",
        "--tolerances",
        tolerances,
    )
    assert code == cli.EXIT_OK, out


@pytest.mark.parametrize(
    "text, message",
    [
        ("[metrics.acne_rate]\nabsolut = 0.1\n", "metrics.acne_rate.absolut: unknown key"),
        ("[metrics.acne_rate]\nabsolute = -1\n", "metrics.acne_rate.absolute: -1 must be >= 0"),
        ("[metrics.acne_rate]\ndirection = 'up'\n", "metrics.acne_rate.direction"),
        ("[metrics.my_metric]\nabsolute = 0.1\n", "metrics.my_metric: 'my_metric' has no default"),
        ("[timing]\nmin_repetitions = 1\n", "timing.min_repetitions: 1 must be an integer >= 2"),
        ("[scene.gate_box]\n", "scene: unknown key"),
        ("[metrics\n", "invalid TOML"),
    ],
)
def test_bad_tolerances_file_is_one_line_naming_file_and_key(capsys, runs, tmp_path, text, message):
    tolerances = tmp_path / "bad.toml"
    tolerances.write_text(text)
    code, _, err = _gate(
        capsys, runs / "base", "--baseline", runs / "base", "--tolerances", tolerances
    )
    assert code == cli.EXIT_USAGE
    (line,) = err.strip().splitlines()
    assert line.startswith(f"shadowproof: error: {tolerances}: ") and message in line


def test_missing_or_foreign_baseline_is_exit_2(capsys, runs, tmp_path):
    code, _, err = _gate(capsys, runs / "base", "--baseline", tmp_path / "nothing")
    assert code == cli.EXIT_USAGE and "no such results file" in err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"schema_version": 1, "cases": [{"id": "x"}]}))
    code, _, err = _gate(capsys, runs / "base", "--baseline", bad)
    assert code == cli.EXIT_USAGE and "cases[0].scene" in err


# ------------------------------------------------------------------ rules on synthetic data

RATE = gate.DEFAULT_METRIC_TOLERANCES["acne_rate"]
IOU = gate.DEFAULT_METRIC_TOLERANCES["iou"]


@pytest.mark.parametrize(
    "name, tol, old, new, verdict",
    [
        ("acne_rate", RATE, 0.010, 0.012, "worse"),  # up by 0.002 > max(0.001, 5 % of 0.01)
        ("acne_rate", RATE, 0.010, 0.0104, "same"),  # within tolerance
        ("acne_rate", RATE, 0.010, 0.002, "better"),
        ("acne_rate", RATE, 0.200, 0.209, "same"),  # relative: 5 % of 0.2 is 0.01
        ("iou", IOU, 0.99, 0.98, "worse"),  # an overlap going down is worse
        ("iou", IOU, 0.98, 0.99, "better"),
        ("acne_rate", RATE, 0.01, None, "worse"),  # the denominator vanished
        ("acne_rate", RATE, None, 0.01, "note"),
        ("acne_rate", RATE, None, None, "same"),
    ],
)
def test_metric_directions_and_thresholds(name, tol, old, new, verdict):
    assert gate.compare_metric(name, old, new, tol).verdict == verdict


def _timing(median, lo, hi, reps=5):
    return {
        "technique_gpu_ms": median,
        "technique_gpu_ms_min": lo,
        "technique_gpu_ms_max": hi,
        "repetitions": reps,
    }


@pytest.mark.parametrize(
    "old, new, verdict",
    [
        (_timing(1.0, 0.9, 1.1), _timing(1.5, 1.2, 1.8), "worse"),  # slower, ranges apart
        (_timing(1.0, 0.9, 1.6), _timing(1.5, 1.2, 1.8), "same"),  # median up 50 %, ranges overlap
        (_timing(1.0, 0.9, 1.0), _timing(1.05, 1.01, 1.1), "same"),  # apart, but only 5 % slower
        (_timing(1.5, 1.2, 1.8), _timing(1.0, 0.9, 1.1), "better"),
        (_timing(1.0, 1.0, 1.0, 1), _timing(9.0, 9.0, 9.0, 1), "skipped"),  # one sample never gates
        (_timing(1.0, 0.9, 1.1), {"technique_gpu_ms": 9.0}, "skipped"),
    ],
)
def test_timing_rule_needs_repetitions_a_threshold_and_disjoint_ranges(old, new, verdict):
    assert (
        gate.compare_timing("technique_gpu_ms", old, new, gate.TimingTolerance()).verdict == verdict
    )


def _results(env, timing, acne=0.0):
    return {
        "schema_version": 1,
        "environment": env,
        "cases": [
            {
                "id": "s/light0/t-000000",
                "scene": "s",
                "light": 0,
                "technique": "t",
                "params": {},
                "metrics": {"acne_rate": acne, "scored_pixels": 10},
                "timing": timing,
            }
        ],
    }


def test_timing_is_gated_only_on_the_same_environment():
    env = {"gl_renderer": "llvmpipe", "cpu": "x"}
    old = _results(env, _timing(1.0, 0.9, 1.1))
    slow = _results(env, _timing(2.0, 1.9, 2.1))
    assert gate.compare(old, slow).regression
    elsewhere = _results({"gl_renderer": "NVIDIA H100", "cpu": "x"}, _timing(2.0, 1.9, 2.1))
    report = gate.compare(old, elsewhere)
    assert not report.regression and not report.timing_gated
    assert "environments differ (gl_renderer" in report.timing_note
    assert not [
        tc for tc in gate.junit_xml(report).getroot().iter("testcase") if "timing" in tc.get("name")
    ]
    disabled = gate.parse_tolerances({"timing": {"enabled": False}})
    assert not gate.compare(old, slow, disabled).regression


def test_counts_are_not_gated_and_new_metrics_are_notes():
    old = _results({}, {})
    new = _results({}, {})
    new["cases"][0]["metrics"].update(scored_pixels=3, ssim=0.5)
    report = gate.compare(old, new)
    assert not report.regression
    (case,) = report.cases
    assert {f.metric: f.verdict for f in case.metrics} == {"acne_rate": "same", "ssim": "note"}


def test_reflected_metrics_inherit_direction_and_scene_overrides_apply():
    tol = gate.parse_tolerances({"scenes": {"s": {"metrics": {"acne_rate": {"absolute": 0.5}}}}})
    assert tol.for_metric("s", "acne_rate").absolute == 0.5
    assert tol.for_metric("other", "acne_rate") == RATE
    assert tol.for_metric("s", "reflected_iou") == IOU
    assert tol.for_metric("s", "scored_pixels") is None
    assert not gate.compare(_results({}, {}), _results({}, {}, acne=0.3), tol).regression
    assert gate.compare(_results({}, {}), _results({}, {}, acne=0.3)).regression


def test_update_baseline_will_not_overwrite_a_runs_results(capsys, runs):
    results = runs / "base" / "results.json"
    before = results.read_text()
    code, _, err = _gate(capsys, runs / "nobias", "--baseline", results, "--update-baseline")
    assert code == cli.EXIT_USAGE and "not a baseline file" in err
    assert results.read_text() == before


def test_a_list_metric_is_judged_part_by_part():
    """cascade_error_rate holds one rate a cascade (metrics.md 1.1): a run against itself
    passes, and one cascade that got worse fails, naming the part."""
    old = _results({}, {})
    old["cases"][0]["metrics"]["cascade_error_rate"] = [None, 0.001, 0.002]
    assert not gate.compare(old, old).regression
    new = _results({}, {})
    new["cases"][0]["metrics"]["cascade_error_rate"] = [None, 0.001, 0.2]
    report = gate.compare(old, new)
    (case,) = report.cases
    finding = {f.metric: f for f in case.metrics}["cascade_error_rate[2]"]
    assert report.regression and finding.verdict == "worse"


@pytest.mark.parametrize("side", ["old", "new"])
def test_a_gpu_timing_marked_unreliable_is_not_judged_either_way(side):
    """A case whose GL timer read implausibly (``gpu_timing_reliable: false``) is neither
    worse nor better: the gate says it could not judge it, and why."""
    old, new = _timing(1.0, 0.9, 1.1), _timing(9.0, 8.9, 9.1)  # would be "worse"
    marked = old if side == "old" else new
    marked.update(
        gpu_timing_reliable=False, gpu_timing_note="1 of 5 repetitions read 6.7 ms for 1.3 ms"
    )
    finding = gate.compare_timing("technique_gpu_ms", old, new, gate.TimingTolerance())
    assert finding.verdict == "skipped"
    assert "not reliable" in finding.detail and "6.7 ms" in finding.detail
    assert (
        gate.compare_timing(
            "technique_cpu_ms",
            {**old, "technique_cpu_ms": 1.0},
            {**new, "technique_cpu_ms": 1.0},
            gate.TimingTolerance(),
        ).detail.find("not reliable")
        == -1
    )


def test_no_timing_gates_the_metrics_alone(capsys, tmp_path):
    """A run timed on a busy machine is slower by the timing rule (6 of 42 timings of the
    hard suite translated by 1e6, run beside other work, while every metric stayed): with
    ``--no-timing`` the gate judges the metrics only, and says so; a worse metric still
    fails it."""
    env = {"gl_renderer": "llvmpipe", "cpu": "x"}
    for name, doc in {
        "base": _results(env, _timing(1.0, 0.9, 1.1)),
        "slow": _results(env, _timing(2.0, 1.9, 2.1)),
        "worse": _results(env, _timing(2.0, 1.9, 2.1), acne=0.5),
    }.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps(doc))
    base = ["--baseline", str(tmp_path / "base")]
    assert cli.main(["gate", str(tmp_path / "slow"), *base]) == 1
    capsys.readouterr()
    assert cli.main(["gate", str(tmp_path / "slow"), *base, "--no-timing"]) == 0
    out = capsys.readouterr().out
    assert "timing not gated: disabled (--no-timing" in out and "result: no regression" in out
    assert cli.main(["gate", str(tmp_path / "worse"), *base, "--no-timing"]) == 1
