"""Light-space projections for shadow maps, fitted to the scene (float64 throughout).

- directional: one orthographic map covering the scene's bounding box;
- spot: one perspective map covering the cone;
- point: six 90-degree perspective faces (a cube map, stored as a 3x2 atlas).

All positions are camera-relative, like the rest of the raster code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from shadowproof.scenes.model import Light, unit

from .declarations import SPLIT_SCHEMES

#: Extra border around the fitted orthographic box, as a share of its size: keeps casters
#: on the bounding box from landing exactly on the map's edge.
ORTHO_MARGIN = 0.01
#: Extra degrees around a spot light's cone, so PCF near the cone edge stays in the map.
SPOT_FOV_MARGIN_DEG = 2.0
#: Widest perspective map a spot light gets (a wider one wastes most of its texels).
SPOT_MAX_FOV_DEG = 170.0
#: Near plane as a share of the distance to the closest caster: strictly in front of it.
NEAR_SHARE_OF_CLOSEST = 0.5
#: Smallest near/far ratio, for a light touching a caster (keeps depth precision finite).
MIN_NEAR_FAR_RATIO = 1e-5
#: Far plane beyond the farthest scene point, as a share of that distance.
FAR_MARGIN = 0.01

#: Cube faces: (forward, up) per face, in the order +X, -X, +Y, -Y, +Z, -Z (matches the
#: shader's ``cube_face``); any up works since the shader projects with these matrices.
CUBE_FACES = (
    ((1, 0, 0), (0, 0, 1)),
    ((-1, 0, 0), (0, 0, 1)),
    ((0, 1, 0), (0, 0, 1)),
    ((0, -1, 0), (0, 0, 1)),
    ((0, 0, 1), (0, 1, 0)),
    ((0, 0, -1), (0, 1, 0)),
)
#: Where each cube face sits in the atlas, in tiles (3 wide, 2 high).
CUBE_TILES = ((0, 0), (1, 0), (2, 0), (0, 1), (1, 1), (2, 1))


@dataclass(frozen=True, eq=False)
class LightProjection:
    """How a shadow map sees the scene.

    Attributes
    ----------
    views : (F, 4, 4) float64
        View matrix per face (F = 1, or 6 for a cube map).
    projection : (4, 4) float64
    near, far : float
        Clip distances along the light's view axis, scene units.
    perspective : bool
    texel_world : float
        Orthographic: a texel's size in scene units; perspective: its size at unit depth.
    tiles : tuple of (col, row)
        Each face's place in the atlas, in tiles of ``resolution`` texels.
    """

    views: np.ndarray
    projection: np.ndarray
    near: float
    far: float
    perspective: bool
    texel_world: float
    tiles: tuple

    @property
    def faces(self) -> int:
        return len(self.views)

    def atlas_size(self, resolution: int) -> tuple[int, int]:
        cols = 1 + max(t[0] for t in self.tiles)
        rows = 1 + max(t[1] for t in self.tiles)
        return cols * resolution, rows * resolution


def look_at(eye, forward, up) -> np.ndarray:
    f = unit(forward)
    if abs(np.dot(f, unit(up))) > 0.999:
        up = (1.0, 0.0, 0.0) if abs(f[0]) < 0.9 else (0.0, 1.0, 0.0)
    r = unit(np.cross(f, up))
    u = np.cross(r, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = r, u, -f
    m[:3, 3] = -m[:3, :3] @ np.asarray(eye, np.float64)
    return m


def perspective(fov_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    t = np.tan(np.radians(fov_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = 1.0 / (t * aspect), 1.0 / t
    m[2, 2] = -(far + near) / (far - near)
    m[2, 3] = -2.0 * far * near / (far - near)
    m[3, 2] = -1.0
    return m


def orthographic(half: float, near: float, far: float) -> np.ndarray:
    m = np.eye(4)
    m[0, 0] = m[1, 1] = 1.0 / half
    m[2, 2] = -2.0 / (far - near)
    m[2, 3] = -(far + near) / (far - near)
    return m


def _corners(bounds: np.ndarray) -> np.ndarray:
    lo, hi = bounds
    return np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )


def _near_far(position: np.ndarray, casters: np.ndarray, bounds: np.ndarray):
    far = np.linalg.norm(_corners(bounds) - position, axis=1).max() * (1.0 + FAR_MARGIN)
    if len(casters):
        closest = trimesh.triangles.closest_point(
            casters.astype(np.float64), np.broadcast_to(position, (len(casters), 3))
        )
        nearest = np.linalg.norm(closest - position, axis=1).min()
    else:
        nearest = far
    near = max(NEAR_SHARE_OF_CLOSEST * nearest, MIN_NEAR_FAR_RATIO * far)
    return near, far


def fit(
    light: Light, casters: np.ndarray, bounds: np.ndarray, origin: np.ndarray, resolution: int
) -> LightProjection:
    """Fit a shadow map's projection for ``light``.

    Parameters
    ----------
    casters : (T, 3, 3) float32
        Camera-relative shadow-casting triangles.
    bounds : (2, 3) float64
        Camera-relative bounds of all geometry.
    origin : (3,) float64
        World position of the camera (the soup's origin).
    resolution : int
        Texels per face side.
    """
    if light.type == "directional":
        d = np.asarray(light.direction, np.float64)
        centre = bounds.mean(axis=0)
        radius = 0.5 * np.linalg.norm(bounds[1] - bounds[0])
        view = look_at(centre - d * 2.0 * radius, d, (0.0, 0.0, 1.0))
        c = (view[:3, :3] @ _corners(bounds).T).T + view[:3, 3]
        half = max(np.abs(c[:, 0]).max(), np.abs(c[:, 1]).max()) * (1.0 + ORTHO_MARGIN)
        depth_pad = ORTHO_MARGIN * (c[:, 2].max() - c[:, 2].min())
        if depth_pad == 0.0:
            # Flat along the light (a lone plane lit head-on): give the depth range the
            # margin's share of the map's width, so near < far.
            depth_pad = ORTHO_MARGIN * half
        near, far = -c[:, 2].max() - depth_pad, -c[:, 2].min() + depth_pad
        return LightProjection(
            views=view[None],
            projection=orthographic(half, near, far),
            near=near,
            far=far,
            perspective=False,
            texel_world=2.0 * half / resolution,
            tiles=((0, 0),),
        )
    position = np.asarray(light.position, np.float64) - origin
    near, far = _near_far(position, casters, bounds)
    if light.type == "spot":
        fov = min(2.0 * light.cone_half_angle + 2.0 * SPOT_FOV_MARGIN_DEG, SPOT_MAX_FOV_DEG)
        view = look_at(position, light.direction, (0.0, 0.0, 1.0))
        return LightProjection(
            views=view[None],
            projection=perspective(fov, 1.0, near, far),
            near=near,
            far=far,
            perspective=True,
            texel_world=2.0 * np.tan(np.radians(fov) / 2.0) / resolution,
            tiles=((0, 0),),
        )
    if light.type == "point":
        views = np.stack([look_at(position, f, u) for f, u in CUBE_FACES])
        return LightProjection(
            views=views,
            projection=perspective(90.0, 1.0, near, far),
            near=near,
            far=far,
            perspective=True,
            texel_world=2.0 / resolution,
            tiles=CUBE_TILES,
        )
    raise ValueError(f"shadow maps need a directional, spot or point light, not {light.type}")


# --- view-fitted maps and cascades (directional lights) ---------------------------------

#: A stabilised cascade's bounding-sphere radius is rounded up to a multiple of this share
#: of itself, so rounding noise in the slice's corners never changes the texel size.
STABLE_RADIUS_QUANTUM = 1e-6


def cascade_splits(
    near: float, far: float, count: int, scheme: str, lam: float = 0.5
) -> np.ndarray:
    """View depths bounding ``count`` cascades between ``near`` and ``far``.

    ``uniform``: ``near + (far - near) i / n``; ``log``: ``near (far / near)^(i / n)``;
    ``practical`` (Zhang et al. 2006, parallel-split shadow maps): ``lam * log + (1 - lam)
    * uniform``.

    Returns
    -------
    (count + 1,) float64
        ``splits[0] = near``, ``splits[-1] = far``, increasing.
    """
    i = np.arange(count + 1) / count
    uniform = near + (far - near) * i
    logarithmic = near * (far / near) ** i
    if scheme == "uniform":
        splits = uniform
    elif scheme == "log":
        splits = logarithmic
    elif scheme == "practical":
        splits = lam * logarithmic + (1.0 - lam) * uniform
    else:
        raise ValueError(f"split scheme {scheme!r} is not one of {', '.join(SPLIT_SCHEMES)}")
    splits[0], splits[-1] = near, far
    return splits


def view_depth_range(camera, bounds: np.ndarray) -> tuple[float, float]:
    """The view depths a view-fitted map or a set of cascades covers: from the camera's
    near plane to its far plane or the scene's bounding-box diagonal, whichever is nearer.

    Neither end depends on where the camera is (the diagonal of camera-relative bounds is
    the scene's own), so the split depths, and with them a stabilised map's texel size, stay
    the same while the camera moves.

    Parameters
    ----------
    bounds : (2, 3) float64
        Camera-relative bounds of all geometry.
    """
    diagonal = float(np.linalg.norm(bounds[1] - bounds[0]))
    far = min(float(camera.far), diagonal)
    near = float(camera.near)
    if not far > near:
        far = 2.0 * near
    return near, far


def frustum_slice_corners(camera, near: float, far: float) -> np.ndarray:
    """The eight camera-relative corners of the view frustum between two view depths, (8, 3)."""
    f, r, u = camera.basis()
    t = np.tan(np.radians(camera.fov_y) / 2.0)
    corners = []
    for depth in (near, far):
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                corners.append(depth * (f + sx * t * camera.aspect * r + sy * t * u))
    return np.array(corners)


def fit_view(
    light: Light,
    corners: np.ndarray,
    bounds: np.ndarray,
    origin: np.ndarray,
    resolution: int,
    stabilize: bool,
) -> LightProjection:
    """An orthographic map of a directional light covering ``corners`` (a view-frustum
    slice), deep enough along the light to hold every caster of the scene.

    Parameters
    ----------
    corners : (N, 3) float64
        Camera-relative points the map must cover (the slice's corners).
    bounds : (2, 3) float64
        Camera-relative bounds of all geometry (the depth range along the light).
    origin : (3,) float64
        World position of the camera: stabilised maps snap in world-anchored light space.
    stabilize : bool
        Fit a bounding sphere (a square of the same size whatever the camera's
        orientation) and snap the map's centre to whole texels of a grid fixed in the
        world, so a moving camera does not move texel edges.
    """
    if light.type != "directional":
        raise ValueError(f"view-fitted maps need a directional light, not {light.type}")
    d = np.asarray(light.direction, np.float64)
    rotation = look_at(np.zeros(3), d, (0.0, 0.0, 1.0))[:3, :3]  # rows: right, up, -d
    if stabilize:
        centre = corners.mean(axis=0)
        radius = np.linalg.norm(corners - centre, axis=1).max()
        quantum = STABLE_RADIUS_QUANTUM * radius
        half = np.ceil(radius / quantum) * quantum
        texel = 2.0 * half / resolution
        world_xy = rotation[:2] @ (centre + origin)  # light-space x, y anchored in the world
        snapped = np.round(world_xy / texel) * texel
        centre_xy = snapped - rotation[:2] @ origin
    else:
        xy = corners @ rotation[:2].T
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        centre_xy = 0.5 * (lo + hi)
        half = 0.5 * (hi - lo).max() * (1.0 + ORTHO_MARGIN)
        texel = 2.0 * half / resolution
    # Depth along the light: every scene point, so casters outside the slice still cast.
    scene_depth = _corners(bounds) @ rotation[2]
    depth_pad = max(ORTHO_MARGIN * (scene_depth.max() - scene_depth.min()), ORTHO_MARGIN * half)
    view = np.eye(4)
    view[:3, :3] = rotation
    view[:2, 3] = -centre_xy
    near, far = -scene_depth.max() - depth_pad, -scene_depth.min() + depth_pad
    view[2, 3] = 0.0
    return LightProjection(
        views=view[None],
        projection=orthographic(half, near, far),
        near=near,
        far=far,
        perspective=False,
        texel_world=texel,
        tiles=((0, 0),),
    )
