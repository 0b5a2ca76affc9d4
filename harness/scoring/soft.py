"""Soft-shadow metrics (area lights): docs/metrics.md, version 1.

Notation as in :mod:`harness.scoring.metrics`: ``V`` the reference visibility with standard
error ``s``, ``R`` the technique's, ``S`` the scored pixels (primary hit, same primitive
in both, the surface receives some of the light).

The z-test
----------
A pixel fails when ``|R - V| > z * s + VISIBILITY_QUANTUM``, with ``z`` the two-sided
normal quantile at the Šidák-corrected level ``1 - (1 - alpha)^(1 / |S|)``, ``alpha =
0.01``: across the whole image, a technique exactly equal to the truth fails anywhere with
probability about ``alpha`` (the reference's errors are close to normal at the sample
counts the adaptive rule leaves in the penumbra). Pixels whose samples all agreed have
``s = 0``; there the quantum alone absorbs float rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtri
from skimage.metrics import structural_similarity

from shadowproof.harness.scoring.masks import MetricsInputError
from shadowproof.harness.scoring.metrics import _json_safe

__all__ = [
    "SOFT_SHADOW_METRIC_NAMES",
    "SoftShadowInputs",
    "Z_TEST_ALPHA",
    "score_soft_shadows",
    "signed_difference_image",
    "sidak_z",
]

#: Family-wise significance of the z-test over one image (spec: alpha = 0.01).
Z_TEST_ALPHA = 0.01
#: Differences below one step of 8-bit visibility are float rounding, never a failure.
VISIBILITY_QUANTUM = 1.0 / 255.0
#: Signed differences at or beyond this saturate the error image's colours.
ERROR_IMAGE_FULL_SCALE = 0.5

SOFT_SHADOW_METRIC_NAMES = (
    "scored_pixels",
    "geometry_mismatch",
    "penumbra_pixels",
    "visibility_mae",
    "visibility_rmse",
    "penumbra_mae",
    "z_test_fail_rate",
    "z_test_critical",
    "ssim",
    "reference_max_stderr",
    "reference_mean_samples",
)


@dataclass(frozen=True, eq=False)
class SoftShadowInputs:
    """Per-pixel inputs of one soft-shadow case, (H, W) each, row 0 on top.

    Attributes
    ----------
    reference_visibility : float32
        ``V`` in [0, 1]; NaN where the primary ray missed.
    reference_stderr : float32
        ``s``, the reference's standard error.
    reference_samples : int32
        Light samples behind each ``V``.
    technique_visibility : float32
        ``R`` in [0, 1].
    scored : bool
        Primary hit and the surface receives the light (reference).
    geometry_match : bool
        The raster pass sees the same primitive as the reference.
    """

    reference_visibility: np.ndarray
    reference_stderr: np.ndarray
    reference_samples: np.ndarray
    technique_visibility: np.ndarray
    scored: np.ndarray
    geometry_match: np.ndarray


def sidak_z(pixels: int, alpha: float = Z_TEST_ALPHA) -> float:
    """Two-sided normal quantile at the Šidák-corrected per-pixel level for ``pixels`` tests."""
    per_pixel = -math.expm1(math.log1p(-alpha) / max(pixels, 1))  # 1 - (1 - alpha)^(1/m)
    # The upper quantile: -ndtri(q) is exactly scipy.stats.norm.isf(q), without importing
    # scipy.stats (half a second of a run's start).
    return float(-ndtri(per_pixel / 2.0))


def _validated(inp: SoftShadowInputs):
    shape = inp.reference_visibility.shape
    for name in (
        "reference_stderr",
        "reference_samples",
        "technique_visibility",
        "scored",
        "geometry_match",
    ):
        if getattr(inp, name).shape != shape:
            raise MetricsInputError(
                f"{name} has shape {getattr(inp, name).shape}; "
                f"expected {shape} like reference_visibility"
            )
    scored = inp.scored.astype(bool) & np.isfinite(inp.reference_visibility)
    match = inp.geometry_match.astype(bool)
    s_mask = scored & match
    v = inp.reference_visibility.astype(np.float64)
    r = inp.technique_visibility.astype(np.float64)
    if np.any(~np.isfinite(r[s_mask])):
        raise MetricsInputError("technique_visibility is not finite on scored pixels")
    return s_mask, int((scored & ~match).sum()), v, r


def _masked_ssim(v, r, s_mask) -> float | None:
    """Mean SSIM of ``r`` against ``v`` over ``s_mask`` (7x7 windows, data range 1).

    The SSIM map is averaged over ``S`` only. Pixels outside ``S`` carry the reference's
    value in both images, so where a window straddles the edge of ``S`` they count as
    agreeing: the closer ``S`` hugs thin features, the more a window leans on them (a
    narrow strip of ``S`` scores higher than the same errors over a wide area).
    """
    if not s_mask.any() or min(v.shape) < 7:
        return None
    filled_v = np.where(s_mask, v, np.nan_to_num(v, nan=0.0))
    filled_r = np.where(s_mask, r, filled_v)
    _, ssim_map = structural_similarity(filled_v, filled_r, data_range=1.0, full=True)
    return float(ssim_map[s_mask].mean())


def score_soft_shadows(inp: SoftShadowInputs) -> tuple[dict, np.ndarray]:
    """Score one soft-shadow case (spec: metrics version 1, soft shadows).

    Returns
    -------
    metrics : dict
        JSON-safe numbers named as in metrics.md (plus ``penumbra_pixels``,
        ``z_test_critical``, ``reference_mean_samples``); None where the denominator is
        empty.
    z_fail : (H, W) bool
        Pixels that fail the z-test.
    """
    s_mask, mismatch, v, r = _validated(inp)
    s_err = np.nan_to_num(inp.reference_stderr.astype(np.float64))
    m = int(s_mask.sum())
    diff = np.where(s_mask, r - v, 0.0)
    penumbra = s_mask & (v > 0.0) & (v < 1.0)
    z = sidak_z(m)
    z_fail = s_mask & (np.abs(diff) > z * s_err + VISIBILITY_QUANTUM)
    values = {
        "scored_pixels": m,
        "geometry_mismatch": mismatch,
        "penumbra_pixels": int(penumbra.sum()),
        "visibility_mae": float(np.abs(diff[s_mask]).mean()) if m else None,
        "visibility_rmse": float(np.sqrt((diff[s_mask] ** 2).mean())) if m else None,
        "penumbra_mae": float(np.abs(diff[penumbra]).mean()) if penumbra.any() else None,
        "z_test_fail_rate": float(z_fail.sum() / m) if m else None,
        "z_test_critical": z,
        "ssim": _masked_ssim(v, r, s_mask),
        "reference_max_stderr": float(s_err[s_mask].max()) if m else None,
        "reference_mean_samples": float(inp.reference_samples[s_mask].mean()) if m else None,
    }
    return {k: _json_safe(k, values[k]) for k in SOFT_SHADOW_METRIC_NAMES}, z_fail


def signed_difference_image(reference_visibility, technique_visibility, scored, z_fail):
    """The soft-shadow error image: ``R - V`` as a diverging colour map, (H, W, 3) uint8.

    Red: the technique is too bright (light where the reference has shadow); blue: too
    dark; white: equal, saturating at :data:`ERROR_IMAGE_FULL_SCALE`. Pixels failing the
    z-test are drawn at least half saturated, so small but significant errors show.
    Unscored surfaces are mid grey, missed pixels black.
    """
    v = np.nan_to_num(np.asarray(reference_visibility, np.float64))
    r = np.asarray(technique_visibility, np.float64)
    t = np.clip((r - v) / ERROR_IMAGE_FULL_SCALE, -1.0, 1.0)
    t = np.where(z_fail, np.sign(t) * np.maximum(np.abs(t), 0.5), t)
    pos, neg = np.clip(t, 0.0, 1.0), np.clip(-t, 0.0, 1.0)
    rgb = np.stack([1.0 - neg, 1.0 - pos - neg, 1.0 - pos], axis=-1)
    image = (rgb * 255.0 + 0.5).astype(np.uint8)
    image[~scored] = (128, 128, 128)
    image[~np.isfinite(np.asarray(reference_visibility, np.float64))] = (0, 0, 0)
    return image


def score_case(scene, frame, light: int, result) -> tuple[dict, np.ndarray]:
    """The runner's scorer for ``soft_shadows``: metrics and the signed-difference image."""
    lv = frame.lights[light]
    scored = frame.hit & lv.receives
    geometry_match = result.primitive_id == frame.primitive_id
    values, z_fail = score_soft_shadows(
        SoftShadowInputs(
            reference_visibility=lv.visibility,
            reference_stderr=lv.stderr,
            reference_samples=lv.samples,
            technique_visibility=result.visibility,
            scored=scored,
            geometry_match=geometry_match,
        )
    )
    return values, signed_difference_image(
        lv.visibility, result.visibility, scored & geometry_match, z_fail
    )
