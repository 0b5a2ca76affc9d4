"""The ``planar_reflection`` technique: flat mirrors by the stencil buffer or by a texture.

Both methods draw the scene as the mirror shows it: every point ``p`` reflected about the
mirror's plane ``n . p + d = 0``, ``M p = p - 2 (n . p + d) n``. ``M`` flips handedness, so
front and back faces swap (``front_face = cw`` while mirrored), and lighting must see the
mirrored lights: the passes shade each mirrored fragment at its *unmirrored* point ``M p``
with the real lights and the eye mirrored to ``M 0`` (the same thing, since ``M`` is its own
inverse), so the shadow lookups are the shadow technique's own, unchanged.

``method = stencil`` (Kilgard's recipe), per mirror, farthest first:

1. **mask**: the mirror's triangles into the stencil (reference value ``k``), no colour, no
   depth writes, depth test off;
2. **reflection**: the scene (less this mirror) with the view-projection ``VP M``, stencil
   test ``== k``, into the *reflected* attachments (primitive ID, visibility, texel footprint);
   what lies behind the mirror is removed by a **user clip plane** (``gl_ClipDistance``,
   the mirror's plane) unless ``clip = false``;
3. **mirror surface**: the mirror's triangles again, stencil ``== k``, depth test ``always``,
   over the reflection's depths: from here on the mirror is an ordinary opaque surface at its
   own depth. (A colour pipeline blends the mirror's tint over the reflection here, weighted
   by ``reflectance``; shadowproof scores which surface each pixel shows and its visibility,
   not colour, so this pass writes the mirror's depth, ID and visibility.)

then 4. **scene**: the unmirrored scene, depth test ``<``: what stands in front of a mirror
hides it (and its reflection).

``method = texture``: per mirror, the *camera* is mirrored instead (view ``V M``), the scene
(less this mirror) is rendered into an offscreen texture of the camera's size, clipped by an
**oblique near plane** (Lengyel 2005: the projection's near plane moved onto the mirror's
plane) unless ``clip = false``; the camera pass draws the scene; then the mirror's triangles
project that texture onto themselves (projective texture coordinates ``V M P`` of their own
points) wherever the camera pass shows them.

Why the stencil method clips with a user clip plane and the texture method with an
oblique near plane: the stencil method draws into the camera's own depth buffer, which an
oblique projection would skew (the far plane tilts, depth precision drops across the whole
reflection), while a clip distance costs one dot product per vertex and leaves depths exact.
The texture method has a depth buffer of its own, so the oblique near plane costs nothing
there, needs no shader support at all, and is how engines without clip distances do it.

Shadows in the reflection come from the shadow map (``shadows = shadow_map``: the same map
the scene uses, sampled by the mirrored passes) or not at all (``shadows = none``).
"""

from __future__ import annotations

from dataclasses import dataclass

import moderngl
import numpy as np

from . import gl_raw
from .gpu_scene import LIGHT_TYPE_CODES, gl_matrix, timed
from .programs import load_program
from .registry import Param, Technique, TechniqueError, TechniqueResult, register
from .shadow_map import ShadowMap, prepare_shadow_map

#: GL_CLIP_DISTANCE0: moderngl has no name for it (``ctx.enable_direct`` takes the enum).
GL_CLIP_DISTANCE0 = 0x3000

#: A mirror's vertices may lie this share of its extent off their best-fit plane: far above
#: float64 rounding of transformed vertices (1e-15), far below any bend that would show.
MIRROR_PLANARITY_SHARE = 1e-6


@dataclass(frozen=True, eq=False)
class MirrorPlane:
    """One mirror object of a scene and its plane, camera-relative.

    Attributes
    ----------
    name : str
    first, count : int
        Its triangles in the soup: ``first`` to ``first + count`` (an object's triangles are
        contiguous).
    plane : (4,) float64
        ``(n, d)`` with ``n . p + d = 0`` on the mirror, ``n`` towards the camera (``d > 0``).
    reflection : (4, 4) float64
        ``M``: reflection about the plane (its own inverse, determinant -1).
    planarity : float
        Largest distance of a vertex from the plane, scene units.
    distance : float
        Distance from the eye to the mirror's centroid (mirrors are drawn farthest first).
    """

    name: str
    first: int
    count: int
    plane: np.ndarray
    reflection: np.ndarray
    planarity: float
    distance: float

    @property
    def mirrored_eye(self) -> np.ndarray:
        """The eye (the origin) reflected about the plane, camera-relative."""
        return -2.0 * self.plane[3] * self.plane[:3]


def reflection_matrix(plane: np.ndarray) -> np.ndarray:
    """``M`` for the plane ``(n, d)`` (unit ``n``): ``M p = p - 2 (n . p + d) n``."""
    n, d = np.asarray(plane[:3], np.float64), float(plane[3])
    m = np.eye(4)
    m[:3, :3] -= 2.0 * np.outer(n, n)
    m[:3, 3] = -2.0 * d * n
    return m


def oblique_projection(projection: np.ndarray, clip_plane: np.ndarray) -> np.ndarray:
    """``projection`` with its near plane replaced by ``clip_plane`` (Lengyel, "Oblique View
    Frustum Depth Projection and Clipping", JGT 2005).

    Parameters
    ----------
    projection : (4, 4) float64
        An OpenGL perspective matrix.
    clip_plane : (4,) float64
        Eye-space plane; points ``e`` with ``clip_plane . e >= 0`` are kept. The eye must lie
        on its negative side (``clip_plane[3] < 0``).

    Returns
    -------
    (4, 4) float64
        Only the third row changes: x, y and w (hence the pixels sampled) stay exact.
    """
    p = np.array(projection, np.float64)
    c = np.asarray(clip_plane, np.float64)
    corner = np.array([(np.sign(c[0]) + p[0, 2]) / p[0, 0], (np.sign(c[1]) + p[1, 2]) / p[1, 1],
                       -1.0, (1.0 + p[2, 2]) / p[2, 3]])
    scaled = c * (2.0 / (c @ corner))
    p[2] = scaled - p[3]
    return p


def mirror_planes(scene, soup) -> list[MirrorPlane]:
    """Every mirror object of ``scene`` with its plane, farthest from the eye first.

    Raises
    ------
    TechniqueError
        When a mirror object is not planar within ``MIRROR_PLANARITY_SHARE`` of its extent.
    """
    origin = np.asarray(soup.origin, np.float64)
    mirrors = []
    for k, obj in enumerate(scene.objects):
        if not obj.material.mirror:
            continue
        index = np.flatnonzero(soup.object_index == k)
        if not len(index):
            continue
        points = np.asarray(obj.vertices, np.float64)[np.unique(obj.faces)] - origin
        centroid = points.mean(axis=0)
        normal = np.linalg.svd(points - centroid)[2][-1]
        off_plane = float(np.abs((points - centroid) @ normal).max())
        extent = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
        tolerance = MIRROR_PLANARITY_SHARE * extent
        if off_plane > tolerance:
            raise TechniqueError(
                f"technique planar_reflection: object {obj.name!r} is a mirror but not planar: "
                f"its vertices lie up to {off_plane:.3g} scene units off their best-fit plane "
                f"(tolerance {tolerance:.3g}); planar reflections need a flat mirror (for "
                "example mesh = { primitive = \"plane\" }), or set material.mirror = false")
        d = -float(normal @ centroid)
        if d < 0.0:  # the camera (the origin) on the positive side
            normal, d = -normal, -d
        plane = np.array([*normal, d])
        mirrors.append(MirrorPlane(name=obj.name, first=int(index[0]), count=len(index),
                                   plane=plane, reflection=reflection_matrix(plane),
                                   planarity=off_plane, distance=float(np.linalg.norm(centroid))))
    return sorted(mirrors, key=lambda m: -m.distance)


def _texture(ctx, size, dtype):
    texture = ctx.texture(size, 1, dtype=dtype)
    texture.filter = (moderngl.NEAREST, moderngl.NEAREST)  # integer IDs: never filtered
    return texture


def _read(texture, size, dtype) -> np.ndarray:
    w, h = size
    return np.frombuffer(texture.read(), dtype=dtype).reshape(h, w)[::-1].copy()


class _ReflectionTarget:
    """The camera-sized target: the visible surface (primitive ID, visibility, footprint),
    what the mirrors show (the same three, reflected), one DEPTH24_STENCIL8 for all.

    ``main_fbo`` and ``reflect_fbo`` write depth; ``mask_fbo`` (no colour) writes neither.
    """

    def __init__(self, ctx, width: int, height: int):
        self.size = size = (width, height)
        self.visible = [_texture(ctx, size, "u4"), _texture(ctx, size, "f4"),
                        _texture(ctx, size, "f4")]
        self.reflected = [_texture(ctx, size, "u4"), _texture(ctx, size, "f4"),
                          _texture(ctx, size, "f4")]
        self.depth_stencil = ctx.depth_texture(size)
        gl_raw.respecify_depth24_stencil8(self.depth_stencil)
        self.main_fbo = ctx.framebuffer(self.visible, self.depth_stencil)
        self.reflect_fbo = ctx.framebuffer(self.reflected, self.depth_stencil)
        self.mask_fbo = ctx.framebuffer(depth_attachment=self.depth_stencil)
        for fbo in (self.main_fbo, self.reflect_fbo, self.mask_fbo):
            gl_raw.attach_depth_stencil(fbo, self.depth_stencil)
        self.mask_fbo.depth_mask = False

    def read(self):
        """``(visible, reflected)``: each ``(primitive_id, visibility, footprint)``, row 0 on
        top, primitive ID -1 where nothing was drawn."""
        def triple(textures):
            prim = _read(textures[0], self.size, np.uint32).astype(np.int64) - 1
            return (prim.astype(np.int32), _read(textures[1], self.size, np.float32),
                    _read(textures[2], self.size, np.float32))
        return triple(self.visible), triple(self.reflected)

    def read_stencil(self) -> np.ndarray:
        return gl_raw.read_stencil(self.mask_fbo, self.size)

    def release(self):
        for obj in (self.main_fbo, self.reflect_fbo, self.mask_fbo, *self.visible,
                    *self.reflected, self.depth_stencil):
            obj.release()


class _MirrorTexture:
    """method=texture: one mirror's reflection, rendered from the mirrored camera."""

    def __init__(self, ctx, width: int, height: int):
        size = (width, height)
        self.textures = [_texture(ctx, size, "u4"), _texture(ctx, size, "f4"),
                         _texture(ctx, size, "f4")]
        self.depth = ctx.depth_renderbuffer(size)
        self.fbo = ctx.framebuffer(self.textures, self.depth)

    def release(self):
        for obj in (self.fbo, *self.textures, self.depth):
            obj.release()


@register
class PlanarReflection(Technique):
    name = "planar_reflection"
    effects = ("planar_reflections",)
    summary = ("Planar mirrors: the scene mirrored about each mirror's plane, masked by the "
               "stencil (user clip plane) or rendered from the mirrored camera into a texture "
               "projected onto the mirror (oblique near plane); shadows from the shadow map")
    params = (
        Param("method", str, "stencil", "stencil: mirrored scene masked by the stencil; "
              "texture: mirrored camera rendered to a texture projected onto the mirror",
              choices=("stencil", "texture")),
        Param("clip", bool, True, "clip away what lies behind the mirror (stencil: user clip "
              "plane; texture: oblique near plane); false shows what that prevents"),
        Param("shadows", str, "shadow_map", "shadows in the scene and its reflection",
              choices=("shadow_map", "none")),
        Param("shadow_resolution", int, 2048, "shadow-map texels per side (shadows = "
              "shadow_map; the shadow_map technique's other defaults)", minimum=16),
    )

    def render(self, ctx, gpu_scene, light_index: int, params: dict,
               repetitions: int) -> TechniqueResult:
        scene = gpu_scene.scene
        light = scene.lights[light_index]
        if light.type not in LIGHT_TYPE_CODES:
            raise TechniqueError(f"technique planar_reflection: light {light_index} is an "
                                 f"{light.type} light; reflections are drawn for directional, "
                                 "spot and point lights")
        soup = gpu_scene.soup
        mirrors = mirror_planes(scene, soup)
        if not mirrors:
            raise TechniqueError(f"technique planar_reflection: scene {scene.name!r} has no "
                                 "mirror (an object with material.mirror = true)")
        cam = scene.camera
        size = (cam.width, cam.height)
        method, clip = params["method"], params["clip"]
        view_proj = gpu_scene.view_proj
        # A program of its own: the mirrored passes change uniforms that shadow_map leaves at 0.
        prog = gpu_scene.target(("planar_reflection", "shadow_map_program"),
                                lambda: load_program(ctx, "shadow_map"))
        map_params = ShadowMap.resolve_params({"resolution": params["shadow_resolution"]})
        prepared = prepare_shadow_map(gpu_scene, light_index, map_params, prog,
                                      technique=self.name)
        target = gpu_scene.target(("planar_reflection", size),
                                  lambda: _ReflectionTarget(ctx, *size))
        vao = gpu_scene.vao(prog)
        triangles = len(soup.triangles)
        everything = [(0, triangles)]

        def draw(ranges):
            for first, count in ranges:
                if count:
                    prog["primitive_base"].value = first
                    vao.render(moderngl.TRIANGLES, vertices=3 * count, first=3 * first)
            prog["primitive_base"].value = 0

        def all_but(m):
            end = m.first + m.count
            return [(0, m.first), (end, triangles - end)]

        def mirrored_view_proj(m):
            if method == "texture" and clip:
                view = cam.view_matrix() @ m.reflection
                plane_eye = np.linalg.inv(view).T @ m.plane
                return oblique_projection(cam.projection_matrix(), plane_eye) @ view
            return view_proj @ m.reflection

        mirrored_vp = [mirrored_view_proj(m) for m in mirrors]

        def view(m=None, k=None):
            """Set the program for the camera (``m`` None) or for mirror ``m``'s reflection."""
            mirrored = m is not None
            prog["view_proj"].write(gl_matrix(mirrored_vp[k] if mirrored else view_proj))
            prog["eye"].value = tuple(m.mirrored_eye) if mirrored else (0.0, 0.0, 0.0)
            user_clip = mirrored and clip and method == "stencil"
            prog["clip_plane"].value = tuple(m.plane) if user_clip else (0.0, 0.0, 0.0, 0.0)
            (ctx.enable_direct if user_clip else ctx.disable_direct)(GL_CLIP_DISTANCE0)
            ctx.front_face = "cw" if mirrored else "ccw"  # M turns the winding inside out

        def shadow_pass():
            if params["shadows"] == "none":
                prepared.fbo.use()
                prepared.fbo.clear(depth=1.0)  # an empty map: everything facing the light is lit
            else:
                prepared.render()

        depth_prog = gpu_scene.program("depth_only")
        mask_vao = gpu_scene.vao(depth_prog)

        def stencil_mirrors():
            target.main_fbo.use()
            target.main_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            target.reflect_fbo.use()
            target.reflect_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            gl_raw.clear_stencil(0)
            prepared.use(location=0)
            ctx.disable(moderngl.CULL_FACE)
            depth_prog["light_view_proj"].write(gl_matrix(view_proj))
            for k, m in enumerate(mirrors):
                ref = k + 1
                target.mask_fbo.use()  # 1: mask
                ctx.disable(moderngl.DEPTH_TEST)
                gl_raw.enable_stencil("always", ref, front=("keep", "keep", "replace"))
                mask_vao.render(moderngl.TRIANGLES, vertices=3 * m.count, first=3 * m.first)
                target.reflect_fbo.use()  # 2: the mirrored scene
                ctx.enable(moderngl.DEPTH_TEST)
                gl_raw.enable_stencil("equal", ref, write_mask=0)
                view(m, k)
                draw(all_but(m))
                view()
                target.main_fbo.use()  # 3: the mirror over its reflection, at its own depth
                ctx.depth_func = "1"
                draw([(m.first, m.count)])
                ctx.depth_func = "<"
                gl_raw.disable_stencil()

        def stencil_scene():
            target.main_fbo.use()  # 4: the unmirrored scene
            ctx.enable(moderngl.DEPTH_TEST)
            prepared.use(location=0)
            view()
            draw(everything)

        textures = [gpu_scene.target(("planar_reflection", "texture", k, size),
                                     lambda: _MirrorTexture(ctx, *size))
                    for k in range(len(mirrors))] if method == "texture" else []
        project_prog = gpu_scene.program("planar_reflection") if method == "texture" else None

        def texture_mirrors():
            prepared.use(location=0)
            ctx.disable(moderngl.CULL_FACE)
            ctx.enable(moderngl.DEPTH_TEST)
            for k, (m, texture) in enumerate(zip(mirrors, textures)):
                texture.fbo.use()
                texture.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
                view(m, k)
                draw(all_but(m))
            view()
            target.reflect_fbo.use()
            target.reflect_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)

        def texture_scene():
            target.main_fbo.use()
            target.main_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            ctx.enable(moderngl.DEPTH_TEST)
            prepared.use(location=0)
            view()
            draw(everything)

        def texture_project():
            target.reflect_fbo.use()
            ctx.disable(moderngl.DEPTH_TEST)
            project_vao = gpu_scene.vao(project_prog)
            project_prog["view_proj"].write(gl_matrix(view_proj))
            target.visible[0].use(location=1)
            for unit, name in enumerate(("visible_primitive", "reflected_primitive",
                                         "reflected_visibility", "reflected_footprint"), 1):
                project_prog[name].value = unit
            for k, (m, texture) in enumerate(zip(mirrors, textures)):
                for unit, tex in enumerate(texture.textures, 2):
                    tex.use(location=unit)
                project_prog["texture_view_proj"].write(gl_matrix(mirrored_vp[k]))
                project_prog["primitive_base"].value = m.first
                project_vao.render(moderngl.TRIANGLES, vertices=3 * m.count, first=3 * m.first)
            ctx.enable(moderngl.DEPTH_TEST)

        if method == "stencil":
            def reflections():
                stencil_mirrors()

            def frame():
                shadow_pass()
                stencil_mirrors()
                stencil_scene()
        else:
            def reflections():
                texture_mirrors()
                texture_project()

            def frame():
                shadow_pass()
                texture_mirrors()
                texture_scene()
                texture_project()

        try:
            shadow_time = timed(ctx, shadow_pass, repetitions)
            frame()  # every target holds this frame's content before the passes are timed alone
            reflection_time = timed(ctx, reflections, repetitions)
            total = timed(ctx, frame, repetitions)
            (primitive, visibility, footprint), reflected = target.read()
        finally:
            view()
            ctx.disable_direct(GL_CLIP_DISTANCE0)
            ctx.front_face = "ccw"
        reflected_primitive, reflected_visibility, reflected_footprint = reflected
        is_mirror_triangle = np.zeros(triangles + 1, bool)
        for m in mirrors:
            is_mirror_triangle[m.first:m.first + m.count] = True
        shows_mirror = is_mirror_triangle[primitive]  # index -1: the padding entry (False)
        reflected_primitive = np.where(shows_mirror, reflected_primitive, -1).astype(np.int32)
        reflected_visibility = np.where(shows_mirror, reflected_visibility, np.nan)
        reflected_footprint = np.where(shows_mirror, reflected_footprint, np.nan)
        total.update(shadow_pass_gpu_ms=shadow_time["technique_gpu_ms"],
                     reflection_passes_gpu_ms=reflection_time["technique_gpu_ms"])
        origin = soup.origin
        diagnostics = {
            "method": method, "clip": clip,
            "clip_method": ("none" if not clip else
                            "user_clip_plane" if method == "stencil" else "oblique_near_plane"),
            "shadows": params["shadows"],
            "reflection_passes": len(mirrors),
            "mirror_pixels": int(np.count_nonzero(shows_mirror)),
            "mirrors": [{"name": m.name, "normal": [float(v) for v in m.plane[:3]],
                         "offset": float(m.plane[3] - m.plane[:3] @ origin),
                         "planarity": m.planarity} for m in mirrors],
            "map_size": list(prepared.size),
        }
        return TechniqueResult(visibility=visibility, primitive_id=primitive,
                               texel_footprint_px=footprint, timing=total,
                               diagnostics=diagnostics,
                               reflected_primitive_id=reflected_primitive,
                               reflected_visibility=reflected_visibility.astype(np.float32),
                               reflected_texel_footprint_px=reflected_footprint.astype(np.float32))
