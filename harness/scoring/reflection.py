"""Planar-reflection metrics: docs/metrics.md, version 1.

Reflection pixels are those whose primary ray (reference) hits a mirror. At each, the
reference knows the surface its mirror ray reaches (:mod:`reference.mirror`) and the
technique says which surface it shows in the mirror (``TechniqueResult.reflected_*``).

- ``reflection_pixels``: how many there are.
- ``reflected_geometry_mismatch_rate``: the share of them where the technique shows another
  reflected surface: a different triangle, something where the mirror ray escapes (geometry
  behind the mirror leaking in), nothing where it hits (missing geometry), or not the mirror
  at all (the pixel's visible surface differs). ``reflected_geometry_mismatch_pixels`` is
  the count.
- every hard-shadow metric of :func:`harness.scoring.metrics.score_hard_shadows`, prefixed
  ``reflected_``, scored on the reflected points: pixels with a reflected point that
  receives the light (reference), where the technique shows the same reflected triangle
  (pixels showing another one are counted in ``reflected_geometry_mismatch``), with the
  shadow rays' occluder distances of the reflected points and the technique's texel
  footprint in the reflection as edge tolerance.
"""

from __future__ import annotations

import numpy as np

from shadowproof.harness.scoring.error_classes import error_class_image
from shadowproof.harness.scoring.masks import HardShadowInputs, MetricsInputError
from shadowproof.harness.scoring.metrics import _json_safe, score_hard_shadows

__all__ = [
    "REFLECTED_GEOMETRY_MISMATCH_COLOUR",
    "REFLECTION_METRIC_NAMES",
    "score_case",
    "score_reflections",
]

#: Error-image colour of reflection pixels whose reflected surface is wrong (orange: apart
#: from every hard-shadow class colour of the spec).
REFLECTED_GEOMETRY_MISMATCH_COLOUR = (255, 127, 0)

#: Names this module adds beside the ``reflected_`` hard-shadow metrics.
REFLECTION_METRIC_NAMES = (
    "reflection_pixels",
    "reflected_geometry_mismatch_pixels",
    "reflected_geometry_mismatch_rate",
)


def score_reflections(scene, frame, light: int, result) -> tuple[dict, np.ndarray, np.ndarray]:
    """Reflection metrics of ``result`` for light ``light``.

    Parameters
    ----------
    scene : Scene
    frame : ReferenceFrame
        With a mirror record (the scene simulates ``planar_reflections``).
    result : TechniqueResult
        With ``reflected_primitive_id`` and ``reflected_visibility``.

    Returns
    -------
    metrics : dict
        :data:`REFLECTION_METRIC_NAMES` and the ``reflected_`` hard-shadow metrics.
    classes : (H, W) uint8
        Hard-shadow error classes of the reflected points (``ErrorClass``).
    mismatch : (H, W) bool
        Reflection pixels whose reflected surface is wrong.

    Raises
    ------
    MetricsInputError
        When the frame has no mirror record or the result no reflected arrays.
    """
    mirror = frame.mirror
    if mirror is None:
        raise MetricsInputError(
            f"scene {scene.name!r} does not simulate planar_reflections: "
            "its reference frame traced no mirror rays"
        )
    if result.reflected_primitive_id is None or result.reflected_visibility is None:
        raise MetricsInputError(
            "the technique reported no reflected_primitive_id / "
            "reflected_visibility: it does not draw planar reflections"
        )
    reflection = mirror.is_mirror
    shows_same = (result.primitive_id == frame.primitive_id) & (
        result.reflected_primitive_id == mirror.primitive_id
    )
    mismatch = reflection & ~shows_same
    n_reflection = int(np.count_nonzero(reflection))
    n_mismatch = int(np.count_nonzero(mismatch))

    lv = mirror.light(light)
    tolerance = np.full(reflection.shape, scene.scoring.edge_tolerance_px, np.float32)
    if result.reflected_texel_footprint_px is not None:
        tolerance = np.maximum(tolerance, np.nan_to_num(result.reflected_texel_footprint_px))
    scored = reflection & (mirror.primitive_id >= 0) & lv.receives
    hard, classes = score_hard_shadows(
        HardShadowInputs(
            reference_visibility=lv.visibility,
            technique_visibility=np.where(scored & shows_same, result.reflected_visibility, 0.0),
            scored=scored,
            geometry_match=shows_same,
            occluder_distance=lv.occluder_distance,
            edge_tolerance_px=tolerance,
            contact_distance=scene.contact_distance,
        )
    )
    values = {
        "reflection_pixels": n_reflection,
        "reflected_geometry_mismatch_pixels": n_mismatch,
        "reflected_geometry_mismatch_rate": n_mismatch / n_reflection if n_reflection else None,
    }
    values.update({f"reflected_{name}": value for name, value in hard.items()})
    return {name: _json_safe(name, value) for name, value in values.items()}, classes, mismatch


def score_case(scene, frame, light: int, result) -> tuple[dict, np.ndarray]:
    """Runner scorer: the metrics and an error image, (H, W, 3) uint8 RGB.

    The image colours the reflected points by the spec's hard-shadow error classes and
    reflection pixels with a wrong reflected surface in
    :data:`REFLECTED_GEOMETRY_MISMATCH_COLOUR`; everything else is black (not scored).
    """
    values, classes, mismatch = score_reflections(scene, frame, light, result)
    image = error_class_image(classes)
    image[mismatch] = REFLECTED_GEOMETRY_MISMATCH_COLOUR
    return values, image
