"""``shadowproof scale``: the growth fit, families that vary one thing, the counters' growth."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from shadowproof.harness import cli
from shadowproof.harness.analysis import scaling
from shadowproof.harness.cli import scale as cli_scale
from shadowproof.reports.scaling import write_scaling_report


def test_fit_recovers_a_known_exponent_from_noisy_repetitions():
    rng = np.random.default_rng(7)
    sizes = np.repeat([1e3, 4e3, 1.6e4, 6.4e4, 2.56e5], 3)
    costs = 3.0 * sizes**1.7 * np.exp(rng.normal(0.0, 0.05, sizes.size))
    growth = scaling.fit_growth(sizes, costs)
    assert growth.low < 1.7 < growth.high
    assert abs(growth.exponent - 1.7) < 0.03
    assert growth.high - growth.low < 0.1
    assert growth.points == 15


def test_fit_of_an_exact_power_law_has_no_spread():
    sizes = np.array([10.0, 100.0, 1000.0, 10.0, 100.0, 1000.0])
    growth = scaling.fit_growth(sizes, 2.0 * np.sqrt(sizes))
    assert growth.exponent == pytest.approx(0.5, abs=1e-12)
    assert growth.high - growth.low == pytest.approx(0.0, abs=1e-9)


def test_fit_of_a_constant_is_zero():
    growth = scaling.fit_growth([1, 2, 4, 8], [5.0, 5.0, 5.0, 5.0])
    assert growth.exponent == pytest.approx(0.0, abs=1e-12)


def test_two_points_give_an_unbounded_interval():
    growth = scaling.fit_growth([1, 10], [1, 100])
    assert growth.exponent == pytest.approx(2.0)
    assert growth.interval == "-" and growth.to_json()["low"] is None


@pytest.mark.parametrize(
    "sizes, costs, match",
    [
        ([1, 1, 1], [1, 2, 3], "two distinct sizes"),
        ([1, 2], [1, 0], "positive and finite"),
        ([1, 2], [1, float("nan")], "positive and finite"),
        ([1, 2, 3], [1, 2], "differ in shape"),
    ],
)
def test_fit_refuses_what_has_no_power_law(sizes, costs, match):
    with pytest.raises(scaling.FitError, match=match):
        scaling.fit_growth(sizes, costs)


@pytest.mark.parametrize("name", sorted(scaling.FAMILIES))
def test_each_family_changes_only_its_one_variable(name):
    family = scaling.FAMILIES[name]
    first, second = family.sizes[:2]
    a = scaling.signature(*family.build(first))
    b = scaling.signature(*family.build(second))
    changed = {part for part in a if a[part] != b[part]}
    assert changed == {family.varies}
    assert family.x(second, family.build(second)[0]) > family.x(first, family.build(first)[0])


def test_geometry_families_span_a_thousand_to_a_million_triangles_with_large():
    for name in ("sphere", "field"):
        family = scaling.FAMILIES[name]
        sizes = family.all_sizes(large=True)
        low = family.x(sizes[0], family.build(sizes[0])[0])
        assert 500 <= low <= 8000
    sphere = scaling.FAMILIES["sphere"]
    top = sphere.all_sizes(large=True)[-1]
    assert sphere.x(top, sphere.build(top)[0]) >= 1e6


def test_volume_quads_grow_like_the_square_root_with_silhouettes_and_linearly_without(ctx):
    """Work counters, not time: the usual claim about silhouette extraction, measured on
    three small spheres."""
    family = dataclasses.replace(
        scaling.FAMILIES["sphere"],
        sizes=(8, 16, 32),
        large_sizes=(),
        measured=(scaling.SILHOUETTE_VOLUMES, scaling.TRIANGLE_VOLUMES),
    )
    results = scaling.measure_family(family, repetitions=2, ctx=ctx)
    rows = {(r["measured"], r["cost"]): r["growth"] for r in scaling.growth_table(family, results)}
    assert 0.4 < rows[("shadow_volume, silhouettes", "volume_quads")].exponent < 0.6
    assert rows[("shadow_volume, per triangle", "volume_quads")].exponent == pytest.approx(
        1.0, abs=0.02
    )
    assert all(len(p.samples["gpu_ms"]) == 2 for p in results["shadow_volume, silhouettes"])


def _document():
    growth = scaling.Growth(0.5, 0.45, 0.55, 6)
    point = scaling.Point(16, 960.0, {"gpu_ms": [1.0, 1.1], "volume_quads": [48.0, 48.0]})
    point2 = scaling.Point(32, 3968.0, {"gpu_ms": [2.0, 2.1], "volume_quads": [96.0, 96.0]})
    rows = [
        {
            "family": "sphere",
            "measured": "shadow_volume, silhouettes",
            "cost": "volume_quads",
            "growth": growth,
            "tail": growth,
            "first": 48.0,
            "last": 96.0,
        }
    ]
    doc = scaling.document(
        {},
        repetitions=2,
        large=False,
        environment={"gl_renderer": "llvmpipe", "cpu": "x86_64", "software_rasteriser": True},
    )
    doc["families"] = [
        {
            "name": "sphere",
            "variable": "triangles",
            "measured": {"shadow_volume, silhouettes": [point.to_json(), point2.to_json()]},
        }
    ]
    doc["exponents"] = [
        {**r, "growth": r["growth"].to_json(), "tail": r["tail"].to_json()} for r in rows
    ]
    doc["verdicts"] = [
        {**v, "growth": v["growth"].to_json(), "between": None} for v in scaling.verdicts(rows)
    ]
    return doc


def test_claims_get_a_verdict_from_the_measured_exponent():
    doc = _document()
    (verdict,) = doc["verdicts"]
    assert verdict["claim"].startswith("silhouette extraction")
    assert verdict["holds"] is True and verdict["expected"] == "0.4 to 0.6"


def test_scaling_page_is_written_from_the_document(tmp_path):
    page = write_scaling_report(_document(), tmp_path)
    html = page.read_text()
    assert (tmp_path / "scaling" / "sphere.png").stat().st_size > 1000
    assert "silhouette extraction" in html and "holds" in html
    assert "software rasteriser" in html
    json.dumps(_document(), allow_nan=False)  # the document is plain JSON


def test_scale_refuses_a_single_repetition(capsys):
    assert cli.main(["scale", "--repetitions", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--repetitions: 1: expected 2 to 100" in err


def test_the_scale_verb_lists_every_family_and_the_default_repetitions():
    assert cli_scale.Scale.FAMILIES == tuple(sorted(scaling.FAMILIES))
    assert cli_scale.Scale.DEFAULT_REPETITIONS == scaling.DEFAULT_REPETITIONS
