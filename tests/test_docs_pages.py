"""The shell blocks of docs/suites.md, gating.md, scale-out.md, scaling.md and
external_renderers.md run top to bottom as written, in one fresh folder per page, as a
user reading the page types them: each line through bash, exit 0 (1 where its comment
says so).

What a page's prose has the user do between two lines (save the page's suite or script,
install its plugin, keep last week's scores) is done by the step named for that line. The
few lines left out are named, each with why; every other line of these pages runs, so a
new line is run unless it is named here. (The README's lines run in tests/test_tour.py and
tests/test_first_hour.py; gating.md's worked example, hard_cases.md's and bias.md's in
tests/test_docs_examples.py.)
"""

from __future__ import annotations

import json
import shutil
import subprocess
import tomllib
from pathlib import Path

import numpy as np
import pytest
from helpers import CONSOLE_SCRIPT, docs_block, docs_block_starting, run_page

from shadowproof.harness.records import images

pytestmark = pytest.mark.slow  # whole runs through the console script

#: Why a line of a page is not run here.
HAND_ONLY = "run by hand, not in CI"
NOT_RUN = {
    "docs/suites.md": {},
    "docs/gating.md": {
        "shadowproof run small_box.toml": "tests/test_docs_examples.py runs the worked example "
        "and checks its table line for line",
        "shadowproof gate nobias": "as the line above",
    },
    "docs/scale-out.md": {
        "pip install 'shadowproof[dask]'": "the tests' environment has the [test] extra, "
        "which holds distributed",
        "shadowproof run my_suite.toml --scheduler tcp://10.0.0.5:8786": "no scheduler at "
        "10.0.0.5 here (tests/test_distributed.py runs on a tcp:// scheduler of its own)",
        "SHADOWPROOF_SCHEDULER=tcp://10.0.0.5:8786": "as the line above",
        "dask scheduler --host 10.0.0.5": "binds another network's address",
        "dask worker tcp://10.0.0.5:8786": "as the line above",
    },
    "docs/scaling.md": {
        "shadowproof scale --family sphere --large": "a million triangles at 3840x2160: "
        "minutes and gigabytes (tests/test_scaling.py checks --large's sizes)",
    },
    "docs/external_renderers.md": {
        "blender -b": f"Blender: {HAND_ONLY}",
        "python examples/blender_score.py": f"bpy: {HAND_ONLY}",
        "npm install --prefix examples/threejs": "CI installs three.js from the example's "
        "lock file (npm ci); this would write into the checkout",
        "python examples/threejs/drive.py": "its optional arguments are in brackets; "
        "tests/test_threejs_example.py drives the example in Chromium",
    },
}


def _my_suite(cwd: Path) -> None:
    """The suite file of docs/suites.md, saved as the page says."""
    (cwd / "my_suite.toml").write_text(
        docs_block("docs/suites.md", "<!-- example: suite -->", "toml")
    )


def _run_page(page: str, cwd: Path, before=None) -> list:
    return run_page(page, cwd, NOT_RUN[page], before)


def _cases(run: Path) -> list[str]:
    return [case["id"] for case in json.loads((run / "results.json").read_text())["cases"]]


def test_the_suites_page_runs_as_written(tmp_path):
    _my_suite(tmp_path)
    done = _run_page("docs/suites.md", tmp_path)
    assert len(done) == 7
    assert len(_cases(tmp_path / "out")) == 21  # "3 scenes x 1 light x 7 configurations"
    assert len(_cases(tmp_path / "sweep")) == 6
    assert (tmp_path / "out" / "report" / "index.html").is_file()
    several = _cases(tmp_path / "several")
    assert {case.split("/")[0] for case in several} >= {"contact_box", "hard_offset_1e6"}
    assert len(list((tmp_path / "shadowproof-out").glob("*/results.json"))) == 1


def _main_and_pr(cwd: Path) -> None:
    """The two runs CI gates: the main branch's, and a pull request's that changed nothing
    the suite measures (its results.json, copied: two runs on a busy machine may differ in
    GPU time)."""
    run = [str(CONSOLE_SCRIPT), "run", "contact_box", "-t", "shadow_map:resolution=512"]
    subprocess.run([*run, "-o", "out/main"], cwd=cwd, check=True, capture_output=True)
    shutil.copytree(cwd / "out" / "main", cwd / "out" / "pr")


def test_the_gating_page_runs_as_written(tmp_path):
    done = _run_page("docs/gating.md", tmp_path, before={"shadowproof gate out/main": _main_and_pr})
    assert [line.split()[2] for line, _ in done] == ["out/main", "out/pr"]
    assert "result: no regression" in done[1][1].stdout
    assert (tmp_path / "baseline.json").is_file() and (tmp_path / "gate.xml").is_file()


def test_the_scale_out_page_runs_as_written(tmp_path):
    _my_suite(tmp_path)
    done = _run_page("docs/scale-out.md", tmp_path)
    ((_, local),) = done
    assert "wrote " in local.stdout and "(21 cases)" in local.stdout


def test_the_scaling_page_runs_as_written(tmp_path):
    done = _run_page("docs/scaling.md", tmp_path)
    ((_, scale),) = done
    table = [row.split() for row in scale.stdout.split("\nclaims:")[0].splitlines() if row]
    assert table[0][:2] == ["family", "measured"]  # the exponents, a row a measurement
    assert {row[0] for row in table[1:]} == {"sphere", "field", "screen", "map", "lights", "area"}
    claims = scale.stdout.split("\nclaims:")[1].splitlines()
    # The claims on work counters (not timers) hold on any machine.
    for counted in ("silhouette extraction", "per-triangle shadow volumes", "shadow-map fill"):
        (line,) = [c for c in claims if c.strip().startswith(counted)]
        assert line.endswith(": holds"), line
    out = tmp_path / "out" / "scaling"
    assert (out / "scaling.json").is_file() and (out / "scaling.html").is_file()
    assert {p.stem for p in (out / "scaling").glob("*.png")} == {
        "sphere",
        "field",
        "screen",
        "map",
        "lights",
        "area",
    }


#: The page whose outside renderer and plugin the steps below save and install.
PAGE = "docs/external_renderers.md"


def _outside_render(cwd: Path) -> None:
    """Section 2's script, saved as ``outside_render.py``."""
    (cwd / "outside_render.py").write_text(docs_block_starting(PAGE, "# outside_render.py"))


def _engine_passes(cwd: Path) -> None:
    """What the Blender and three.js examples write, ``rendered/on.exr`` and ``off.exr``:
    linear RGBA, alpha 0 where nothing is drawn. Neither engine runs here: pyrender's
    linear passes stand in, with its coverage (its PNGs' alpha) as their alpha."""
    rendered = cwd / "rendered"
    for name in ("on", "off"):
        rgb = images.read_image(rendered / f"{name}.exr")
        if rgb.shape[2] < 4:
            alpha = images.read_image(rendered / f"{name}.png")[..., 3:4]
            images.write_exr(rendered / f"{name}.exr", np.concatenate([rgb[..., :3], alpha], 2))


def _last_week(cwd: Path) -> None:
    """Last week's scores, to gate against: this week's, kept."""
    shutil.copytree(cwd / "scored", cwd / "last_week_scored")


def _install_plugin(cwd: Path) -> dict:
    """``pip install ./outside-raycaster``: the package of the page's pyproject.toml and
    ``__init__.py`` (with section 2's script beside it), installed as pip lays it out: the
    package and a dist-info whose entry points are the pyproject's, on ``PYTHONPATH``."""
    init = docs_block_starting(PAGE, "# outside_raycaster/__init__.py")
    project = tomllib.loads(docs_block_starting(PAGE, "# pyproject.toml"))["project"]
    site = cwd / "site-packages"
    package = site / "outside_raycaster"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text(init)
    shutil.copy(cwd / "outside_render.py", package / "outside_render.py")
    info = site / f"{project['name'].replace('-', '_')}-{project['version']}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: {project['name']}\nVersion: {project['version']}\n"
    )
    entry_points = "".join(
        f"[{group}]\n" + "".join(f"{name} = {target}\n" for name, target in points.items())
        for group, points in project["entry-points"].items()
    )
    (info / "entry_points.txt").write_text(entry_points)
    return {"PYTHONPATH": str(site)}


def test_the_external_renderers_page_runs_as_written(tmp_path):
    done = _run_page(
        PAGE,
        tmp_path,
        before={
            "shadowproof score --export-dir exported/ --shadowed rendered/on.exr": _engine_passes,
            "python outside_render.py": _outside_render,
            "shadowproof gate scored/ --baseline last_week_scored/": _last_week,
            "shadowproof techniques": _install_plugin,
        },
    )
    assert len(done) == 14
    assert (tmp_path / "rendered" / "visibility.exr").is_file()  # pyrender's, on EGL
    (techniques,) = [p for line, p in done if line.startswith("shadowproof techniques")]
    assert "outside_raycaster" in techniques.stdout
    (case,) = _cases(tmp_path / "out")
    assert case.startswith("contact_box/light0/outside_raycaster")
    assert len(_cases(tmp_path / "scored")) == 2  # the score, then the one with its map
