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

import moderngl
import numpy as np

from . import gl_raw
from .gpu_scene import LIGHT_TYPE_CODES, gl_matrix, set_light_uniforms, timed
from .programs import load_program
from .technique import Param, Technique, TechniqueError, TechniqueResult
from .shadow_map import ShadowMap, prepare_shadow_map
from .stencil_volumes import STENCIL_OPERATIONS, build_volumes, infinite_projection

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
    ``shadows = shadow_volume`` draws with the shadow_volume surface program, which writes
    primitive ID and visibility only: ``main_depth_fbo`` and ``reflect_depth_fbo`` hold those
    two and write depth, ``main_light_fbo`` and ``reflect_light_fbo`` the same without depth.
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
        self.main_depth_fbo = ctx.framebuffer(self.visible[:2], self.depth_stencil)
        self.main_light_fbo = ctx.framebuffer(self.visible[:2], self.depth_stencil)
        self.reflect_depth_fbo = ctx.framebuffer(self.reflected[:2], self.depth_stencil)
        self.reflect_light_fbo = ctx.framebuffer(self.reflected[:2], self.depth_stencil)
        self._fbos = (self.main_fbo, self.reflect_fbo, self.mask_fbo, self.main_depth_fbo,
                      self.main_light_fbo, self.reflect_depth_fbo, self.reflect_light_fbo)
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
            return (prim.astype(np.int32), _read(textures[1], self.size, np.float32),
                    _read(textures[2], self.size, np.float32))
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
        self.textures = [_texture(ctx, size, "u4"), _texture(ctx, size, "f4"),
                         _texture(ctx, size, "f4")]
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


class PlanarReflection(Technique):
    name = "planar_reflection"
    effects = ("planar_reflections",)
    summary = ("Planar mirrors: the scene mirrored about each mirror's plane, masked by the "
               "stencil (user clip plane) or rendered from the mirrored camera into a texture "
               "projected onto the mirror (oblique near plane); shadows from the shadow map or "
               "from stencil shadow volumes counted in the mirrored view")
    params = (
        Param("method", str, "stencil", "stencil: mirrored scene masked by the stencil; "
              "texture: mirrored camera rendered to a texture projected onto the mirror",
              choices=("stencil", "texture")),
        Param("clip", bool, True, "clip away what lies behind the mirror (stencil: user clip "
              "plane; texture: oblique near plane); false shows what that prevents"),
        Param("shadows", str, "shadow_map", "shadows in the scene and its reflection: "
              "shadow_map (the shadow map, sampled by the mirrored passes), shadow_volume "
              "(z-fail stencil shadow volumes, counted in the mirrored view too; method = "
              "texture then clips with a user clip plane), none",
              choices=("shadow_map", "shadow_volume", "none")),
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
        volumes_mode = params["shadows"] == "shadow_volume"
        # Shadow volumes extrude to infinity: every pass of the frame uses the infinite-far
        # projection then, so the depths the volumes are tested against match.
        projection = infinite_projection(cam) if volumes_mode else cam.projection_matrix()
        view_proj = projection @ cam.view_matrix() if volumes_mode else gpu_scene.view_proj
        # A program of its own: the mirrored passes change uniforms that shadow_map leaves at 0.
        prog = gpu_scene.target(("planar_reflection", "shadow_map_program"),
                                lambda: load_program(ctx, "shadow_map"))
        prepared = None
        if not volumes_mode:
            map_params = ShadowMap.resolve_params({"resolution": params["shadow_resolution"]})
            prepared = prepare_shadow_map(gpu_scene, light_index, map_params, prog,
                                          technique=self.name)
        target = gpu_scene.target(("planar_reflection", size),
                                  lambda: _ReflectionTarget(ctx, *size))
        vao = gpu_scene.vao(prog)
        triangles = len(soup.triangles)
        everything = [(0, triangles)]

        def draw(ranges, program=prog, vertex_array=vao):
            for first, count in ranges:
                if count:
                    program["primitive_base"].value = first
                    vertex_array.render(moderngl.TRIANGLES, vertices=3 * count, first=3 * first)
            program["primitive_base"].value = 0

        def all_but(m):
            end = m.first + m.count
            return [(0, m.first), (end, triangles - end)]

        # The texture method clips with the oblique near plane, except with shadow volumes
        # (an oblique projection's far plane is not at infinity): a user clip plane there.
        user_clip_method = method == "stencil" or volumes_mode

        def mirrored_view_proj(m):
            if not user_clip_method and clip:
                view = cam.view_matrix() @ m.reflection
                plane_eye = np.linalg.inv(view).T @ m.plane
                return oblique_projection(cam.projection_matrix(), plane_eye) @ view
            return view_proj @ m.reflection

        mirrored_vp = [mirrored_view_proj(m) for m in mirrors]

        def view(m=None, k=None, program=prog):
            """Set ``program`` for the camera (``m`` None) or for mirror ``m``'s reflection."""
            mirrored = m is not None
            program["view_proj"].write(gl_matrix(mirrored_vp[k] if mirrored else view_proj))
            program["eye"].value = tuple(m.mirrored_eye) if mirrored else (0.0, 0.0, 0.0)
            user_clip = mirrored and clip and user_clip_method
            program["clip_plane"].value = tuple(m.plane) if user_clip else (0.0, 0.0, 0.0, 0.0)
            (ctx.enable_direct if user_clip else ctx.disable_direct)(GL_CLIP_DISTANCE0)
            ctx.front_face = "cw" if mirrored else "ccw"  # M turns the winding inside out

        def map_shadow_pass():
            if params["shadows"] == "none":
                prepared.fbo.use()
                prepared.fbo.clear(depth=1.0)  # an empty map: everything facing the light is lit
            else:
                prepared.render()

        depth_prog = gpu_scene.program("depth_only")
        mask_vao = gpu_scene.vao(depth_prog)

        def stencil_mirrors():
            target.clear()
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

        textures = [gpu_scene.target(("planar_reflection", "texture", k, size, volumes_mode),
                                     lambda: _MirrorTexture(ctx, *size, stencil=volumes_mode))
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

        # --- shadows = shadow_volume -------------------------------------------------------
        volume_sets, volume_vaos = [], []
        if volumes_mode:
            sv_prog = gpu_scene.target(("planar_reflection", "shadow_volume_surface_program"),
                                       lambda: load_program(ctx, "shadow_volume_surface"))
            set_light_uniforms(sv_prog, gpu_scene, light)
            sv_vao = gpu_scene.vao(sv_prog)
            # Its own instance: the mirrored passes set a clip plane the technique leaves at 0.
            volume_prog = gpu_scene.target(("planar_reflection", "shadow_volume_program"),
                                           lambda: load_program(ctx, "shadow_volume"))
            ops = STENCIL_OPERATIONS[VOLUME_METHOD]
            # One set per view: the CPU clip of infinite triangles is the view's own.
            views = [view_proj, *mirrored_vp]
            volume_sets = [build_volumes(soup, scene, light, VOLUME_METHOD, VOLUME_SILHOUETTE,
                                         None, vp) for vp in views]
            for volumes in volume_sets:
                if len(volumes.vertices):
                    buffer = ctx.buffer(np.ascontiguousarray(volumes.vertices).tobytes())
                    volume_vaos.append((buffer, ctx.vertex_array(
                        volume_prog, [(buffer, "4f", "in_position")])))
                else:
                    volume_vaos.append((None, None))

        def count_volumes(m, k, masked):
            """The volumes of the camera's view (``m`` None) or of mirror ``m`` (index ``k``)
            into the bound framebuffer's stencil, z-fail; ``masked``: only where the mirror
            bit is set, in the count bits.

            Mirrored volumes are clipped at the mirror's plane like the mirrored surfaces
            (with ``clip``): a light cap must be clipped as the surface it lies on, or the
            two rasterise to depths a bit apart and the cap shadows its own surface. What
            this removes lies in front of the mirror, hence of every reflected point, where
            z-fail counts nothing.
            """
            mirrored = m is not None
            volume_prog["view_proj"].write(gl_matrix(views[k + 1 if mirrored else 0]))
            user_clip = mirrored and clip
            volume_prog["clip_plane"].value = (tuple(m.plane) if user_clip
                                               else (0.0, 0.0, 0.0, 0.0))
            (ctx.enable_direct if user_clip else ctx.disable_direct)(GL_CLIP_DISTANCE0)
            ctx.front_face = "cw" if mirrored else "ccw"
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.disable(moderngl.CULL_FACE)  # both faces count, with opposite signs
            if masked:
                gl_raw.enable_stencil("equal", MIRROR_STENCIL_BIT, write_mask=VOLUME_COUNT_BITS,
                                      front=ops["front"], back=ops["back"],
                                      read_mask=MIRROR_STENCIL_BIT)
            else:
                gl_raw.enable_stencil("always", 0, front=ops["front"], back=ops["back"])
            try:
                index = k + 1 if mirrored else 0
                volume_vao = volume_vaos[index][1]
                if volume_vao is not None:
                    volume_vao.render(moderngl.TRIANGLES,
                                      vertices=3 * len(volume_sets[index].vertices))
            finally:
                gl_raw.disable_stencil()

        def shaded(fbo, ranges, stencil_ref, read_mask):
            """The lighting pass: ``ranges`` again where the stencil (``& read_mask``) equals
            ``stencil_ref``, depth test ``<=``, visibility from the light's direction alone."""
            fbo.use()
            ctx.depth_func = "<="
            gl_raw.enable_stencil("equal", stencil_ref, write_mask=0, read_mask=read_mask)
            try:
                sv_prog["lighting"].value = True
                draw(ranges, sv_prog, sv_vao)
            finally:
                gl_raw.disable_stencil()
                sv_prog["lighting"].value = False
                ctx.depth_func = "<"

        def volume_mirrors_stencil():
            target.clear()
            ctx.disable(moderngl.CULL_FACE)
            depth_prog["light_view_proj"].write(gl_matrix(view_proj))
            sv_prog["lighting"].value = False
            for k, m in enumerate(mirrors):
                target.mask_fbo.use()  # 1: mask (the count bits zeroed with it)
                ctx.disable(moderngl.DEPTH_TEST)
                gl_raw.enable_stencil("always", MIRROR_STENCIL_BIT,
                                      front=("keep", "keep", "replace"))
                mask_vao.render(moderngl.TRIANGLES, vertices=3 * m.count, first=3 * m.first)
                gl_raw.disable_stencil()
                target.reflect_depth_fbo.use()  # 2a: the mirrored scene's depths
                ctx.enable(moderngl.DEPTH_TEST)
                view(m, k, sv_prog)
                gl_raw.enable_stencil("equal", MIRROR_STENCIL_BIT, write_mask=0,
                                      read_mask=MIRROR_STENCIL_BIT)
                draw(all_but(m), sv_prog, sv_vao)
                gl_raw.disable_stencil()
                target.mask_fbo.use()  # 2b: the mirrored volumes, counted inside the mask
                count_volumes(m, k, masked=True)
                view(m, k, sv_prog)  # 2c: lit where the mask is set and the count is 0
                shaded(target.reflect_light_fbo, all_but(m), MIRROR_STENCIL_BIT,
                       gl_raw.STENCIL_ALL_BITS)
                view(program=sv_prog)
                target.main_depth_fbo.use()  # 3: the mirror at its own depth; mask cleared
                ctx.depth_func = "1"
                gl_raw.enable_stencil("equal", MIRROR_STENCIL_BIT, front=("keep", "zero", "zero"),
                                      read_mask=MIRROR_STENCIL_BIT)
                draw([(m.first, m.count)], sv_prog, sv_vao)
                gl_raw.disable_stencil()
                ctx.depth_func = "<"

        def volume_scene():
            """4: the unmirrored scene's depth, stencil and lighting passes."""
            view(program=sv_prog)
            target.main_depth_fbo.use()
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.disable(moderngl.CULL_FACE)
            sv_prog["lighting"].value = False
            draw(everything, sv_prog, sv_vao)
            target.mask_fbo.use()
            gl_raw.clear_stencil(0)
            count_volumes(None, None, masked=False)
            view(program=sv_prog)
            shaded(target.main_light_fbo, everything, 0, gl_raw.STENCIL_ALL_BITS)

        def volume_mirrors_texture():
            ctx.disable(moderngl.CULL_FACE)
            ctx.enable(moderngl.DEPTH_TEST)
            sv_prog["lighting"].value = False
            for k, (m, texture) in enumerate(zip(mirrors, textures)):
                texture.fbo.use()
                texture.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
                view(m, k, sv_prog)
                texture.depth_fbo.use()
                draw(all_but(m), sv_prog, sv_vao)
                texture.volume_fbo.use()
                gl_raw.clear_stencil(0)
                count_volumes(m, k, masked=False)
                view(m, k, sv_prog)
                shaded(texture.light_fbo, all_but(m), 0, gl_raw.STENCIL_ALL_BITS)
            view(program=sv_prog)
            target.reflect_fbo.use()
            target.reflect_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)

        def volume_scene_texture():
            target.main_fbo.use()
            target.main_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            volume_scene()

        def volume_shadow_pass():
            """The camera's volumes alone (what a shadow pass costs with shadow volumes)."""
            target.mask_fbo.use()
            gl_raw.clear_stencil(0)
            count_volumes(None, None, masked=False)

        shadow_pass = volume_shadow_pass if volumes_mode else map_shadow_pass
        if volumes_mode and method == "stencil":
            def reflections():
                volume_mirrors_stencil()

            def frame():
                volume_mirrors_stencil()
                volume_scene()
        elif volumes_mode:
            def reflections():
                volume_mirrors_texture()
                texture_project()

            def frame():
                volume_mirrors_texture()
                volume_scene_texture()
                texture_project()
        elif method == "stencil":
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
            for buffer, volume_vao in volume_vaos:
                if volume_vao is not None:
                    volume_vao.release()
                    buffer.release()
        reflected_primitive, reflected_visibility, reflected_footprint = reflected
        is_mirror_triangle = np.zeros(triangles + 1, bool)
        for m in mirrors:
            is_mirror_triangle[m.first:m.first + m.count] = True
        shows_mirror = is_mirror_triangle[primitive]  # index -1: the padding entry (False)
        reflected_primitive = np.where(shows_mirror, reflected_primitive, -1).astype(np.int32)
        reflected_visibility = np.where(shows_mirror, reflected_visibility, np.nan)
        reflected_footprint = np.where(shows_mirror, reflected_footprint, np.nan)
        if volumes_mode:  # shadow volumes have no texels
            footprint = reflected_footprint = None
        total.update(shadow_pass_gpu_ms=shadow_time["technique_gpu_ms"],
                     reflection_passes_gpu_ms=reflection_time["technique_gpu_ms"])
        origin = soup.origin
        diagnostics = {
            "method": method, "clip": clip,
            "clip_method": ("none" if not clip else
                            "user_clip_plane" if user_clip_method else "oblique_near_plane"),
            "shadows": params["shadows"],
            "reflection_passes": len(mirrors),
            "mirror_pixels": int(np.count_nonzero(shows_mirror)),
            "mirrors": [{"name": m.name, "normal": [float(v) for v in m.plane[:3]],
                         "offset": float(m.plane[3] - m.plane[:3] @ origin),
                         "planarity": m.planarity} for m in mirrors],
            "map_size": list(prepared.size) if prepared is not None else None,
        }
        if volumes_mode:
            diagnostics.update(
                volume_method=VOLUME_METHOD, volume_silhouette=VOLUME_SILHOUETTE,
                projection="infinite_far",
                volume_triangles=[len(v.vertices) for v in volume_sets])
        return TechniqueResult(visibility=visibility, primitive_id=primitive,
                               texel_footprint_px=footprint, timing=total,
                               diagnostics=diagnostics,
                               reflected_primitive_id=reflected_primitive,
                               reflected_visibility=reflected_visibility.astype(np.float32),
                               reflected_texel_footprint_px=(
                                   None if reflected_footprint is None
                                   else reflected_footprint.astype(np.float32)))
