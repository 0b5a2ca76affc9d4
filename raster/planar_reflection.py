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

import numpy as np

from . import declarations
from .gpu_scene import LIGHT_TYPE_CODES, add_pass_timings, timed
from .mirror_geometry import (
    MirrorPlane,
    mirror_diagnostics,
    mirror_pixels,
    mirror_planes,
    only_on_mirrors,
)
from .reflection_methods import ReflectionMethod, _StencilMethod, _TextureMethod
from .reflection_shading import ReflectionShading, _MapShading, _VolumeShading
from .reflection_views import GL_CLIP_DISTANCE0, _ReflectionTarget, _Views
from .stencil_volumes import infinite_projection
from .technique import Technique, TechniqueError, TechniqueResult


class PlanarReflection(Technique, declared=declarations.PLANAR_REFLECTION):
    def render(
        self, ctx, gpu_scene, light_index: int, params: dict, repetitions: int
    ) -> TechniqueResult:
        mirrors = _mirrors_to_draw(gpu_scene, light_index)
        cam = gpu_scene.scene.camera
        size = (cam.width, cam.height)
        method, clip = params["method"], params["clip"]
        volumes_mode = params["shadows"] == "shadow_volume"
        views = _frame_views(ctx, gpu_scene, mirrors, params)
        target = gpu_scene.target(
            ("planar_reflection", size), lambda: _ReflectionTarget(ctx, *size)
        )
        shading = _shading(
            ctx,
            gpu_scene,
            views,
            target,
            technique=self.name,
            light_index=light_index,
            params=params,
        )
        try:
            passes: ReflectionMethod = (
                _StencilMethod(ctx, gpu_scene, views, target, shading)
                if method == "stencil"
                else _TextureMethod(ctx, gpu_scene, views, target, shading, stencil=volumes_mode)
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
        shows_mirror = mirror_pixels(mirrors, views.triangles, primitive)
        reflected_primitive, reflected_visibility, reflected_footprint = only_on_mirrors(
            shows_mirror, reflected
        )
        if volumes_mode:  # shadow volumes have no texels
            footprint = reflected_footprint = None
        add_pass_timings(total, shadow_pass=shadow_time, reflection_passes=reflection_time)
        diagnostics = {
            "method": method,
            "clip": clip,
            "clip_method": _clip_method(clip, views.user_clip_method),
            "shadows": params["shadows"],
            "reflection_passes": len(mirrors),
            "mirror_pixels": int(np.count_nonzero(shows_mirror)),
            "mirrors": mirror_diagnostics(mirrors, gpu_scene.soup.origin),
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


def _clip_method(clip: bool, user_clip_method: bool) -> str:
    """How what lies behind a mirror is clipped away: ``none``, ``user_clip_plane`` or
    ``oblique_near_plane``."""
    if not clip:
        return "none"
    return "user_clip_plane" if user_clip_method else "oblique_near_plane"


def _mirrors_to_draw(gpu_scene, light_index: int) -> list[MirrorPlane]:
    """The scene's mirrors, farthest first (:func:`raster.mirror_geometry.mirror_planes`).

    Raises
    ------
    TechniqueError
        Light ``light_index`` is an area light, or the scene has no mirror.
    """
    scene = gpu_scene.scene
    light = scene.lights[light_index]
    if light.type not in LIGHT_TYPE_CODES:
        raise TechniqueError(
            f"technique planar_reflection: light {light_index} is an "
            f"{light.type} light; reflections are drawn for directional, "
            "spot and point lights"
        )
    mirrors = mirror_planes(scene, gpu_scene.soup)
    if not mirrors:
        raise TechniqueError(
            f"technique planar_reflection: scene {scene.name!r} has no "
            "mirror (an object with material.mirror = true)"
        )
    return mirrors


def _frame_views(ctx, gpu_scene, mirrors: list[MirrorPlane], params: dict) -> _Views:
    """The camera's view and each mirror's, with the projection and the clip the method
    and the shadows need."""
    cam = gpu_scene.scene.camera
    volumes_mode = params["shadows"] == "shadow_volume"
    # Shadow volumes extrude to infinity: every pass of the frame uses the infinite-far
    # projection then, so the depths the volumes are tested against match.
    view_proj = (
        infinite_projection(cam) @ cam.view_matrix() if volumes_mode else gpu_scene.view_proj
    )
    # The texture method clips with the oblique near plane, except with shadow volumes
    # (an oblique projection's far plane is not at infinity): a user clip plane there.
    user_clip_method = params["method"] == "stencil" or volumes_mode
    return _Views(
        ctx,
        cam,
        mirrors,
        view_proj,
        clip=params["clip"],
        user_clip_method=user_clip_method,
        triangles=len(gpu_scene.soup.triangles),
    )


def _shading(
    ctx, gpu_scene, views, target, *, technique: str, light_index: int, params: dict
) -> ReflectionShading:
    """The shading strategy of ``params["shadows"]``: stencil shadow volumes counted in
    every view, or the shadow map (an empty one for ``none``)."""
    if params["shadows"] == "shadow_volume":
        light = gpu_scene.scene.lights[light_index]
        return _VolumeShading(ctx, gpu_scene, light, views, target)
    return _MapShading(
        ctx, gpu_scene, views, target, technique=technique, light_index=light_index, params=params
    )
