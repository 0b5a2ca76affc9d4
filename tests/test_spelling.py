"""Values as users write them (issue 26, item 8): parameters as they are typed in
``-t name:key=value`` (``false``, ``8``), recorded figures to a few digits, in the
technique listing, case labels and the report's case pages."""

from __future__ import annotations

import pytest

from shadowproof.harness import cli
from shadowproof.harness.records.results import TechniqueConfig
from shadowproof.raster import registry
from shadowproof.reports.html import _what_it_is
from shadowproof.scenes.spelling import figure_text, value_text


def _every_param():
    return [(name, p) for name, d in registry.declared().items() for p in d.params]


@pytest.mark.parametrize(("name", "param"), _every_param(), ids=lambda v: getattr(v, "name", v))
def test_every_default_typed_back_is_the_same_value(name, param):
    text = value_text(param.default)
    assert text not in ("True", "False") and not text.endswith(".0")
    assert param.coerce(name, text) == param.default


def test_values_are_spelled_as_typed_and_figures_to_four_digits():
    assert [value_text(v) for v in (True, False, 8.0, 0.75, 1024, "practical")] == [
        "true",
        "false",
        "8",
        "0.75",
        "1024",
        "practical",
    ]
    assert value_text(0.1 + 0.2) == "0.30000000000000004"  # typed back: the same float
    assert figure_text([0.5, 4.858441821208479, 11.136781560330244]) == "[0.5, 4.858, 11.14]"
    assert figure_text({"kind": "cascades", "size": [4096, 1024], "fit": False}) == (
        "kind=cascades, size=[4096, 1024], fit=false"
    )
    label = TechniqueConfig("lightmap", {"texels_per_unit": 8.0, "dilate": 3, "bake": "raytrace"})
    assert label.label == "lightmap(texels_per_unit=8, dilate=3, bake=raytrace)"


def test_the_listing_prints_defaults_as_typed(capsys):
    assert cli.main(["techniques"]) == 0
    out = capsys.readouterr().out
    assert "default false" in out and "default 16 " in out  # stabilize, texels_per_unit
    assert "default False" not in out and "default True" not in out
    assert "default 16.0" not in out


def test_a_metric_row_says_what_a_number_without_a_direction_is():
    assert _what_it_is("acne_rate", 0.1) == "lower is better"
    assert _what_it_is("agreement", 0.9) == "higher is better"
    assert _what_it_is("acne_pixels", 17) == "count"
    assert _what_it_is("shadow_offset_px", 1.25) == "diagnostic, pixels"
    assert _what_it_is("z_test_critical", 3.1) == "diagnostic, z"
