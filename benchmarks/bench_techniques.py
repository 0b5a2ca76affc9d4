"""Cost and accuracy of ``shadow_map`` across resolutions and PCF kernel widths.

What is measured
----------------
Every combination of ``resolution`` (default 512, 1024, 2048, 4096 texels per side, per
cube face for point lights) and ``pcf`` (default 1, 3, 5 texels), other parameters at
their defaults, on the built-in ``mesh_on_plane`` (directional light: one orthographic
map) and ``point_room`` (point light: a six-face cube-map atlas) scenes, each at its own
camera resolution.

Each case goes through the harness exactly as ``shadowproof run`` runs it
(``harness.run.runner.run_case``): the technique renders ``--repetitions`` times and reports
the median GPU time (GL timer query) and median CPU wall time of one shadow pass plus one
camera pass, excluding read-back and scoring; then the harness scores the read-back
against the Embree reference. ``agree`` is the metrics' ``agreement``: the share of
scored pixels where the binarised technique visibility equals the reference's. The last
two columns divide each case's GPU and CPU time by the ``2048 / pcf 1`` case of the same
scene (the technique's defaults).

Reference frames come from the reference cache (``$SHADOWPROOF_CACHE``, else the user
cache directory; traced and stored on first use). Artifacts go to a temporary directory
that is removed afterwards.

On a software OpenGL driver (llvmpipe) the times measure the CPU rasteriser, not a GPU;
the renderer in use is printed first.

Run it from the repository root with the project's environment active::

    python benchmarks/bench_techniques.py
    python benchmarks/bench_techniques.py --scenes contact_box --resolutions 256 1024

It prints its figures; it asserts nothing about them.
"""

from __future__ import annotations

import argparse
import tempfile

from shadowproof.harness.run import runner
from shadowproof.harness.run.suite import TechniqueConfig, expand_sweep
from shadowproof.raster.context import describe, get_context
from shadowproof.raster.technique import TechniqueError
from shadowproof.reference import ReferenceCache

#: The configuration every ratio is taken against: the technique's default resolution, no PCF.
BASELINE = {"resolution": 2048, "pcf": 1}
DEFAULT_SCENES = ("mesh_on_plane", "point_room")
DEFAULT_RESOLUTIONS = (512, 1024, 2048, 4096)
DEFAULT_PCF = (1, 3, 5)
#: Timed repetitions per case (the harness reports their median).
DEFAULT_REPETITIONS = 10


def run_cases(
    scene_target: str,
    configs: list[TechniqueConfig],
    repetitions: int,
    out_dir: str,
    cache_dir: str,
) -> list[tuple[TechniqueConfig, dict | str]]:
    """Each config's results.json record, or the reason it could not run."""
    records = []
    for config in configs:
        task = runner.CaseTask(scene_target, False, 0, config, out_dir, cache_dir, repetitions)
        try:
            records.append((config, runner.run_case(task)))
        except TechniqueError as exc:  # e.g. a map larger than this GL's texture limit
            records.append((config, str(exc)))
    return records


def print_table(scene_target: str, records) -> None:
    baseline = next(
        (
            r
            for c, r in records
            if isinstance(r, dict) and all(c.params[k] == v for k, v in BASELINE.items())
        ),
        None,
    )
    header = (
        f"{'scene':14s} {'res':>5s} {'pcf':>3s} {'gpu ms':>8s} {'cpu ms':>8s} "
        f"{'agree %':>8s} {'gpu x':>6s} {'cpu x':>6s}"
    )
    print(header)
    print("-" * len(header))
    for config, record in records:
        res, pcf = config.params["resolution"], config.params["pcf"]
        if isinstance(record, str):
            print(f"{scene_target:14s} {res:>5d} {pcf:>3d}  not run: {record}")
            continue
        timing, agreement = record["timing"], record["metrics"]["agreement"]
        gpu, cpu = timing["technique_gpu_ms"], timing["technique_cpu_ms"]
        if baseline is not None:
            ratios = (
                f"{gpu / baseline['timing']['technique_gpu_ms']:>6.2f} "
                f"{cpu / baseline['timing']['technique_cpu_ms']:>6.2f}"
            )
        else:
            ratios = f"{'-':>6s} {'-':>6s}"
        agree = f"{100 * agreement:>8.2f}" if agreement is not None else f"{'-':>8s}"
        print(f"{scene_target:14s} {res:>5d} {pcf:>3d} {gpu:>8.2f} {cpu:>8.2f} {agree} {ratios}")
    print()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--scenes",
        nargs="+",
        default=list(DEFAULT_SCENES),
        help=f"built-in scenes or scene files (default: {' '.join(DEFAULT_SCENES)})",
    )
    parser.add_argument(
        "--resolutions",
        nargs="+",
        type=int,
        default=list(DEFAULT_RESOLUTIONS),
        help="shadow-map resolutions (default: 512 1024 2048 4096)",
    )
    parser.add_argument(
        "--pcf",
        nargs="+",
        type=int,
        default=list(DEFAULT_PCF),
        help="PCF kernel widths (default: 1 3 5)",
    )
    parser.add_argument(
        "--repetitions",
        type=int,
        default=DEFAULT_REPETITIONS,
        help=f"timed repetitions per case (default {DEFAULT_REPETITIONS})",
    )
    args = parser.parse_args(argv)

    info = describe(get_context())
    print(
        f"GL: {info['gl_renderer']} ({info['gl_version']}); "
        f"median of {args.repetitions} repetitions; ratios to resolution "
        f"{BASELINE['resolution']}, pcf {BASELINE['pcf']}"
    )
    print()
    configs = expand_sweep("shadow_map", {"resolution": args.resolutions, "pcf": args.pcf})
    cache_dir = str(ReferenceCache().directory.parent)
    with tempfile.TemporaryDirectory(prefix="bench-techniques-") as out_dir:
        try:
            for scene_target in args.scenes:
                print_table(
                    scene_target,
                    run_cases(scene_target, configs, args.repetitions, out_dir, cache_dir),
                )
        finally:
            runner.release_worker_state()


if __name__ == "__main__":
    main()
