"""Hard-light visibility: one shadow ray per receiving point to a point, spot or directional light."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shadowproof.scenes.model import Light

from .embree import RayCaster
from .rays import hard_shadow_rays


@dataclass(eq=False)
class LightVisibility:
    """Visibility of one hard light, per pixel.

    Attributes
    ----------
    visibility : (H, W) float32
        1 lit, 0 shadowed or not receiving; NaN where the primary ray missed.
    receives : (H, W) bool
        The seen surface faces the light (``N . L > 0``) and lies inside its domain.
    occluder_distance : (H, W) float32
        ``t_occ``: distance along the shadow ray to the first occluder; NaN where none.
    occluder_primitive : (H, W) int32
        The triangle that blocks the light; -1 where none.
    shadow_rays : int
    """

    visibility: np.ndarray
    receives: np.ndarray
    occluder_distance: np.ndarray
    occluder_primitive: np.ndarray
    shadow_rays: int


def trace_hard_light(
    light: Light,
    points: np.ndarray,
    normals: np.ndarray,
    magnitude: np.ndarray,
    hit: np.ndarray,
    caster: RayCaster,
    origin: np.ndarray,
    shape: tuple,
) -> LightVisibility:
    """Trace one hard light's shadow rays from the surface points of the pixels ``hit`` marks.

    Parameters
    ----------
    points, normals : (N, 3) float64
        Camera-relative surface points and unit normals facing the side they are seen
        from, for the ``N`` pixels that ``hit`` marks, in pixel order.
    magnitude : (N,) float64
        Largest coordinate magnitude per point (see :mod:`reference.rays`).
    hit : (P,) bool
        Which pixels have a surface point.
    caster : RayCaster
        The shadow-casting triangles.
    origin : (3,) float64
        World position of the camera-relative frame's origin.
    shape : tuple
        Shape of the per-pixel output arrays (``P`` elements).
    """
    receives, o, d, tfar = hard_shadow_rays(light, points, normals, magnitude, origin)
    # Any-hit queries for every ray; the closest hit (t_occ, the occluder) only for the
    # blocked ones, the few the peter-panning classes need it for.
    blocked = np.flatnonzero(caster.occluded(o, d, tfar))
    first = caster.intersect(o[blocked], d[blocked], tfar[blocked])
    n = hit.size
    vis = np.full(n, np.nan, np.float32)
    vis[hit] = 0.0
    rec = np.zeros(n, bool)
    rec_idx = np.flatnonzero(hit)[receives]
    rec[rec_idx] = True
    vis[rec_idx] = 1.0
    blocked_idx = rec_idx[blocked]
    vis[blocked_idx] = np.where(first.hit, 0.0, 1.0)
    t_occ = np.full(n, np.nan, np.float32)
    t_occ[blocked_idx] = np.where(first.hit, first.distance, np.nan)
    occ_prim = np.full(n, -1, np.int32)
    occ_prim[blocked_idx] = first.primitive
    return LightVisibility(
        vis.reshape(shape),
        rec.reshape(shape),
        t_occ.reshape(shape),
        occ_prim.reshape(shape),
        int(len(o)),
    )
