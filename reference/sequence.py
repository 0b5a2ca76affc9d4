"""Tracing the frames of an animated scene, reusing what does not change from one to the next.

A frame's reference is made in three layers, each from its own inputs and the layer
before it:

- the camera-relative soup (the objects' triangles rebased around the camera position),
  and from it the Embree BVHs and the triangle table (:class:`parallel.Geometry`);
- with the camera, the primary hits: every pixel's triangle, world position and normal,
  and the camera-relative points, normals and magnitudes its shadow rays start from
  (:class:`frame.KeptPoints`);
- with a hard light's kernel row (:func:`kernels.light_rows`), that light's shadow rays.

:class:`SequenceTracer` keeps the last frame's geometry, its primary hits and its lights'
visibility, keyed by exactly those inputs: the bytes of every object's vertices, faces and
shadow flag and of the camera position (the soup); with the camera's every parameter
(the primary rays); and the float64 row a hard light is traced from. A frame whose soup
key equals the previous one's reuses its BVHs and table; one whose camera key also equals
it reuses the primary hits and traces only the shadow rays of the lights whose rows
differ (:func:`kernels.shadow_band`, the same code the one-pass kernel runs for them); a
light whose row is unchanged keeps its visibility. Nothing is compared approximately, so
every frame is bit-identical to tracing it alone (``tests/test_animation_reuse.py``).

A frame that traces area lights or mirrors reuses the geometry only: those start from
every frame's hit points inside the band kernel, and are traced with it.

Frames the tracer returns share arrays with one another (the primary hits of one camera,
the visibility of an unchanged light); they are marked read-only.
"""

from __future__ import annotations

import hashlib
import time
from concurrent.futures import Executor
from dataclasses import dataclass, field

import numpy as np

from shadowproof.scenes.model import Scene

from .area import SoftSettings
from .frame import (
    KeptPoints,
    LightVisibility,
    ReferenceFrame,
    shadow_primitive_ids,
    traced_effects,
)
from .parallel import Geometry, build_geometry, row_bands, run_bands, trace_bands


def soup_key(scene: Scene) -> bytes:
    """A digest of everything the camera-relative soup is made from: every object's
    vertices, faces and shadow flag, in order, and the camera position (float64 bytes)."""
    h = hashlib.sha256(np.asarray(scene.camera.position, np.float64).tobytes())
    for o in scene.objects:
        vertices = np.ascontiguousarray(o.vertices, np.float64)
        faces = np.ascontiguousarray(o.faces, np.int64)
        h.update(repr((vertices.shape, faces.shape, bool(o.casts_shadows))).encode())
        h.update(vertices.tobytes())
        h.update(faces.tobytes())
    return h.digest()


def camera_key(scene: Scene) -> bytes:
    """A digest of every camera parameter the primary rays are made from."""
    c = scene.camera
    h = hashlib.sha256()
    for a in (c.position, c.target, c.up):
        h.update(np.asarray(a, np.float64).tobytes())
    h.update(repr((float(c.fov_y), tuple(c.resolution), float(c.near), float(c.far))).encode())
    return h.digest()


@dataclass(eq=False)
class PrimaryHits:
    """The primary hits of one camera over one soup, and the visibility of the hard lights
    last traced from them, by their kernel rows' bytes."""

    key: bytes
    frame: ReferenceFrame
    kept: KeptPoints
    lights: dict = field(default_factory=dict)


@dataclass(eq=False)
class SequenceWork:
    """What a tracer did, and where its time went (milliseconds).

    Attributes
    ----------
    builds : int
        Geometries built (soup, triangle table, BVHs); ``geometry_ms`` their time, with
        every frame's soup key.
    whole : int
        Frames traced whole (camera rays, hit points and the shadow rays of every light,
        in one pass); ``whole_ms`` their time.
    lights_only : int
        Frames made from reused primary hits; ``lights_only_ms`` their time, nearly all of
        it the shadow rays of the ``moved_lights`` lights traced again (the others reused).
    """

    builds: int = 0
    whole: int = 0
    lights_only: int = 0
    moved_lights: int = 0
    geometry_ms: float = 0.0
    whole_ms: float = 0.0
    lights_only_ms: float = 0.0


class SequenceTracer:
    """Traces frames one after another, reusing what each shares with the one before.

    Parameters
    ----------
    reuse : bool
        False traces every frame whole, as :func:`parallel.trace_parallel` does (for
        comparison: ``benchmarks/bench_animation.py``).
    """

    def __init__(self, reuse: bool = True):
        self.reuse = reuse
        self.work = SequenceWork()
        self._geometry: tuple[bytes, Geometry] | None = None
        self._primary: PrimaryHits | None = None
        self._following: tuple[Scene, tuple[bytes, bytes]] | None = None

    def trace(
        self,
        scene: Scene,
        pool: Executor | None,
        workers: int,
        soft: SoftSettings,
        following: Scene | None = None,
    ) -> ReferenceFrame:
        """The reference frame of the still ``scene`` (a frame of a sequence), traced on
        ``pool`` (``workers`` threads) with ``soft``'s area-light settings.

        ``following``: the frame to be traced next, when known; a frame's surface points
        are kept for the next only when it shares this one's soup and camera (unknown:
        always)."""
        work = self.work
        start = time.perf_counter()
        key, primary_key = self._keys(scene)
        geometry = self._geometry_of(scene, pool, key)
        built = time.perf_counter()
        work.geometry_ms += (built - start) * 1e3
        _, area, mirrors = traced_effects(scene)
        reusable = self._primary is not None and self._primary.key == primary_key
        if reusable and not (area or mirrors):
            frame = self._trace_lights(scene, geometry, pool, workers)
            work.lights_only += 1
            work.lights_only_ms += (time.perf_counter() - built) * 1e3
            return frame
        self._primary = None
        keep = self.reuse and not (area or mirrors)  # those start from the kernel's points
        if keep and following is not None:
            self._following = (following, self._keys(following))
            keep = self._following[1][1] == primary_key
        if keep:
            frame = self._trace_keeping(scene, geometry, pool, workers, soft, primary_key)
        else:
            frame = trace_bands(scene, geometry, pool, workers, soft)
        work.whole += 1
        work.whole_ms += (time.perf_counter() - built) * 1e3
        return frame

    def _keys(self, scene: Scene) -> tuple[bytes, bytes]:
        """``scene``'s soup key and primary key (soup and camera), computed once for the
        frame a previous call was told follows it."""
        if self._following is not None and self._following[0] is scene:
            return self._following[1]
        key = soup_key(scene)
        return key, key + camera_key(scene)

    def _geometry_of(self, scene: Scene, pool: Executor | None, key: bytes) -> Geometry:
        """The previous frame's geometry if its soup key is ``key`` (``scene``'s), else
        ``scene``'s, built."""
        if self.reuse and self._geometry is not None and self._geometry[0] == key:
            return self._geometry[1]
        self._primary = None
        geometry = build_geometry(scene, pool)
        self._geometry = (key, geometry) if self.reuse else None
        self.work.builds += 1
        return geometry

    def _trace_keeping(self, scene, geometry, pool, workers, soft, key) -> ReferenceFrame:
        """Trace ``scene`` whole, keeping its surface points for the frames after it."""
        cam = scene.camera
        kept = KeptPoints.empty(cam.width * cam.height)
        frame = trace_bands(scene, geometry, pool, workers, soft, kept)
        _freeze(frame)
        rows = hard_light_rows(scene, geometry)
        lights = {row.tobytes(): frame.lights[k] for k, row in rows}
        self._primary = PrimaryHits(key, frame, kept, lights)
        return frame

    def _trace_lights(self, scene, geometry, pool, workers) -> ReferenceFrame:
        """The frame of ``scene`` from the kept primary hits: the visibility of each hard
        light whose row was traced from them before, the shadow rays of the others."""
        primary = self._primary
        rows = hard_light_rows(scene, geometry)
        lights = [None] * len(scene.lights)
        moved = {}  # row bytes -> (row, the lights with that row)
        for k, row in rows:
            known = primary.lights.get(row.tobytes())
            if known is not None:
                lights[k] = known
            else:
                moved.setdefault(row.tobytes(), (row, []))[1].append(k)
        self.work.moved_lights += len(moved)
        if moved:
            traced = trace_shadows(
                scene, geometry, primary, [row for row, _ in moved.values()], pool, workers
            )
            for lv, (_, indices) in zip(traced, moved.values()):
                _freeze_light(lv)
                for k in indices:
                    lights[k] = lv
        primary.lights = {row.tobytes(): lights[k] for k, row in rows}
        first = primary.frame
        return ReferenceFrame(
            primitive_id=first.primitive_id,
            position=first.position,
            normal=first.normal,
            lights=lights,
            primary_rays=first.primary_rays,
        )


def hard_light_rows(scene: Scene, geometry: Geometry) -> list[tuple[int, np.ndarray]]:
    """Each hard light the frame traces, as ``(index, its (8,) float64 kernel row)``:
    exactly what its shadow rays are made from (:func:`kernels.light_rows`)."""
    from . import kernels  # numba: imported when a frame is first traced

    hard, _, _ = traced_effects(scene)
    rows = kernels.light_rows([scene.lights[k] for k in hard], geometry.soup.origin)
    return list(zip(hard, rows))


def trace_shadows(
    scene: Scene,
    geometry: Geometry,
    primary: PrimaryHits,
    rows: list[np.ndarray],
    pool: Executor | None,
    workers: int,
) -> list[LightVisibility]:
    """The visibility of hard lights of kernel rows ``rows`` from ``primary``'s hits, in
    row bands on ``pool`` (:func:`kernels.shadow_band`)."""
    from . import kernels  # numba: imported when a frame is first traced

    cam = scene.camera
    h, w = cam.height, cam.width
    lights, n = np.asarray(rows, np.float64).reshape(-1, 8), h * w
    out = (
        np.empty((len(lights), n), np.float32),
        np.empty((len(lights), n), bool),
        np.empty((len(lights), n), np.float32),
        np.empty((len(lights), n), np.int32),
    )
    intersect_fn, _, occluded16_fn = kernels.addresses()
    shadow_scene = geometry.shadow.scene_pointer()
    shadow_ids = shadow_primitive_ids(geometry.shadow)
    primitive = primary.frame.primitive_id.reshape(-1)
    kept = primary.kept

    def band_task(band):
        span = slice(band[0] * w, band[1] * w)
        return kernels.shadow_band(
            intersect_fn,
            occluded16_fn,
            shadow_scene,
            shadow_ids,
            w,
            primitive[span],
            kept.points[span],
            kept.normals[span],
            kept.magnitude[span],
            lights,
            *(a[:, span] for a in out),
        )

    rays = np.sum(run_bands(pool, band_task, row_bands(scene, pool, workers)), axis=0)
    return [
        LightVisibility(*(a[j].reshape(h, w) for a in out), int(rays[j]))
        for j in range(len(lights))
    ]


def _freeze(frame: ReferenceFrame) -> None:
    """Mark a frame's arrays read-only: later frames share them."""
    for a in (frame.primitive_id, frame.position, frame.normal):
        a.setflags(write=False)
    for lv in frame.lights:
        if isinstance(lv, LightVisibility):
            _freeze_light(lv)


def _freeze_light(lv: LightVisibility) -> None:
    for a in (lv.visibility, lv.receives, lv.occluder_distance, lv.occluder_primitive):
        a.setflags(write=False)
