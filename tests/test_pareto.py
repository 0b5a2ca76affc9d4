"""Pareto fronts and the cheapest configuration meeting a bound, on results built by hand.

Every front here is known by construction: points are placed so that which of them dominate
which is plain from their coordinates.
"""

from __future__ import annotations

import pytest

from shadowproof.harness import cli
from shadowproof.harness.compare import pareto


def _case(scene, technique, params, gpu_ms, light=0, spread=0.5, **metrics):
    return {
        "id": f"{scene}/light{light}/{technique}-{'-'.join(map(str, params.values()))}",
        "scene": scene,
        "light": light,
        "effect": "hard_shadows",
        "technique": technique,
        "params": params,
        "metrics": {"scored_pixels": 1000, **metrics},
        "timing": {
            "technique_gpu_ms": gpu_ms,
            "technique_gpu_ms_min": gpu_ms - spread,
            "technique_gpu_ms_max": gpu_ms + spread,
            "repetitions": 5,
        },
    }


def _results(*cases):
    return {"schema_version": 1, "cases": list(cases)}


# Error (1 - agreement) against time, one scene:
#   a: 0.10 at 1 ms   front (cheapest)
#   b: 0.05 at 2 ms   front
#   c: 0.08 at 3 ms   dominated by b (slower and worse)
#   d: 0.01 at 4 ms   front
#   e: 0.01 at 5 ms   dominated by d (as accurate, slower)
SWEEP = _results(
    _case("s", "shadow_map", {"resolution": 256}, 1.0, agreement=0.90, aliasing_rate=0.02),
    _case("s", "shadow_map", {"resolution": 512}, 2.0, agreement=0.95, aliasing_rate=0.03),
    _case("s", "shadow_map", {"resolution": 768}, 3.0, agreement=0.92, aliasing_rate=0.01),
    _case("s", "shadow_map", {"resolution": 1024}, 4.0, agreement=0.99, aliasing_rate=0.04),
    _case("s", "shadow_volume", {"method": "zfail"}, 5.0, agreement=0.99, aliasing_rate=0.0),
)


def _ids(points):
    return [p.label for p in points]


def test_front_keeps_exactly_the_non_dominated_points_cheapest_first():
    (front,) = pareto.pareto_fronts(SWEEP, "agreement")
    assert _ids(front.front) == [
        "shadow_map resolution=256",
        "shadow_map resolution=512",
        "shadow_map resolution=1024",
    ]
    assert [p.error for p in front.front] == pytest.approx([0.10, 0.05, 0.01])
    assert len(front.points) == 5 and front.skipped == ()


def test_lower_is_better_metric_uses_the_value_as_error():
    (front,) = pareto.pareto_fronts(SWEEP, "aliasing_rate")
    # 256 (0.02, 1 ms), 768 (0.01, 3 ms), volume (0.0, 5 ms); 512 and 1024 are dominated.
    assert _ids(front.front) == [
        "shadow_map resolution=256",
        "shadow_map resolution=768",
        "shadow_volume",
    ]
    assert [p.error for p in front.front] == [0.02, 0.01, 0.0]


def test_metric_directions():
    assert pareto.metric_direction("agreement") == "higher"
    assert pareto.metric_direction("iou") == "higher"
    assert pareto.metric_direction("ssim") == "higher"
    assert pareto.metric_direction("reflected_iou") == "higher"
    for name in (
        "acne_rate",
        "light_leak_rate",
        "boundary_hausdorff_px",
        "peter_panning_gap",
        "visibility_rmse",
        "reflected_aliasing_rate",
        "reflected_geometry_mismatch_rate",
        "geometry_mismatch",
    ):  # pixels lost to a wrong primitive: fewer is better
        assert pareto.metric_direction(name) == "lower", name
    for count in ("scored_pixels", "error_pixels", "reference_max_stderr"):
        assert pareto.metric_direction(count) is None, count
    assert pareto.error_of("iou", 0.75) == 0.25 and pareto.error_of("acne_rate", 0.25) == 0.25


def test_equal_points_are_both_on_the_front():
    results = _results(
        _case("s", "shadow_map", {"pcf": 1}, 2.0, agreement=0.9),
        _case("s", "shadow_map", {"pcf": 3}, 2.0, agreement=0.9),
    )
    (front,) = pareto.pareto_fronts(results, "agreement")
    assert len(front.front) == 2


def test_cheapest_meeting_a_bound():
    (front,) = pareto.pareto_fronts(SWEEP, "agreement")
    assert pareto.cheapest_meeting(front.points, 0.06).label == "shadow_map resolution=512"
    assert pareto.cheapest_meeting(front.points, 0.01).label == "shadow_map resolution=1024"
    assert pareto.cheapest_meeting(front.points, 0.5).label == "shadow_map resolution=256"
    assert pareto.cheapest_meeting(front.points, 0.001) is None


def test_cheapest_tie_on_time_goes_to_the_lower_error():
    results = _results(
        _case("s", "a", {"k": 1}, 2.0, agreement=0.95),
        _case("s", "a", {"k": 2}, 2.0, agreement=0.99),
    )
    (front,) = pareto.pareto_fronts(results, "agreement")
    assert pareto.cheapest_meeting(front.points, 0.1).label == "a k=2"


def test_fronts_are_per_scene_and_light():
    results = _results(
        _case("one", "shadow_map", {"resolution": 256}, 1.0, agreement=0.9),
        _case("one", "shadow_map", {"resolution": 512}, 2.0, agreement=0.99),
        _case("two", "shadow_map", {"resolution": 256}, 1.0, agreement=0.99),
        _case("two", "shadow_map", {"resolution": 512}, 2.0, agreement=0.9),
        _case("two", "shadow_map", {"resolution": 256}, 1.0, light=1, agreement=0.5),
    )
    fronts = pareto.pareto_fronts(results, "agreement")
    assert [(f.scene, f.light, len(f.front)) for f in fronts] == [
        ("one", 0, 2),
        ("two", 0, 1),
        ("two", 1, 1),
    ]


def test_null_metric_is_left_out_not_counted_as_zero():
    results = _results(
        _case("s", "a", {"k": 1}, 1.0, light_leak_rate=None),
        _case("s", "a", {"k": 2}, 2.0, light_leak_rate=0.5),
    )
    (front,) = pareto.pareto_fronts(results, "light_leak_rate")
    assert _ids(front.front) == ["a k=2"] and front.skipped == ("s/light0/a-1",)


def test_labels_name_only_the_parameters_that_vary():
    results = _results(
        _case("s", "shadow_map", {"resolution": 256, "pcf": 3}, 1.0, agreement=0.9),
        _case("s", "shadow_map", {"resolution": 512, "pcf": 3}, 2.0, agreement=0.9),
        _case("s", "shadow_volume", {"method": "zfail"}, 2.0, agreement=0.9),
    )
    (front,) = pareto.pareto_fronts(results, "agreement")
    assert {p.label for p in front.points} == {
        "shadow_map resolution=256",
        "shadow_map resolution=512",
        "shadow_volume",
    }


def test_unknown_metric_and_bad_bound_are_user_errors():
    with pytest.raises(
        pareto.ParetoError, match="'scored_pixels' is not an error metric.*agreement"
    ):
        pareto.pareto_fronts(SWEEP, "scored_pixels")
    with pytest.raises(pareto.ParetoError, match="--max-error: 'abc' is not a number"):
        pareto.check_bound("abc")
    with pytest.raises(pareto.ParetoError, match=">= 0"):
        pareto.check_bound("-1")
    with pytest.raises(pareto.ParetoError, match=">= 0"):
        pareto.check_bound("nan")


def test_error_metrics_lists_agreement_first_and_no_counts():
    assert pareto.error_metrics(SWEEP) == ["agreement", "aliasing_rate"]


def test_table_names_front_and_cheapest():
    table = pareto.format_fronts(pareto.pareto_fronts(SWEEP, "agreement"), max_error=0.06)
    assert "shadow_map resolution=768" not in table  # dominated
    assert "agreement >= 0.94" in table
    assert table.strip().splitlines()[-1].startswith("s/light0")
    assert "shadow_map resolution=512: agreement 0.95, 2.00 ms" in table
    none = pareto.format_fronts(pareto.pareto_fronts(SWEEP, "agreement"), max_error=0.001)
    assert "none meets it (the lowest error is 0.01)" in none


def test_pareto_command(tmp_path, capsys):
    import json

    (tmp_path / "results.json").write_text(json.dumps(SWEEP))
    assert cli.main(["pareto", str(tmp_path), "--max-error", "0.06"]) == 0
    out = capsys.readouterr().out
    assert "Pareto fronts of agreement" in out and "shadow_map resolution=512" in out
    assert cli.main(["pareto", str(tmp_path), "--metric", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("shadowproof: error: --metric: 'nope'") and "aliasing_rate" in err


def _effect_case(scene, technique, effect, gpu_ms, **metrics):
    case = _case(scene, technique, {}, gpu_ms, **metrics)
    case["effect"] = effect
    return case


#: One scene light per effect, two configurations each; the hard light also reports a
#: soft-shadow metric name it never has (null), to show fronts stay per effect.
MIXED = _results(
    _case("h", "shadow_map", {}, 2.0, agreement=0.99),
    _case("h", "shadow_volume", {}, 1.0, agreement=1.0),
    _effect_case("s", "shadow_map", "soft_shadows", 1.0, visibility_mae=0.026, penumbra_mae=0.18),
    _effect_case("s", "pcss", "soft_shadows", 3.0, visibility_mae=0.006, penumbra_mae=0.036),
    _effect_case(
        "m",
        "planar_reflection",
        "planar_reflections",
        2.0,
        reflected_geometry_mismatch_rate=2e-5,
        reflected_agreement=0.9998,
    ),
)


def test_each_effect_gets_the_front_of_its_primary_metric():
    fronts = pareto.effect_fronts(MIXED)
    assert list(fronts) == ["hard_shadows", "soft_shadows", "planar_reflections"]
    assert [[(f.scene, f.metric) for f in fs] for fs in fronts.values()] == [
        [("h", "agreement")],
        [("s", "visibility_mae")],
        [("m", "reflected_geometry_mismatch_rate")],
    ]
    (hard,) = fronts["hard_shadows"]
    assert _ids(hard.front) == ["shadow_volume"] and hard.skipped == ()
    (soft,) = fronts["soft_shadows"]
    assert _ids(soft.front) == ["shadow_map", "pcss"]  # cheaper / more accurate
    assert [p.error for p in soft.front] == [0.026, 0.006]
    (mirror,) = fronts["planar_reflections"]
    assert [p.error for p in mirror.front] == [2e-5]


def test_pareto_command_prints_one_front_per_effect(tmp_path, capsys):
    import json

    (tmp_path / "results.json").write_text(json.dumps(MIXED))
    assert cli.main(["pareto", str(tmp_path), "--max-error", "0.01"]) == 0
    out = capsys.readouterr().out
    blocks = out.split("\n\n== ")
    assert [b.splitlines()[0].strip("= ") for b in blocks] == [
        "hard_shadows",
        "soft_shadows",
        "planar_reflections",
    ]
    assert "Pareto fronts of visibility_mae (lower is better)" in blocks[1]
    assert "pcss: visibility_mae 0.006, 3.00 ms" in blocks[1]  # the cheapest with error <= 0.01
    assert "Pareto fronts of reflected_geometry_mismatch_rate" in blocks[2]
    assert "left out" not in out  # no effect's cases are dropped for lack of another's metric
    # One metric for every case, as before: the other effects' groups say they lack it.
    assert cli.main(["pareto", str(tmp_path), "--metric", "agreement"]) == 0
    out = capsys.readouterr().out
    assert "(s/light0: 2 cases with no agreement or no reliable GPU time left out)" in out


def test_a_case_whose_gpu_timing_is_unreliable_is_left_out_of_the_gpu_front():
    """Its GPU time cannot be judged: it is listed as skipped, never placed by a misread
    time; a front over another timing key (the wall clock) keeps it."""
    unreliable = _case("s", "a", {"k": 1}, 0.1, agreement=0.99)
    unreliable["timing"].update(
        gpu_timing_reliable=False, gpu_timing_note="read 6.7 ms for 1.3 ms", technique_cpu_ms=1.3
    )
    reliable = _case("s", "a", {"k": 2}, 2.0, agreement=0.90)
    reliable["timing"]["technique_cpu_ms"] = 2.5
    (front,) = pareto.pareto_fronts(_results(unreliable, reliable), "agreement")
    assert _ids(front.front) == ["a k=2"] and front.skipped == ("s/light0/a-1",)
    (wall,) = pareto.pareto_fronts(
        _results(unreliable, reliable), "agreement", time="technique_cpu_ms"
    )
    assert not wall.skipped and len(wall.points) == 2
    assert "no reliable GPU time" in pareto.format_fronts([front])
