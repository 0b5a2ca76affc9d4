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
the scene uses, sampled by the mirrored passes), from stencil shadow volumes
(``shadows = shadow_volume``) or not at all (``shadows = none``).

``shadows = shadow_volume`` counts the volumes in the mirrored view itself, so each reflected
point is shadowed exactly as the unmirrored scene's points are (:mod:`raster.shadow_volume`:
z-fail, silhouette volumes, extruded to infinity). The volumes are built from the real light,
camera-relative, and drawn mirrored like all geometry, with the same view-projection as the
mirrored surfaces (``P_inf V M``, the infinite-far projection, in both methods); ``M`` turns
their winding inside out too, which ``front_face = cw`` undoes, so the two-sided z-fail
operations are the shadow_volume technique's own. Per view: a depth pass (surfaces, visibility
0), the volumes into the stencil, a lighting pass where the count is 0 (depth test ``<=``);
all surfaces with the shadow_volume technique's surface program (invariant positions, so the
light caps fall exactly on their surfaces). The two methods differ in where they count:

- ``method = stencil``: in the camera's own depth-stencil buffer. The stencil's top bit is the
  mirror mask (``MIRROR_STENCIL_BIT``); the mirrored volumes count in the low seven bits
  (write mask ``VOLUME_COUNT_BITS``, wrapping modulo 128) where the mask is set (read mask);
  the mirrored lighting pass needs the mask set and a zero count (read mask all bits). The
  mirror-surface pass zeroes the mirror's stencil (each mirror's mask pass sets it again, so
  the farthest-first order and the overlaps behave as with distinct reference values). After
  the mirrors the stencil is cleared and the unmirrored scene runs the same three passes.
- ``method = texture``: in the mirrored camera's own target, which gets a depth-stencil
  attachment. Its clip is a **user clip plane** there, not the oblique near plane: an oblique
  projection replaces the projection's depth row, so its far plane is no longer at infinity
  and the volumes' points at infinity would be clipped away.

With ``clip``, the mirrored volumes are clipped at the mirror's plane like the mirrored
surfaces, so each light cap is clipped exactly as the surface it lies on (else the two
rasterise to slightly different depths and the cap shadows its own surface); what that removes
lies in front of every reflected point, where z-fail counts nothing.

Shadow volumes have no texels: with ``shadows = shadow_volume`` the texel footprints are None.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import moderngl
import numpy as np

from shadowproof.scenes.model import Effect

from . import gl_raw
from .gpu_scene import LIGHT_TYPE_CODES, add_pass_timings, gl_matrix, set_light_uniforms, timed
from .light_depth import MAX_MAP_RESOLUTION
from .programs import load_program
from .shadow_map import ShadowMap, prepare_shadow_map
from .stencil_volumes import (
    VolumeMesh,
    build_volumes,
    count_volumes,
    infinite_projection,
    light_unshadowed,
)
from .technique import Param, Technique, TechniqueError, TechniqueResult

#: shadows = shadow_volume: the shadow_volume technique's defaults (z-fail, silhouette edges,
#: extruded to infinity), the robust combination.
VOLUME_METHOD = "zfail"
VOLUME_SILHOUETTE = True

#: GL_CLIP_DISTANCE0: moderngl has no name for it (``ctx.enable_direct`` takes the enum).
GL_CLIP_DISTANCE0 = 0x3000

#: shadows = shadow_volume, method = stencil: the stencil bit that marks the mirror being
#: drawn; the seven bits below count its reflection's shadow volumes (modulo 128: a point
#: inside exactly 128 volumes would read as lit, far beyond any scene's nesting).
MIRROR_STENCIL_BIT = 0x80
VOLUME_COUNT_BITS = 0x7F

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
    corner = np.array(
        [
            (np.sign(c[0]) + p[0, 2]) / p[0, 0],
            (np.sign(c[1]) + p[1, 2]) / p[1, 1],
            -1.0,
            (1.0 + p[2, 2]) / p[2, 3],
        ]
    )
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
                'example mesh = { primitive = "plane" }), or set material.mirror = false'
            )
        d = -float(normal @ centroid)
        if d < 0.0:  # the camera (the origin) on the positive side
            normal, d = -normal, -d
        plane = np.array([*normal, d])
        mirrors.append(
            MirrorPlane(
                name=obj.name,
                first=int(index[0]),
                count=len(index),
                plane=plane,
                reflection=reflection_matrix(plane),
                planarity=off_plane,
                distance=float(np.linalg.norm(centroid)),
            )
        )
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
    ``shadows = shadow_volume`` draws with the shadow_volume surface program, which writes
    primitive ID and visibility only: ``main_depth_fbo`` and ``reflect_depth_fbo`` hold those
    two and write depth, ``main_light_fbo`` and ``reflect_light_fbo`` the same without depth.
    """

    def __init__(self, ctx, width: int, height: int):
        self.size = size = (width, height)
        self.visible = [
            _texture(ctx, size, "u4"),
            _texture(ctx, size, "f4"),
            _texture(ctx, size, "f4"),
        ]
        self.reflected = [
            _texture(ctx, size, "u4"),
            _texture(ctx, size, "f4"),
            _texture(ctx, size, "f4"),
        ]
        self.depth_stencil = ctx.depth_texture(size)
        gl_raw.respecify_depth24_stencil8(self.depth_stencil)
        self.main_fbo = ctx.framebuffer(self.visible, self.depth_stencil)
        self.reflect_fbo = ctx.framebuffer(self.reflected, self.depth_stencil)
        self.mask_fbo = ctx.framebuffer(depth_attachment=self.depth_stencil)
        self.main_depth_fbo = ctx.framebuffer(self.visible[:2], self.depth_stencil)
        self.main_light_fbo = ctx.framebuffer(self.visible[:2], self.depth_stencil)
        self.reflect_depth_fbo = ctx.framebuffer(self.reflected[:2], self.depth_stencil)
        self.reflect_light_fbo = ctx.framebuffer(self.reflected[:2], self.depth_stencil)
        self._fbos = (
            self.main_fbo,
            self.reflect_fbo,
            self.mask_fbo,
            self.main_depth_fbo,
            self.main_light_fbo,
            self.reflect_depth_fbo,
            self.reflect_light_fbo,
        )
        for fbo in self._fbos:
            gl_raw.attach_depth_stencil(fbo, self.depth_stencil)
        for fbo in (self.mask_fbo, self.main_light_fbo, self.reflect_light_fbo):
            fbo.depth_mask = False

    def clear(self):
        """Clear both sets of attachments, the shared depth and the stencil; leaves
        ``reflect_fbo`` bound."""
        for fbo in (self.main_fbo, self.reflect_fbo):
            fbo.use()
            fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        gl_raw.clear_stencil(0)

    def read(self):
        """``(visible, reflected)``: each ``(primitive_id, visibility, footprint)``, row 0 on
        top, primitive ID -1 where nothing was drawn."""

        def triple(textures):
            prim = _read(textures[0], self.size, np.uint32).astype(np.int64) - 1
            return (
                prim.astype(np.int32),
                _read(textures[1], self.size, np.float32),
                _read(textures[2], self.size, np.float32),
            )

        return triple(self.visible), triple(self.reflected)

    def read_stencil(self) -> np.ndarray:
        return gl_raw.read_stencil(self.mask_fbo, self.size)

    def release(self):
        for obj in (*self._fbos, *self.visible, *self.reflected, self.depth_stencil):
            obj.release()


class _MirrorTexture:
    """method=texture: one mirror's reflection, rendered from the mirrored camera.

    With ``stencil`` (shadows = shadow_volume) its depth is a DEPTH24_STENCIL8 texture, with
    the shadow-volume passes' framebuffers over it: ``depth_fbo`` (primitive ID and
    visibility, writes depth), ``volume_fbo`` (no colour, no depth writes), ``light_fbo``
    (primitive ID and visibility, no depth writes).
    """

    def __init__(self, ctx, width: int, height: int, stencil: bool = False):
        size = (width, height)
        self.textures = [
            _texture(ctx, size, "u4"),
            _texture(ctx, size, "f4"),
            _texture(ctx, size, "f4"),
        ]
        self.extra = []
        if stencil:
            self.depth = ctx.depth_texture(size)
            gl_raw.respecify_depth24_stencil8(self.depth)
            self.fbo = ctx.framebuffer(self.textures, self.depth)
            self.depth_fbo = ctx.framebuffer(self.textures[:2], self.depth)
            self.volume_fbo = ctx.framebuffer(depth_attachment=self.depth)
            self.light_fbo = ctx.framebuffer(self.textures[:2], self.depth)
            self.extra = [self.depth_fbo, self.volume_fbo, self.light_fbo]
            for fbo in (self.fbo, *self.extra):
                gl_raw.attach_depth_stencil(fbo, self.depth)
            self.volume_fbo.depth_mask = False
            self.light_fbo.depth_mask = False
        else:
            self.depth = ctx.depth_renderbuffer(size)
            self.fbo = ctx.framebuffer(self.textures, self.depth)

    def release(self):
        for obj in (self.fbo, *self.extra, *self.textures, self.depth):
            obj.release()


class _PassFramebuffers(NamedTuple):
    """Where one view's shadow-volume passes draw: depth pass, volume count, lighting."""

    depth_fbo: object
    volume_fbo: object
    light_fbo: object


class _Views:
    """The camera's view and each mirror's reflected view of one render, and drawing the
    scene's triangles by ranges in either.

    ``mirrored_vp[k]`` is mirror ``k``'s view-projection: ``VP M``, or with the texture
    method's oblique near plane ``P_oblique V M``.
    """

    def __init__(
        self, ctx, cam, mirrors, view_proj, clip: bool, user_clip_method: bool, triangles: int
    ):
        self.ctx, self.mirrors, self.view_proj = ctx, mirrors, view_proj
        self.clip, self.user_clip_method = clip, user_clip_method
        self.triangles = triangles
        self.everything = [(0, triangles)]
        self.mirrored_vp = [self._mirrored_view_proj(cam, m) for m in mirrors]

    def _mirrored_view_proj(self, cam, m):
        if not self.user_clip_method and self.clip:
            view = cam.view_matrix() @ m.reflection
            plane_eye = np.linalg.inv(view).T @ m.plane
            return oblique_projection(cam.projection_matrix(), plane_eye) @ view
        return self.view_proj @ m.reflection

    def all_but(self, m):
        end = m.first + m.count
        return [(0, m.first), (end, self.triangles - end)]

    def set(self, program, m=None, k=None) -> None:
        """``program`` and the GL state for the camera (``m`` None) or mirror ``m``'s
        reflection (index ``k``): view-projection, eye, user clip plane, front face."""
        mirrored = m is not None
        program["view_proj"].write(gl_matrix(self.mirrored_vp[k] if mirrored else self.view_proj))
        if "eye" in program:
            program["eye"].value = tuple(m.mirrored_eye) if mirrored else (0.0, 0.0, 0.0)
        user_clip = mirrored and self.clip and self.user_clip_method
        program["clip_plane"].value = tuple(m.plane) if user_clip else (0.0, 0.0, 0.0, 0.0)
        (self.ctx.enable_direct if user_clip else self.ctx.disable_direct)(GL_CLIP_DISTANCE0)
        self.ctx.front_face = "cw" if mirrored else "ccw"  # M turns the winding inside out

    @staticmethod
    def draw(program, vertex_array, ranges) -> None:
        for first, count in ranges:
            if count:
                program["primitive_base"].value = first
                vertex_array.render(moderngl.TRIANGLES, vertices=3 * count, first=3 * first)
        program["primitive_base"].value = 0

    def surfaces(self, program, vertex_array, ranges, m=None, k=None) -> None:
        """``ranges`` drawn in one view; the camera's view is set again afterwards."""
        self.set(program, m, k)
        try:
            self.draw(program, vertex_array, ranges)
        finally:
            self.set(program)


class _MapShading:
    """shadows = shadow_map or none: every view shaded by the ``shadow_map`` program with
    the light's depth map (an empty map for none)."""

    def __init__(self, technique, ctx, gpu_scene, light_index, params, views, target):
        self.ctx, self.views, self.target, self.shadows = ctx, views, target, params["shadows"]
        # A program of its own: the mirrored passes change uniforms that shadow_map leaves at 0.
        self.program = gpu_scene.target(
            ("planar_reflection", "shadow_map_program"), lambda: load_program(ctx, "shadow_map")
        )
        map_params = ShadowMap.resolve_params({"resolution": params["shadow_resolution"]})
        self.prepared = prepare_shadow_map(
            gpu_scene, light_index, map_params, self.program, technique=technique
        )
        self.vao = gpu_scene.vao(self.program)
        self.views.set(self.program)

    def release(self) -> None:
        pass

    def shadow_pass(self) -> None:
        if self.shadows == "none":
            self.prepared.fbo.use()
            self.prepared.fbo.clear(depth=1.0)  # an empty map: everything facing the light is lit
        else:
            self.prepared.render()

    frame_shadow_pass = shadow_pass

    def begin(self) -> None:
        """State every view of a frame shares: the map on unit 0, no culling."""
        self.prepared.use(location=0)
        self.ctx.disable(moderngl.CULL_FACE)

    def mask_ref(self, k: int) -> int:
        return k + 1  # one reference value per mirror

    def reflection_in_mask(self, m, k) -> None:
        """Mirror ``m``'s reflection where the stencil holds its mask."""
        self.target.reflect_fbo.use()
        self.ctx.enable(moderngl.DEPTH_TEST)
        gl_raw.enable_stencil("equal", self.mask_ref(k), write_mask=0)
        try:
            self.views.surfaces(self.program, self.vao, self.views.all_but(m), m, k)
        finally:
            gl_raw.disable_stencil()

    def mirror_surface(self, m, k) -> None:
        """The mirror over its reflection, at its own depth, inside its mask."""
        self.target.main_fbo.use()
        gl_raw.enable_stencil("equal", self.mask_ref(k), write_mask=0)
        self.ctx.depth_func = "1"
        try:
            self.views.draw(self.program, self.vao, [(m.first, m.count)])
        finally:
            self.ctx.depth_func = "<"
            gl_raw.disable_stencil()

    def camera_view(self) -> None:
        """The unmirrored scene into the visible surface's attachments."""
        self.target.main_fbo.use()
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.prepared.use(location=0)
        self.views.surfaces(self.program, self.vao, self.views.everything)

    def mirror_texture(self, m, k, texture) -> None:
        """Mirror ``m``'s reflection into its cleared texture (method = texture)."""
        texture.fbo.use()
        texture.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.views.surfaces(self.program, self.vao, self.views.all_but(m), m, k)

    def diagnostics(self) -> dict:
        return {"map_size": list(self.prepared.size)}


class _VolumeShading:
    """shadows = shadow_volume: each view counts its own z-fail volumes into a stencil and
    is lit where the count is zero (:mod:`raster.stencil_volumes`), all surfaces with the
    shadow_volume technique's surface program and the infinite-far projection."""

    def __init__(self, ctx, gpu_scene, light, views, target):
        self.ctx, self.views, self.target = ctx, views, target
        self.program = gpu_scene.target(
            ("planar_reflection", "shadow_volume_surface_program"),
            lambda: load_program(ctx, "shadow_volume_surface"),
        )
        set_light_uniforms(self.program, gpu_scene, light)
        self.vao = gpu_scene.vao(self.program)
        # Its own instance: the mirrored passes set a clip plane the technique leaves at 0.
        self.volume_prog = gpu_scene.target(
            ("planar_reflection", "shadow_volume_program"),
            lambda: load_program(ctx, "shadow_volume"),
        )
        # One set per view: the CPU clip of infinite triangles is the view's own.
        view_projs = [views.view_proj, *views.mirrored_vp]
        self.meshes = []
        try:
            for vp in view_projs:
                volumes = build_volumes(
                    gpu_scene.soup,
                    gpu_scene.scene,
                    light,
                    VOLUME_METHOD,
                    VOLUME_SILHOUETTE,
                    None,
                    vp,
                )
                self.meshes.append(VolumeMesh(ctx, self.volume_prog, volumes))
        except BaseException:
            self.release()
            raise
        self.main = _PassFramebuffers(target.main_depth_fbo, target.mask_fbo, target.main_light_fbo)
        self.reflected = _PassFramebuffers(
            target.reflect_depth_fbo, target.mask_fbo, target.reflect_light_fbo
        )
        self.program["lighting"].value = False
        self.views.set(self.program)

    def release(self) -> None:
        for mesh in self.meshes:
            mesh.release()

    def count(self, m=None, k=None, masked: bool = False) -> None:
        """The volumes of the camera's view (``m`` None) or of mirror ``m`` into the bound
        framebuffer's stencil; ``masked``: only where the mirror bit is set, in the count
        bits.

        Mirrored volumes are clipped at the mirror's plane like the mirrored surfaces
        (with ``clip``): a light cap must be clipped as the surface it lies on, or the two
        rasterise to depths a bit apart and the cap shadows its own surface. What this
        removes lies in front of the mirror, hence of every reflected point, where z-fail
        counts nothing.
        """
        self.views.set(self.volume_prog, m, k)
        mesh = self.meshes[0 if m is None else k + 1]
        try:
            if masked:
                count_volumes(
                    self.ctx,
                    mesh.draw,
                    VOLUME_METHOD,
                    mask_bit=MIRROR_STENCIL_BIT,
                    count_bits=VOLUME_COUNT_BITS,
                )
            else:
                count_volumes(self.ctx, mesh.draw, VOLUME_METHOD)
        finally:
            self.views.set(self.volume_prog)

    def lit(self, fbo, ranges, m=None, k=None, stencil_ref: int = 0) -> None:
        """The lighting pass of one view into ``fbo`` where the stencil equals ``stencil_ref``."""
        fbo.use()
        self.views.set(self.program, m, k)
        try:
            light_unshadowed(
                self.ctx,
                self.program,
                lambda: self.views.draw(self.program, self.vao, ranges),
                stencil_ref=stencil_ref,
            )
        finally:
            self.views.set(self.program)

    def depth(self, fbo, ranges, m=None, k=None, in_mask: bool = False) -> None:
        """The depth pass of one view (visibility 0); ``in_mask``: inside the mirror mask."""
        fbo.use()
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.ctx.disable(moderngl.CULL_FACE)
        self.program["lighting"].value = False
        if in_mask:
            gl_raw.enable_stencil(
                "equal", MIRROR_STENCIL_BIT, write_mask=0, read_mask=MIRROR_STENCIL_BIT
            )
        try:
            self.views.surfaces(self.program, self.vao, ranges, m, k)
        finally:
            if in_mask:
                gl_raw.disable_stencil()

    def unmasked_view(self, fbos: _PassFramebuffers, ranges, m=None, k=None) -> None:
        """Depth, a cleared stencil's volume count and lighting of one whole view."""
        self.depth(fbos.depth_fbo, ranges, m, k)
        fbos.volume_fbo.use()
        gl_raw.clear_stencil(0)
        self.count(m, k)
        self.lit(fbos.light_fbo, ranges, m, k)

    def shadow_pass(self) -> None:
        """The camera's volumes alone (what a shadow pass costs with shadow volumes)."""
        self.target.mask_fbo.use()
        gl_raw.clear_stencil(0)
        self.count()

    def frame_shadow_pass(self) -> None:
        """Nothing: each view counts its own volumes."""

    def begin(self) -> None:
        self.ctx.disable(moderngl.CULL_FACE)

    def mask_ref(self, k: int) -> int:
        return MIRROR_STENCIL_BIT  # the count bits are zeroed with the mask

    def reflection_in_mask(self, m, k) -> None:
        """Depth, masked volume count and lighting of mirror ``m``'s reflection."""
        ranges = self.views.all_but(m)
        self.depth(self.reflected.depth_fbo, ranges, m, k, in_mask=True)
        self.reflected.volume_fbo.use()
        self.count(m, k, masked=True)
        self.lit(self.reflected.light_fbo, ranges, m, k, stencil_ref=MIRROR_STENCIL_BIT)

    def mirror_surface(self, m, k) -> None:
        """The mirror at its own depth inside its mask; the mask is cleared with it."""
        self.main.depth_fbo.use()
        self.ctx.depth_func = "1"
        gl_raw.enable_stencil(
            "equal",
            MIRROR_STENCIL_BIT,
            front=("keep", "zero", "zero"),
            read_mask=MIRROR_STENCIL_BIT,
        )
        try:
            self.views.draw(self.program, self.vao, [(m.first, m.count)])
        finally:
            gl_raw.disable_stencil()
            self.ctx.depth_func = "<"

    def camera_view(self) -> None:
        self.unmasked_view(self.main, self.views.everything)

    def mirror_texture(self, m, k, texture) -> None:
        texture.fbo.use()
        texture.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.unmasked_view(
            _PassFramebuffers(texture.depth_fbo, texture.volume_fbo, texture.light_fbo),
            self.views.all_but(m),
            m,
            k,
        )

    def diagnostics(self) -> dict:
        return {
            "map_size": None,
            "volume_method": VOLUME_METHOD,
            "volume_silhouette": VOLUME_SILHOUETTE,
            "projection": "infinite_far",
            "volume_triangles": [len(mesh.volumes.vertices) for mesh in self.meshes],
        }


def _mask_pass(ctx, gpu_scene, target, views, m, ref: int) -> None:
    """Mirror ``m``'s triangles into the stencil as ``ref``: no colour, no depth writes,
    depth test off."""
    depth_prog = gpu_scene.program("depth_only")
    depth_prog["light_view_proj"].write(gl_matrix(views.view_proj))
    target.mask_fbo.use()
    ctx.disable(moderngl.DEPTH_TEST)
    gl_raw.enable_stencil("always", ref, front=("keep", "keep", "replace"))
    try:
        gpu_scene.vao(depth_prog).render(
            moderngl.TRIANGLES, vertices=3 * m.count, first=3 * m.first
        )
    finally:
        gl_raw.disable_stencil()


class _StencilMethod:
    """method = stencil, per mirror farthest first: mask, reflection inside the mask, the
    mirror's surface over it; then the unmirrored scene."""

    def __init__(self, ctx, gpu_scene, views, target, shading):
        self.ctx, self.gpu_scene, self.views = ctx, gpu_scene, views
        self.target, self.shading = target, shading

    def reflections(self) -> None:
        self.target.clear()
        self.shading.begin()
        for k, m in enumerate(self.views.mirrors):
            _mask_pass(
                self.ctx, self.gpu_scene, self.target, self.views, m, self.shading.mask_ref(k)
            )
            self.shading.reflection_in_mask(m, k)
            self.shading.mirror_surface(m, k)

    def frame(self) -> None:
        self.shading.frame_shadow_pass()
        self.reflections()
        self.shading.camera_view()

    def release(self) -> None:
        pass


class _TextureMethod:
    """method = texture: each mirror's reflection from the mirrored camera into a texture,
    the unmirrored scene, then the textures projected onto the mirrors' pixels."""

    def __init__(self, ctx, gpu_scene, views, target, shading, stencil: bool):
        self.ctx, self.views, self.target, self.shading = ctx, views, target, shading
        size = target.size
        self.textures = [
            gpu_scene.target(
                ("planar_reflection", "texture", k, size, stencil),
                lambda: _MirrorTexture(ctx, *size, stencil=stencil),
            )
            for k in range(len(views.mirrors))
        ]
        self.project_prog = gpu_scene.program("planar_reflection")
        self.project_vao = gpu_scene.vao(self.project_prog)

    def mirror_textures(self) -> None:
        self.shading.begin()
        self.ctx.enable(moderngl.DEPTH_TEST)
        for k, (m, texture) in enumerate(zip(self.views.mirrors, self.textures)):
            self.shading.mirror_texture(m, k, texture)
        self.target.reflect_fbo.use()
        self.target.reflect_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)

    def scene(self) -> None:
        self.target.main_fbo.use()
        self.target.main_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.shading.camera_view()

    def project(self) -> None:
        """Each mirror's texture onto its own pixels (projective texture coordinates)."""
        ctx, prog, target = self.ctx, self.project_prog, self.target
        target.reflect_fbo.use()
        ctx.disable(moderngl.DEPTH_TEST)
        prog["view_proj"].write(gl_matrix(self.views.view_proj))
        target.visible[0].use(location=1)
        for unit, name in enumerate(
            (
                "visible_primitive",
                "reflected_primitive",
                "reflected_visibility",
                "reflected_footprint",
            ),
            1,
        ):
            prog[name].value = unit
        for k, (m, texture) in enumerate(zip(self.views.mirrors, self.textures)):
            for unit, tex in enumerate(texture.textures, 2):
                tex.use(location=unit)
            prog["texture_view_proj"].write(gl_matrix(self.views.mirrored_vp[k]))
            prog["primitive_base"].value = m.first
            self.project_vao.render(moderngl.TRIANGLES, vertices=3 * m.count, first=3 * m.first)
        ctx.enable(moderngl.DEPTH_TEST)

    def reflections(self) -> None:
        self.mirror_textures()
        self.project()

    def frame(self) -> None:
        self.shading.frame_shadow_pass()
        self.mirror_textures()
        self.scene()
        self.project()


class PlanarReflection(Technique):
    name = "planar_reflection"
    effects = (Effect.PLANAR_REFLECTIONS,)
    summary = (
        "Planar mirrors: the scene mirrored about each mirror's plane, masked by the "
        "stencil (user clip plane) or rendered from the mirrored camera into a texture "
        "projected onto the mirror (oblique near plane); shadows from the shadow map or "
        "from stencil shadow volumes counted in the mirrored view"
    )
    params = (
        Param(
            "method",
            str,
            "stencil",
            "stencil: mirrored scene masked by the stencil; "
            "texture: mirrored camera rendered to a texture projected onto the mirror",
            choices=("stencil", "texture"),
        ),
        Param(
            "clip",
            bool,
            True,
            "clip away what lies behind the mirror (stencil: user clip "
            "plane; texture: oblique near plane); false shows what that prevents",
        ),
        Param(
            "shadows",
            str,
            "shadow_map",
            "shadows in the scene and its reflection: "
            "shadow_map (the shadow map, sampled by the mirrored passes), shadow_volume "
            "(z-fail stencil shadow volumes, counted in the mirrored view too; method = "
            "texture then clips with a user clip plane), none",
            choices=("shadow_map", "shadow_volume", "none"),
        ),
        Param(
            "shadow_resolution",
            int,
            2048,
            "shadow-map texels per side (shadows = "
            "shadow_map; the shadow_map technique's other defaults)",
            minimum=16,
            maximum=MAX_MAP_RESOLUTION,
        ),
    )

    def render(
        self, ctx, gpu_scene, light_index: int, params: dict, repetitions: int
    ) -> TechniqueResult:
        scene = gpu_scene.scene
        light = scene.lights[light_index]
        if light.type not in LIGHT_TYPE_CODES:
            raise TechniqueError(
                f"technique planar_reflection: light {light_index} is an "
                f"{light.type} light; reflections are drawn for directional, "
                "spot and point lights"
            )
        soup = gpu_scene.soup
        mirrors = mirror_planes(scene, soup)
        if not mirrors:
            raise TechniqueError(
                f"technique planar_reflection: scene {scene.name!r} has no "
                "mirror (an object with material.mirror = true)"
            )
        cam = scene.camera
        size = (cam.width, cam.height)
        method, clip = params["method"], params["clip"]
        volumes_mode = params["shadows"] == "shadow_volume"
        # Shadow volumes extrude to infinity: every pass of the frame uses the infinite-far
        # projection then, so the depths the volumes are tested against match.
        view_proj = (
            infinite_projection(cam) @ cam.view_matrix() if volumes_mode else gpu_scene.view_proj
        )
        # The texture method clips with the oblique near plane, except with shadow volumes
        # (an oblique projection's far plane is not at infinity): a user clip plane there.
        user_clip_method = method == "stencil" or volumes_mode
        triangles = len(soup.triangles)
        views = _Views(ctx, cam, mirrors, view_proj, clip, user_clip_method, triangles)
        target = gpu_scene.target(
            ("planar_reflection", size), lambda: _ReflectionTarget(ctx, *size)
        )
        shading = (
            _VolumeShading(ctx, gpu_scene, light, views, target)
            if volumes_mode
            else _MapShading(self.name, ctx, gpu_scene, light_index, params, views, target)
        )
        try:
            passes = (
                _StencilMethod(ctx, gpu_scene, views, target, shading)
                if method == "stencil"
                else _TextureMethod(ctx, gpu_scene, views, target, shading, volumes_mode)
            )
            shadow_time = timed(ctx, shading.shadow_pass, repetitions)
            passes.frame()  # every target holds this frame's content before the passes are timed alone
            reflection_time = timed(ctx, passes.reflections, repetitions)
            total = timed(ctx, passes.frame, repetitions)
            (primitive, visibility, footprint), reflected = target.read()
        finally:
            ctx.disable_direct(GL_CLIP_DISTANCE0)
            ctx.front_face = "ccw"
            shading.release()
        reflected_primitive, reflected_visibility, reflected_footprint = reflected
        is_mirror_triangle = np.zeros(triangles + 1, bool)
        for m in mirrors:
            is_mirror_triangle[m.first : m.first + m.count] = True
        shows_mirror = is_mirror_triangle[primitive]  # index -1: the padding entry (False)
        reflected_primitive = np.where(shows_mirror, reflected_primitive, -1).astype(np.int32)
        reflected_visibility = np.where(shows_mirror, reflected_visibility, np.nan)
        reflected_footprint = np.where(shows_mirror, reflected_footprint, np.nan)
        if volumes_mode:  # shadow volumes have no texels
            footprint = reflected_footprint = None
        add_pass_timings(total, shadow_pass=shadow_time, reflection_passes=reflection_time)
        origin = soup.origin
        diagnostics = {
            "method": method,
            "clip": clip,
            "clip_method": (
                "none"
                if not clip
                else "user_clip_plane"
                if user_clip_method
                else "oblique_near_plane"
            ),
            "shadows": params["shadows"],
            "reflection_passes": len(mirrors),
            "mirror_pixels": int(np.count_nonzero(shows_mirror)),
            "mirrors": [
                {
                    "name": m.name,
                    "normal": [float(v) for v in m.plane[:3]],
                    "offset": float(m.plane[3] - m.plane[:3] @ origin),
                    "planarity": m.planarity,
                }
                for m in mirrors
            ],
            **shading.diagnostics(),
        }
        return TechniqueResult(
            visibility=visibility,
            primitive_id=primitive,
            texel_footprint_px=footprint,
            timing=total,
            diagnostics=diagnostics,
            reflected_primitive_id=reflected_primitive,
            reflected_visibility=reflected_visibility.astype(np.float32),
            reflected_texel_footprint_px=(
                None if reflected_footprint is None else reflected_footprint.astype(np.float32)
            ),
        )
