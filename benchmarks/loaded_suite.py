"""The test suite on a busy machine: runs it N times in a row while CPU-bound processes of
its own keep every core busy, and says how long each run took and what failed.

    python benchmarks/loaded_suite.py [--runs 3] [--burners 2] [--logs DIR] [-- PYTEST ARGS...]

Users' CI machines are shared; every test must hold when other work keeps both cores
busy (issue 24). The burners are plain Python busy loops in child processes, started
before the first run and stopped (SIGTERM, then SIGKILL) when the script ends however it
ends. Each run is ``python -m pytest -q -p no:cacheprovider`` in a child process with a
fresh reference cache; its last lines (pytest's summary, failures by name) are printed,
and its whole output is kept as ``DIR/run-K.log`` (``--logs``, default a new temporary
folder, named at the start) so that a failure can be read in full.
Exit status: 0 when every run passed, 1 otherwise. Nothing here gates CI.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: A CPU-bound child: a busy loop with nothing to wait on (one core each).
BURNER = "while True:\n    pass\n"
#: Lines of each run's output printed (pytest's short summary and closing line).
TAIL_LINES = 12


def start_burners(count: int) -> list[subprocess.Popen]:
    return [
        subprocess.Popen(
            [sys.executable, "-c", BURNER],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        for _ in range(count)
    ]


def stop_burners(burners: list[subprocess.Popen]) -> None:
    for burner in burners:
        if burner.poll() is None:
            burner.send_signal(signal.SIGTERM)
    for burner in burners:
        try:
            burner.wait(timeout=5)
        except subprocess.TimeoutExpired:
            burner.kill()
            burner.wait()


def run_suite(pytest_args: list[str], log: Path) -> tuple[int, float, list[str]]:
    """(pytest's exit code, wall seconds, its last lines) of one run of the suite; its
    whole output goes to ``log``."""
    with tempfile.TemporaryDirectory(prefix="shadowproof-loaded-") as cache:
        env = {**os.environ, "SHADOWPROOF_CACHE": cache}
        start = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *pytest_args],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
        )
        wall = time.perf_counter() - start
    log.write_text(proc.stdout + proc.stderr)
    lines = (proc.stdout + proc.stderr).strip().splitlines()
    return proc.returncode, wall, lines[-TAIL_LINES:]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--burners", type=int, default=os.cpu_count() or 2)
    parser.add_argument("--logs", type=Path, help="folder for each run's whole output")
    parser.add_argument("pytest_args", nargs="*", help="after --: passed to pytest")
    args = parser.parse_args(argv)
    logs = args.logs or Path(tempfile.mkdtemp(prefix="shadowproof-loaded-logs-"))
    logs.mkdir(parents=True, exist_ok=True)
    print(f"whole outputs in {logs}/run-K.log", flush=True)
    burners = start_burners(args.burners)
    failed = 0
    try:
        time.sleep(1.0)  # the burners at full speed before the first test
        for k in range(1, args.runs + 1):
            load = os.getloadavg()
            code, wall, tail = run_suite(args.pytest_args, logs / f"run-{k}.log")
            failed += code != 0
            print(
                f"run {k}/{args.runs}: exit {code}, {wall:.0f} s wall, load average "
                f"{load[0]:.1f} at its start, {args.burners} burner(s)",
                flush=True,
            )
            print("\n".join(f"    {line}" for line in tail), flush=True)
    finally:
        stop_burners(burners)
    print(f"{args.runs - failed} of {args.runs} loaded runs passed")
    return 0 if failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
