"""The reference's visibility at arbitrary surface points, for techniques that bake it.

:class:`ReferenceOracle` is the :class:`shadowproof.raster.technique.VisibilityOracle` the
runner hands to every :class:`~shadowproof.raster.gpu_scene.GPUScene` (``raster`` and
``reference`` never import each other). It traces with the reference's own code: the
shadow-ray origins, offsets and directions of :func:`reference.rays.hard_shadow_rays`, and
the area-light estimator of :func:`reference.area.trace_area_light` at a uniform sample
count, so a baked texel sees exactly what the reference would see at that point.

Nothing is built until a technique asks: the Embree scene of the casters is made on the
first query and kept for the oracle's lifetime.
"""

from __future__ import annotations

import numpy as np

from shadowproof.reference.area import SoftSettings, trace_area_light
from shadowproof.reference.embree import RayCaster
from shadowproof.reference.rays import hard_shadow_rays, triangle_table


class ReferenceOracle:
    """Exact hard visibility and sampled area-light visibility of ``scene``'s lights."""

    def __init__(self, scene):
        self.scene = scene
        self._soup = self._caster = self._table = None

    def _geometry(self):
        if self._soup is None:
            self._soup = soup = self.scene.camera_relative_soup()
            self._caster = RayCaster(
                soup.caster_triangles, primitive_ids=np.flatnonzero(soup.casts_shadows)
            )
            self._table = triangle_table(soup)
        return self._soup, self._caster, self._table

    def _magnitude(self, points, primitive):
        """Largest coordinate magnitude per point: the point and its triangle's vertices
        (what :func:`reference.rays.offset_origins` scales the step by)."""
        magnitude = np.abs(points).max(axis=1)
        if primitive is not None:
            magnitude = np.maximum(magnitude, self._table.magnitude[np.asarray(primitive)])
        return magnitude

    def hard(self, light_index: int, points, normals, primitive=None) -> np.ndarray:
        """(N,) float32: 1 where the point receives light ``light_index`` unoccluded, else 0.

        Parameters
        ----------
        points, normals : (N, 3) float64
            Camera-relative points and unit normals facing the side to bake.
        primitive : (N,) int or None
            Soup triangle per point (for the ray offset).
        """
        soup, caster, _ = self._geometry()
        points = np.asarray(points, np.float64)
        normals = np.asarray(normals, np.float64)
        light = self.scene.lights[light_index]
        receives, o, d, tfar = hard_shadow_rays(
            light, points, normals, self._magnitude(points, primitive), soup.origin
        )
        visibility = np.zeros(len(points), np.float32)
        visibility[np.flatnonzero(receives)] = np.where(caster.occluded(o, d, tfar), 0.0, 1.0)
        return visibility

    def area(
        self, light_index: int, points, normals, primitive=None, samples: int = 16
    ) -> np.ndarray:
        """(N,) float32 in [0, 1]: the area light's unoccluded share at each point, from
        ``samples`` stratified light samples (the reference's estimator, uniform count).

        Parameters as for :meth:`hard`; ``samples`` is rounded up to whole blocks of 16.
        """
        soup, caster, _ = self._geometry()
        points = np.asarray(points, np.float64)
        normals = np.asarray(normals, np.float64)
        n = len(points)
        if n == 0:
            return np.zeros(0, np.float32)
        count = 16 * max(1, -(-int(samples) // 16))
        settings = SoftSettings(
            target_stderr=0.0,
            initial_samples=count,
            max_samples=count,
            seed=int(self.scene.reference.seed),
        )
        traced = trace_area_light(
            self.scene.lights[light_index],
            light_index,
            points,
            normals,
            self._magnitude(points, primitive),
            np.ones(n, bool),
            caster,
            soup.origin,
            (1, n),
            settings,
        )
        return traced.visibility.reshape(n).astype(np.float32)
