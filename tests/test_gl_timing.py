"""GL timings: timer queries read 64 bits wide, and no reading longer than the wall clock
around it reaches results.json, nor fails a render.

moderngl's ``Query.elapsed`` reads a timer query 32 bits wide: GL clamps the result, so a
pass of more than 4.295 s read exactly 2^32 - 1 ns, and ``raster.gpu_scene.timed`` took
that for a broken timer and aborted the run. Read 64 bits wide (``gl_raw.TimerQuery``),
llvmpipe's reading for the first timed draw of a context is the clock's time at the
query's end (CLOCK_MONOTONIC, the machine's uptime), which the wall-clock check refuses
like any other reading that is too long.
"""

from __future__ import annotations

import math
import time

import moderngl
import numpy as np
import pytest

from shadowproof.raster import gl_raw, gpu_scene
from shadowproof.raster.context import REQUIRED_GL_VERSION, get_context
from shadowproof.raster.light_depth import time_passes

#: The longest pass a 32-bit query result holds, in ms: 2^32 - 1 ns.
U32_LIMIT_MS = (2**32 - 1) / 1e6


@pytest.fixture
def fresh():
    """A context of its own (llvmpipe misreads a context's first timed draw), released
    after the test, the process's context made current again.

    moderngl does not switch contexts: GL calls go to whichever context is current, and a
    new context becomes current. Entering the process's context (``__enter__``, never
    exited: its exit would restore the released one) makes it current again, or every
    later test would draw into the released context.
    """
    get_context()  # first, so that PyOpenGL (gl_raw) drives EGL, as in a run
    context = moderngl.create_standalone_context(backend="egl", require=REQUIRED_GL_VERSION)
    try:
        yield context
    finally:
        context.release()
        get_context().__enter__()


#: A fragment shader whose cost is set by uniforms: ``n`` steps of a chain the compiler
#: cannot fold (llvmpipe stops any loop at 65535 iterations, so long passes take
#: instances, not steps).
HEAVY_FRAGMENT = """#version 330
uniform int n;
out vec4 c;
void main() {
    float x = gl_FragCoord.x;
    for (int i = 0; i < n; ++i) x = fract(x * 1.000173 + 0.618);
    c = vec4(x);
}
"""
#: Steps per fragment of the heavy shader: under llvmpipe's loop limit.
HEAVY_STEPS = 60000
#: The long pass's aimed length, as a share of the 32-bit limit: room for the machine (shared,
#: its load changing) to run the pass faster than the draw it was sized by.
LONG_PASS_SHARE = 1.4


def _triangle_draw(ctx, size=256, fragment=None, steps=0):
    """A draw of one full-screen triangle into a ``size`` x ``size`` framebuffer of
    ``ctx``; ``draw(instances)`` draws it that many times over itself."""
    prog = ctx.program(
        vertex_shader="#version 330\nin vec2 p; void main() { gl_Position = vec4(p, 0, 1); }",
        fragment_shader=fragment or "#version 330\nout vec4 c; void main() { c = vec4(1); }",
    )
    if steps:
        prog["n"].value = steps
    vbo = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], "f4").tobytes())
    vao = ctx.vertex_array(prog, vbo, "p")
    fbo = ctx.simple_framebuffer((size, size))
    fbo.use()
    return lambda instances=1: vao.render(moderngl.TRIANGLES, instances=instances)


def test_the_first_timed_draw_of_a_fresh_context_reads_no_more_than_its_wall_clock(fresh):
    timing = gpu_scene.timed(fresh, _triangle_draw(fresh), 3)
    # On a busy machine a repetition may still read implausibly three tries running: it is
    # then kept apart (reliable False, its wall clock kept), never reported as GPU time.
    gpu_max = timing["technique_gpu_ms_max"]
    assert gpu_max is not None or not timing["gpu_timing_reliable"]
    if gpu_max is not None:
        assert gpu_max <= 1.1 * timing["technique_cpu_ms_max"] + 1.0
        assert gpu_max < 1000.0  # not the first draw's misreading
    assert timing["repetitions"] == 3


def test_a_two_pass_frame_in_a_fresh_context_is_timed_by_its_plausible_readings(fresh):
    draw = _triangle_draw(fresh)
    timing = time_passes(fresh, draw, draw, 3)
    gpu_max = timing["technique_gpu_ms_max"]  # None only when every frame misread (load)
    assert gpu_max is not None or not timing["gpu_timing_reliable"]
    if gpu_max is not None:
        assert gpu_max <= 1.1 * timing["technique_cpu_ms_max"] + 2.0
        assert timing["shadow_pass_gpu_ms"] < 1000.0


def test_a_fresh_context_first_reading_is_its_length_or_a_clock_time_never_plausible(fresh):
    """Read 64 bits wide, the first timed draw of a context reads either its length or
    (llvmpipe) the clock's time at its end: at least the uptime before it, so far beyond
    its wall clock that the check refuses it, with no special value."""
    draw = _triangle_draw(fresh)
    query = gl_raw.TimerQuery()
    fresh.finish()
    clock_ns, start = time.monotonic_ns(), time.perf_counter()
    with query:
        draw()
        fresh.finish()
    cpu_ms = (time.perf_counter() - start) * 1e3
    reading = query.elapsed
    plausible = gpu_scene._plausible(reading, cpu_ms)
    assert plausible or reading >= clock_ns, (reading, clock_ns, cpu_ms)
    assert reading != 2**32 - 1  # no longer clamped to 32 bits


class _SpyGL:
    """PyOpenGL's ``GL`` module, but ``glGetQueryObjectui64v`` writes ``result`` after the
    real call (a value 32 bits cannot hold) and the 32-bit read is refused."""

    def __init__(self, gl, result):
        self._gl, self.result, self.calls = gl, result, []

    def __getattr__(self, name):
        return getattr(self._gl, name)

    def glGetQueryObjectui64v(self, query, pname, params):
        self.calls.append((query, pname))
        self._gl.glGetQueryObjectui64v(query, pname, params)
        params[0] = self.result

    def glGetQueryObjectuiv(self, *args):
        raise AssertionError("a timer query read 32 bits wide")


def test_the_timer_query_is_read_with_the_64_bit_call_at_full_width(fresh, monkeypatch):
    draw = _triangle_draw(fresh, size=16)
    gl, raw = gl_raw._gl()
    spy = _SpyGL(gl, 2**40 + 7)
    monkeypatch.setattr(gl_raw, "_gl", lambda: (spy, raw))
    query = gpu_scene._timer_query(fresh)
    assert isinstance(query, gl_raw.TimerQuery)
    with query:
        draw()
    assert query.elapsed == 2**40 + 7
    assert spy.calls == [(query.glo, gl.GL_QUERY_RESULT)]


@pytest.mark.slow
def test_a_pass_longer_than_32_bits_of_nanoseconds_reads_its_true_length(fresh):
    """A single 64 x 64 tile (llvmpipe times a pass by its rasterizer tiles) drawn over
    itself until the pass takes over 4.295 s: the 64-bit reading matches the wall clock;
    the same query read 32 bits wide saturates at 2^32 - 1 ns."""
    draw = _triangle_draw(fresh, size=64, fragment=HEAVY_FRAGMENT, steps=HEAVY_STEPS)
    one = gpu_scene.timed(fresh, draw, 1)  # also takes the first draw's misreading
    instances = math.ceil(LONG_PASS_SHARE * U32_LIMIT_MS / one["technique_cpu_ms"])
    timing = gpu_scene.timed(fresh, lambda: draw(instances), 1)
    if timing["technique_cpu_ms"] < 1.02 * U32_LIMIT_MS:  # the machine got faster: once more
        instances = math.ceil(
            instances * LONG_PASS_SHARE * U32_LIMIT_MS / timing["technique_cpu_ms"]
        )
        timing = gpu_scene.timed(fresh, lambda: draw(instances), 1)
    cpu_ms, gpu_ms = timing["technique_cpu_ms"], timing["technique_gpu_ms"]
    print(f"{instances} instances: GPU {gpu_ms} ms, wall clock {cpu_ms:.3f} ms")
    assert cpu_ms > U32_LIMIT_MS
    assert timing["gpu_timing_reliable"], timing.get("gpu_timing_note")
    assert U32_LIMIT_MS < gpu_ms <= cpu_ms * 1.1 + 1.0
    assert gpu_ms > 0.9 * cpu_ms  # one tile: the whole pass
    GL = gl_raw._gl()[0]
    narrow = GL.glGetQueryObjectuiv(gpu_scene._timer_query(fresh).glo, GL.GL_QUERY_RESULT)
    assert int(np.asarray(narrow).ravel()[0]) == 2**32 - 1


class _Query:
    """A timer query that reads ``readings`` (ns) in turn."""

    def __init__(self, readings):
        self.readings = list(readings)
        self.elapsed = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.elapsed = self.readings.pop(0)


class _Context:
    info = {"GL_RENDERER": "fake"}

    def finish(self):
        pass


def test_an_impossible_reading_is_measured_again_and_the_draw_repeated(monkeypatch):
    query = _Query([2**32 - 1, 250_000, 260_000, 240_000])
    monkeypatch.setattr(gpu_scene, "_timer_query", lambda ctx: query)
    draws = []
    timing = gpu_scene.timed(_Context(), lambda: draws.append(1), 3)
    assert len(draws) == 4  # the first repetition ran twice
    assert timing["technique_gpu_ms_max"] == pytest.approx(0.26)
    assert timing["technique_gpu_ms"] == pytest.approx(0.25)
    assert timing["gpu_timing_reliable"] and "gpu_timing_note" not in timing


def test_a_timer_that_never_reads_right_keeps_the_wall_clock_and_says_so(monkeypatch):
    query = _Query([6_700_000] * gpu_scene.TIMER_TRIES)  # 6.7 ms within well under 1 ms
    monkeypatch.setattr(gpu_scene, "_timer_query", lambda ctx: query)
    draws = []
    timing = gpu_scene.timed(_Context(), lambda: draws.append(1), 1)  # no exception
    assert len(draws) == gpu_scene.TIMER_TRIES
    assert timing["gpu_timing_reliable"] is False
    assert timing["technique_gpu_ms"] is None
    assert timing["technique_gpu_ms_min"] is timing["technique_gpu_ms_max"] is None
    assert 0.0 <= timing["technique_cpu_ms"] < 1000.0  # the wall clock is kept
    assert timing["repetitions"] == 1
    note = timing["gpu_timing_note"]
    assert note.startswith("1 of 1 repetitions") and "fake" in note and "6.700 ms" in note


def test_gpu_figures_are_over_the_plausible_repetitions_only(monkeypatch):
    query = _Query([300_000, *[9_000_000_000] * gpu_scene.TIMER_TRIES, 100_000])
    monkeypatch.setattr(gpu_scene, "_timer_query", lambda ctx: query)
    timing = gpu_scene.timed(_Context(), lambda: None, 3)
    assert timing["technique_gpu_ms"] == pytest.approx(0.2)  # median of 0.3 and 0.1
    assert timing["technique_gpu_ms_max"] == pytest.approx(0.3)
    assert timing["technique_cpu_ms_max"] is not None
    assert not timing["gpu_timing_reliable"]
    assert "1 of 3 repetitions" in timing["gpu_timing_note"]
    assert "9000.000 ms" in timing["gpu_timing_note"]


def test_a_frame_with_an_implausible_pass_keeps_its_wall_clock_only(monkeypatch):
    # frame 1: both passes plausible; frame 2: the shadow pass never reads right
    query = _Query([200_000, 400_000, *[2**33] * gpu_scene.TIMER_TRIES, 500_000])
    monkeypatch.setattr(gpu_scene, "_timer_query", lambda ctx: query)
    timing = time_passes(_Context(), lambda: None, lambda: None, 2)
    assert timing["technique_gpu_ms"] == pytest.approx(0.6)  # frame 1 alone
    assert timing["shadow_pass_gpu_ms"] == pytest.approx(0.2)
    assert timing["camera_pass_gpu_ms"] == pytest.approx(0.45)
    assert not timing["gpu_timing_reliable"] and "1 of 2" in timing["gpu_timing_note"]
    assert timing["repetitions"] == 2


def test_pass_timings_carry_their_reliability_into_the_total(monkeypatch):
    query = _Query([100_000, *[2**33] * gpu_scene.TIMER_TRIES])
    monkeypatch.setattr(gpu_scene, "_timer_query", lambda ctx: query)
    total = gpu_scene.timed(_Context(), lambda: None, 1)
    depth = gpu_scene.timed(_Context(), lambda: None, 1)
    gpu_scene.add_pass_timings(total, depth_pass=depth)
    assert total["depth_pass_gpu_ms"] is None
    assert not total["gpu_timing_reliable"]
    assert total["gpu_timing_note"].startswith("depth pass: 1 of 1")


def _no_query(ctx):
    raise AssertionError("an untimed render made a timer query")


def test_zero_repetitions_draw_once_untimed(monkeypatch):
    monkeypatch.setattr(gpu_scene, "_timer_query", _no_query)
    draws = []
    timing = gpu_scene.timed(_Context(), lambda: draws.append(1), 0)
    assert draws == [1]
    assert timing["repetitions"] == 0 and timing["gpu_timing_reliable"]
    assert all(timing[k] is None for k in timing if k.endswith("_ms") or "_ms_" in k)
    frame = []
    timing = time_passes(
        _Context(), lambda: frame.append("shadow"), lambda: frame.append("camera"), 0
    )
    assert frame == ["shadow", "camera"]
    assert timing["shadow_pass_gpu_ms"] is timing["technique_gpu_ms"] is None


def test_a_reading_over_32_bits_is_plausible_under_a_long_enough_wall_clock():
    assert gpu_scene._plausible(2**32 - 1, 5000.0)  # a 4.295 s pass, no special value
    assert gpu_scene._plausible(5_203_394_915, 5203.3)  # 5.2 s, read 64 bits wide
    assert not gpu_scene._plausible(233_297_054_350, 32.6)  # llvmpipe's first reading
    assert not gpu_scene._plausible(4_000_000, 1.0)  # 4 ms inside 1 ms of wall clock
