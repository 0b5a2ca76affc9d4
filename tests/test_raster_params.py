"""Issue 10: every numeric technique parameter has an upper bound, refused when the run is
planned (harness/suite.py calls resolve_params), before any reference is traced."""

from __future__ import annotations

import pytest

from shadowproof.harness import cli
from shadowproof.raster import registry
from shadowproof.reference import Reference


def test_every_numeric_parameter_has_a_maximum():
    unbounded = [f"{name}:{p.name}" for name, cls in registry.techniques().items()
                 for p in cls.params if p.type in (int, float) and p.maximum is None]
    assert unbounded == []


@pytest.mark.parametrize("spec, message", [
    ("vsm:blur=1000001", "technique vsm: parameter blur: 1000001 is above the maximum 255"),
    ("pcss:filter_samples=1000000000",
     "technique pcss: parameter filter_samples: 1000000000 is above the maximum 1024"),
    ("shadow_map:pcf=1000001", "technique shadow_map: parameter pcf: 1000001 is above the maximum 63"),
    ("shadow_map:resolution=16385",
     "technique shadow_map: parameter resolution: 16385 is above the maximum 16384"),
])
def test_a_huge_parameter_is_one_line_and_exit_2_before_any_tracing(capsys, tmp_path,
                                                                     monkeypatch, spec, message):
    def no_tracing(*args, **kwargs):
        raise AssertionError("the reference was traced before the parameters were checked")

    monkeypatch.setattr(Reference, "frame", no_tracing)
    out = tmp_path / "out"
    code = cli.main(["run", "contact_box", "-t", spec, "-o", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err == [f"shadowproof: error: {message}"]
    assert not out.exists()
