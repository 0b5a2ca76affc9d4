"""A small testing API for engines' own test suites: score a renderer's images, fail with
the metric that broke.

    from shadowproof.harness.testing import ShadowTolerances, assert_shadows

    def test_my_engine_shadows(tmp_path):
        render_my_engine("exported/", light=0, out=tmp_path)        # on.png, off.png
        assert_shadows("contact_box", shadowed=tmp_path / "on.png",
                       unshadowed=tmp_path / "off.png", out_dir=tmp_path / "shadows",
                       tolerances=ShadowTolerances(min_agreement=0.99))

With pytest, the ``shadowproof_shadows`` fixture (this module is a pytest plugin, through the
``pytest11`` entry point) is :func:`assert_shadows` writing into the test's ``tmp_path``.

The images are read and scored exactly as ``shadowproof score`` reads and scores them
(:mod:`harness.interop.external`). On failure the reference's visibility, the renderer's visibility
and the error-class picture are written to ``out_dir`` and the AssertionError names every
bound that broke, the image paths and the diagnostics (flipped image, shaded colour, ...).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

try:  # the fixture needs pytest; assert_shadows does not
    import pytest
except ImportError:  # pragma: no cover - pytest is in the test extra
    pytest = None

__all__ = ["ShadowTolerances", "ShadowAssertionError", "assert_shadows", "shadowproof_shadows"]


@dataclass(frozen=True)
class ShadowTolerances:
    """Bounds a renderer's shadows must meet; None leaves a bound out.

    Attributes
    ----------
    min_agreement, min_shadow_recall, min_iou : float or None
        Lower bounds of those metrics (shares in [0, 1]).
    max_geometry_mismatch, max_coverage_mismatch : int or None
        Most pixels where the renderer's surface disagrees with the reference's.
    max_misregistration_rate : float or None
        Largest share of scored pixels explained by a displaced shadow.
    max_rates : dict
        Further upper bounds by metric name (``{"light_leak_rate": 0.01}``).
    """

    min_agreement: float | None = 0.99
    min_shadow_recall: float | None = 0.9
    min_iou: float | None = None
    max_geometry_mismatch: int | None = None
    max_coverage_mismatch: int | None = None
    max_misregistration_rate: float | None = None
    max_rates: dict = field(default_factory=dict)

    def broken(self, values: dict) -> list[str]:
        """One line per bound ``values`` breaks (a None metric breaks its bound)."""
        bounds = [
            ("agreement", self.min_agreement, min),
            ("shadow_recall", self.min_shadow_recall, min),
            ("iou", self.min_iou, min),
            ("geometry_mismatch", self.max_geometry_mismatch, max),
            ("coverage_mismatch", self.max_coverage_mismatch, max),
            ("misregistration_rate", self.max_misregistration_rate, max),
            *((name, bound, max) for name, bound in self.max_rates.items()),
        ]
        out = []
        for name, bound, kind in bounds:
            if bound is None:
                continue
            value = values.get(name)
            if value is None or (value < bound if kind is min else value > bound):
                sign = ">=" if kind is min else "<="
                shown = "null" if value is None else f"{value:.6g}"
                out.append(f"{name} = {shown}, needs {sign} {bound:g}")
        return out


class ShadowAssertionError(AssertionError):
    """A renderer's shadows broke a bound; ``metrics`` holds every metric of the case."""

    def __init__(self, message: str, metrics: dict):
        super().__init__(message)
        self.metrics = metrics


def assert_shadows(
    scene,
    *,
    visibility=None,
    shadowed=None,
    unshadowed=None,
    light: int = 0,
    transfer: str | None = None,
    coverage: str | None = None,
    tolerances: ShadowTolerances = ShadowTolerances(),
    out_dir=None,
    edge_tolerance_px: float | None = None,
    texel_footprint_px: float | None = None,
    cache_dir=None,
) -> dict:
    """Score a renderer's images of ``scene``'s light ``light`` and check ``tolerances``.

    Parameters
    ----------
    scene : str, path or Scene
        A built-in scene name, a scene file, or a loaded ``Scene``.
    visibility, shadowed, unshadowed : path
        A visibility image, or the pictures with and without shadows (``score``'s rules).
    transfer, coverage : str, optional
        As ``score --transfer`` (``linear``, ``srgb``, ``gamma:G``) and ``--coverage``.
    out_dir : path, optional
        Where the images go when the check fails (nothing is written when it passes).
    cache_dir : path, optional
        Reference cache (default: ``$SHADOWPROOF_CACHE`` or ``~/.cache/shadowproof``).

    Returns
    -------
    dict
        The case's metrics, with ``warnings`` (the diagnostics) added.

    Raises
    ------
    ShadowAssertionError
        When a bound breaks: its message names each one, the diagnostics and the images.
    """
    from shadowproof import scenes
    from shadowproof.harness.interop import external
    from shadowproof.harness.records import images
    from shadowproof.harness.scoring import error_classes
    from shadowproof.reference import Reference, ReferenceCache

    if not hasattr(scene, "lights"):
        scene = scenes.resolve_scene(str(scene))
    inputs = external.ScoreInputs(
        visibility=Path(visibility) if visibility is not None else None,
        shadowed=Path(shadowed) if shadowed is not None else None,
        unshadowed=Path(unshadowed) if unshadowed is not None else None,
        transfer=external.parse_transfer(transfer) if transfer else None,
        coverage=coverage,
    )
    cache = ReferenceCache(cache_dir) if cache_dir is not None else ReferenceCache()
    frame = Reference(cache).frame(scene)
    footprint = external.Footprint(pixels=texel_footprint_px)
    values, classes, result = external.score_image(
        scene, frame, light, inputs=inputs, edge_tolerance_px=edge_tolerance_px, footprint=footprint
    )
    values = {**values, "warnings": list(result.notes)}
    broken = tolerances.broken(values)
    if not broken:
        return values
    lines = [f"{scene.name} light {light} ({inputs.label}): " + "; ".join(broken)]
    lines += [f"  warning: {w}" for w in result.notes]
    if out_dir is not None:
        out = Path(out_dir)
        written = {
            "reference": out / "reference_visibility.exr",
            "technique": out / "technique_visibility.exr",
            "error classes": out / "error_classes.png",
        }
        images.write_exr(written["reference"], frame.lights[light].visibility)
        images.write_exr(written["technique"], np.where(result.covered, result.visibility, np.nan))
        images.write_png(written["error classes"], error_classes.error_class_image(classes))
        lines += [f"  {what}: {path}" for what, path in written.items()]
    raise ShadowAssertionError("\n".join(lines), values)


def _shadowproof_shadows(tmp_path):
    """:func:`assert_shadows` with ``out_dir`` defaulting to ``tmp_path / "shadowproof"``."""

    def check(scene, **kwargs):
        kwargs.setdefault("out_dir", tmp_path / "shadowproof")
        return assert_shadows(scene, **kwargs)

    return check


if pytest is not None:
    shadowproof_shadows = pytest.fixture(_shadowproof_shadows, name="shadowproof_shadows")
