"""A light's depth map, shared by the shadow-map family (``shadow_map``, ``pcss``, ...).

:class:`LightDepthMap` fits the light's projection to the scene (:mod:`raster.light_space`),
keeps the depth atlas alive on the scene's GPU objects, renders the depth pass, and sets
the uniforms every camera-pass shader of the family reads (``light_view``, ``light_proj``,
``tile_origin``, ``resolution``, ``light_near``, ``light_far``, ``texel_world``,
``perspective``, ``shadow_map``).
"""

from __future__ import annotations

import dataclasses

import moderngl
import numpy as np

from . import gl_raw, light_space
from .gpu_scene import (
    gl_matrix,
    median_or_none,
    renderer,
    samples_query,
    summarize,
    time_repetition,
    untimed_timing,
)
from .technique import TechniqueError

#: Faces a light-view uniform array holds (a cube map's six).
MAX_FACES = 6


def point_proxy(light):
    """The light a depth map projects from: an area light's centre as a point light."""
    return dataclasses.replace(light, type="point") if light.is_area else light


def emitter_plane(light, origin) -> tuple[float, float, float, float]:
    """A one-sided emitter's plane ``(n, -n . centre)`` camera-relative; zeros for none.

    Points ``p`` with ``n . p + w > 0`` lie in front of it (rect: ``n = cross(u, v)``).
    """
    if not light.is_area or light.shape == "sphere":
        return (0.0, 0.0, 0.0, 0.0)
    n = np.cross(light.u, light.v) if light.shape == "rect" else np.asarray(light.normal)
    n = np.asarray(n, np.float64) / np.linalg.norm(n)
    centre = np.asarray(light.position, np.float64) - origin
    return (*map(float, n), float(-n @ centre))


class DepthTarget:
    """A depth texture and its framebuffer (a depth map, or an atlas of them)."""

    def __init__(self, ctx, size, depth_format):
        self.texture = ctx.depth_texture(size)
        if depth_format == "depth32f":
            gl_raw.respecify_depth32f(self.texture)
        self.texture.compare_func = ""  # raw depths: the shaders compare them themselves
        self.texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.fbo = ctx.framebuffer(depth_attachment=self.texture)

    def release(self):
        self.fbo.release()
        self.texture.release()


class LightDepthMap:
    """The depth map of one light, fitted to the scene.

    Parameters
    ----------
    technique : str
        Named in errors (``technique shadow_map: parameter resolution: ...``).
    resolution : int
        Texels per face side.
    depth_format : ``"depth24"`` or ``"depth32f"``
    cull : ``"none"``, ``"front"`` or ``"back"``
        Faces left out of the map.
    fit : ``"scene"`` or ``"view"``
        Cover the scene's bounds, or (directional lights) the camera's view frustum.
    stabilize : bool
        With ``fit="view"``: bounding-sphere fit, origin snapped to whole texels.
    """

    def __init__(
        self,
        gpu_scene,
        light,
        technique: str,
        resolution: int,
        depth_format: str = "depth24",
        cull: str = "none",
        fit: str = "scene",
        stabilize: bool = False,
    ):
        self.gpu_scene, self.ctx = gpu_scene, gpu_scene.ctx
        self.resolution, self.cull = resolution, cull
        self.light = point_proxy(light)
        if fit == "view":
            if self.light.type != "directional":
                raise TechniqueError(
                    f"technique {technique}: parameter fit: 'view' needs a "
                    f"directional light, not a {light.type} light"
                )
            camera, bounds = gpu_scene.scene.camera, gpu_scene.bounds
            corners = light_space.frustum_slice_corners(
                camera, *light_space.view_depth_range(camera, bounds)
            )
            self.projection = proj = light_space.fit_view(
                self.light, corners, bounds, gpu_scene.soup.origin, resolution, stabilize
            )
        else:
            self.projection = proj = light_space.fit(
                self.light,
                gpu_scene.soup.caster_triangles,
                gpu_scene.bounds,
                gpu_scene.soup.origin,
                resolution,
            )
        self.size = proj.atlas_size(resolution)
        limit = gl_raw.max_texture_size()
        if max(self.size) > limit:
            per_side = limit // (3 if proj.faces == MAX_FACES else 1)
            raise TechniqueError(
                f"technique {technique}: parameter resolution: {resolution} "
                f"needs a {self.size[0]}x{self.size[1]} texture; this GL "
                f"allows resolution <= {per_side} for a {light.type} light"
            )
        target = gpu_scene.shared_target(
            ("light_depth", self.size, depth_format),
            lambda: DepthTarget(self.ctx, self.size, depth_format),
        )
        self.texture, self.fbo = target.texture, target.fbo
        self.program = gpu_scene.program("depth_only")
        self.face_view_proj = [proj.projection @ v for v in proj.views]

    def render(self) -> None:
        """The depth pass: every caster into each face's tile of the atlas."""
        ctx, res = self.ctx, self.resolution
        self.fbo.use()
        self.fbo.clear(depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        if self.cull == "none":
            ctx.disable(moderngl.CULL_FACE)
        else:
            ctx.enable(moderngl.CULL_FACE)
            ctx.cull_face = self.cull
        vao = self.gpu_scene.vao(self.program, casters_only=True)
        for (col, row), vp in zip(self.projection.tiles, self.face_view_proj):
            self.fbo.viewport = (col * res, row * res, res, res)
            self.program["light_view_proj"].write(gl_matrix(vp))
            vao.render(moderngl.TRIANGLES, vertices=self.gpu_scene.caster_vertex_count)
        ctx.disable(moderngl.CULL_FACE)

    def fill_fragments(self) -> int:
        """Fragments of one depth pass that pass the depth test (a samples-passed query)."""
        query = samples_query(self.ctx)
        with query:
            self.render()
        return int(query.samples)

    def use(self, location: int = 0) -> None:
        self.texture.use(location=location)

    def write_uniforms(self, prog, location: int = 0) -> None:
        """The family's shared uniforms (those a shader does not declare are skipped)."""
        proj, res = self.projection, self.resolution
        views = np.zeros((MAX_FACES, 4, 4))
        views[: proj.faces] = proj.views
        tiles = list(proj.tiles) + [(0, 0)] * (MAX_FACES - proj.faces)
        values = {
            "light_view": b"".join(gl_matrix(v) for v in views),
            "light_proj": gl_matrix(proj.projection),
            "tile_origin": np.array([(c * res, r * res) for c, r in tiles], np.int32).tobytes(),
        }
        for name, data in values.items():
            if name in prog:
                prog[name].write(data)
        scalars = {
            "resolution": res,
            "perspective": proj.perspective,
            "light_near": proj.near,
            "light_far": proj.far,
            "texel_world": proj.texel_world,
            "shadow_map": location,
        }
        for name, value in scalars.items():
            if name in prog:
                prog[name].value = value

    def diagnostics(self) -> dict:
        proj = self.projection
        kind = (
            "cube"
            if proj.faces == MAX_FACES
            else ("perspective" if proj.perspective else "orthographic")
        )
        return {
            "light_space": kind,
            "map_size": list(self.size),
            "light_near": proj.near,
            "light_far": proj.far,
            "texel_world": proj.texel_world,
        }


def time_passes(ctx, shadow_pass, camera_pass, repetitions: int) -> dict:
    """Timings of a frame's two passes: a depth (shadow) pass, then a camera pass.

    Each of ``repetitions`` frames runs the shadow pass and then the camera pass, each
    inside its own GL timer query (:func:`raster.gpu_scene.time_repetition`, which finishes
    the GL before and after, and runs a pass again whose GPU reading cannot be right). A
    frame's GPU time is the sum of its two queries, its CPU time the sum of their wall
    clocks. The technique's timing is the median and spread of those frames
    (:func:`raster.gpu_scene.timed`'s keys); the passes' own GPU medians are added as
    ``shadow_pass_gpu_ms`` and ``camera_pass_gpu_ms``. The passes are not run again on
    their own for the timing (a technique may run one more untimed pass after it, to count
    fragments).

    A frame with a pass that read implausibly on every try keeps its wall clock and has no
    GPU time: the GPU figures are over the other frames (a pass's median over its plausible
    readings), None where there are none, and ``gpu_timing_reliable`` is False with a
    ``gpu_timing_note``; nothing raises for a reading.

    ``repetitions=0`` is an untimed frame: each pass runs once, with no query, and every
    figure is None (``repetitions`` 0).
    """
    if repetitions == 0:
        shadow_pass()
        camera_pass()
        return {**untimed_timing(), "shadow_pass_gpu_ms": None, "camera_pass_gpu_ms": None}
    shadows, cameras = [], []
    for _ in range(repetitions):
        shadows.append(time_repetition(ctx, shadow_pass))
        cameras.append(time_repetition(ctx, camera_pass))
    timing = summarize([s + c for s, c in zip(shadows, cameras)], renderer(ctx))
    timing["shadow_pass_gpu_ms"] = median_or_none(r.gpu_ms for r in shadows)
    timing["camera_pass_gpu_ms"] = median_or_none(r.gpu_ms for r in cameras)
    return timing
