"""CPU-only commands never load OpenGL: ``score --help``, a real ``score`` and a ``gate``;
``--help``, ``scenes`` and ``techniques`` load no heavy library at all (issue 27).

Each command runs in a fresh interpreter (this test process has GL loaded by other
tests), calls ``cli.main`` and then reports which GL modules ``sys.modules`` holds.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from helpers import SMALL_SCENE

from shadowproof import scenes
from shadowproof.harness.cli.listing import scene_lines, technique_lines
from shadowproof.harness.records.images import write_exr
from shadowproof.raster import registry
from shadowproof.scenes import builtin_suite_names
from shadowproof.scenes.catalog import SceneSummary

#: Modules a CPU-only command must not import.
GL_MODULES = ("OpenGL", "moderngl")
#: The project's layers below the harness, and the runner: imported by a command only when
#: it needs them (``score`` needs the reference, nothing else here needs any).
LAYERS = ("shadowproof.raster", "shadowproof.reference", "shadowproof.harness.run.runner")

PROBE = """
import json, sys
from shadowproof.harness import cli
exec(sys.argv[2])  # before the command: the self-check imports a technique module here
try:
    code = cli.main(json.loads(sys.argv[1]))
except SystemExit as exc:  # --help
    code = exc.code
gl = sorted(m for m in sys.modules if m.split(".")[0] in {gl_modules!r})
layers = [m for m in {layers!r} if m in sys.modules]
print(json.dumps({{"code": code, "gl_modules": gl, "layers": layers}}))
""".format(gl_modules=set(GL_MODULES), layers=LAYERS)


def _probe(argv, tmp_path, before: str = "") -> dict:
    done = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps([str(a) for a in argv]), before],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def scored_run(tmp_path_factory):
    """A real ``shadowproof score`` of an all-lit image of the small scene, in a subprocess."""
    root = tmp_path_factory.mktemp("imports")
    scene = root / "small_box.toml"
    scene.write_text(SMALL_SCENE)
    image = root / "all_lit.exr"
    write_exr(image, np.ones((72, 96), np.float32))  # SMALL_SCENE's camera is 96 x 72
    probe = _probe(
        [
            "score",
            "--scene",
            scene,
            "--visibility",
            image,
            "--cache-dir",
            root / "cache",
            "-o",
            root / "scored",
        ],
        root,
    )
    return root, probe


def test_score_help_loads_no_gl(tmp_path):
    probe = _probe(["score", "--help"], tmp_path)
    assert probe == {"code": 0, "gl_modules": [], "layers": []}


def test_score_run_loads_no_gl(scored_run):
    root, probe = scored_run
    assert probe == {"code": 0, "gl_modules": [], "layers": ["shadowproof.reference"]}
    (case,) = json.loads((root / "scored" / "results.json").read_text())["cases"]
    # All lit: every reference-shadowed scored pixel is an error, none of the lit ones.
    assert case["metrics"]["false_shadow_rate"] == 0.0
    assert case["metrics"]["false_lit_rate"] == 1.0
    assert case["metrics"]["error_pixels"] == case["metrics"]["reference_shadow_pixels"] > 0


def test_gate_loads_no_gl(scored_run):
    root, _ = scored_run
    probe = _probe(["gate", root / "scored", "--baseline", root / "scored"], root)
    assert probe == {"code": 0, "gl_modules": [], "layers": []}


def test_the_probe_sees_gl_where_it_is_loaded(tmp_path):
    """The probe sees GL when it is loaded (a technique's module imports moderngl), so that
    the tests above, which find none, do not pass by not looking."""
    probe = _probe(["gate", "--help"], tmp_path, before="import shadowproof.raster.shadow_map")
    assert probe["code"] == 0 and "moderngl" in probe["gl_modules"]


FACADE_PROBE = """
import json, sys
import shadowproof.harness as harness
import shadowproof.raster as raster
loaded_before = sorted(m for m in sys.modules if m.split(".")[0] in {gl_modules!r})
resolved = {{n: getattr(harness, n).__module__ for n in harness.__all__}}
resolved.update({{n: getattr(raster, n).__module__ for n in raster.__all__}})
print(json.dumps({{"before": loaded_before, "resolved": resolved}}))
""".format(gl_modules=set(GL_MODULES))


def test_the_package_facades_name_every_public_entry_point_and_load_nothing_first():
    """``shadowproof.harness`` and ``shadowproof.raster`` list their public names in
    ``__all__``; importing either loads no GL module until a name is used, and every name
    resolves to the module that defines it."""
    done = subprocess.run(
        [sys.executable, "-c", FACADE_PROBE], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    probe = json.loads(done.stdout.strip().splitlines()[-1])
    assert probe["before"] == []
    assert probe["resolved"]["run_plan"] == "shadowproof.harness.run.runner"
    assert probe["resolved"]["score_hard_shadows"] == "shadowproof.harness.scoring.metrics"
    assert probe["resolved"]["Technique"] == "shadowproof.raster.technique"
    assert all(module.startswith("shadowproof.") for module in probe["resolved"].values())


HELP_PROBE = """
import json, sys
from shadowproof.harness import cli
try:
    cli.main(["--help"])
except SystemExit:
    pass
print(json.dumps(sorted({{m.split(".")[0] for m in sys.modules}} & {heavy!r})))
"""
#: What ``shadowproof --help`` must not import: each costs a start-up a user waits for
#: (trimesh and scipy about 1 s together) and none is needed to print the verbs.
HEAVY_MODULES = {
    "trimesh",
    "scipy",
    "numba",
    "moderngl",
    "OpenGL",
    "OpenImageIO",
    "matplotlib",
    "distributed",
    "embreex",
}


def test_help_imports_no_heavy_library():
    """``shadowproof --help`` starts without trimesh, scipy, numba, moderngl, OpenGL,
    OpenImageIO, matplotlib, Dask or Embree, nor numpy (a third of what was left: the
    scene model's Effect and a default's home pulled it in): verbs import what they need
    when they run."""
    done = subprocess.run(
        [sys.executable, "-c", HELP_PROBE.format(heavy=HEAVY_MODULES | {"numpy"})],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.strip().splitlines()[-1]) == []


LISTING_PROBE = """
import contextlib, io, json, sys
from shadowproof.harness import cli
out = io.StringIO()
with contextlib.redirect_stdout(out):
    code = cli.main([sys.argv[1]])
heavy = sorted({{m.split(".")[0] for m in sys.modules}} & {heavy!r})
print(json.dumps({{"code": code, "heavy": heavy, "out": out.getvalue()}}))
"""


def _listing(verb: str) -> dict:
    """``shadowproof <verb>`` in a fresh interpreter: its exit code, what it printed and the
    heavy libraries it imported (numpy counted too)."""
    done = subprocess.run(
        [sys.executable, "-c", LISTING_PROBE.format(heavy=HEAVY_MODULES | {"numpy"}), verb],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("verb", ["scenes", "techniques"])
def test_the_listings_import_no_heavy_library(verb):
    """``shadowproof scenes`` reads each scene's TOML (no mesh built, no trimesh or scipy);
    ``shadowproof techniques`` reads the techniques' declarations (no GL, and no numpy:
    issue 27, a tenth of a second of its start-up). Counting an OBJ mesh's triangles, the
    scene listing needs numpy (two built-in scenes name one)."""
    probe = _listing(verb)
    assert probe["code"] == 0
    assert probe["heavy"] == (["numpy"] if verb == "scenes" else [])


def test_scenes_lists_what_the_loaded_scenes_hold():
    """The listing, read from TOML, is the one the scenes give when loaded and built (what
    ``scenes`` printed before it stopped loading them): triangles, lights, description."""
    loaded = {name: scenes.load_builtin(name) for name in scenes.builtin_scene_names()}
    summaries = {
        name: SceneSummary(
            light_types=tuple(light.type for light in scene.lights),
            description=scene.description,
            triangle_count=scene.triangle_count,
        )
        for name, scene in loaded.items()
    }
    expected = scene_lines(summaries) + ["", f"suites: {', '.join(builtin_suite_names())}"]
    assert _listing("scenes")["out"].splitlines() == expected


def test_techniques_lists_what_the_technique_classes_declare():
    """The listing, read from the declarations, is the one the loaded technique classes give
    (what ``techniques`` printed before it stopped importing them)."""
    expected = technique_lines(registry.techniques())
    assert _listing("techniques")["out"].splitlines() == expected
