"""Issue 10: every numeric technique parameter has an upper bound, refused when the run is
planned (harness/run/suite.py calls resolve_params), before any reference is traced."""

from __future__ import annotations

import pytest

from shadowproof.harness import cli
from shadowproof.raster import registry
from shadowproof.reference import Reference


def test_every_numeric_parameter_has_a_maximum():
    unbounded = [
        f"{name}:{p.name}"
        for name, cls in registry.techniques().items()
        for p in cls.params
        if p.type in (int, float) and p.maximum is None
    ]
    assert unbounded == []


@pytest.mark.parametrize(
    "spec, message",
    [
        ("vsm:blur=1000001", "technique vsm: parameter blur: 1000001 is above the maximum 255"),
        (
            "pcss:filter_samples=1000000000",
            "technique pcss: parameter filter_samples: 1000000000 is above the maximum 1024",
        ),
        (
            "shadow_map:pcf=1000001",
            "technique shadow_map: parameter pcf: 1000001 is above the maximum 63",
        ),
        (
            "shadow_map:resolution=16385",
            "technique shadow_map: parameter resolution: 16385 is above the maximum 16384",
        ),
    ],
)
def test_a_huge_parameter_is_one_line_and_exit_2_before_any_tracing(
    capsys, tmp_path, monkeypatch, spec, message
):
    def no_tracing(*args, **kwargs):
        raise AssertionError("the reference was traced before the parameters were checked")

    monkeypatch.setattr(Reference, "frame", no_tracing)
    out = tmp_path / "out"
    code = cli.main(["run", "contact_box", "-t", spec, "-o", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err == [f"shadowproof: error: {message}"]
    assert not out.exists()


def test_parameters_added_later_keep_the_case_ids_of_earlier_runs():
    """``fit`` and ``stabilize`` came after shadow_map's first results: at their defaults
    they stay out of the resolved parameters, so a run's case ids still match its baseline."""
    from shadowproof.harness.records.results import TechniqueConfig, params_hash
    from shadowproof.raster.shadow_map import ShadowMap

    defaults = ShadowMap.resolve_params({})
    assert "fit" not in defaults and "stabilize" not in defaults
    # the id of the default shadow_map in the landed default suite's results
    assert params_hash(TechniqueConfig("shadow_map", defaults)) == "5b3aed"
    moved = ShadowMap.resolve_params({"fit": "view", "stabilize": "true"})
    assert moved["fit"] == "view" and moved["stabilize"] is True
    assert ShadowMap.resolve_params({"fit": "scene"}) == defaults
