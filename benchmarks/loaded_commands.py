"""`run`, `scale`, `bias` and `score` end to end, quiet and on a busy machine: each must
complete with exit 0 and give the same figures both ways.

    python benchmarks/loaded_commands.py [--burners 2] [--out DIR]

Users' CI machines are shared (issue 24): a timer reading must never end a run, and no
figure but a time may depend on the load. Each command runs twice, first with nothing of
ours beside it, then while CPU-bound busy loops keep every core busy
(``loaded_suite.start_burners``), each time with a fresh reference cache. Compared:

- ``run`` (the default suite): every case's id and metrics, bit for bit;
- ``bias contact_box -t shadow_map:resolution=1024 --verify``: bias.json, times left out;
- ``score`` of one of the run's technique images: the case's metrics and findings;
- ``scale`` (default sizes): exit 0 and its exponent table (times are what it measures,
  so its figures are not compared).

Prints one line per command (exit codes, wall seconds quiet and loaded, same or not) and
exits 1 if any command failed or differed. Nothing here gates CI.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from loaded_suite import start_burners, stop_burners  # noqa: E402

#: Keys whose values are times (or depend on them) and so differ between two runs.
TIMING_KEYS = {"timing", "reference_cache", "elapsed_s", "wall_ms", "verify_ms", "created"}


def _cli() -> str:
    return str(Path(sys.executable).with_name("shadowproof"))


def _without_times(value):
    """``value`` with every timing key removed, recursively."""
    if isinstance(value, dict):
        return {k: _without_times(v) for k, v in value.items() if k not in TIMING_KEYS}
    if isinstance(value, list):
        return [_without_times(v) for v in value]
    return value


def _shadowproof(args: list[str], cache: Path) -> tuple[int, float, str]:
    """(exit code, wall seconds, last line of stderr) of one command."""
    env = {**os.environ, "SHADOWPROOF_CACHE": str(cache)}
    start = time.perf_counter()
    proc = subprocess.run([_cli(), *args], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    last = (proc.stderr.strip().splitlines() or [""])[-1]
    return proc.returncode, wall, last


def _cases(results: Path) -> dict:
    """Each case's metrics and the codes of its findings, by id (a GPU-timing note may
    differ with the load: it is a diagnostic, not a figure)."""
    cases = json.loads(results.read_text())["cases"]
    return {
        c["id"]: {
            "metrics": c["metrics"],
            "findings": [f["code"] for f in (c.get("diagnostics") or {}).get("findings", [])],
        }
        for c in cases
    }


def _technique_image(run: Path) -> tuple[str, Path]:
    """(scene, a technique visibility image) of the run's first contact_box case."""
    for case in json.loads((run / "results.json").read_text())["cases"]:
        if case["scene"] == "contact_box" and case["light"] == 0:
            return "contact_box", run / case["artifacts"]["technique_visibility"]
    raise SystemExit("loaded_commands: the default suite has no contact_box case")


def one_pass(root: Path) -> dict:
    """Every command once into ``root``; ``{command: (exit, wall, figures or None, last)}``."""
    root.mkdir(parents=True)
    cache = root / "cache"
    out = {}
    code, wall, last = _shadowproof(["run", "-o", str(root / "run")], cache)
    out["run"] = (code, wall, _cases(root / "run" / "results.json") if code == 0 else None, last)
    bias_args = ["bias", "contact_box", "-t", "shadow_map:resolution=1024", "--verify"]
    code, wall, last = _shadowproof([*bias_args, "-o", str(root / "bias")], cache)
    bias = (
        _without_times(json.loads((root / "bias" / "bias.json").read_text())) if code == 0 else None
    )
    out["bias"] = (code, wall, bias, last)
    if out["run"][0] == 0:
        scene, image = _technique_image(root / "run")
        args = ["score", "--scene", scene, "--visibility", str(image), "-o", str(root / "score")]
        code, wall, last = _shadowproof(args, cache)
        out["score"] = (
            code,
            wall,
            _cases(root / "score" / "results.json") if code == 0 else None,
            last,
        )
    code, wall, last = _shadowproof(["scale", "-o", str(root / "scale")], cache)
    table = (root / "scale" / "scaling.json").exists()
    out["scale"] = (code, wall, None, last if not table else "scaling.json written")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--burners", type=int, default=os.cpu_count() or 2)
    parser.add_argument("--out", type=Path, help="folder for both passes' outputs")
    args = parser.parse_args(argv)
    root = args.out or Path(tempfile.mkdtemp(prefix="shadowproof-loaded-commands-"))
    print(f"outputs in {root}", flush=True)
    quiet = one_pass(root / "quiet")
    burners = start_burners(args.burners)
    try:
        time.sleep(1.0)
        load = os.getloadavg()[0]
        loaded = one_pass(root / "loaded")
    finally:
        stop_burners(burners)
    print(f"loaded pass: {args.burners} burner(s), load average {load:.1f} at its start")
    bad = 0
    for command in ("run", "bias", "score", "scale"):
        q, b = quiet.get(command), loaded.get(command)
        if q is None or b is None:
            print(f"{command:6s} not run (an earlier command failed)")
            bad += 1
            continue
        same = (
            "figures not compared"
            if command == "scale"
            else ("same figures" if q[2] is not None and q[2] == b[2] else "FIGURES DIFFER")
        )
        ok = q[0] == 0 and b[0] == 0 and same != "FIGURES DIFFER"
        bad += not ok
        print(
            f"{command:6s} exit {q[0]} quiet ({q[1]:.0f} s), {b[0]} loaded ({b[1]:.0f} s): "
            f"{same}" + ("" if ok else f"; last lines: {q[3]!r} / {b[3]!r}"),
            flush=True,
        )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
