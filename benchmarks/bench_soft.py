"""Soft shadows: adaptive against uniform reference sampling, and the techniques' accuracy.

What is measured
----------------
0. **Against Mitsuba 3 at equal error** (issue 13; skipped with ``--skip-equal-error``,
   alone with ``--equal-error-only``). ``soft_contact`` at ``--equal-error-size``
   (default 640x480): the adaptive reference (target s = 0.01, a thread per core, primary
   rays and BVH builds timed; its numba kernels compiled or loaded from numba's cache on a
   32x24 frame first, as Mitsuba's kernels are cached by its searching render) against
   Mitsuba 3 ``llvm_ad_rgb`` rendering the same visibility with uniform light sampling
   (:func:`mitsuba_uniform`) at the first block count whose maximum standard error is at
   most the adaptive run's; Mitsuba renders that count again without the per-block
   checks, and that render is the one compared.
1. **Reference rays at equal error.** For each soft scene (at ``--size``, default 160x120)
   the adaptive reference is traced with its defaults (16 initial samples, target
   s = 0.01, cap 4096); then uniform sampling of the same light, with another seed, is
   traced up to ``--uniform-cap`` samples per pixel, and the shadow rays are counted at
   every count in steps of 16. ``uniform rays`` is the count at the smallest number of
   samples per pixel whose maximum standard error is at most the adaptive run's target;
   ``ratio`` divides it by the adaptive run's rays. ``MAD`` is the mean absolute
   difference of the two references over the receiving pixels.
2. **Techniques.** ``shadow_map`` (hard, ``pcf=1``), ``shadow_map`` with PCF kernels
   (``pcf=5`` and ``9``) and ``pcss``, all at ``resolution=1024``, scored against the
   adaptive reference at the scene's own camera resolution: ``penumbra_mae``, ``ssim``
   and the median GPU time of one frame (GL timer query; on llvmpipe a CPU rasteriser).

Run it from the repository root with the project's environment active::

    python benchmarks/bench_soft.py
    python benchmarks/bench_soft.py --scenes soft_contact --size 96 72
    python benchmarks/bench_soft.py --equal-error-only

It prints its figures; it asserts nothing about them.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np
from mitsuba_meshes import soup_mesh

from shadowproof import scenes
from shadowproof.harness.scoring import soft
from shadowproof.raster import registry
from shadowproof.raster.context import describe, get_context
from shadowproof.raster.gpu_scene import GPUScene
from shadowproof.reference import Reference, make_pool, rays
from shadowproof.reference.area import DEFAULT_MAX_SAMPLES, DEFAULT_TARGET_STDERR
from shadowproof.reference.area_convergence import uniform_error_curve
from shadowproof.reference.area_sampling import (
    BLOCK_SAMPLES,
    _orthonormal_basis,
    _ratio_estimate,
    emitter_normal,
)

#: The equal-error comparison of issue 13: soft_contact at 640x480, target s = 0.01.
EQUAL_ERROR_SCENE = "soft_contact"
EQUAL_ERROR_SIZE = (640, 480)
#: The frame traced once before the timed adaptive references (kernels compiled).
WARM_UP_SIZE = (32, 24)
#: Light samples per pixel that Mitsuba traces per kernel launch (one block of 16): 4.9 M
#: shadow rays per launch at 640x480.
MITSUBA_BATCH_SPP = BLOCK_SAMPLES
SOFT_SCENES = ("soft_wide_penumbra", "soft_contact", "soft_sphere_light")
TECHNIQUES = (
    ("shadow_map (hard)", "shadow_map", {"resolution": 1024}),
    ("shadow_map pcf=5", "shadow_map", {"resolution": 1024, "pcf": 5}),
    ("shadow_map pcf=9", "shadow_map", {"resolution": 1024, "pcf": 9}),
    ("pcss", "pcss", {"resolution": 1024}),
)


def reference_rays(names, size, uniform_cap):
    print(
        f"{'scene':20s} {'penumbra':>8s} {'adaptive rays':>14s} {'max s':>7s} "
        f"{'uniform spp':>11s} {'uniform rays':>13s} {'ratio':>6s} {'MAD':>8s} "
        f"{'t adapt':>8s} {'t unif':>7s}"
    )
    for name in names:
        scene = scenes.load_builtin(name)
        scene = dataclasses.replace(
            scene, camera=dataclasses.replace(scene.camera, resolution=tuple(size))
        )
        start = time.perf_counter()
        frame = Reference().frame(scene)
        t_adaptive = time.perf_counter() - start
        lv = frame.lights[0]
        start = time.perf_counter()
        curve = uniform_error_curve(scene, frame, 0, uniform_cap, seed=scene.reference.seed + 1)
        t_uniform = time.perf_counter() - start
        k = curve.needed(DEFAULT_TARGET_STDERR)
        scored = lv.receives
        penumbra = float((scored & (lv.visibility > 0) & (lv.visibility < 1)).sum() / scored.sum())
        mad = float(np.abs(curve.visibility[scored] - lv.visibility[scored]).mean())
        spp = f"{curve.samples_per_pixel[k]}" if k is not None else f">{uniform_cap}"
        rays = curve.shadow_rays[k] if k is not None else curve.shadow_rays[-1]
        ratio = f"{rays / lv.shadow_rays:.1f}" + ("" if k is not None else "+")
        print(
            f"{name:20s} {penumbra:8.3f} {lv.shadow_rays:14d} {lv.max_stderr:7.4f} "
            f"{spp:>11s} {rays:13d} {ratio:>6s} {mad:8.5f} {t_adaptive:7.1f}s "
            f"{t_uniform:6.1f}s"
        )


def mitsuba_uniform(scene, max_spp: int, target: float | None, seed: int = 1) -> dict | None:
    """Mitsuba 3 (``llvm_ad_rgb``) renders the direct-light visibility of the scene's disk
    light with uniform light sampling; None if mitsuba is not installed.

    The same primary rays as the reference (``reference.rays.primary_rays``), the scene's
    two triangle soups as ``mi.Mesh`` shapes (all triangles; shadow casters), built inside
    the timing. Per pixel, blocks of 16 samples uniform over the disk (Mitsuba's
    ``square_to_uniform_disk_concentric`` on its ``PCG32``), one ``ray_test`` each from the
    hit point offset along the camera-facing normal (Mitsuba's ``RayEpsilon``), weights ``G``
    and the ratio estimator's running sums as in ``reference.area``, accumulated on Mitsuba's
    side (``scatter_reduce``). With ``target`` set, the per-pixel standard error is computed
    after every block and the render stops at the first count whose maximum over receiving
    pixels is at most ``target`` (those checks are inside the timing); without, it renders
    exactly ``max_spp``.

    Returns ``seconds`` (wall, build included), ``spp`` (samples per pixel rendered),
    ``max_stderr`` at that count, ``shadow_rays``, ``threads``, ``visibility`` (H, W).
    """
    try:
        import drjit as dr
        import mitsuba as mi
    except ImportError:
        return None
    mi.set_variant("llvm_ad_rgb")
    light = scene.lights[0]
    if not (light.is_area and light.shape == "disk"):
        raise ValueError(f"{scene.name}: the Mitsuba comparison needs a disk light")
    soup = scene.camera_relative_soup()
    width, height = scene.camera.resolution
    origins, directions, tfar = (
        np.ascontiguousarray(a, np.float32) for a in rays.primary_rays(scene.camera)
    )
    centre = np.asarray(light.position, np.float64) - soup.origin
    n_light = emitter_normal(light)
    e1, e2 = (e[0] for e in _orthonormal_basis(n_light[None]))
    npix = width * height

    def mesh(name, triangles):
        return soup_mesh(mi, name, triangles)

    def vec(a):
        return mi.Vector3f(*(mi.Float(a[:, k]) for k in range(3)))

    start = time.perf_counter()
    everything = mi.load_dict({"type": "scene", "all": mesh("all", soup.triangles)})
    casters = mi.load_dict({"type": "scene", "casters": mesh("casters", soup.caster_triangles)})
    primary = mi.Ray3f(mi.Point3f(vec(origins)), vec(directions))
    primary.maxt = mi.Float(tfar)
    si = everything.ray_intersect(primary)
    hit = si.is_valid()
    normal = mi.Vector3f(dr.select(dr.dot(si.n, primary.d) > 0, -si.n, si.n))
    point = mi.Point3f(si.p)
    dr.eval(hit, normal, point)
    lanes = npix * MITSUBA_BATCH_SPP
    pixel = dr.arange(mi.UInt32, lanes) // MITSUBA_BATCH_SPP
    p = dr.gather(mi.Point3f, point, pixel)
    n = dr.gather(mi.Vector3f, normal, pixel)
    valid = dr.gather(mi.Bool, hit, pixel)
    offset = (1.0 + dr.max(dr.abs(p))) * mi.math.RayEpsilon
    o = p + n * offset
    dr.eval(p, n, valid, o)
    sampler = mi.PCG32(size=lanes, initstate=seed)
    sums = {k: dr.zeros(mi.Float, npix) for k in ("w", "wv", "w2", "w2v")}
    counts = {k: dr.zeros(mi.UInt32, npix) for k in ("weighted", "lit")}
    c, r = mi.Point3f(*map(float, centre)), float(light.radius)
    a1, a2, nl = (mi.Vector3f(*map(float, e)) for e in (e1, e2, n_light))
    spp, max_err, shadow_rays = 0, float("inf"), 0
    while spp < max_spp:
        disk = mi.warp.square_to_uniform_disk_concentric(
            mi.Point2f(sampler.next_float32(), sampler.next_float32())
        )
        x = c + r * (disk.x * a1 + disk.y * a2)
        delta = x - p
        dist2 = dr.squared_norm(delta)
        dist = dr.sqrt(dist2)
        d = delta / dist
        # dr.select, not dr.maximum: the LLVM 15 this machine has cannot select fmaximum.
        cos_point, cos_light = dr.dot(n, d), -dr.dot(d, nl)
        w = (
            dr.select(cos_point > 0.0, cos_point, 0.0)
            * dr.select(cos_light > 0.0, cos_light, 0.0)
            / dist2
        )
        live = valid & (w > 0.0)
        shadow = mi.Ray3f(o, d)
        shadow.maxt = dist * (1.0 - mi.math.ShadowEpsilon)
        lit = live & ~casters.ray_test(shadow, live)
        w = dr.select(live, w, 0.0)
        wv = dr.select(lit, w, 0.0)
        for key, value in (("w", w), ("wv", wv), ("w2", w * w), ("w2v", wv * w)):
            dr.scatter_reduce(dr.ReduceOp.Add, sums[key], value, pixel)
        dr.scatter_reduce(dr.ReduceOp.Add, counts["weighted"], mi.UInt32(live), pixel)
        dr.scatter_reduce(dr.ReduceOp.Add, counts["lit"], mi.UInt32(lit), pixel)
        shadow_rays += dr.count(live)
        dr.eval(sampler, *sums.values(), *counts.values())
        spp += MITSUBA_BATCH_SPP
        if target is not None:
            max_err = _max_stderr(spp, sums, counts)
            if max_err <= target:
                break
    dr.sync_thread()
    seconds = time.perf_counter() - start
    if target is None:
        max_err = _max_stderr(spp, sums, counts)
    with np.errstate(divide="ignore", invalid="ignore"):  # NaN where nothing is received
        vis = np.asarray(sums["wv"], np.float64) / np.asarray(sums["w"], np.float64)
    return {
        "seconds": seconds,
        "spp": spp,
        "max_stderr": max_err,
        "shadow_rays": int(shadow_rays[0]) if hasattr(shadow_rays, "__len__") else int(shadow_rays),
        "threads": dr.thread_count(),
        "visibility": vis.reshape(height, width),
    }


def _max_stderr(spp, sums, counts) -> float:
    """Largest standard error over receiving pixels, from Mitsuba's running sums."""
    weighted = np.asarray(counts["weighted"], np.int64)
    _, err, _ = _ratio_estimate(
        np.full(len(weighted), spp),
        np.asarray(counts["lit"], np.int64),
        weighted,
        *(np.asarray(sums[k], np.float64) for k in ("w", "wv", "w2", "w2v")),
    )
    err = err[weighted > 0]
    return float(err.max()) if err.size else 0.0


def equal_error(size, uniform_cap, repeats):
    """Issue 13's target: the adaptive reference against Mitsuba 3's uniform light sampling
    at the sample count that reaches the adaptive run's maximum standard error."""
    scene = scenes.load_builtin(EQUAL_ERROR_SCENE)
    scene = dataclasses.replace(
        scene, camera=dataclasses.replace(scene.camera, resolution=tuple(size))
    )
    pool = make_pool()
    try:
        reference = Reference(cache=None, pool=pool)
        # The reference's numba kernels compiled (or loaded from numba's disk cache) before
        # the timing, as Mitsuba's kernels are in its cache when its timed render runs.
        reference.frame(
            dataclasses.replace(
                scene, camera=dataclasses.replace(scene.camera, resolution=WARM_UP_SIZE)
            )
        )
        best, frame = float("inf"), None
        for _ in range(repeats):
            start = time.perf_counter()
            frame = reference.frame(scene)
            best = min(best, time.perf_counter() - start)
    finally:
        if pool is not None:
            pool.shutdown()
    lv = frame.lights[0]
    print(
        f"equal error: {scene.name} at {size[0]}x{size[1]}, target s = {DEFAULT_TARGET_STDERR}, "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    print(
        f"  adaptive reference: {best:.2f} s (best of {repeats}, primary rays and BVH builds "
        f"included), {lv.shadow_rays} shadow rays, max s = {lv.max_stderr:.4f}"
    )
    search = mitsuba_uniform(scene, uniform_cap, lv.max_stderr)
    if search is None:
        print("  Mitsuba 3: not installed (pip install -e '.[bench]')")
        return
    reached = search["max_stderr"] <= lv.max_stderr
    print(
        f"  Mitsuba 3 uniform, searching: max s = {search['max_stderr']:.4f} at "
        f"{search['spp']} spp{'' if reached else ' (the cap: not reached)'}, "
        f"{search['seconds']:.2f} s with a check after every block"
    )
    timed_run = mitsuba_uniform(scene, search["spp"], None)
    scored = lv.receives
    mad = float(np.nanmean(np.abs(timed_run["visibility"][scored] - lv.visibility[scored])))
    print(
        f"  Mitsuba 3 uniform at {timed_run['spp']} spp: {timed_run['seconds']:.2f} s "
        f"({timed_run['threads']} threads), {timed_run['shadow_rays']} shadow rays, "
        f"max s = {timed_run['max_stderr']:.4f}; MAD to the adaptive reference {mad:.5f}"
    )
    ratio = best / timed_run["seconds"]
    print(
        f"  adaptive / Mitsuba 3 time: {ratio:.3f} (target < 0.333: "
        f"{'met' if ratio < 1 / 3 and reached else 'NOT met'})"
    )


def techniques(names, repetitions):
    ctx = get_context()
    print(
        f"{'scene':20s} {'technique':18s} {'penumbra_mae':>12s} {'ssim':>7s} "
        f"{'vis_mae':>8s} {'z_fail':>7s} {'gpu ms':>8s}"
    )
    for name in names:
        scene = scenes.load_builtin(name)
        frame = Reference().frame(scene)
        lv = frame.lights[0]
        gpu_scene = GPUScene(ctx, scene)
        try:
            for label, technique, params in TECHNIQUES:
                cls = registry.get(technique)
                result = cls().render(ctx, gpu_scene, 0, cls.resolve_params(params), repetitions)
                values, _ = soft.score_soft_shadows(
                    soft.SoftShadowInputs(
                        lv.visibility,
                        lv.stderr,
                        lv.samples,
                        result.visibility,
                        frame.hit & lv.receives,
                        result.primitive_id == frame.primitive_id,
                    )
                )
                print(
                    f"{name:20s} {label:18s} {values['penumbra_mae']:12.4f} "
                    f"{values['ssim']:7.4f} {values['visibility_mae']:8.4f} "
                    f"{values['z_test_fail_rate']:7.3f} {result.timing['technique_gpu_ms']:8.2f}"
                )
        finally:
            gpu_scene.release()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", nargs="+", default=list(SOFT_SCENES))
    parser.add_argument(
        "--size",
        nargs=2,
        type=int,
        default=(160, 120),
        metavar=("W", "H"),
        help="camera resolution of the reference comparison",
    )
    parser.add_argument("--uniform-cap", type=int, default=4096)
    parser.add_argument("--repetitions", type=int, default=5)
    parser.add_argument("--skip-rays", action="store_true")
    parser.add_argument(
        "--equal-error-size",
        nargs=2,
        type=int,
        default=EQUAL_ERROR_SIZE,
        metavar=("W", "H"),
        help="resolution of the Mitsuba comparison",
    )
    parser.add_argument(
        "--equal-error-repeats",
        type=int,
        default=1,
        help="timed adaptive references; the best is reported",
    )
    parser.add_argument("--skip-equal-error", action="store_true")
    parser.add_argument("--equal-error-only", action="store_true")
    args = parser.parse_args(argv)
    if not args.skip_equal_error:
        # Before any GL context: Mitsuba's JIT (drjit) miscompiles its kernels once
        # llvmpipe's own LLVM is loaded into the process.
        equal_error(tuple(args.equal_error_size), DEFAULT_MAX_SAMPLES, args.equal_error_repeats)
        print()
        if args.equal_error_only:
            return
    info = describe(get_context())
    print(f"GL: {info['gl_renderer']} ({info['gl_version']})\n")
    if not args.skip_rays:
        reference_rays(args.scenes, tuple(args.size), args.uniform_cap)
        print()
    techniques(args.scenes, args.repetitions)


if __name__ == "__main__":
    main()
