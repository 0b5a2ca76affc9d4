"""Throughput of the Embree reference, next to a bare embreex loop and Mitsuba 3 on the same rays.

What is measured
----------------
One frame at ``--width`` x ``--height`` (default 1920x1080) of ``--scene``:

``bunny`` (default)
    The Stanford bunny (69,451 triangles, ``../shared/assets/meshes/stanford-bunny.obj``
    or ``--bunny PATH``) on a ground slab under one point light: the frame of issue 13.
``mesh_on_plane``
    The built-in scene (Spot the cow, 5,858 triangles, one directional light).

Rows:

``reference (N threads)``
    ``Reference(cache=None, pool=make_pool()).frame(scene)``: what ``shadowproof run``
    does for a reference frame that is not cached. Primary rays, then one shadow ray per
    pixel that faces the light (an any-hit query; the closest hit only for blocked rays),
    in one numba kernel per band of rows (``reference.kernels``), bands traced by threads.
    The Embree BVHs are built inside the timing (every frame builds its own), as in the
    issue's measurement.
``reference (1 thread)``
    The same with ``pool=None``. The ratio of the two is the gain of the threads.
``Embree packets alone (1 thr)``, ``(N thr)``
    The same rays through the reference's own Embree packet queries (``reference.embree4``:
    ``rtcIntersect16`` closest hits for the primary rays, ``rtcOccluded16`` any-hit
    queries for the shadow rays, sixteen consecutive rays to a packet, as the reference
    casts them), BVH built outside the timing, nothing else: Embree's own cost for these
    rays, on one thread and with each batch split between the tracing threads. No code
    around Embree can be faster than the second row; the line after the table compares it
    with Mitsuba 3 (whose time includes its build).
``the same, not robust``
    The same with the scenes built without ``RTC_SCENE_FLAG_ROBUST``: what Embree's fast
    mode would gain, and (the line after the table) how many answers it changes. The
    reference stays robust.

A line after the table splits one thread's reference frame into its stages
(camera-relative soup, triangle table, BVH builds, the one-pass kernel).

``bare embreex (1 thread)``
    One ``rtcore_scene.EmbreeScene`` per geometry (all triangles; shadow casters), and
    ``EmbreeScene.run(..., output=1)`` over exactly the rays the reference casts: the
    primary rays of ``reference.rays.primary_rays``, then the shadow rays derived from
    those hits by the reference's own functions (``reference.rays.surface_points`` and
    ``hard_shadow_rays``), closest-hit for all of them. Only the ``run`` calls are timed
    (no BVH build, no bookkeeping); the build time is printed separately.
``Mitsuba 3 llvm_ad_rgb`` (when ``mitsuba`` is installed: ``pip install -e '.[bench]'``)
    The same two triangle soups as ``mi.Mesh`` shapes, the same ray arrays
    (``ray_intersect_preliminary`` for the primary rays, ``ray_test`` for the shadow rays,
    ``ray.maxt`` set explicitly: the third positional argument of ``mi.Ray3f`` is time),
    with the scene (BVH) build inside the timing, as for the reference. Mitsuba's Embree
    scenes are not robust by default; the reference's are (``RTC_SCENE_FLAG_ROBUST``, as
    embreex's: robust traversal does not lose hits to rounding at edges and vertices, and
    costs time).
``Mitsuba 3, robust``
    The same with the scene's ``embree_use_robust_intersections`` on: Embree's robust
    mode, as the reference traces.

Rays counted are ``frame.primary_rays + frame.shadow_rays``; rays/s divides that by the
best-of-``--repeats`` wall time.

Run it from the repository root with the project's environment active::

    python benchmarks/bench_reference.py
    python benchmarks/bench_reference.py --scene mesh_on_plane --width 640 --height 480

It prints its figures; it asserts nothing about them.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time
from pathlib import Path

import numpy as np
from mitsuba_meshes import soup_mesh

from shadowproof import scenes
from shadowproof.reference import Reference, embree, embree4, make_pool, parallel, rays
from shadowproof.reference import frame as frame_module
from shadowproof.reference.area import soft_settings
from shadowproof.scenes import parse_scene

#: Resolution of the warm-up frame: small, just enough to run every code path once.
WARMUP_RESOLUTION = (160, 90)
#: The shared test meshes, beside the repository (../shared/assets/meshes).
DEFAULT_BUNNY = (
    Path(__file__).resolve().parents[1].parent / "shared/assets/meshes/stanford-bunny.obj"
)


def bunny_scene(mesh: Path, width: int, height: int):
    """The Stanford bunny (Y-up, turned Z-up, resting on z = 0) on a 2 x 2 x 0.02 slab,
    one point light above and beside it, the camera framing the bunny."""
    data = {
        "name": "bench_bunny_on_slab",
        "camera": {
            "position": [0.25, -0.3, 0.2],
            "target": [-0.02, 0.0, 0.08],
            "up": [0.0, 0.0, 1.0],
            "resolution": [width, height],
            "fov_y": 40,
        },
        "lights": [{"type": "point", "position": [0.3, -0.1, 0.5]}],
        "objects": [
            {
                "name": "ground",
                "mesh": {"primitive": "box", "extents": [2.0, 2.0, 0.02]},
                "transform": {"translate": [0.0, 0.0, -0.01]},
            },
            # The mesh's lowest point is y = 0.033 before turning it Z-up.
            {
                "name": "bunny",
                "mesh": {"file": str(mesh)},
                "transform": {"rotate": [[1.0, 0.0, 0.0, 90.0]], "translate": [0.0, 0.0, -0.033]},
            },
        ],
    }
    return parse_scene(data, None, allow_outside=True)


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


def reference_rays(scene, soup):
    """The rays the reference casts, as float32 arrays: the primary rays, and per hard light
    the shadow rays from the primary hits (derived by the reference's own functions).

    Returns
    -------
    primary : (origins (N, 3), directions (N, 3), tfar (N,)) float32
    shadow : list of (origins (M, 3), directions (M, 3), tfar (M,)) float32, one per light
    """
    origins, directions, tfar = rays.primary_rays(scene.camera)
    hits = embree.RayCaster(soup.triangles).intersect(origins, directions, tfar)
    seen = rays.surface_points(rays.triangle_table(soup), hits, hits.hit, directions[hits.hit])
    shadow = []
    for light in scene.lights:
        if light.is_area:
            continue
        _, o, d, t = rays.hard_shadow_rays(
            light, seen.points, seen.normals, seen.magnitude, soup.origin
        )
        shadow.append(tuple(np.ascontiguousarray(a, np.float32) for a in (o, d, t)))
    primary = tuple(np.ascontiguousarray(a, np.float32) for a in (origins, directions, tfar))
    return primary, shadow


def bare_embree(soup, primary, shadow, repeats: int) -> dict:
    """Time a bare, single-thread embreex loop over the reference's rays."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    def build(triangles):
        embree_scene = rtcore_scene.EmbreeScene()
        TriangleMesh(embree_scene, np.ascontiguousarray(triangles, np.float32))
        return embree_scene

    start = time.perf_counter()
    everything, casters = build(soup.triangles), build(soup.caster_triangles)
    # Embree builds lazily on the first query; one ray makes the build happen here.
    for s in (everything, casters):
        s.run(
            np.zeros((1, 3), np.float32),
            np.array([[0, 0, 1]], np.float32),
            dists=np.ones(1, np.float32),
            output=1,
        )
    build_s = time.perf_counter() - start
    origins, directions, tfar = primary

    def trace():
        everything.run(origins, directions, dists=tfar.copy(), output=1)
        for o, d, t in shadow:
            casters.run(o, d, dists=t.copy(), output=1)

    seconds, _ = best_of(repeats, trace)
    count = len(origins) + sum(len(o) for o, _, _ in shadow)
    return {"seconds": seconds, "rays": count, "build_s": build_s}


def mitsuba_contender(soup, primary, shadow, repeats: int, robust: bool = False) -> dict | None:
    """Time Mitsuba 3 (``llvm_ad_rgb``) on the same rays, scene build included; None if
    mitsuba is not installed. ``robust``: Mitsuba's ``embree_use_robust_intersections``
    (off by default), Embree's robust mode, which the reference always uses."""
    try:
        import drjit as dr
        import mitsuba as mi
    except ImportError:
        return None
    mi.set_variant("llvm_ad_rgb")

    def mesh(name, triangles):
        return soup_mesh(mi, name, triangles)

    def ray(o, d, t):
        r = mi.Ray3f(
            mi.Point3f(*(mi.Float(o[:, k]) for k in range(3))),
            mi.Vector3f(*(mi.Float(d[:, k]) for k in range(3))),
        )
        r.maxt = mi.Float(np.minimum(t, np.finfo(np.float32).max))  # maxt, not time
        return r

    rays_in = [ray(*primary)] + [ray(*batch) for batch in shadow]

    def trace():
        everything = mi.load_dict(
            {
                "type": "scene",
                "embree_use_robust_intersections": robust,
                "all": mesh("all", soup.triangles),
            }
        )
        casters = mi.load_dict(
            {
                "type": "scene",
                "embree_use_robust_intersections": robust,
                "casters": mesh("casters", soup.caster_triangles),
            }
        )
        first = everything.ray_intersect_preliminary(rays_in[0])
        blocked = [casters.ray_test(r) for r in rays_in[1:]]
        dr.eval(first.t, first.prim_index, *blocked)
        dr.sync_thread()
        return first, blocked

    seconds, (first, blocked) = best_of(repeats, trace)
    count = len(primary[0]) + sum(len(o) for o, _, _ in shadow)
    return {
        "seconds": seconds,
        "rays": count,
        "threads": dr.thread_count(),
        "primary_hits": int(np.count_nonzero(np.isfinite(np.asarray(first.t)))),
        "blocked": [int(np.count_nonzero(np.asarray(b))) for b in blocked],
    }


def embree_floor(
    soup, primary, shadow, repeats: int, pool=None, workers: int = 1, robust: bool = True
) -> dict:
    """Time Embree alone on the same rays, through the reference's own packet queries
    (``reference.embree4``: ``rtcIntersect16`` closest hits of the primary rays,
    ``rtcOccluded16`` any-hit queries of the shadow rays); no BVH build, no ray making, no
    bookkeeping. With ``pool``, ``workers`` threads each take an equal share of every batch.
    The floor the reference stands on: no code around Embree can be faster than this.
    ``robust=False`` builds the scenes without ``RTC_SCENE_FLAG_ROBUST`` (Embree's faster
    mode); the answers it changes are counted in ``changed``."""
    scenes_ = [
        embree.TriangleScene(soup.triangles, robust=robust),
        embree.TriangleScene(soup.caster_triangles, robust=robust),
    ]
    address = embree.embree().address
    n = len(primary[0])
    out = (
        np.empty(n, np.float32),
        np.empty(n, np.int32),
        np.empty(n, np.float32),
        np.empty(n, np.float32),
    )
    blocked = [np.empty(len(o), bool) for o, _, _ in shadow]

    def shares(count: int) -> list[slice]:
        edges = np.linspace(0, count, workers + 1).round().astype(int)
        return [slice(int(lo), int(hi)) for lo, hi in zip(edges[:-1], edges[1:]) if hi > lo]

    calls = []  # (function, arguments): one per share of each batch
    for span in shares(n):
        calls.append(
            (
                embree4.intersect_rays,
                (
                    address["rtcIntersect16"],
                    scenes_[0].pointer,
                    *(a[span] for a in primary),
                    *(a[span] for a in out),
                ),
            )
        )
    for (o, d, t), b in zip(shadow, blocked):
        for span in shares(len(o)):
            calls.append(
                (
                    embree4.occluded_rays,
                    (
                        address["rtcOccluded16"],
                        scenes_[1].pointer,
                        o[span],
                        d[span],
                        t[span],
                        b[span],
                    ),
                )
            )

    def trace():
        if pool is None:
            for fn, args in calls:
                fn(*args)
        else:
            for f in [pool.submit(fn, *args) for fn, args in calls]:
                f.result()

    trace()  # compiles the kernels, outside the timing
    seconds, _ = best_of(repeats, trace)
    return {
        "seconds": seconds,
        "rays": n + sum(len(o) for o, _, _ in shadow),
        "answers": (out[1].copy(), out[0].copy(), [b.copy() for b in blocked]),
    }


def changed_answers(a: dict, b: dict) -> str:
    """How many primary hits (their triangle; their distance) and shadow answers differ
    between two floor runs. Of the rays that hit another triangle: those at the same
    distance to 1e-6 (a tie on a shared edge or vertex), those ``b`` found farther away
    (through the crack between two triangles, to what lies behind them; how much farther
    is printed), and those ``a`` hit and ``b`` missed."""
    (prim_a, dist_a, blocked_a), (prim_b, dist_b, blocked_b) = a["answers"], b["answers"]
    other = prim_a != prim_b
    both = other & (prim_a >= 0) & (prim_b >= 0)
    tie = both & (np.abs(dist_b - dist_a) <= 1e-6 * dist_a)
    behind = both & (dist_b > dist_a * (1 + 1e-6))
    lost = other & (prim_a >= 0) & (prim_b < 0)
    farther = ", ".join(f"{x:.2g}" for x in np.sort(dist_b[behind] - dist_a[behind]))
    shadow = sum(int(np.count_nonzero(x != y)) for x, y in zip(blocked_a, blocked_b))
    return (
        f"{np.count_nonzero(other)} primary rays hit another triangle "
        f"({np.count_nonzero(tie)} at the same distance, {np.count_nonzero(behind)} "
        f"through a crack to one behind it, farther by {farther or '-'}; "
        f"{np.count_nonzero(lost)} hit nothing), "
        f"{np.count_nonzero(dist_a != dist_b)} another distance; "
        f"{shadow} shadow rays answered otherwise"
    )


def stage_profile(scene, repeats: int) -> dict:
    """Where one thread's reference frame goes, stage by stage (best of ``repeats`` each):
    the camera-relative soup, the triangle table, the Embree BVH builds, and the one-pass
    kernel (camera rays, primary queries, hit points, shadow rays and their queries)."""
    soft = soft_settings(scene.reference)
    stages = {}

    def stage(name, fn):
        seconds, result = best_of(repeats, fn)
        stages[name] = seconds
        return result

    soup, everything, shadow = stage("soup", lambda: parallel.casters_for(scene))
    table = stage("triangle table", lambda: rays.triangle_table(soup))

    geometries = {id(c): c.triangles for c in (everything, shadow)}.values()
    stage("BVH builds", lambda: [embree.TriangleScene(t) for t in geometries])
    n = scene.camera.width * scene.camera.height
    lights = len(frame_module.hard_lights(scene))
    stage(
        "trace_band",
        lambda: frame_module.trace_rows(
            scene,
            everything,
            shadow,
            soup,
            table,
            (0, scene.camera.height),
            frame_module.FrameArrays.empty(n, lights),
            soft,
        ),
    )
    return stages


def faster(a: dict | None, b: dict | None) -> dict | None:
    """The quicker of two timings of one contender (None: not run)."""
    if a is None or b is None:
        return a or b
    return a if a["seconds"] <= b["seconds"] else b


def time_reference(scene, pool, repeats: int) -> dict:
    reference = Reference(cache=None, pool=pool)
    reference.frame(with_resolution(scene, *WARMUP_RESOLUTION))  # warm the code paths
    seconds, frame = best_of(repeats, lambda: reference.frame(scene))
    blocked = [
        int(np.count_nonzero((lv.visibility == 0.0) & lv.receives))
        for lv in frame.lights
        if lv is not None
    ]
    return {
        "seconds": seconds,
        "rays": frame.primary_rays + frame.shadow_rays,
        "primary": frame.primary_rays,
        "shadow": frame.shadow_rays,
        "primary_hits": int(frame.hit.sum()),
        "blocked": blocked,
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--scene",
        choices=["bunny", "mesh_on_plane"],
        default="bunny",
        help="the frame traced (default bunny)",
    )
    parser.add_argument(
        "--bunny",
        type=Path,
        default=DEFAULT_BUNNY,
        help=f"the Stanford bunny mesh (default {DEFAULT_BUNNY})",
    )
    parser.add_argument("--width", type=int, default=1920, help="frame width (default 1920)")
    parser.add_argument("--height", type=int, default=1080, help="frame height (default 1080)")
    parser.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="timed repeats per row; the best is reported (default 3)",
    )
    args = parser.parse_args(argv)

    if args.scene == "bunny":
        scene = bunny_scene(args.bunny, args.width, args.height)
    else:
        scene = with_resolution(scenes.resolve_scene(args.scene), args.width, args.height)
    workers = embree.default_workers()
    pool = make_pool()
    try:
        threaded = time_reference(scene, pool, args.repeats)
    finally:
        if pool is not None:
            pool.shutdown()
    single = time_reference(scene, None, args.repeats)
    soup = scene.camera_relative_soup()
    primary, shadow = reference_rays(scene, soup)
    bare = bare_embree(soup, primary, shadow, args.repeats)
    floor = embree_floor(soup, primary, shadow, args.repeats)
    pool = make_pool()
    try:
        floor_threads = embree_floor(soup, primary, shadow, args.repeats, pool, workers)
        fast_threads = embree_floor(
            soup, primary, shadow, args.repeats, pool, workers, robust=False
        )
    finally:
        if pool is not None:
            pool.shutdown()
    stages = stage_profile(scene, args.repeats)
    # Dr.Jit keeps freed memory for later arrays, so a contender run after another finds
    # its memory ready: each Mitsuba row is run twice, in turn, and its best kept.
    mitsuba = mitsuba_robust = None
    for _ in range(2):
        mitsuba = faster(mitsuba, mitsuba_contender(soup, primary, shadow, args.repeats))
        mitsuba_robust = faster(
            mitsuba_robust, mitsuba_contender(soup, primary, shadow, args.repeats, robust=True)
        )

    print(
        f"scene {scene.name}: {scene.triangle_count} triangles, {args.width}x{args.height}, "
        f"{threaded['primary']} primary + {threaded['shadow']} shadow rays; "
        f"best of {args.repeats}"
    )
    print(
        f"{workers} tracing threads (CPU affinity); {os.cpu_count()} CPUs; "
        f"{platform.processor() or platform.machine()}; "
        f"{workers * parallel.BANDS_PER_WORKER} row bands; load average "
        f"{os.getloadavg()[0]:.1f}"
    )
    if bare["rays"] != threaded["rays"]:
        print(f"warning: the bare loop cast {bare['rays']} rays, the reference {threaded['rays']}")
    print()
    header = f"{'':28s} {'rays':>10s} {'ms':>9s} {'Mrays/s':>9s} {'vs bare':>8s}"
    print(header)
    print("-" * len(header))
    rows = [
        (f"reference ({workers} threads)", threaded),
        ("reference (1 thread)", single),
        ("bare embreex (1 thread)", bare),
        ("Embree packets alone (1 thr)", floor),
        (f"Embree packets alone ({workers} thr)", floor_threads),
        (f"  the same, not robust ({workers})", fast_threads),
    ]
    if mitsuba is not None:
        rows.append((f"Mitsuba 3 llvm_ad_rgb ({mitsuba['threads']} thr)", mitsuba))
        rows.append((f"Mitsuba 3, robust ({mitsuba['threads']} thr)", mitsuba_robust))
    bare_rate = bare["rays"] / bare["seconds"]
    for label, row in rows:
        rate = row["rays"] / row["seconds"]
        print(
            f"{label:28s} {row['rays']:>10d} {row['seconds'] * 1e3:>9.1f} "
            f"{rate / 1e6:>9.2f} {rate / bare_rate:>7.2f}x"
        )
    print()
    print(
        f"thread gain (1 thread / {workers} threads): "
        f"{single['seconds'] / threaded['seconds']:.2f}x"
    )
    print(
        f"bare embreex BVH build (both geometries, not in its row): {bare['build_s'] * 1e3:.1f} ms"
    )
    print(
        "where one thread's reference frame goes (best of each stage): "
        + ", ".join(f"{name} {seconds * 1e3:.1f} ms" for name, seconds in stages.items())
    )
    print(
        f"trace_band / Embree packets alone (1 thread): "
        f"{stages['trace_band'] / floor['seconds']:.2f}x (trace_band also makes the rays, "
        f"reconstructs the hits and writes the frame)"
    )
    print(
        f"Embree packets alone, thread gain: "
        f"{floor['seconds'] / floor_threads['seconds']:.2f}x; without "
        f"RTC_SCENE_FLAG_ROBUST {floor_threads['seconds'] / fast_threads['seconds']:.2f}x "
        f"faster, and {changed_answers(floor_threads, fast_threads)}"
    )
    if mitsuba is None:
        print("Mitsuba 3: not installed (pip install -e '.[bench]')")
        return
    print(
        f"reference / Mitsuba 3 ray rate: {mitsuba['seconds'] / threaded['seconds']:.3f} "
        f"({workers} threads), {mitsuba['seconds'] / single['seconds']:.3f} (1 thread)"
    )
    print(
        f"Embree packets alone ({workers} threads, robust, no build) / Mitsuba 3 ray rate: "
        f"{mitsuba['seconds'] / floor_threads['seconds']:.3f} (Mitsuba's time includes its "
        f"BVH build, the floor's does not): above what any code around embreex's Embree "
        f"could reach"
    )
    print(
        f"reference / Mitsuba 3 with robust intersections (Embree's robust mode, which the "
        f"reference uses): {mitsuba_robust['seconds'] / threaded['seconds']:.3f} "
        f"({workers} threads)"
    )
    print(
        f"same answers: primary hits {threaded['primary_hits']} (reference) vs "
        f"{mitsuba['primary_hits']} (Mitsuba); blocked shadow rays {threaded['blocked']} vs "
        f"{mitsuba['blocked']}"
    )


if __name__ == "__main__":
    main()
