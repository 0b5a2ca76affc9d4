"""Throughput of the Embree reference, next to a bare embreex loop over the same rays.

What is measured
----------------
One frame of the built-in ``mesh_on_plane`` scene (5,858 triangles, one directional
light) at ``--width`` x ``--height`` (default 1920x1080), three ways:

``reference (pool)``
    ``Reference(cache=None, pool=make_pool()).frame(scene)``: what ``shadowproof run``
    does for a reference frame that is not cached. Primary rays, then one shadow ray per
    pixel that faces the light, split into chunks that spawned worker processes trace.
    The pool's process start-up is excluded: every worker is started (and has imported
    embreex) before the clock runs, and one small frame is traced first.
``reference (in-process)``
    The same with ``pool=None``: everything traced in this process. The ratio of the two
    is the multi-process gain.
``bare embreex``
    One ``rtcore_scene.EmbreeScene`` per geometry (all triangles; shadow casters), built
    directly from ``scene.camera_relative_soup()``, and two ``EmbreeScene.run(...,
    output=1)`` calls over exactly the rays the reference casts: the primary rays with the
    origins, directions and ``tfar`` of ``reference.rays.primary_rays``, then the shadow
    rays derived from those hits by the reference's own functions
    (``reference.rays.surface_points`` and ``hard_shadow_rays``). Only the two ``run`` calls are timed, so this is Embree's own
    single-process cost, with none of the reference's numpy bookkeeping, pickling or
    process hand-offs.

Rays counted are ``frame.primary_rays + frame.shadow_rays``; rays/s divides that by the
best-of-``--repeats`` wall time. Embree acceleration structures are built once per
geometry and process and then reused (the reference's workers keep them between chunks),
so the best of several repeats excludes building them in every row; the bare loop's
build time is printed separately.

Run it from the repository root with the project's environment active::

    python benchmarks/bench_reference.py
    python benchmarks/bench_reference.py --width 640 --height 480 --repeats 5

It prints its figures; it asserts nothing about them.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time

import numpy as np

from shadowproof import scenes
from shadowproof.reference import Reference, make_pool
from shadowproof.reference import embree, parallel, rays

#: The scene measured: the largest built-in mesh with a single hard light.
SCENE = "mesh_on_plane"
#: Resolution of the warm-up frame: small, just enough to run every code path once.
WARMUP_RESOLUTION = (160, 90)


def with_resolution(scene, width: int, height: int):
    """``scene`` with its camera set to ``width`` x ``height`` pixels."""
    camera = dataclasses.replace(scene.camera, resolution=(width, height))
    return dataclasses.replace(scene, camera=camera)


def best_of(repeats: int, fn):
    """Best wall time of ``repeats`` calls of ``fn``, in seconds, and the last result."""
    best, result = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - start)
    return best, result


def bare_primary_rays(scene):
    """The reference's primary rays (``reference.rays.primary_rays``), as float32 for Embree.

    Returns
    -------
    origins, directions : (N, 3) float32
        Camera-relative; one ray per pixel, row-major, row 0 on top.
    tfar : (N,) float32
        Searched distance: the near-to-far slab of view depth.
    """
    return tuple(np.ascontiguousarray(a, np.float32) for a in rays.primary_rays(scene.camera))


def bare_shadow_rays(scene, soup, directions, first):
    """Shadow rays from the primary hits, derived by the reference's own code.

    Parameters
    ----------
    directions : (N, 3) float64
        Primary ray directions (``reference.rays.primary_rays``).
    first : dict
        The output of ``EmbreeScene.run(..., output=1)`` for the primary rays.

    Returns
    -------
    list of (origins (M, 3) float32, directions (M, 3) float32, tfar (M,) float32)
        One entry per hard light.
    """
    hits = embree.Hits(first["tfar"], first["primID"], first["u"], first["v"])
    seen = rays.surface_points(soup, hits, hits.hit, directions[hits.hit])
    batches = []
    for light in scene.lights:
        if light.is_area:
            continue
        _, origins, d, tmax = rays.hard_shadow_rays(light, seen.points, seen.normals,
                                                    seen.magnitude, soup.origin)
        batches.append(tuple(np.ascontiguousarray(a, np.float32) for a in (origins, d, tmax)))
    return batches


def warm_pool(pool, workers: int) -> None:
    """Start every worker process and have each import embreex, before any timing.

    A ``ProcessPoolExecutor`` starts a process per submitted task while none is idle, so
    ``workers`` tasks submitted at once start them all.
    """
    futures = [pool.submit(parallel.casters_for, scenes.resolve_scene("contact_box"))
               for _ in range(workers)]
    for future in futures:
        future.result()


def bare_embree(scene, repeats: int) -> dict:
    """Time a bare, single-process embreex loop over the reference's rays."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    soup = scene.camera_relative_soup()

    def build(triangles):
        embree_scene = rtcore_scene.EmbreeScene()
        TriangleMesh(embree_scene, np.ascontiguousarray(triangles, np.float32))
        return embree_scene

    start = time.perf_counter()
    everything, casters = build(soup.triangles), build(soup.caster_triangles)
    # Embree builds lazily on the first query; one ray makes the build happen here.
    for s in (everything, casters):
        s.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32),
              dists=np.ones(1, np.float32), output=1)
    build_s = time.perf_counter() - start

    origins, directions, tfar = bare_primary_rays(scene)
    first = everything.run(origins, directions, dists=tfar.copy(), output=1)
    batches = bare_shadow_rays(scene, soup, rays.primary_rays(scene.camera)[1], first)

    def trace():
        everything.run(origins, directions, dists=tfar.copy(), output=1)
        for o, d, t in batches:
            casters.run(o, d, dists=t.copy(), output=1)

    seconds, _ = best_of(repeats, trace)
    count = len(origins) + sum(len(o) for o, _, _ in batches)
    return {"seconds": seconds, "rays": count, "build_s": build_s}


def time_reference(scene, pool, repeats: int) -> dict:
    reference = Reference(cache=None, pool=pool)
    reference.frame(with_resolution(scene, *WARMUP_RESOLUTION))  # warm the code paths
    seconds, frame = best_of(repeats, lambda: reference.frame(scene))
    return {"seconds": seconds, "rays": frame.primary_rays + frame.shadow_rays,
            "primary": frame.primary_rays, "shadow": frame.shadow_rays}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--width", type=int, default=1920, help="frame width (default 1920)")
    parser.add_argument("--height", type=int, default=1080, help="frame height (default 1080)")
    parser.add_argument("--repeats", type=int, default=3,
                        help="timed repeats per row; the best is reported (default 3)")
    args = parser.parse_args(argv)

    scene = with_resolution(scenes.resolve_scene(SCENE), args.width, args.height)
    workers = embree.default_workers()
    pool = make_pool()
    try:
        if pool is not None:
            warm_pool(pool, workers)
        pooled = time_reference(scene, pool, args.repeats)
    finally:
        if pool is not None:
            pool.shutdown()
    inprocess = time_reference(scene, None, args.repeats)
    bare = bare_embree(scene, args.repeats)

    print(f"scene {SCENE}: {scene.triangle_count} triangles, {args.width}x{args.height}, "
          f"{pooled['primary']} primary + {pooled['shadow']} shadow rays; "
          f"best of {args.repeats}")
    print(f"{workers} worker processes (CPU affinity); {os.cpu_count()} CPUs; "
          f"{platform.processor() or platform.machine()}; "
          f"{workers * parallel.BANDS_PER_WORKER} row bands")
    if bare["rays"] != pooled["rays"]:
        print(f"warning: the bare loop cast {bare['rays']} rays, the reference {pooled['rays']}")
    print()
    header = f"{'':24s} {'rays':>10s} {'ms':>9s} {'Mrays/s':>9s} {'vs bare':>8s}"
    print(header)
    print("-" * len(header))
    for label, row in (("reference (pool)", pooled), ("reference (in-process)", inprocess),
                       ("bare embreex (1 proc)", bare)):
        rate = row["rays"] / row["seconds"]
        bare_rate = bare["rays"] / bare["seconds"]
        print(f"{label:24s} {row['rays']:>10d} {row['seconds'] * 1e3:>9.1f} "
              f"{rate / 1e6:>9.2f} {rate / bare_rate:>7.2f}x")
    print()
    print(f"multi-process gain (pool / in-process): "
          f"{inprocess['seconds'] / pooled['seconds']:.2f}x")
    print(f"bare embreex BVH build (both geometries, not in the times above): "
          f"{bare['build_s'] * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
