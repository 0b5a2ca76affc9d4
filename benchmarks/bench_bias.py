"""``shadowproof bias --verify``, the code of a git revision against the working tree's.

    python benchmarks/bench_bias.py [--before HEAD] [--repeats 3] [-- BIAS ARGS...]

What is measured
----------------
The whole command (default ``bias contact_box -t shadow_map:resolution=1024,cull=back
--verify``, issue 27's), each run in a fresh process as a user runs it, its output in a
temporary folder, with the working tree's code (``after``) and with ``--before``'s
(default ``HEAD``): the bias verb's own modules (``harness/cli/bias.py`` and the
``harness/analysis`` modules it runs) taken from that revision with ``git show`` and put
in their place before the command is imported; every other module is the working
tree's, so the difference is the bias verb's alone. Both use the same reference cache
(the default one, filled first), so neither traces the reference.

With ``--whole-tree`` the before is the whole package as it was at ``--before`` (issue
27 was filed at 7a7ab09): the revision's five folders (``git archive``) under the
``shadowproof`` name, with its own entry points (a ``.dist-info`` made from its
``pyproject.toml``), run with ``python -S`` on the installed libraries but not the
installed shadowproof: what the command cost a user then, against what it costs now.

Each run prints its wall and CPU (user + system, every thread) seconds; the two
versions run interleaved, ``--repeats`` times each, so that they share the machine's
load, and the best of each is compared as a ratio (before / after). One untimed run of
each comes first: it fills the reference cache and loads (or compiles) the numba
kernels. The two ``bias.json`` files are compared byte for byte and, if they differ,
with any key naming a time left out (the document holds none today): the script says
whether every curve, window and verdict is the same. It prints its figures and asserts
nothing about them.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The command issue 27 times.
DEFAULT_ARGS = ["bias", "contact_box", "-t", "shadow_map:resolution=1024,cull=back", "--verify"]

#: The bias verb's own modules: (module name, path in the repository). A module the
#: revision lacks is left out there (it is new since).
BIAS_MODULES = (
    ("shadowproof.harness.analysis.bias", "harness/analysis/bias.py"),
    ("shadowproof.harness.analysis.bias_sweep", "harness/analysis/bias_sweep.py"),
    ("shadowproof.harness.cli.bias", "harness/cli/bias.py"),
)

#: Run in the child: the revision's files stand in for those modules when they are first
#: imported (a finder ahead of the installed package), then the command runs.
CHILD = """
import importlib.abc, importlib.util, sys
FILES = dict({modules!r})
class RevisionFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name in FILES:
            return importlib.util.spec_from_file_location(name, FILES[name])
        return None
sys.meta_path.insert(0, RevisionFinder())
from shadowproof.harness.cli.main import main
raise SystemExit(main({args!r}))
"""


def revision_modules(revision: str, folder: Path) -> list[tuple[str, str]]:
    """The bias modules of ``revision``, written under ``folder``: (name, file) pairs."""
    out = []
    for name, path in BIAS_MODULES:
        shown = subprocess.run(
            ["git", "show", f"{revision}:{path}"], cwd=ROOT, capture_output=True, text=True
        )
        if shown.returncode == 0:
            file = folder / path.replace("/", "_")
            file.write_text(shown.stdout)
            out.append((name, str(file)))
    return out


#: The package's folders, as the wheel installs them under ``shadowproof``.
PACKAGE_FOLDERS = ("harness", "raster", "reference", "reports", "scenes")


def revision_tree(revision: str, folder: Path) -> dict:
    """The whole package of ``revision`` importable from ``folder``: its folders under
    ``shadowproof/``, a ``.dist-info`` with its entry points, and a copy of this
    interpreter's site-packages without the installed shadowproof. Returns the child's
    environment (``PYTHONPATH``), for ``python -S``."""
    import tomllib

    source, package, site = folder / "source", folder / "package", folder / "site"
    source.mkdir(parents=True)
    archive = subprocess.run(
        ["git", "archive", revision, *PACKAGE_FOLDERS, "pyproject.toml"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(source)], input=archive, check=True)
    (package / "shadowproof").mkdir(parents=True)
    for name in PACKAGE_FOLDERS:
        (package / "shadowproof" / name).symlink_to(source / name)
    project = tomllib.loads((source / "pyproject.toml").read_text())["project"]
    info = package / "shadowproof-0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: shadowproof\nVersion: {project['version']}\n"
    )
    groups = project.get("entry-points", {})
    (info / "entry_points.txt").write_text(
        "".join(
            f"[{group}]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items()) + "\n"
            for group, eps in groups.items()
            if group != "pytest11"
        )
    )
    site.mkdir()
    installed = Path(next(p for p in sys.path if p.endswith("site-packages")))
    for entry in installed.iterdir():
        if not entry.name.startswith(("shadowproof", "__editable__")) and entry.suffix != ".pth":
            (site / entry.name).symlink_to(entry)
    return {**os.environ, "PYTHONPATH": f"{package}{os.pathsep}{site}"}


def run(argv: list[str], out: Path, modules=None) -> tuple[float, float]:
    """(wall s, CPU s) of one command in a fresh process, with ``modules`` in place (a
    list of module files, or a whole revision's environment from :func:`revision_tree`)."""
    args = [*argv, "-o", str(out)]
    env = None
    if modules is None:
        command = [sys.executable, "-m", "shadowproof.harness.cli", *args]
    elif isinstance(modules, dict):
        env = modules
        code = "import sys; from shadowproof.harness.cli import main; sys.exit(main(sys.argv[1:]))"
        command = [sys.executable, "-S", "-P", "-c", code, *args]  # no site, no cwd
    else:
        command = [sys.executable, "-c", CHILD.format(modules=modules, args=args)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - wall
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command[:3])} ... failed:\n{done.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def without_times(document: dict) -> dict:
    """``bias.json`` with every key naming a time removed, at any depth."""
    if isinstance(document, dict):
        return {
            k: without_times(v)
            for k, v in document.items()
            if not any(word in k for word in ("time", "_ms", "seconds", "created"))
        }
    if isinstance(document, list):
        return [without_times(v) for v in document]
    return document


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", default="HEAD", help="git revision of the old code")
    parser.add_argument(
        "--repeats", type=int, default=3, help="timed runs of each (0: compare the outputs only)"
    )
    parser.add_argument(
        "--whole-tree",
        action="store_true",
        help="the before is the revision's whole package, not only the bias verb's modules",
    )
    parser.add_argument("args", nargs="*", help="the bias command (default: issue 27's)")
    options = parser.parse_args()
    argv = options.args or DEFAULT_ARGS
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if options.whole_tree:
            modules = revision_tree(options.before, tmp / "tree")
        else:
            modules = revision_modules(options.before, tmp)
        outs = {"before": tmp / "before", "after": tmp / "after"}
        versions = {"before": modules, "after": None}
        for label, mods in versions.items():  # warm: reference cache, numba kernels
            run(argv, outs[label], mods)
        best = {label: (float("inf"), float("inf")) for label in versions}
        for repeat in range(options.repeats):
            for label, mods in versions.items():
                wall, cpu = run(argv, outs[label], mods)
                print(f"{label:6s} run {repeat + 1}: wall {wall:7.2f} s  cpu {cpu:7.2f} s")
                best[label] = (min(best[label][0], wall), min(best[label][1], cpu))
        print(f"command: shadowproof {' '.join(argv)}")
        if options.repeats:
            (bw, bc), (aw, ac) = best["before"], best["after"]
            what = "whole package" if options.whole_tree else "bias modules"
            print(f"before ({options.before}, {what}): best wall {bw:.2f} s, cpu {bc:.2f} s")
            print(f"after (working tree): best wall {aw:.2f} s, cpu {ac:.2f} s")
            print(f"ratio before / after: wall {bw / aw:.2f}x, cpu {bc / ac:.2f}x")
        files = [(outs[k] / "bias.json").read_bytes() for k in ("before", "after")]
        if files[0] == files[1]:
            print("bias.json: byte for byte the same")
        else:
            same = without_times(json.loads(files[0])) == without_times(json.loads(files[1]))
            print(f"bias.json, times left out: {'the same' if same else 'DIFFERENT'}")


if __name__ == "__main__":
    main()
