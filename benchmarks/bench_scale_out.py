"""Wall time of a technique sweep with ``--jobs 1``, ``--jobs 2`` and ``--scheduler local:2``,
and of one soft reference in-process against on a local Dask cluster, as ratios measured in
one run (docs/scale-out.md). Prints figures; never gates anything.

    python benchmarks/bench_scale_out.py [--scenes contact_box mesh_on_plane] [--repetitions 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time

from shadowproof import scenes
from shadowproof.harness import cli

#: 32 configurations: 4 resolutions x 2 PCF widths x 2 depth biases x 2 cull modes.
SWEEP = "shadow_map:resolution=256|512|1024|2048,pcf=1|3,depth_bias=0|0.02,cull=none|back"


def _timed_run(targets, extra) -> float:
    with tempfile.TemporaryDirectory() as out, tempfile.TemporaryDirectory() as cache:
        start = time.perf_counter()
        code = cli.main(
            [
                "run",
                *targets,
                "-t",
                SWEEP,
                "--repetitions",
                "3",
                "--cache-dir",
                cache,
                "-o",
                out,
                *extra,
            ]
        )
        elapsed = time.perf_counter() - start
    if code != 0:
        sys.exit(f"run {extra} exited {code}")
    return elapsed


def _soft_reference(scheduler: str | None, width: int, height: int) -> float:
    """Seconds to trace soft_contact's reference at ``width`` x ``height``: in this process
    (threads), or as band tasks on a Dask cluster (its start-up not counted)."""
    from shadowproof.reference import Reference
    from shadowproof.reference.area import soft_settings

    scene = scenes.load_builtin("soft_contact")
    scene = dataclasses.replace(
        scene, camera=dataclasses.replace(scene.camera, resolution=(width, height))
    )
    if scheduler is None:
        start = time.perf_counter()
        Reference(cache=None).frame(scene)
        return time.perf_counter() - start
    from shadowproof.harness.run import distributed

    client, cluster = distributed.connect(scheduler)
    try:
        workers = len(client.scheduler_info()["workers"])
        start = time.perf_counter()
        future = client.scatter(scene)
        bands = [
            client.submit(
                distributed.trace_band, future, rows, soft_settings(scene.reference), pure=False
            )
            for rows in distributed._bands(scene.camera.height, workers)
        ]
        client.submit(distributed.merge_frame, bands).result()
        return time.perf_counter() - start
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=["contact_box", "mesh_on_plane"])
    args = parser.parse_args()
    rows = [
        ("--jobs 1", []),
        ("--jobs 2", ["--jobs", "2"]),
        ("--scheduler local:2", ["--scheduler", "local:2"]),
    ]
    times = {label: _timed_run(args.scenes, extra) for label, extra in rows}
    base = times["--jobs 1"]
    print(
        f"\n32-configuration sweep on {', '.join(args.scenes)} "
        f"({32 * len(args.scenes)} cases, cold cache):"
    )
    for label, seconds in times.items():
        print(f"  {label:22s} {seconds:7.1f} s   {base / seconds:5.2f}x of --jobs 1")
    inproc = _soft_reference(None, 640, 480)
    dask = _soft_reference("local:2", 640, 480)
    print("\nsoft_contact reference at 640x480:")
    print(f"  in-process (threads)   {inproc:7.1f} s")
    print(
        f"  local:2 Dask workers   {dask:7.1f} s   {inproc / dask:5.2f}x (cluster start excluded)"
    )


if __name__ == "__main__":
    main()
