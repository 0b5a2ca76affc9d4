"""Where each pixel's surface point falls in a shadow map, in texels.

A shadow map's light projection (its view matrices, projection matrix, atlas tiles and
resolution) says which texel every surface point looks up. The built-in ``shadow_map``
technique reports its projection in its diagnostics (``light_projection``);
``shadowproof score --shadow-map resolution=N`` fits one as the built-in technique fits its
own. The misregistration metrics (docs/metrics.md, version 1.1) use the coordinates to give
a shadow's offset in texels along the map's axes.

NumPy only: the CPU-only harness never imports the raster package.
"""

from __future__ import annotations

import numpy as np


def projection_record(projection, resolution: int) -> dict:
    """A light projection as plain lists (JSON): ``views`` (F, 4, 4) and ``projection``
    (4, 4), row-major for column vectors, camera-relative; ``tiles`` (F, 2) in tiles;
    ``resolution`` texels per face side. ``projection`` is any object with ``views``,
    ``projection`` and ``tiles`` (``raster.light_space.LightProjection``)."""
    return {
        "views": np.asarray(projection.views, np.float64).tolist(),
        "projection": np.asarray(projection.projection, np.float64).tolist(),
        "tiles": [list(t) for t in projection.tiles],
        "resolution": int(resolution),
    }


def light_texel_coordinates(scene, frame, light_index: int, record: dict) -> np.ndarray:
    """Texel coordinates of every pixel's hit point in a light's shadow map.

    Parameters
    ----------
    record : dict
        The map's projection (:func:`projection_record`).

    Returns
    -------
    (H, W, 2) float64
        ``(u, v)``: ``u`` along the map's columns, ``v`` along its rows counted from its
        bottom, in texels (texel ``i`` spans ``[i, i + 1)``); a cube map's faces at their
        atlas tiles. NaN where the primary ray missed.
    """
    views = np.asarray(record["views"], np.float64)
    projection = np.asarray(record["projection"], np.float64)
    tiles = np.asarray(record["tiles"], np.float64)
    resolution = float(record["resolution"])
    origin = np.asarray(scene.camera.position, np.float64)  # positions are camera-relative
    points = np.asarray(frame.position, np.float64) - origin
    h, w, _ = points.shape
    flat = points.reshape(-1, 3)
    if len(views) == 1:
        face = np.zeros(len(flat), int)
    else:  # the shader's cube_face: the major axis of the direction from the light
        light = scene.lights[light_index]
        d = np.nan_to_num(flat - (np.asarray(light.position, np.float64) - origin))
        major = np.argmax(np.abs(d), axis=1)
        face = 2 * major + (d[np.arange(len(d)), major] < 0)
    homogeneous = np.concatenate([flat, np.ones((len(flat), 1))], axis=1)
    if len(views) == 1:  # one face holds every pixel: no selection, no scatter
        clip = homogeneous @ (projection @ views[0]).T
        uv = (clip[:, :2] / clip[:, 3:]) * 0.5 + 0.5
        return ((uv + tiles[0]) * resolution).reshape(h, w, 2)
    coordinates = np.full((len(flat), 2), np.nan)
    for index, view in enumerate(views):
        on_face = face == index
        clip = homogeneous[on_face] @ (projection @ view).T
        uv = (clip[:, :2] / clip[:, 3:]) * 0.5 + 0.5
        coordinates[on_face] = (uv + tiles[index]) * resolution
    return coordinates.reshape(h, w, 2)
