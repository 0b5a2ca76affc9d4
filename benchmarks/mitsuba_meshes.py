"""Mitsuba 3 meshes from shadowproof's triangle soups: the same float32 triangles, one
vertex per corner, so that both tracers intersect exactly the same geometry. Shared by
bench_reference.py and bench_soft.py (which import ``mitsuba`` and set its variant)."""

from __future__ import annotations

import numpy as np


def soup_mesh(mi, name: str, triangles: np.ndarray):
    """A ``mi.Mesh`` of ``triangles`` ((T, 3, 3), camera-relative) for ``mi.load_dict``."""
    shape = mi.Mesh(name, 3 * len(triangles), len(triangles))
    params = mi.traverse(shape)
    params["vertex_positions"] = mi.Float(np.ascontiguousarray(triangles, np.float32).ravel())
    params["faces"] = mi.UInt32(np.arange(3 * len(triangles), dtype=np.uint32))
    params.update()
    return shape
