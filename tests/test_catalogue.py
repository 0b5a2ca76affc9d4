"""The metric catalogue: every key a scorer returns has an entry, every reader agrees with
it, and docs/metrics.md's generated table is current."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from shadowproof.harness.cli import progress
from shadowproof.harness.compare import gate, pareto
from shadowproof.harness.run import animation
from shadowproof.harness.scoring import catalogue, scorers, temporal
from shadowproof.reports import html

DOCS_METRICS = Path(__file__).resolve().parents[1] / "docs" / "metrics.md"

#: A 6 x 8 frame: the left half reference-shadowed, the technique shadows one column less.
H, W = 6, 8


def _light():
    visibility = np.ones((H, W), np.float32)
    visibility[:, :4] = 0.0
    return SimpleNamespace(
        visibility=visibility,
        receives=np.ones((H, W), bool),
        occluder_distance=np.where(visibility == 0, 0.1, np.inf),
        stderr=np.full((H, W), 0.01, np.float32),
        samples=np.full((H, W), 64, np.int32),
    )


def _technique_visibility():
    visibility = np.ones((H, W), np.float32)
    visibility[:, :3] = 0.0
    return visibility


def _case(effect):
    """Synthetic (scene, frame, light, result) a scorer of ``effect`` accepts."""
    scene = SimpleNamespace(
        name="synthetic", contact_distance=0.5, scoring=SimpleNamespace(edge_tolerance_px=1.5)
    )
    ids = np.arange(H * W, dtype=np.int32).reshape(H, W)
    light = _light()
    frame = SimpleNamespace(
        hit=np.ones((H, W), bool),
        primitive_id=ids,
        lights=[light],
        mirror=SimpleNamespace(
            is_mirror=np.ones((H, W), bool), primitive_id=ids, light=lambda k: light
        ),
    )
    result = SimpleNamespace(
        visibility=_technique_visibility(),
        primitive_id=ids,
        texel_footprint_px=None,
        reflected_primitive_id=ids,
        reflected_visibility=_technique_visibility(),
        reflected_texel_footprint_px=None,
        chart_id=np.where(np.arange(W) < 4, 0, 1) + np.zeros((H, 1), int),
    )
    return scene, frame, 0, result


@pytest.mark.parametrize("effect", sorted(scorers.SCORERS))
def test_every_key_a_scorer_returns_has_an_entry(effect):
    values, image = scorers.SCORERS[effect](*_case(effect))
    assert image.shape == (H, W, 3) and image.dtype == np.uint8
    missing = sorted(set(values) - set(catalogue.METRICS))
    assert missing == [], f"add these {effect} metrics to harness/scoring/catalogue.py: {missing}"
    assert all(effect in catalogue.METRICS[name].effects for name in values)
    # The scorers do compute on the synthetic frame: one column of 6 is false light.
    primary = catalogue.EFFECTS[effect].primary_metric
    assert primary in values
    expected = {
        "hard_shadows": ("agreement", 1 - 6 / 48),
        "soft_shadows": ("visibility_mae", 6 / 48),
        "planar_reflections": ("reflected_agreement", 1 - 6 / 48),
    }[effect]
    assert values[expected[0]] == pytest.approx(expected[1])


def test_every_entry_is_returned_by_a_scorer():
    returned = set()
    for effect, scorer in scorers.SCORERS.items():
        returned |= set(scorer(*_case(effect))[0])
    # A technique with cascades adds the cascade metrics; an animated case the temporal ones.
    scene, frame, light, result = _case("hard_shadows")
    result.cascade_index, result.diagnostics = np.zeros((H, W), np.int8), {"cascades": 1}
    returned |= set(scorers.SCORERS["hard_shadows"](scene, frame, light, result)[0])
    returned |= set(temporal.TEMPORAL_METRIC_NAMES) | set(animation.NEAR_METRIC_NAMES)
    assert sorted(set(catalogue.METRICS) - returned) == []


def test_entries_are_consistent():
    for metric in catalogue.METRICS.values():
        assert metric.direction in (catalogue.LOWER, catalogue.HIGHER, None), metric.name
        assert set(metric.effects) <= set(catalogue.EFFECTS), metric.name
        # Only a metric with a direction can be gated; a share of pixels is a percent.
        if metric.tolerance is not None:
            assert metric.direction is not None, metric.name
        if metric.name.endswith("_rate"):
            assert metric.percent and metric.direction == catalogue.LOWER, metric.name
        assert metric.meaning and "\n" not in metric.meaning, metric.name
    for effect in catalogue.EFFECTS.values():
        assert catalogue.METRICS[effect.primary_metric].direction is not None
        for name in effect.summary_columns:
            assert catalogue.METRICS[name].column, name
    primaries = {e.name: e.primary_metric for e in catalogue.EFFECTS.values()}
    assert primaries == {
        "hard_shadows": "agreement",
        "soft_shadows": "visibility_mae",
        "planar_reflections": "reflected_geometry_mismatch_rate",
    }


def test_gate_pareto_summary_and_report_read_the_catalogue():
    for name, metric in catalogue.METRICS.items():
        tol = gate.Tolerances().for_metric("any_scene", name)
        if metric.direction is None:
            assert tol is None, name  # counts are never gated by default
        else:
            assert tol is not None and tol.higher_is_better == (metric.direction == "higher")
            assert pareto.metric_direction(name) == metric.direction
        assert html.format_metric(name, 0.5).endswith(" %") == metric.percent, name
    # geometry_mismatch: the gate gated it as lower-is-better while pareto called it a
    # count; the catalogue says lower is better, and both now agree.
    assert gate.DEFAULT_METRIC_TOLERANCES["geometry_mismatch"].absolute == 8.0
    assert pareto.metric_direction("geometry_mismatch") == "lower"
    assert progress.SUMMARY_COLUMNS["hard_shadows"][0] == ("agreement", "agree", True)
    assert progress.SUMMARY_COLUMNS["soft_shadows"][-1] == ("reference_max_stderr", "ref-se", False)


def test_a_metric_missing_from_the_catalogue_is_not_gated():
    assert catalogue.get("made_up_rate") is None
    assert gate.Tolerances().for_metric("s", "made_up_rate") is None
    assert pareto.metric_direction("made_up_rate") is None


def test_docs_metrics_table_is_current():
    text = DOCS_METRICS.read_text(encoding="utf-8")
    assert catalogue.docs_with_table(text) == text, (
        "docs/metrics.md is out of date: run `python docs/make_metrics_table.py`"
    )
    for name in catalogue.METRICS:
        assert f"| `{name}` |" in text, name


def test_docs_table_needs_its_markers():
    with pytest.raises(ValueError, match="no generated-table markers"):
        catalogue.docs_with_table("# a page without the markers\n")
