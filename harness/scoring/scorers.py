"""The three scorers, one per effect, and the table the runner picks them from.

A scorer takes a scene, its reference frame, a light index and a technique's result and
returns ``(metrics, error image (H, W, 3) uint8)``; every key of ``metrics`` has an entry
in :mod:`harness.scoring.catalogue`. CPU only: ``shadowproof score`` scores an outside render
through :func:`score_hard` without importing OpenGL.
"""

from __future__ import annotations

import numpy as np

from shadowproof.harness.scoring import (
    cascades,
    error_classes,
    masks,
    metrics,
    reflection,
    seams,
    soft,
)
from shadowproof.harness.scoring import light_texels as light_texels_module
from shadowproof.harness.scoring.umbra import umbra_visibility_median
from shadowproof.scenes.model import Effect


def edge_tolerance(
    scene, result, shape, edge_tolerance_px: float | None = None, dtype=np.float32
) -> np.ndarray:
    """The edge tolerance of every pixel: ``max(scene tolerance, texel footprint)``.

    The one rule every hard-shadow score uses (a still case, each frame of a sequence,
    its near half and its temporal metrics).

    Parameters
    ----------
    shape : tuple
        The image's (H, W).
    edge_tolerance_px : float, optional
        Replaces the scene's ``scoring.edge_tolerance_px`` (``score --edge-tolerance-px``).
    dtype : numpy dtype
        Of the image (the temporal metrics compare in float64).

    Returns
    -------
    (H, W) array of ``dtype``, pixels
    """
    if edge_tolerance_px is None:
        edge_tolerance_px = scene.scoring.edge_tolerance_px
    tolerance = np.full(shape, edge_tolerance_px, dtype)
    if result.texel_footprint_px is not None:
        # Never below the scene's tolerance: a sub-pixel texel would otherwise make the
        # camera's own pixel-level sampling of an edge count as acne or peter-panning.
        tolerance = np.maximum(tolerance, np.nan_to_num(result.texel_footprint_px))
    return tolerance


def score_hard(
    scene,
    frame,
    light: int,
    result,
    *,
    edge_tolerance_px: float | None = None,
    light_texels: np.ndarray | None = None,
) -> tuple[dict, np.ndarray]:
    """Hard-shadow metrics and the error-class map of a technique's result for one light.

    Parameters
    ----------
    edge_tolerance_px : float, optional
        Replaces the scene's ``scoring.edge_tolerance_px`` (``score --edge-tolerance-px``).
    light_texels : (H, W, 2) float64, optional
        Each pixel's shadow-map texel coordinates
        (:func:`harness.scoring.light_texels.light_texel_coordinates`). Without them, a result
        whose diagnostics hold its map's ``light_projection`` (the built-in
        ``shadow_map``) gets them from it, so its misregistration is also in texels.

    Returns
    -------
    metrics : dict
        The hard-shadow metrics of metrics.md.
    classes : (H, W) uint8
        :class:`harness.scoring.error_classes.ErrorClass` per pixel.
    """
    lv = frame.lights[light]
    tolerance = edge_tolerance(scene, result, lv.visibility.shape, edge_tolerance_px)
    if light_texels is None:
        record = (getattr(result, "diagnostics", None) or {}).get("light_projection")
        if record is not None:
            light_texels = light_texels_module.light_texel_coordinates(scene, frame, light, record)
    values, classes = metrics.score_hard_shadows(
        masks.HardShadowInputs(
            reference_visibility=lv.visibility,
            technique_visibility=result.visibility,
            scored=frame.hit & lv.receives,
            geometry_match=result.primitive_id == frame.primitive_id,
            occluder_distance=lv.occluder_distance,
            edge_tolerance_px=tolerance,
            contact_distance=scene.contact_distance,
            light_texel_coordinates=light_texels,
            texel_footprint_px=result.texel_footprint_px,
        )
    )
    # The technique's visibility itself where the reference is surely in shadow: a faint
    # umbra (an exponential map's constant, ambient light) binarises as lit.
    values["umbra_visibility_median"] = umbra_visibility_median(
        lv.visibility,
        result.visibility,
        frame.hit & lv.receives & (result.primitive_id == frame.primitive_id),
        tolerance,
    )
    # Coverage both ways (version 1.1): where one side sees a surface and the other none.
    # An outside renderer says where it saw one (``covered``); a technique, by its IDs.
    # Null when the images say nothing about coverage (a PNG without alpha or mask).
    covered = getattr(result, "covered", None)
    if covered is None:
        covered = result.primitive_id >= 0
    if getattr(result, "coverage_known", True):
        missing = int(np.count_nonzero(frame.hit & ~covered))
        extra = int(np.count_nonzero(~frame.hit & covered))
        values.update(
            coverage_missing_pixels=missing,
            coverage_extra_pixels=extra,
            coverage_mismatch=missing + extra,
        )
    else:
        values.update(
            coverage_missing_pixels=None, coverage_extra_pixels=None, coverage_mismatch=None
        )
    if getattr(result, "chart_id", None) is not None:  # an atlas technique (lightmap)
        values.update(seams.uv_seam_metrics(result.chart_id, classes))
    return values, classes


def score_hard_case(scene, frame, light: int, result) -> tuple[dict, np.ndarray]:
    """Runner scorer of ``hard_shadows``: :func:`score_hard` with the error classes coloured."""
    values, classes = score_hard(scene, frame, light, result)
    cascade_index = getattr(result, "cascade_index", None)
    if cascade_index is not None:  # a technique with cascades (csm): metrics.md 1.1
        values.update(
            cascades.cascade_metrics(classes, cascade_index, result.diagnostics["cascades"])
        )
    return values, error_classes.error_class_image(classes)


#: Effect -> ``scorer(scene, frame, light, result) -> (metrics, error image (H, W, 3) uint8)``.
SCORERS = {
    Effect.HARD_SHADOWS: score_hard_case,
    Effect.SOFT_SHADOWS: soft.score_case,
    Effect.PLANAR_REFLECTIONS: reflection.score_case,
}


def case_effect(scene, light) -> str | None:
    """The effect a light's cases score, or None when the scene does not simulate it."""
    effect = Effect.SOFT_SHADOWS if light.is_area else Effect.HARD_SHADOWS
    return effect if effect in scene.effects and effect in SCORERS else None


def case_effects(scene, light) -> list[str]:
    """Every effect a light's cases score: its shadows (:func:`case_effect`) and, in a scene
    that simulates ``planar_reflections``, the reflections (hard lights: the reference
    traces no area lights from reflected points)."""
    effects = [e for e in (case_effect(scene, light),) if e is not None]
    if Effect.PLANAR_REFLECTIONS in scene.effects and not light.is_area:
        effects.append(Effect.PLANAR_REFLECTIONS)
    return effects
