"""The in-memory scene: what the loader produces and every other package consumes.

All geometry is stored in world space, float64, with the object's transform already
applied. Consumers that need float32 (Embree, OpenGL) take it through
:meth:`Scene.camera_relative_soup`, which rebases around the camera in float64 first so
that scenes far from the origin keep their precision.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .effects import Effect

#: Default contact distance ``g`` as a share of the scene's bounding-box diagonal (metrics.md).
CONTACT_DISTANCE_SHARE = 0.02
#: Default edge tolerance ``w`` in pixels (metrics.md).
EDGE_TOLERANCE_PX = 1.5


HARD_LIGHT_TYPES = ("directional", "point", "spot")


def unit(v) -> np.ndarray:
    """Return ``v`` as a float64 unit vector."""
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


@dataclass(frozen=True, eq=False)
class Camera:
    """Pinhole camera with the pixel convention of scene-format.md."""

    position: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fov_y: float = 45.0
    resolution: tuple[int, int] = (640, 480)  # (width, height)
    near: float = 0.05
    far: float = 1000.0

    @property
    def width(self) -> int:
        return int(self.resolution[0])

    @property
    def height(self) -> int:
        return int(self.resolution[1])

    @property
    def aspect(self) -> float:
        return self.width / self.height

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Forward, right and true-up unit vectors ``(f, r, u)``, float64."""
        f = unit(np.asarray(self.target, np.float64) - np.asarray(self.position, np.float64))
        r = unit(np.cross(f, self.up))
        u = np.cross(r, f)
        return f, r, u

    def ray_directions(self, rows: tuple[int, int] | None = None) -> np.ndarray:
        """Primary ray directions.

        Parameters
        ----------
        rows : (start, stop), optional
            Only this band of rows (default: the whole image).

        Returns
        -------
        directions : (H, W, 3) float64
            Unit direction of the ray through the centre of pixel (column i, row j),
            row 0 at the top, exactly as scene-format.md defines it.
        """
        w, h = self.width, self.height
        r0, r1 = rows or (0, h)
        f, r, u = self.basis()
        t = np.tan(np.radians(self.fov_y) / 2.0)
        x = 2.0 * (np.arange(w, dtype=np.float64) + 0.5) / w - 1.0
        y = 1.0 - 2.0 * (np.arange(r0, r1, dtype=np.float64) + 0.5) / h
        d = (
            f[None, None, :]
            + (x[None, :, None] * t * self.aspect) * r[None, None, :]
            + (y[:, None, None] * t) * u[None, None, :]
        )
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def view_matrix(self) -> np.ndarray:
        """Camera-relative view matrix (rotation only; the eye is the origin), float64 4x4."""
        f, r, u = self.basis()
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = r, u, -f
        return m

    def projection_matrix(self) -> np.ndarray:
        """The standard OpenGL perspective matrix for ``fov_y``, aspect, near and far."""
        t = np.tan(np.radians(self.fov_y) / 2.0)
        n, fa = self.near, self.far
        m = np.zeros((4, 4))
        m[0, 0] = 1.0 / (t * self.aspect)
        m[1, 1] = 1.0 / t
        m[2, 2] = -(fa + n) / (fa - n)
        m[2, 3] = -2.0 * fa * n / (fa - n)
        m[3, 2] = -1.0
        return m


@dataclass(frozen=True, eq=False)
class Light:
    """One light. Fields that a type does not use are ``None``."""

    type: str  # "directional" | "point" | "spot" | "area"
    intensity: float = 1.0
    name: str | None = None
    position: np.ndarray | None = None
    direction: np.ndarray | None = None  # direction the light travels, unit length
    cone_half_angle: float | None = None  # degrees, spot only
    shape: str | None = None  # area only: "rect" | "disk" | "sphere"
    u: np.ndarray | None = None  # rect: full edge vectors
    v: np.ndarray | None = None
    normal: np.ndarray | None = None  # disk: emitting side, unit length
    radius: float | None = None  # disk, sphere

    @property
    def is_area(self) -> bool:
        return self.type == "area"

    @property
    def label(self) -> str:
        return self.name or self.type


@dataclass(frozen=True, eq=False)
class Material:
    """The surface of a scene object (``material`` in a scene file).

    No metric depends on ``albedo`` or ``reflectance``: shadowproof scores which surface a
    pixel shows and whether it is lit, not colour. Both go into the glTF that
    ``shadowproof export`` writes for other renderers.

    Attributes
    ----------
    albedo : (3,) float64
        The surface colour, RGB, each channel in [0, 1] (default 0.8 grey).
    mirror : bool
        A perfect flat mirror: the reference traces mirror rays from the pixels that see it
        (:mod:`reference.mirror`), and a scene with a mirror simulates
        ``planar_reflections`` unless its ``effects`` say otherwise.
    reflectance : float
        Share of the incoming light a mirror reflects, in [0, 1] (dimensionless).
    """

    albedo: np.ndarray = field(default_factory=lambda: np.array([0.8, 0.8, 0.8]))
    mirror: bool = False
    reflectance: float = 1.0


@dataclass(frozen=True, eq=False)
class SceneObject:
    """A triangle mesh placed in the world."""

    name: str
    vertices: np.ndarray  # (N, 3) float64, world space
    faces: np.ndarray  # (M, 3) int64
    material: Material = field(default_factory=Material)
    casts_shadows: bool = True
    source: str = ""  # primitive name or mesh file path, for messages


@dataclass(frozen=True)
class Scoring:
    """How a scene's cases are scored (``[scoring]`` in a scene file, metrics.md).

    Attributes
    ----------
    edge_tolerance_px : float
        The smallest edge tolerance ``w``, in pixels, in (0, 32768]: a wrong pixel within
        ``w`` pixels of a true shadow edge counts as aliasing, not as acne or peter-panning
        (a technique's texel footprint can widen it). Default ``EDGE_TOLERANCE_PX`` (1.5).
    contact_distance : float or None
        The contact distance ``g``, in scene units: false light whose occluder lies within
        ``g`` of the lit point is peter-panning. None: ``CONTACT_DISTANCE_SHARE`` (2 %) of
        the scene's bounding-box diagonal (:attr:`Scene.contact_distance` resolves it).
    """

    edge_tolerance_px: float = EDGE_TOLERANCE_PX
    contact_distance: float | None = None  # None: CONTACT_DISTANCE_SHARE of the diagonal


@dataclass(frozen=True)
class ReferenceSettings:
    """How the ray-traced reference is traced (``[reference]`` in a scene file).

    Attributes
    ----------
    samples : int or None
        Area lights only: the most light samples one pixel may get, 1 to 65536 (rounded up
        to a multiple of 16 when sampled; ``--reference-samples`` overrides it). None: the
        default cap, ``reference.area.DEFAULT_MAX_SAMPLES`` (4096).
    seed : int
        Area lights only: seeds the sample pattern, 0 to 2^63 - 1. The same seed gives the
        same samples in every run, however the rays are batched or split across threads.
    target_stderr : float or None
        Area lights only: a pixel stops getting samples once the standard error of its
        visibility (a share of the visibility range [0, 1], dimensionless) is below this,
        in (0, 1) (``--reference-stderr`` overrides it). None: the default,
        ``reference.area.DEFAULT_TARGET_STDERR`` (0.01).
    mirror_bounces : int
        Mirror rays traced per mirror pixel at most, 1 to 64: with 2 or more, a mirror seen
        in a mirror is followed further (planar reflections).
    """

    samples: int | None = None  # area lights only
    seed: int = 0
    target_stderr: float | None = None  # area lights: adaptive target; None: the default
    mirror_bounces: int = 1  # mirror rays traced per mirror pixel (planar reflections)


def slerp(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    """Spherical interpolation between unit vectors ``a`` and ``b`` at ``s`` in [0, 1].

    The result is unit length and moves at a constant angular speed; ``s = 0`` gives ``a``
    and ``s = 1`` gives ``b`` exactly. ``a`` and ``b`` must not be opposite (the loader
    refuses such keyframes: the great circle between them is not unique).
    """
    if s <= 0.0:
        return np.array(a, np.float64)
    if s >= 1.0:
        return np.array(b, np.float64)
    cos_angle = float(np.clip(np.dot(a, b), -1.0, 1.0))
    angle = np.arccos(cos_angle)
    if angle < SLERP_LINEAR_ANGLE:  # sin(angle) ~ 0: the chord is the arc
        return unit((1.0 - s) * a + s * b)
    wa, wb = np.sin((1.0 - s) * angle) / np.sin(angle), np.sin(s * angle) / np.sin(angle)
    return unit(wa * a + wb * b)


#: Below this angle (radians) slerp's weights divide by ~0; normalised lerp is then exact
#: to float64 rounding (the arc and the chord differ by angle^3 / 24, under 1e-25).
SLERP_LINEAR_ANGLE = 1e-9


@dataclass(frozen=True, eq=False)
class Keyframe:
    """One keyframed value of an animation channel: ``value`` at frame ``frame``."""

    frame: int
    value: np.ndarray  # (3,) float64


@dataclass(frozen=True, eq=False)
class Channel:
    """Keyframes of one animated vector, sorted by frame (scene-format.md 1.1).

    Between keyframes the value interpolates linearly, or spherically (``spherical``: unit
    directions); before the first and after the last keyframe it holds.
    """

    keys: tuple[Keyframe, ...]
    spherical: bool = False

    def at(self, frame: int) -> np.ndarray:
        """The value at ``frame``, (3,) float64."""
        keys = self.keys
        if frame <= keys[0].frame:
            return np.array(keys[0].value, np.float64)
        if frame >= keys[-1].frame:
            return np.array(keys[-1].value, np.float64)
        for a, b in zip(keys, keys[1:]):
            if a.frame <= frame <= b.frame:
                s = (frame - a.frame) / (b.frame - a.frame)
                if self.spherical:
                    return slerp(a.value, b.value, s)
                return (1.0 - s) * a.value + s * b.value
        raise AssertionError("unreachable: keyframes are sorted and cover the frame")


@dataclass(frozen=True, eq=False)
class Animation:
    """The ``[animation]`` table: how many frames, and the animated camera and lights.

    Attributes
    ----------
    frames : int
        Frames in the sequence, 2 to 1000.
    camera : dict
        ``"position"`` / ``"target"`` -> :class:`Channel`.
    lights : dict
        ``(light index, "position" | "direction")`` -> :class:`Channel`.
    """

    frames: int
    camera: dict
    lights: dict


@dataclass(frozen=True, eq=False)
class TriangleSoup:
    """All triangles of a scene, camera-relative, in one array.

    The global index of a triangle in ``triangles`` is the primitive ID that both the
    reference (Embree ``primID``) and the raster passes (``gl_PrimitiveID`` of one draw
    call) report, so their pictures can be compared pixel by pixel.
    """

    triangles: np.ndarray  # (T, 3, 3) float32, camera-relative positions
    normals: np.ndarray  # (T, 3) float32, unit geometric normals (winding order)
    object_index: np.ndarray  # (T,) int32, index into Scene.objects
    casts_shadows: np.ndarray  # (T,) bool
    origin: np.ndarray  # (3,) float64, world position of the soup's origin (the camera)

    @property
    def caster_triangles(self) -> np.ndarray:
        return self.triangles[self.casts_shadows]


@dataclass(frozen=True, eq=False)
class Scene:
    """A loaded scene: the camera, the lights, the objects, and what to simulate and score
    (scene-format.md).

    Geometry is in world space, float64, in scene units, each object's transform applied.

    Attributes
    ----------
    name : str
        Identifier of lower-case letters, digits, ``_`` and ``-``, at most 100 characters:
        the name of the run's output folder for the scene.
    camera : Camera
        The camera the reference traces and the techniques render from.
    lights : tuple of Light
        1 to 64 lights in file order; a light's index here is the one cases and keyframes
        name.
    objects : tuple of SceneObject
        The triangle meshes in file order. Their triangles, concatenated in this order, are
        the soup whose indices are the primitive IDs (:meth:`camera_relative_soup`).
    description : str
        One or two sentences: what the scene tests ("" when not given).
    tags : tuple of str
        Free labels, e.g. ``("contact", "peter-panning")``.
    effects : tuple of str
        What is simulated and scored, in ``effects.EFFECTS`` order, as plain strings (the content
        hash sees them so): ``hard_shadows``, ``soft_shadows``, ``planar_reflections``.
    scoring : Scoring
        The edge tolerance and contact distance of its scores.
    reference : ReferenceSettings
        How its reference is traced (area-light samples, seed, mirror bounces).
    source_path : Path or None
        The resolved scene file; None for a scene parsed from data without a file.
    animation : Animation or None
        The ``[animation]`` table (scene-format.md 1.1); None for a still scene.
    """

    name: str
    camera: Camera
    lights: tuple[Light, ...]
    objects: tuple[SceneObject, ...]
    description: str = ""
    tags: tuple[str, ...] = ()
    effects: tuple[str, ...] = (Effect.HARD_SHADOWS.value,)  # plain strings: the content hash
    scoring: Scoring = field(default_factory=Scoring)
    reference: ReferenceSettings = field(default_factory=ReferenceSettings)
    source_path: Path | None = None
    animation: Animation | None = None

    @property
    def frame_count(self) -> int:
        """Frames of the sequence: 1 for a still scene."""
        return self.animation.frames if self.animation is not None else 1

    def frame(self, k: int) -> "Scene":
        """Frame ``k`` of an animated scene: the v1 scene with the interpolated camera and
        lights (``animation`` None). A still scene is its own only frame."""
        if self.animation is None:
            if k != 0:
                raise IndexError(f"scene {self.name} is still: frame {k} of 1")
            return self
        if not 0 <= k < self.animation.frames:
            raise IndexError(f"scene {self.name}: frame {k} of {self.animation.frames}")
        anim, cam = self.animation, self.camera
        camera = dataclasses.replace(
            cam, **{name: channel.at(k) for name, channel in anim.camera.items()}
        )
        lights = list(self.lights)
        for (index, name), channel in anim.lights.items():
            lights[index] = dataclasses.replace(lights[index], **{name: channel.at(k)})
        return dataclasses.replace(self, camera=camera, lights=tuple(lights), animation=None)

    def bounds(self) -> np.ndarray:
        """World-space axis-aligned bounds of all geometry, (2, 3) float64."""
        v = np.concatenate([o.vertices for o in self.objects])
        return np.stack([v.min(axis=0), v.max(axis=0)])

    @property
    def diagonal(self) -> float:
        lo, hi = self.bounds()
        return float(np.linalg.norm(hi - lo))

    @property
    def contact_distance(self) -> float:
        """The contact distance ``g`` of metrics.md, in scene units."""
        if self.scoring.contact_distance is not None:
            return float(self.scoring.contact_distance)
        return CONTACT_DISTANCE_SHARE * self.diagonal

    @property
    def triangle_count(self) -> int:
        return int(sum(len(o.faces) for o in self.objects))

    def camera_relative_soup(self) -> TriangleSoup:
        """Every triangle, rebased around the camera in float64, then stored as float32."""
        origin = np.asarray(self.camera.position, dtype=np.float64)
        tris, obj, casts = [], [], []
        for k, o in enumerate(self.objects):
            # float64 subtraction before rounding, once per vertex (the same values as
            # per corner: a corner is a copy of its vertex)
            t = (o.vertices - origin)[o.faces]
            tris.append(t)
            obj.append(np.full(len(t), k, np.int32))
            casts.append(np.full(len(t), o.casts_shadows, bool))
        tri64 = np.concatenate(tris)
        n = _cross(tri64[:, 1] - tri64[:, 0], tri64[:, 2] - tri64[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
        return TriangleSoup(
            triangles=tri64.astype(np.float32),
            normals=n.astype(np.float32),
            object_index=np.concatenate(obj),
            casts_shadows=np.concatenate(casts),
            origin=origin,
        )

    def content_hash(self) -> str:
        """SHA-256 over everything that affects a rendered or traced frame."""
        h = hashlib.sha256()
        c = self.camera
        for a in (c.position, c.target, c.up):
            h.update(np.asarray(a, np.float64).tobytes())
        h.update(repr((c.fov_y, tuple(c.resolution), c.near, c.far)).encode())
        for light in self.lights:
            for k, val in sorted(vars(light).items()):
                h.update(k.encode())
                h.update(
                    np.asarray(val, np.float64).tobytes()
                    if isinstance(val, np.ndarray)
                    else repr(val).encode()
                )
        for o in self.objects:
            h.update(o.name.encode())
            h.update(np.ascontiguousarray(o.vertices, np.float64).tobytes())
            h.update(np.ascontiguousarray(o.faces, np.int64).tobytes())
            h.update(repr((o.casts_shadows, o.material.mirror, o.material.reflectance)).encode())
        h.update(repr((self.effects, self.scoring, self.reference)).encode())
        return h.hexdigest()


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two (N, 3) float64 arrays, the same bits (the same products and
    differences, none fused), column by column: a third of its time."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out
