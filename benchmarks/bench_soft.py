"""Soft shadows: adaptive against uniform reference sampling, and the techniques' accuracy.

What is measured
----------------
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

It prints its figures; it asserts nothing about them.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from shadowproof import scenes
from shadowproof.harness import soft
from shadowproof.raster import registry
from shadowproof.raster.context import describe, get_context
from shadowproof.raster.gpu_scene import GPUScene
from shadowproof.reference import Reference
from shadowproof.reference.area import DEFAULT_TARGET_STDERR, uniform_error_curve

SOFT_SCENES = ("soft_wide_penumbra", "soft_contact", "soft_sphere_light")
TECHNIQUES = (("shadow_map (hard)", "shadow_map", {"resolution": 1024}),
              ("shadow_map pcf=5", "shadow_map", {"resolution": 1024, "pcf": 5}),
              ("shadow_map pcf=9", "shadow_map", {"resolution": 1024, "pcf": 9}),
              ("pcss", "pcss", {"resolution": 1024}))


def reference_rays(names, size, uniform_cap):
    print(f"{'scene':20s} {'penumbra':>8s} {'adaptive rays':>14s} {'max s':>7s} "
          f"{'uniform spp':>11s} {'uniform rays':>13s} {'ratio':>6s} {'MAD':>8s} "
          f"{'t adapt':>8s} {'t unif':>7s}")
    for name in names:
        scene = scenes.load_builtin(name)
        scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera,
                                                                      resolution=tuple(size)))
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
        print(f"{name:20s} {penumbra:8.3f} {lv.shadow_rays:14d} {lv.max_stderr:7.4f} "
              f"{spp:>11s} {rays:13d} {ratio:>6s} {mad:8.5f} {t_adaptive:7.1f}s "
              f"{t_uniform:6.1f}s")


def techniques(names, repetitions):
    ctx = get_context()
    print(f"{'scene':20s} {'technique':18s} {'penumbra_mae':>12s} {'ssim':>7s} "
          f"{'vis_mae':>8s} {'z_fail':>7s} {'gpu ms':>8s}")
    for name in names:
        scene = scenes.load_builtin(name)
        frame = Reference().frame(scene)
        lv = frame.lights[0]
        gpu_scene = GPUScene(ctx, scene)
        try:
            for label, technique, params in TECHNIQUES:
                cls = registry.get(technique)
                result = cls().render(ctx, gpu_scene, 0, cls.resolve_params(params), repetitions)
                values, _ = soft.score_soft_shadows(soft.SoftShadowInputs(
                    lv.visibility, lv.stderr, lv.samples, result.visibility,
                    frame.hit & lv.receives, result.primitive_id == frame.primitive_id))
                print(f"{name:20s} {label:18s} {values['penumbra_mae']:12.4f} "
                      f"{values['ssim']:7.4f} {values['visibility_mae']:8.4f} "
                      f"{values['z_test_fail_rate']:7.3f} {result.timing['technique_gpu_ms']:8.2f}")
        finally:
            gpu_scene.release()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", nargs="+", default=list(SOFT_SCENES))
    parser.add_argument("--size", nargs=2, type=int, default=(160, 120), metavar=("W", "H"),
                        help="camera resolution of the reference comparison")
    parser.add_argument("--uniform-cap", type=int, default=4096)
    parser.add_argument("--repetitions", type=int, default=5)
    parser.add_argument("--skip-rays", action="store_true")
    args = parser.parse_args(argv)
    info = describe(get_context())
    print(f"GL: {info['gl_renderer']} ({info['gl_version']})\n")
    if not args.skip_rays:
        reference_rays(args.scenes, tuple(args.size), args.uniform_cap)
        print()
    techniques(args.scenes, args.repetitions)


if __name__ == "__main__":
    main()
