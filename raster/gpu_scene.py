"""A scene uploaded to the GPU, and the camera pass's render target.

Geometry is uploaded camera-relative (rebased around the eye in float64, then float32)
as one unindexed triangle list, so ``gl_PrimitiveID`` of a single draw call is the
triangle's index in the scene's soup: the same ID the reference reports.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

import moderngl
import numpy as np

from shadowproof.scenes.model import Scene

from . import gl_raw
from .context import park, per_context
from .programs import load_program


class TargetPool:
    """Render targets that outlive one scene: textures and framebuffers only (nothing
    bound to a scene's programs or buffers), keyed by what they are (kind, size, format),
    made on first use and released together by :meth:`release`.

    A run hands one to each :class:`GPUScene` so that its scenes reuse the camera target
    and the light depth and moment maps of the same size instead of making them again
    (allocating a 2048x2048 depth map, or a 6144x4096 cube atlas, each scene).
    """

    def __init__(self, ctx):
        self.ctx = ctx
        self._targets = {}

    def get(self, key, make):
        if key not in self._targets:
            self._targets[key] = make()
        return self._targets[key]

    def release(self) -> None:
        park(self.ctx)
        for target in self._targets.values():
            target.release()
        self._targets.clear()


class GPUScene:
    """Vertex buffers and camera matrices of one scene on one context.

    ``oracle`` (a :class:`raster.technique.VisibilityOracle`, optional) answers exact
    visibility queries for techniques that bake it (``lightmap``'s ``bake=raytrace``).
    ``shared_targets`` (a :class:`TargetPool`, optional) holds the targets that
    :meth:`shared_target` makes, for the pool's owner to release; without one they are
    the scene's own, released with it.
    """

    def __init__(self, ctx, scene: Scene, oracle=None, shared_targets: TargetPool | None = None):
        self.ctx, self.scene, self.oracle = ctx, scene, oracle
        self.shared_targets = shared_targets
        self.soup = soup = scene.camera_relative_soup()
        normals = np.repeat(soup.normals[:, None, :], 3, axis=1)
        interleaved = np.concatenate([soup.triangles, normals], axis=2).astype(np.float32)
        self.all_buffer = ctx.buffer(np.ascontiguousarray(interleaved).tobytes())
        self.caster_buffer = ctx.buffer(np.ascontiguousarray(soup.caster_triangles).tobytes())
        self.vertex_count = 3 * len(soup.triangles)
        self.caster_vertex_count = 3 * len(soup.caster_triangles)
        tri = soup.triangles.reshape(-1, 3).astype(np.float64)
        self.bounds = np.stack([tri.min(axis=0), tri.max(axis=0)])  # camera-relative
        cam = scene.camera
        self.view_proj = cam.projection_matrix() @ cam.view_matrix()
        self._vaos = {}
        self._programs = {}
        self._targets = {}

    def program(self, name: str, defines: dict | None = None):
        """Shader program ``raster/shaders/<name>.glsl`` with ``defines``, compiled once
        per scene."""
        key = (name, tuple(sorted((defines or {}).items())))
        if key not in self._programs:
            self._programs[key] = load_program(self.ctx, name, defines)
        return self._programs[key]

    def target(self, key, make):
        """A render target kept for the scene's lifetime (created by ``make()`` once).

        Targets are reused rather than released between renders: releasing the bound
        framebuffer of a standalone context leaves GL without a valid draw framebuffer.
        """
        if key not in self._targets:
            self._targets[key] = make()
        return self._targets[key]

    def shared_target(self, key, make):
        """:meth:`target` for a target that holds only textures and framebuffers (no
        program, buffer or vertex array of this scene): kept in ``shared_targets`` when
        the scene has one, so that later scenes reuse it. Every pass clears what it
        draws into, so a reused target starts as a new one would."""
        if self.shared_targets is None:
            return self.target(key, make)
        return self.shared_targets.get(key, make)

    def camera_target(self, depth: str = "depth24") -> "CameraTarget":
        """The camera pass's target; ``depth`` is ``depth24`` or ``reversed_z``."""
        cam = self.scene.camera
        return self.shared_target(
            ("camera", depth, cam.width, cam.height),
            lambda: CameraTarget(self.ctx, cam.width, cam.height, depth),
        )

    def camera_view_proj(self, depth: str = "depth24") -> np.ndarray:
        """Camera-relative view-projection for the camera pass's depth mode."""
        if depth == "reversed_z":
            return reversed_z_projection(self.scene.camera) @ self.scene.camera.view_matrix()
        return self.view_proj

    def vao(self, program, casters_only: bool = False):
        """A vertex array binding ``program`` to the scene (cached)."""
        key = (program.glo, casters_only)
        if key not in self._vaos:
            if casters_only:
                content = [(self.caster_buffer, "3f", "in_position")]
            elif "in_normal" in program:
                content = [(self.all_buffer, "3f 3f", "in_position", "in_normal")]
            else:
                content = [(self.all_buffer, "3f 12x", "in_position")]
            self._vaos[key] = self.ctx.vertex_array(program, content)
        return self._vaos[key]

    def release(self):
        """Release every GL object made for this scene: vertex arrays, targets, programs,
        buffers (the context's parking framebuffer is bound first, never released)."""
        park(self.ctx)
        for objects in (self._vaos, self._targets, self._programs):
            for obj in objects.values():
                obj.release()
            objects.clear()
        self.all_buffer.release()
        self.caster_buffer.release()


def gl_matrix(m: np.ndarray) -> bytes:
    """A row-major float64 matrix as the column-major float32 bytes GLSL expects."""
    return np.ascontiguousarray(np.asarray(m, np.float64).T, dtype=np.float32).tobytes()


def reversed_z_projection(cam) -> np.ndarray:
    """The camera's perspective with depth reversed into [0, 1]: near -> 1, far -> 0.

    Used with glClipControl(ZERO_TO_ONE), a float32 depth buffer and the GREATER test;
    x and y are those of the standard projection, so the same pixel centres are sampled.
    """
    m = cam.projection_matrix()
    n, f = cam.near, cam.far
    m[2, 2] = n / (f - n)
    m[2, 3] = f * n / (f - n)
    return m


class CameraTarget:
    """The camera pass's framebuffer: primitive ID, visibility and texel footprint.

    ``depth="depth24"`` gives a 24-bit depth buffer with the standard projection;
    ``"reversed_z"`` a float32 depth texture for reversed-Z (see :meth:`begin`).
    """

    def __init__(self, ctx, width: int, height: int, depth: str = "depth24"):
        self.ctx, self.size, self.mode = ctx, (width, height), depth
        self.primitive = ctx.texture(self.size, 1, dtype="u4")
        self.visibility = ctx.texture(self.size, 1, dtype="f4")
        self.footprint = ctx.texture(self.size, 1, dtype="f4")
        if depth == "reversed_z":
            self.depth = ctx.depth_texture(self.size)
            gl_raw.respecify_depth32f(self.depth)
        else:
            self.depth = ctx.depth_renderbuffer(self.size)
        self.fbo = ctx.framebuffer([self.primitive, self.visibility, self.footprint], self.depth)

    def clear(self):
        self.fbo.use()
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=0.0 if self.mode == "reversed_z" else 1.0)

    def begin(self):
        """Clear and set the depth state of this target's mode (undo with :meth:`end`)."""
        self.clear()
        self.ctx.enable(moderngl.DEPTH_TEST)
        if self.mode == "reversed_z":
            gl_raw.set_zero_to_one_depth(True)
            self.ctx.depth_func = ">"

    def end(self):
        if self.mode == "reversed_z":
            gl_raw.set_zero_to_one_depth(False)
            self.ctx.depth_func = "<"

    def draw(self, vao) -> None:
        """A camera pass into this target: :meth:`begin`, render ``vao``, :meth:`end`."""
        self.begin()
        vao.render(moderngl.TRIANGLES)
        self.end()

    def read(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(primitive_id, visibility, footprint)``, (H, W) each, row 0 on top.

        ``primitive_id`` is -1 where nothing was drawn.
        """
        w, h = self.size

        def grab(texture, dtype):
            return np.frombuffer(texture.read(), dtype=dtype).reshape(h, w)[::-1]

        prim = grab(self.primitive, np.uint32).astype(np.int64) - 1
        return (
            prim.astype(np.int32),
            grab(self.visibility, np.float32).copy(),
            grab(self.footprint, np.float32).copy(),
        )

    def release(self):
        for obj in (self.fbo, self.primitive, self.visibility, self.footprint, self.depth):
            obj.release()


def _timer_query(ctx):
    """One timer query per context, reused, read 64 bits wide (:class:`gl_raw.TimerQuery`:
    moderngl's ``Query.elapsed`` reads 32 bits and clamps a pass over 4.295 s)."""
    return per_context(ctx, "timer_query_u64", gl_raw.TimerQuery)


def samples_query(ctx):
    """One samples-passed query per context, reused (moderngl cannot release queries).

    Not re-entrant: a pass counted with it must not count another inside.
    """
    return per_context(ctx, "samples_query", lambda: ctx.query(samples=True))


#: Tries of one repetition whose GPU reading cannot be right; after the last, the repetition
#: keeps its wall-clock time and no GPU time (see :func:`timed`).
TIMER_TRIES = 3
#: Room a GPU reading has over the wall clock around it, as a share of the wall clock and
#: in ms: two clocks, each read a little apart from the other and rounded its own way.
TIMER_SLACK_SHARE = 0.1
TIMER_SLACK_MS = 1.0


def _plausible(elapsed_ns: int, cpu_ms: float) -> bool:
    """Whether a timer query's reading fits inside the wall-clock interval that contains
    it (the query begins after and ends before a ``finish``), give or take
    :data:`TIMER_SLACK_SHARE` and :data:`TIMER_SLACK_MS`.

    Read 64 bits wide, llvmpipe's reading for the first timed draw of a context is the
    clock's time at the query's end (CLOCK_MONOTONIC: the machine's uptime, minutes to
    days), no special value: it fails this test like any other reading that is too long.
    """
    return elapsed_ns / 1e6 <= (1.0 + TIMER_SLACK_SHARE) * cpu_ms + TIMER_SLACK_MS


@dataclass(frozen=True)
class Reading:
    """One timed repetition of a pass (or the sum of a frame's passes).

    Attributes
    ----------
    cpu_ms : float
        Wall-clock time of the repetition's last try.
    gpu_ms : float or None
        The timer query's reading; None when it read implausibly on every try.
    implausible : (reading_ms, wall_ms) or None
        With ``gpu_ms`` None: the last try's GPU reading and its wall clock, for the note.
    """

    cpu_ms: float
    gpu_ms: float | None
    implausible: tuple[float, float] | None = None

    def __add__(self, other: "Reading") -> "Reading":
        """The frame of two passes: wall clocks summed, GPU times summed when both read
        plausibly (else None, with the first implausible pass's example)."""
        gpu = None if self.gpu_ms is None or other.gpu_ms is None else self.gpu_ms + other.gpu_ms
        return Reading(self.cpu_ms + other.cpu_ms, gpu, self.implausible or other.implausible)


def time_repetition(ctx, draw) -> Reading:
    """One repetition of ``draw`` inside a GL timer query and the wall clock, run again (up
    to :data:`TIMER_TRIES` tries in all) while the GPU reading cannot be right; never
    raises for a reading."""
    query = _timer_query(ctx)
    for _ in range(TIMER_TRIES):
        ctx.finish()
        start = time.perf_counter()
        with query:
            draw()
            ctx.finish()  # software GL renders lazily; make the work happen inside the query
        cpu_ms = (time.perf_counter() - start) * 1e3
        elapsed_ns = query.elapsed
        if _plausible(elapsed_ns, cpu_ms):
            return Reading(cpu_ms, elapsed_ns / 1e6)
    return Reading(cpu_ms, None, (elapsed_ns / 1e6, cpu_ms))


def median_or_none(values):
    """Median of the values that are not None; None when every value is."""
    kept = [v for v in values if v is not None]
    return statistics.median(kept) if kept else None


def summarize(readings: list[Reading], renderer: str) -> dict:
    """A timing dict of ``readings`` (one per repetition): see :func:`timed`."""
    cpu = [r.cpu_ms for r in readings]
    gpu = [r.gpu_ms for r in readings if r.gpu_ms is not None]
    timing = {
        "technique_gpu_ms": median_or_none(gpu),
        "technique_cpu_ms": statistics.median(cpu),
        "technique_gpu_ms_min": min(gpu, default=None),
        "technique_gpu_ms_max": max(gpu, default=None),
        "technique_cpu_ms_min": min(cpu),
        "technique_cpu_ms_max": max(cpu),
        "repetitions": len(readings),
        "gpu_timing_reliable": len(gpu) == len(readings),
    }
    if not timing["gpu_timing_reliable"]:
        bad = [r for r in readings if r.gpu_ms is None]
        reading_ms, wall_ms = bad[0].implausible
        rest = (
            f"the GPU figures are over the other {len(gpu)}" if gpu else "there are no GPU figures"
        )
        timing["gpu_timing_note"] = (
            f"{len(bad)} of {len(readings)} repetitions: the GL timer query ({renderer}) "
            f"read more than the wall clock {TIMER_TRIES} tries running (e.g. "
            f"{reading_ms:.3f} ms for {wall_ms:.3f} ms); their wall clocks are kept, {rest}"
        )
    return timing


def untimed_timing() -> dict:
    """The timing dict of an untimed render (``repetitions=0``): every figure None."""
    return {
        "technique_gpu_ms": None,
        "technique_cpu_ms": None,
        "technique_gpu_ms_min": None,
        "technique_gpu_ms_max": None,
        "technique_cpu_ms_min": None,
        "technique_cpu_ms_max": None,
        "repetitions": 0,
        "gpu_timing_reliable": True,
    }


def renderer(ctx) -> str:
    """The GL renderer's name, for timing notes."""
    return ctx.info.get("GL_RENDERER", "?")


def timed(ctx, draw, repetitions: int) -> dict:
    """Run ``draw`` ``repetitions`` times, timing each with a GL timer query and the wall clock.

    ``draw`` must not read anything back. A repetition whose GPU reading cannot be right
    (more than its wall-clock time, give or take 10 % and 1 ms) is run again, up to
    :data:`TIMER_TRIES` tries in all; after the last it keeps its wall-clock time and no
    GPU time. Nothing here raises for a reading: a render's correctness never depends on
    its timer.

    ``repetitions=0`` is an untimed render: ``draw`` runs once, with no query and no
    ``finish``, and the timing is :func:`untimed_timing`'s.

    Returns
    -------
    timing : dict
        ``technique_gpu_ms``, ``technique_cpu_ms`` (medians), ``technique_gpu_ms_min``,
        ``technique_gpu_ms_max``, ``technique_cpu_ms_min``, ``technique_cpu_ms_max`` in
        ms, ``repetitions``, and ``gpu_timing_reliable``: False when some repetition read
        implausibly on every try, and then ``gpu_timing_note``, a sentence saying how many
        of them did with an example reading and its wall clock. The CPU figures are over
        every repetition; the GPU figures over the repetitions that read plausibly only,
        and None (JSON null) when none did. Untimed: every figure None, ``repetitions`` 0,
        ``gpu_timing_reliable`` True (no reading was kept apart).
    """
    if repetitions == 0:
        draw()
        return untimed_timing()
    return summarize([time_repetition(ctx, draw) for _ in range(repetitions)], renderer(ctx))


def add_pass_timings(total: dict, **passes: dict) -> dict:
    """``total`` (a timing dict) given ``<name>_gpu_ms``, the GPU median of each of
    ``passes`` (timing dicts, by name), and reliable only if every one of them is, their
    notes added to its own (``name: note``). Changes ``total`` and returns it."""
    notes = [total["gpu_timing_note"]] if "gpu_timing_note" in total else []
    for name, timing in passes.items():
        total[f"{name}_gpu_ms"] = timing["technique_gpu_ms"]
        if not timing["gpu_timing_reliable"]:
            notes.append(f"{name.replace('_', ' ')}: {timing['gpu_timing_note']}")
    if notes:
        total["gpu_timing_reliable"] = False
        total["gpu_timing_note"] = "; ".join(notes)
    return total


#: Light type codes the shaders' ``light_type`` uniform uses.
LIGHT_TYPE_CODES = {"directional": 0, "point": 1, "spot": 2}


def set_light_uniforms(prog, gpu_scene: GPUScene, light) -> None:
    """``light_type``, ``light_vector`` (directional: unit direction towards the light;
    else the camera-relative position) and, for spots, ``spot_axis`` and ``spot_cos``."""
    prog["light_type"].value = LIGHT_TYPE_CODES[light.type]
    if light.type == "directional":
        prog["light_vector"].value = tuple(-np.asarray(light.direction, np.float64))
    else:
        prog["light_vector"].value = tuple(
            np.asarray(light.position, np.float64) - gpu_scene.soup.origin
        )
    if light.type == "spot":
        prog["spot_axis"].value = tuple(light.direction)
        prog["spot_cos"].value = float(np.cos(np.radians(light.cone_half_angle)))
