"""An animated scene's reference, traced cold, with and without reuse between frames.

    python benchmarks/bench_animation.py [--scene anim_sunset] [--repeats 3] [--threads N]

What is measured
----------------
Every frame of ``--scene`` (default ``anim_sunset``: the camera holds while the sun
sinks over 16 frames) traced with no cache, as a cold ``shadowproof run`` traces them:

``still frame``
    Frame 0 alone, ``Reference(cache=None, pool).frame(scene.frame(0))``: one still
    scene's ``reference_ms``.
``sequence, no reuse``
    Every frame traced whole, one after another (``SequenceTracer(reuse=False)``): what
    the reference did before frames reused anything.
``sequence, reuse``
    ``Reference.sequence``: a frame whose soup (objects and camera position) equals the
    previous one's reuses its BVHs and triangle table; one whose camera also equals it
    reuses the primary hits and traces only the shadow rays of the lights that moved
    (``reference.sequence``; every frame bit-identical to tracing it alone,
    ``tests/test_animation_reuse.py``).

A sequence's time is the sum of its frames' ``reference_ms``: an animated case's
``timing.reference_ms``. The ratio printed is that against ``frames x still frame``
(issue 27's bound for ``anim_sunset``: at most 0.6). The reused sequence's time is split
into geometry (soup keys, the one BVH build), frames traced whole (primary work: camera
rays, hit points, and the shadow rays cast in the same pass) and frames made from reused
hits (shadow rays alone); a frame from reused hits whose one light moved costs its shadow
rays, so a whole frame is that and the rest, its primary work.

Last, the sequence is stored in a fresh cache (a temporary folder) and the bytes its
entries take are printed against its frames stored whole (frame 0's entry, which holds
everything, times the frames): a frame whose primary hits are those of the entry before
it is stored without them (``reference.cache``), and read back bit for bit.

Each configuration is timed ``--repeats`` times, interleaved so that they share the
machine's load, and the best is printed, wall and CPU (all threads) seconds. The numba
kernels are compiled or loaded from their cache before any timing. It prints its
figures; it asserts nothing about them.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from shadowproof import scenes
from shadowproof.reference import Reference, ReferenceCache, SequenceTracer, make_pool
from shadowproof.reference.embree import default_workers


def timed(fn):
    """(wall ms, CPU ms of every thread, result) of one call of ``fn``."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = fn()
    return (time.perf_counter() - wall) * 1e3, (time.process_time() - cpu) * 1e3, result


def trace_sequence(reference: Reference, scene, reuse: bool):
    """Every frame of ``scene`` traced cold; (sum of reference_ms, the tracer's work)."""
    tracer = SequenceTracer(reuse=reuse)
    total = sum(frame.reference_ms for frame in reference.sequence(scene, tracer))
    return total, tracer.work


def measure(scene, pool, repeats: int) -> dict:
    """Best wall and CPU ms of each configuration over ``repeats`` interleaved rounds."""
    reference = Reference(cache=None, pool=pool)
    runs = {
        "still frame": lambda: (reference.frame(scene.frame(0)).reference_ms, None),
        "sequence, no reuse": lambda: trace_sequence(reference, scene, reuse=False),
        "sequence, reuse": lambda: trace_sequence(reference, scene, reuse=True),
    }
    best = {name: {"ms": float("inf"), "cpu_ms": float("inf")} for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            _, cpu, (ms, work) = timed(run)
            if ms < best[name]["ms"]:
                best[name].update(ms=ms, work=work)
            best[name]["cpu_ms"] = min(best[name]["cpu_ms"], cpu)
    return best


def cache_bytes(scene, pool) -> tuple[int, int, float]:
    """(bytes of the sequence's cache entries, bytes of frame 0's entry times the frames,
    ms to read every frame back), the frames read back checked bit for bit."""
    with tempfile.TemporaryDirectory() as folder:
        traced = list(Reference(ReferenceCache(Path(folder)), pool).sequence(scene))
        store = ReferenceCache(Path(folder))
        sizes = [store.path(f.cache["key"]).stat().st_size for f in traced]
        start = time.perf_counter()
        again = list(Reference(store, pool).sequence(scene))
        read_ms = (time.perf_counter() - start) * 1e3
        for a, b in zip(traced, again):
            assert b.cache["status"] == "hit"
            for name in ("primitive_id", "position", "normal"):
                assert getattr(a, name).tobytes() == getattr(b, name).tobytes()
            for la, lb in zip(a.lights, b.lights):
                assert la.visibility.tobytes() == lb.visibility.tobytes()
    return sum(sizes), sizes[0] * len(sizes), read_ms


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="anim_sunset", help="an animated built-in scene")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=default_workers())
    args = parser.parse_args()
    scene = scenes.load_builtin(args.scene)
    if scene.animation is None:
        parser.error(f"{args.scene} is a still scene; name an animated one")
    pool = make_pool(args.threads)
    warm = Reference(cache=None, pool=pool)
    list(warm.sequence(scene))  # numba kernels compiled or loaded, outside the timing
    best = measure(scene, pool, args.repeats)
    frames, cam = scene.frame_count, scene.camera
    print(
        f"{args.scene}: {frames} frames of {cam.width}x{cam.height}, "
        f"{len(scene.lights)} light(s), {args.threads} thread(s), cold (no cache), "
        f"best of {args.repeats}"
    )
    still = best["still frame"]
    print(f"{'':28} {'ms':>9} {'CPU ms':>9} {'/ frames x still':>17}")
    for name in ("still frame", "sequence, no reuse", "sequence, reuse"):
        row = best[name]
        ratio = "" if name == "still frame" else f"{row['ms'] / (frames * still['ms']):.2f}x"
        print(f"{name:28} {row['ms']:9.1f} {row['cpu_ms']:9.1f} {ratio:>17}")
    reuse, plain = best["sequence, reuse"], best["sequence, no reuse"]
    work = reuse["work"]
    print(
        f"sequence with reuse / {frames} x still frame: "
        f"{reuse['ms'] / (frames * still['ms']):.2f}x "
        f"(CPU {reuse['cpu_ms'] / (frames * still['cpu_ms']):.2f}x); "
        f"against no reuse {reuse['ms'] / plain['ms']:.2f}x"
    )
    print(
        f"reuse split: geometry {work.geometry_ms:.1f} ms ({work.builds} build(s)); "
        f"primary work {work.whole_ms:.1f} ms ({work.whole} frame(s) traced whole, their "
        f"shadow rays included); shadow rays {work.lights_only_ms:.1f} ms "
        f"({work.lights_only} frame(s) from reused hits, {work.moved_lights} light(s) "
        f"traced again)"
    )
    if work.lights_only:
        shadow = work.lights_only_ms / work.lights_only
        print(
            f"per frame: traced whole {work.whole_ms / work.whole:.1f} ms, from reused hits "
            f"{shadow:.1f} ms (its shadow rays); so a whole frame is about "
            f"{work.whole_ms / work.whole - shadow:.1f} ms primary work (camera rays, hits, "
            f"points) and {shadow:.1f} ms shadow rays"
        )
    stored, whole, read_ms = cache_bytes(scene, pool)
    print(
        f"cache: {stored / 2**20:.1f} MiB for the {frames} frames, against "
        f"{whole / 2**20:.1f} MiB stored whole ({stored / whole:.2f}x); read back in "
        f"{read_ms:.0f} ms, bit for bit"
    )
    if pool is not None:
        pool.shutdown()


if __name__ == "__main__":
    main()
