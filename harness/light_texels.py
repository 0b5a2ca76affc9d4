"""Where each pixel's surface point falls in a shadow map, in texels.

The built-in shadow-map family fits its light projection with
:func:`shadowproof.raster.light_space.fit`; given the map's resolution, the same fit run here
on the scene and the reference's hit points says which texel every pixel looks up. The
misregistration metrics (docs/metrics.md, version 1.1) use it to give a shadow's offset in
texels along the map's axes; ``shadowproof score --shadow-map resolution=N`` uses it for an
outside renderer whose map is fitted the same way.

NumPy and trimesh only, no OpenGL: ``raster.light_space`` is imported when a function here
is called, so that ``shadowproof score`` without ``--shadow-map`` loads no raster module.
"""

from __future__ import annotations

import numpy as np


def light_texel_coordinates(scene, frame, light_index: int, resolution: int) -> np.ndarray:
    """Texel coordinates of every pixel's hit point in light ``light_index``'s fitted map.

    Parameters
    ----------
    resolution : int
        Texels per side of the map (per cube face).

    Returns
    -------
    (H, W, 2) float64
        ``(u, v)``: ``u`` along the map's columns, ``v`` along its rows counted from its
        bottom, in texels (texel ``i`` spans ``[i, i + 1)``); a cube map's faces at their
        atlas tiles. NaN where the primary ray missed.
    """
    from shadowproof.raster.light_depth import point_proxy
    from shadowproof.raster.light_space import fit

    soup = scene.camera_relative_soup()
    triangles = soup.triangles.reshape(-1, 3).astype(np.float64)
    bounds = np.stack([triangles.min(axis=0), triangles.max(axis=0)])
    light = point_proxy(scene.lights[light_index])
    projection = fit(light, soup.caster_triangles, bounds, soup.origin, resolution)

    points = np.asarray(frame.position, np.float64) - soup.origin  # camera-relative, as raster
    h, w, _ = points.shape
    flat = points.reshape(-1, 3)
    if projection.faces == 1:
        face = np.zeros(len(flat), int)
    else:  # the shader's cube_face: the major axis of the direction from the light
        d = flat - (np.asarray(light.position, np.float64) - soup.origin)
        major = np.nanargmax(np.abs(np.nan_to_num(d)), axis=1)
        negative = d[np.arange(len(d)), major] < 0
        face = 2 * major + negative
    homogeneous = np.concatenate([flat, np.ones((len(flat), 1))], axis=1)
    coordinates = np.full((len(flat), 2), np.nan)
    for index, (view, tile) in enumerate(zip(projection.views, projection.tiles)):
        on_face = face == index
        clip = homogeneous[on_face] @ (projection.projection @ view).T
        uv = (clip[:, :2] / clip[:, 3:]) * 0.5 + 0.5
        coordinates[on_face] = uv * resolution + np.asarray(tile, np.float64) * resolution
    return coordinates.reshape(h, w, 2)


def technique_map_resolution(diagnostics: dict) -> int | None:
    """The per-face resolution of a shadow-map-family technique's map, from the diagnostics
    its :class:`~shadowproof.raster.light_depth.LightDepthMap` reports; None for others."""
    kind, size = diagnostics.get("light_space"), diagnostics.get("map_size")
    if kind not in ("orthographic", "perspective", "cube") or not size:
        return None
    return int(size[0]) // (3 if kind == "cube" else 1)
