"""How long ``shadowproof --help``, ``scenes`` and ``techniques`` take to start and answer.

    python benchmarks/bench_startup.py [--repeats 9] [--burners 2]

Each command runs ``--repeats`` times in a fresh process, as a user types it (the console
script next to this interpreter, output discarded), first with nothing of ours beside it,
then while ``--burners`` CPU-bound busy loops keep the cores busy
(``loaded_suite.start_burners``; 0 leaves that half out). It prints the median and the
best wall seconds of each, and which heavy libraries each command imported (numpy, trimesh,
scipy, numba, moderngl, OpenGL, matplotlib): a listing reads declarations and TOML, not
meshes or GL (issue 27: under 0.4 s). It prints its figures and asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from loaded_suite import start_burners, stop_burners  # noqa: E402

COMMANDS = (["--help"], ["scenes"], ["techniques"])
HEAVY = ("numpy", "trimesh", "scipy", "numba", "moderngl", "OpenGL", "matplotlib")

#: Runs the CLI in this process and prints which heavy libraries it imported.
PROBE = """
import contextlib, io, sys
from shadowproof.harness.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    try:
        main(sys.argv[1:])
    except SystemExit:
        pass
print(",".join(m for m in {heavy!r} if m in sys.modules))
"""


def _script() -> str:
    return str(Path(sys.executable).with_name("shadowproof"))


def timed(argv: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run([_script(), *argv], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def heavy_imports(argv: list[str]) -> str:
    done = subprocess.run(
        [sys.executable, "-c", PROBE.format(heavy=HEAVY), *argv],
        capture_output=True,
        text=True,
        check=True,
    )
    return done.stdout.strip() or "none"


def measure(repeats: int) -> dict:
    """Each command's wall seconds, interleaved so that they share the machine's load."""
    times = {tuple(c): [] for c in COMMANDS}
    for argv in COMMANDS:
        timed(argv)  # .pyc files written, the disk cache warm
    for _ in range(repeats):
        for argv in COMMANDS:
            times[tuple(argv)].append(timed(argv))
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--burners", type=int, default=2)
    args = parser.parse_args()
    rows = {"quiet": measure(args.repeats)}
    if args.burners:
        burners = start_burners(args.burners)
        try:
            time.sleep(1.0)  # the busy loops running
            rows[f"{args.burners} busy loops"] = measure(args.repeats)
        finally:
            stop_burners(burners)
    print(f"{'command':24} {'machine':14} {'median s':>9} {'best s':>8}  heavy imports")
    for argv in COMMANDS:
        name = "shadowproof " + " ".join(argv)
        heavy = heavy_imports(argv)
        for machine, times in rows.items():
            t = times[tuple(argv)]
            print(f"{name:24} {machine:14} {statistics.median(t):9.3f} {min(t):8.3f}  {heavy}")


if __name__ == "__main__":
    main()
