"""Planar reflections: each method's accuracy against the mirror rays, and its cost.

What is measured
----------------
The ``reflections`` suite (``scenes/suites/reflections.toml``) runs through the library
exactly as ``shadowproof run reflections`` does: every built-in mirror scene at its own
camera resolution (640x480), ``planar_reflection`` with ``method = stencil | texture`` and
``clip = true | false`` (shadows from a 2048² shadow map), and ``shadow_map`` alone on the
same scenes as the baseline without reflections. Printed per case:

- ``mismatch``: ``reflected_geometry_mismatch_rate`` over ``reflection_pixels``;
- the reflected hard-shadow metrics: ``reflected_agreement``, ``reflected_false_shadow_rate``,
  ``reflected_false_lit_rate``, ``reflected_iou``, over ``reflected_scored_pixels``;
- the median GPU time of one whole frame (shadow map, reflections, scene) and of the
  reflection passes alone (GL timer queries; on llvmpipe a CPU rasteriser), with
  ``--repetitions`` repetitions;
- the reference's ``reflection_rays`` and the technique's reflection passes.

``--figure`` also writes ``docs/images/reflection_clip.png``: the error-class images of the
crossing-box scene (``mirror_floor``), stencil method, clip on (left) and off (right).

Run it from the repository root with the project's environment active::

    python benchmarks/bench_reflections.py
    python benchmarks/bench_reflections.py --repetitions 15 --figure

It prints its figures; it asserts nothing about them.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from shadowproof.harness.records import images
from shadowproof.harness.run import runner
from shadowproof.harness.run.suite import make_plan

ROOT = Path(__file__).resolve().parent.parent
SUITE = ROOT / "scenes" / "suites" / "reflections.toml"
FIGURE = ROOT / "docs" / "images" / "reflection_clip.png"


def _fmt(value, percent=False):
    if value is None:
        return "null"
    return f"{value:.3%}" if percent else f"{value:.4f}"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repetitions", type=int, default=runner.DEFAULT_REPETITIONS)
    parser.add_argument("--figure", action="store_true", help=f"write {FIGURE}")
    parser.add_argument("--out", type=Path, help="keep the run directory here")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as scratch:
        out = args.out or Path(scratch) / "run"
        runner.run(make_plan([str(SUITE)], []), out, repetitions=args.repetitions)
        results = json.loads((out / "results.json").read_text())
        print(
            f"{'scene':22} {'technique':34} {'mismatch':>9} {'agree':>7} {'false_sh':>8} "
            f"{'false_lit':>9} {'iou':>7} {'frame ms':>9} {'refl ms':>8} {'rays':>7} passes"
        )
        clip_images = {}
        for case in results["cases"]:
            m, t, k = case["metrics"], case["timing"], case["counters"]
            if case["effect"] == "planar_reflections":
                p = case["params"]
                label = f"{p['method']} clip={str(p['clip']).lower()} {p['shadows']}"
                print(
                    f"{case['scene']:22} {label:34} "
                    f"{_fmt(m['reflected_geometry_mismatch_rate'], True):>9} "
                    f"{_fmt(m['reflected_agreement']):>7} "
                    f"{_fmt(m['reflected_false_shadow_rate']):>8} "
                    f"{_fmt(m['reflected_false_lit_rate']):>9} {_fmt(m['reflected_iou']):>7} "
                    f"{t['technique_gpu_ms']:9.2f} {t['reflection_passes_gpu_ms']:8.2f} "
                    f"{k['reflection_rays']:7d} {k['reflection_passes']}"
                )
                if (
                    case["scene"] == "mirror_floor"
                    and p["method"] == "stencil"
                    and p["shadows"] == "shadow_map"
                ):
                    clip_images[p["clip"]] = out / case["artifacts"]["error_classes"]
            else:
                print(
                    f"{case['scene']:22} {case['technique'] + ' (' + case['effect'] + ')':34} "
                    f"{'':>9} {_fmt(m.get('agreement')):>7} {'':>8} {'':>9} {'':>7} "
                    f"{t['technique_gpu_ms']:9.2f} {'':>8} {k['reflection_rays']:7d} "
                    f"{k['reflection_passes']}"
                )
        if args.figure and len(clip_images) == 2:
            left, right = (
                np.round(images.read_image(clip_images[c])[..., :3] * 255).astype(np.uint8)
                for c in (True, False)
            )
            gap = np.full((left.shape[0], 8, 3), 255, np.uint8)
            images.write_png(FIGURE, np.concatenate([left, gap, right], axis=1)[::2, ::2])
            print(f"wrote {FIGURE}")


if __name__ == "__main__":
    main()
