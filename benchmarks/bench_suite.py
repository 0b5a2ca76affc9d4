"""Wall and CPU time of the default suite, cold (empty reference cache) and warm.

    python benchmarks/bench_suite.py [--runs 2] [--jobs 1]

Each run is ``shadowproof run`` in a child process; cold runs get a fresh cache folder,
warm runs reuse the one the first cold run filled. Printed per run: wall seconds, the
child's user + system CPU seconds (llvmpipe's threads and the scoring threads included)
and the load average before it started. CPU seconds move much less than wall seconds when
the machine is shared, so compare before/after by both, measured in the same minutes.
Issue 13's bounds: cold <= 20 s, warm <= 12 s on the 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def shadowproof_command() -> list[str]:
    """The ``shadowproof`` entry point beside this interpreter, else ``python -m``."""
    script = Path(sys.executable).with_name("shadowproof")
    if script.exists():
        return [str(script)]
    return [sys.executable, "-m", "shadowproof.harness.cli"]


def timed_run(cache: Path, out: Path, jobs: int) -> tuple[float, float, tuple]:
    """(wall s, child user + system CPU s, load average before) of one suite run."""
    load = os.getloadavg()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(
        [
            *shadowproof_command(),
            "run",
            "--cache-dir",
            str(cache),
            "-o",
            str(out),
            "--jobs",
            str(jobs),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, load


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=2, help="cold and warm runs each")
    parser.add_argument("--jobs", type=int, default=1)
    args = parser.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix="bench-suite-"))
    try:
        warm_cache = None
        rows = []
        for kind in ["cold"] * args.runs + ["warm"] * args.runs:
            if kind == "cold":
                cache = scratch / f"cache-{len(rows)}"
                warm_cache = warm_cache or cache
            else:
                cache = warm_cache
            wall, cpu, load = timed_run(cache, scratch / "out", args.jobs)
            rows.append((kind, wall, cpu, load))
            print(
                f"{kind}  wall {wall:6.2f} s  cpu {cpu:6.2f} s  "
                f"load before {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}",
                flush=True,
            )
        for kind in ("cold", "warm"):
            walls = [r[1] for r in rows if r[0] == kind]
            cpus = [r[2] for r in rows if r[0] == kind]
            print(
                f"{kind}: best wall {min(walls):.2f} s, best cpu {min(cpus):.2f} s "
                f"({len(walls)} runs)"
            )
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
