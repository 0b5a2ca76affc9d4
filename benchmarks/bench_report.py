"""The default suite's report against the warm run that made it, as a ratio of wall times.

    python benchmarks/bench_report.py [--rounds 1] [--cache-dir DIR]

One invocation measures both, in the same minutes, so that a busy machine slows both
alike: the default suite runs once cold to fill a fresh reference cache (not timed
against anything; skipped with ``--cache-dir`` naming a cache the suite already filled),
then each round runs it warm (``shadowproof run``) and writes that run's report
(``shadowproof report``), each in a child process. Printed per round: both wall times,
their CPU times (user + system of the child) and the load average before each; then

    report / warm run: 0.XXx

the median over the rounds of the report's wall time over the warm run's. Issue 26's
bound is 1.0: the report takes no longer than the run that made it; the script exits 1
when the ratio is over it.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_suite import shadowproof_command  # noqa: E402

#: Issue 26's bound on the report's wall time over the warm run's.
BOUND = 1.0


def timed(argv: list[str]) -> tuple[float, float, float]:
    """(wall s, child user + system CPU s, 1-minute load before) of one ``shadowproof``
    command, its output discarded (shown when it fails)."""
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(
        [*shadowproof_command(), *argv], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    wall = time.perf_counter() - start
    if done.returncode != 0:
        sys.stderr.buffer.write(done.stderr)
        raise SystemExit(f"bench_report: `shadowproof {' '.join(argv)}` failed")
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, load


def _line(name: str, wall: float, cpu: float, load: float) -> str:
    return f"{name:9s} wall {wall:7.2f} s  cpu {cpu:7.2f} s  load before {load:.2f}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=1, help="warm run + report pairs")
    parser.add_argument(
        "--cache-dir",
        type=Path,
        default=None,
        help="a reference cache the default suite already filled (default: a fresh one, "
        "filled by a cold run first)",
    )
    args = parser.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix="bench-report-"))
    try:
        cache = args.cache_dir or scratch / "cache"
        run = ["run", "--cache-dir", str(cache), "-o", str(scratch / "run")]
        if args.cache_dir is None:
            print(_line("cold run", *timed(run)), flush=True)
        ratios = []
        for _ in range(args.rounds):
            warm = timed([*run, "--replace"])
            report = timed(["report", str(scratch / "run")])
            ratios.append(report[0] / warm[0])
            print(_line("warm run", *warm), flush=True)
            print(_line("report", *report), flush=True)
        ratio = statistics.median(ratios)
        print(f"report / warm run: {ratio:.2f}x (bound {BOUND:.1f}; {len(ratios)} round(s))")
        return 0 if ratio <= BOUND else 1
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
