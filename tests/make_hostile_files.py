"""Build the hostile output folders and analysis documents of issue 28 in a temporary folder.

Unlike tests/make_bad_inputs.py and tests/make_bad_results.py, nothing here is committed:
most cases are symlinks to a "victim" file outside the folder a command writes, FIFOs or
files of thousands of records, so each is built afresh under pytest's ``tmp_path``. Every
builder takes that folder and returns a :class:`Case`: the command line, the exit code it
must give, the fragment its one error line must hold and the file that line must name,
and the victims whose bytes (or folders whose listing) must stay as they were.
tests/test_hostile_outputs.py runs each through ``shadowproof.harness.cli.main``.

:data:`CASES` holds every case by id with the finding it belongs to: symlinks inside a
run's report folder (1) and at the files ``export -o`` writes (2), family names that are
paths and symlinks in a scale or bias folder (3), the old page writer's fixed temporary
name (4), documents of more records than a page draws (5), documents with missing or
mistyped keys, not JSON, not UTF-8 or nested too deeply to parse, and valid oddities that
must draw (6), camera.json files ``score --export-dir`` must refuse (7), and folders the
report must not replace (8). :func:`fifo_case` makes the FIFOs, run in a child process.
"""

from __future__ import annotations

import copy
import functools
import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from helpers import cube_scene_toml
from make_bad_results import ARTIFACTS, IMAGE_SIZE, VALID

#: What every victim file holds before a case runs.
VICTIM_BYTES = b"the victim: nothing shadowproof writes may change this file\n"
#: The marker an earlier report leaves in its folder (``reports.html.MARKER``).
REPORT_MARKER = ".shadowproof-report"
#: The scene ``export`` writes (a cube on a slab, no reference traced).
EXPORT_SCENE = "hostile_box"
#: The folders ``scale`` and ``bias`` write, by the document they hold.
ANALYSIS_FOLDERS = {"scaling.json": "scale", "bias.json": "bias"}
#: What the error line of a refused symlink says.
LINK_FRAGMENT = "a symlink inside the output folder"


@dataclass
class Case:
    """One hostile input and what the command must do with it."""

    id: str
    argv: list[str]
    code: int
    fragment: str = ""  # in the error line (code 2)
    names: Path | None = None  # the file or link the error line must name (code 2)
    victims: dict = field(default_factory=dict)  # Path -> bytes it must keep
    folders: dict = field(default_factory=dict)  # Path -> sorted listing it must keep
    absent: list = field(default_factory=list)  # paths that must not appear
    root: Path | None = None  # the folder that must be left without temporary files


# --------------------------------------------------------------------------- parts


def victim(root: Path, name: str = "victim.txt") -> Path:
    """A file outside every output folder, holding :data:`VICTIM_BYTES`."""
    path = root / "outside" / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(VICTIM_BYTES)
    return path


def victim_folder(root: Path, name: str = "victim_folder") -> Path:
    """A folder outside every output folder, holding one victim file."""
    folder = root / "outside" / name
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "kept.txt").write_bytes(VICTIM_BYTES)
    return folder


def link(path: Path, target: Path) -> Path:
    """A symlink at ``path`` to ``target`` (its folders made, a file there replaced)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.unlink(missing_ok=True)
    path.symlink_to(target)
    return path


def listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def run_folder(root: Path, name: str = "run") -> Path:
    """A valid run folder, as cheap as one can be: make_bad_results' one-case document and
    8 x 6 images at its artifact paths (no scene is traced or rendered)."""
    from shadowproof.harness.records import images

    run_dir = root / name
    run_dir.mkdir(parents=True)
    (run_dir / "results.json").write_text(json.dumps(VALID, indent=1))
    w, h = IMAGE_SIZE
    ramp = np.linspace(0, 1, w * h, dtype=np.float32).reshape(h, w)
    images.write_exr(run_dir / ARTIFACTS["reference_visibility"], (ramp > 0.3).astype(np.float32))
    images.write_exr(run_dir / ARTIFACTS["reference_position"], np.dstack([ramp] * 3))
    images.write_exr(run_dir / ARTIFACTS["technique_visibility"], (ramp > 0.35).astype(np.float32))
    images.write_png(
        run_dir / ARTIFACTS["error_classes"], np.dstack([(ramp * 255).astype(np.uint8)] * 3)
    )
    return run_dir


def earlier_report(run_dir: Path) -> Path:
    """``run_dir/report`` as an earlier report leaves it (the marker and an index)."""
    folder = run_dir / "report"
    (folder / "cases").mkdir(parents=True)
    (folder / REPORT_MARKER).write_text("written by `shadowproof report`; safe to delete\n")
    (folder / "index.html").write_text("<!DOCTYPE html><title>the earlier report</title>\n")
    return folder


GROWTH = {"exponent": 0.5, "low": 0.45, "high": 0.55, "points": 4, "interval": "0.450 .. 0.550"}
SILHOUETTES = "shadow_volume, silhouettes"


def scaling_document(families: int = 1) -> dict:
    """A small valid scaling.json, as ``shadowproof scale`` writes it (hand-made: no GL)."""
    points = [
        {"size": 16, "x": 960.0, "samples": {"gpu_ms": [1.0, 1.1], "volume_quads": [48.0, 48.0]}},
        {"size": 32, "x": 3968.0, "samples": {"gpu_ms": [2.0, 2.1], "volume_quads": [96.0, 96.0]}},
    ]
    names = ["sphere"] + [f"family{n}" for n in range(1, families)]
    document = {
        "schema_version": 1,
        "kind": "scaling",
        "repetitions": 2,
        "large": False,
        "environment": {"gl_renderer": "llvmpipe", "cpu": "x86_64", "software_rasteriser": True},
        "families": [
            {"name": name, "variable": "triangles", "measured": {SILHOUETTES: points}}
            for name in names
        ],
        "exponents": [
            {
                "family": "sphere",
                "measured": SILHOUETTES,
                "cost": "volume_quads",
                "growth": GROWTH,
                "tail": GROWTH,
                "first": 48.0,
                "last": 96.0,
            }
        ],
        "verdicts": [
            {
                "claim": "silhouette extraction: volume quads grow like the square root",
                "family": "sphere",
                "measured": SILHOUETTES,
                "cost": "volume_quads",
                "between": [0.4, 0.6],
                "tail": False,
                "growth": GROWTH,
                "expected": "0.4 to 0.6",
                "holds": True,
            }
        ],
    }
    return copy.deepcopy(document)  # no two documents share a part


def bias_record(values: int = 4, kinds=("depth_bias", "slope_bias", "normal_offset")) -> dict:
    """One scene light's record of bias.json (hand-made: no reference traced)."""
    xs = [0.01 * k for k in range(values)]
    rates = {
        "acne_rate": [max(0.0, 0.5 - 10 * x) for x in xs],
        "peter_panning_rate": [min(1.0, 2 * x) for x in xs],
        "light_leak_rate": [0.0] * values,
        "lost_shadow_rate": [min(1.0, 2 * x) for x in xs],
    }
    return {
        "scene": "grazing_plane",
        "light": 0,
        "light_type": "directional",
        "resolution": 256,
        "cull": "back",
        "max_rate": 0.001,
        "analysed_pixels": 100,
        "edge_pixels": 4,
        "lit_pixels": 60,
        "shadow_pixels": 40,
        "texel_world": 0.01,
        "kinds": {
            kind: {
                "unit": "scene units",
                "window": [xs[1], None],
                "unsatisfiable_pixels": 0,
                "best": xs[1],
                "exact": True,
                "values": xs,
                "predicted": copy.deepcopy(rates),
            }
            for kind in kinds
        },
    }


def bias_document(records: int = 1) -> dict:
    """A small valid bias.json, as ``shadowproof bias`` writes it."""
    return {
        "schema_version": 1,
        "kind": "bias",
        "technique": "shadow_map",
        "params": {"resolution": 256},
        "verified": False,
        "lights": [bias_record() for _ in range(records)],
    }


def analysis_folder(root: Path, name: str, document, *, text: bytes | None = None) -> Path:
    """A scale (``scaling.json``) or bias (``bias.json``) folder holding ``document``."""
    folder = root / ANALYSIS_FOLDERS[name]
    folder.mkdir(parents=True, exist_ok=True)
    data = text if text is not None else json.dumps(document, indent=1).encode()
    (folder / name).write_bytes(data)
    return folder


def _victims(*paths: Path) -> dict:
    return {p: p.read_bytes() for p in paths}


def _error(fragment: str, names: Path, **keys) -> dict:
    return {"code": 2, "fragment": fragment, "names": names, **keys}


# --------------------------------------------------------------------------- the cases

#: Every case by id: ``(finding, builder)``, the builder ``(root) -> Case`` making it in a
#: fresh folder ``root``. Ids are known without building anything (pytest's parameters).
CASES: dict[str, tuple[int, Callable[[Path], Case]]] = {}


def _case(finding: int, cid: str):
    def register(build):
        CASES[cid] = (finding, build)
        return build

    return register


def _add(finding: int, cid: str, build, *args) -> None:
    CASES[cid] = (finding, functools.partial(build, cid, *args))


# --------------------------------------------------------------------------- 1: report

#: Links inside an earlier report folder at what the report writes (finding 1).
REPORT_LINKS = ("index.html", "cases/0.html", "static/report.css", "static/report.js")


def _report_link(cid: str, relative: str, marked: bool, root: Path) -> Case:
    run_dir = run_folder(root)
    if marked:
        earlier_report(run_dir)
    target = victim(root)
    at = link(run_dir / "report" / relative, target)
    return Case(
        cid,
        ["report", str(run_dir)],
        root=root,
        victims=_victims(target),
        **_error(LINK_FRAGMENT, at),
    )


for _relative in REPORT_LINKS:
    # As the issue found them (a folder without the marker, which the old report wrote
    # into as it was), and in an earlier report's folder.
    _add(1, f"report/{_relative} a symlink", _report_link, _relative, False)
    _add(1, f"report/{_relative} a symlink, in an earlier report", _report_link, _relative, True)


@_case(1, "report: the default report folder a symlink")
def _report_folder_link(root: Path) -> Case:
    run_dir = run_folder(root)
    folder = victim_folder(root)
    at = link(run_dir / "report", folder)
    return Case(
        "report: the default report folder a symlink",
        ["report", str(run_dir)],
        root=root,
        folders={folder: listing(folder)},
        **_error(LINK_FRAGMENT, at),
    )


@_case(1, "report/notes a symlink the report does not write (removed with the old report)")
def _report_other_link(root: Path) -> Case:
    run_dir = run_folder(root)
    earlier_report(run_dir)
    folder = victim_folder(root)
    link(run_dir / "report" / "notes", folder)
    return Case(
        "report/notes",
        ["report", str(run_dir)],
        0,
        root=root,
        folders={folder: listing(folder)},
        absent=[run_dir / "report" / "notes"],
    )


@_case(8, "report -o a folder of other files")
def _report_foreign(root: Path) -> Case:
    run_dir = run_folder(root)
    foreign = root / "mine"
    foreign.mkdir()
    (foreign / "thesis.tex").write_bytes(VICTIM_BYTES)
    return Case(
        "report -o a folder of other files",
        ["report", str(run_dir), "-o", str(foreign)],
        root=root,
        victims=_victims(foreign / "thesis.tex"),
        **_error("a folder of other files", foreign),
    )


@_case(8, "report -o a folder that holds the run")
def _report_holds_run(root: Path) -> Case:
    run_dir = run_folder(root / "all", "run")
    return Case(
        "report -o a folder that holds the run",
        ["report", str(run_dir), "-o", str(root / "all")],
        root=root,
        victims=_victims(run_dir / "results.json"),
        **_error("must not hold the run", root / "all"),
    )


# --------------------------------------------------------------------------- 2: export

EXPORT_FILES = ("camera.json", f"{EXPORT_SCENE}.gltf", f"{EXPORT_SCENE}.bin")


def _export_link(cid: str, name: str, root: Path) -> Case:
    scene = root / f"{EXPORT_SCENE}.toml"
    scene.write_text(cube_scene_toml(EXPORT_SCENE))
    target = victim(root)
    out = root / "E"
    at = link(out / name, target)
    return Case(
        cid,
        ["export", "--scene", str(scene), "-o", str(out)],
        root=root,
        victims=_victims(target),
        absent=[out / n for n in EXPORT_FILES if n != name],  # refused before any is written
        **_error(LINK_FRAGMENT, at),
    )


for _name in EXPORT_FILES:
    _add(2, f"export -o E: E/{_name} a symlink", _export_link, _name)


# --------------------------------------------------------------------------- 3, 4: pages


def _family_named(cid: str, name: str, written: str | None, root: Path) -> Case:
    doc = scaling_document()
    doc["families"][0]["name"] = name
    folder = analysis_folder(root, "scaling.json", doc)
    absent = [folder / "scaling.html"] + ([root / written] if written else [])
    return Case(
        cid,
        ["report", str(folder)],
        root=root,
        absent=absent,
        **_error(": families[0].name: ", folder / "scaling.json"),
    )


#: Family names that are paths, and where the page wrote their figure (relative to the
#: case's folder; the scale folder is ``scale/``).
FAMILY_NAMES = (
    ("absolute", None, "escaped.png"),  # the name: the case folder's "escaped"
    ("parent", "../../x", "x.png"),
    ("slash", "a/b", "scale/scaling/a/b.png"),
    ("dots", "..", "scale/scaling/...png"),
    ("empty", "", "scale/scaling/.png"),
    ("NUL", "a\0b", None),
    ("too long", "f" * 65, None),
)


def _absolute_family(cid: str, root: Path) -> Case:
    return _family_named(cid, str(root / "escaped"), "escaped.png", root)


for _what, _name, _written in FAMILY_NAMES:
    _cid = f"scaling.json: a family name {_what}"
    if _name is None and _written:
        _add(3, _cid, _absolute_family)
    else:
        _add(3, _cid, _family_named, _name, _written)


@_case(3, "scaling.json: two families of one name")
def _family_twice(root: Path) -> Case:
    doc = scaling_document(2)
    doc["families"][1]["name"] = "sphere"
    folder = analysis_folder(root, "scaling.json", doc)
    return Case(
        "scaling.json: two families of one name",
        ["report", str(folder)],
        root=root,
        **_error(
            ": families[1].name: 'sphere' is also the name of families[0]", folder / "scaling.json"
        ),
    )


#: Symlinks where a page writes: (document, its page, the link inside the folder).
PAGE_LINKS = (
    ("scaling.json", "scaling.html", "static/report.css"),
    ("scaling.json", "scaling.html", "static"),
    ("scaling.json", "scaling.html", "scaling"),
    ("scaling.json", "scaling.html", "scaling/sphere.png"),
    ("scaling.json", "scaling.html", "scaling.html"),
    ("bias.json", "bias.html", "bias"),
    ("bias.json", "bias.html", "bias/0.png"),
    ("bias.json", "bias.html", "bias.html"),
    ("bias.json", "bias.html", "static/report.css"),
)


def _document(name: str) -> dict:
    return scaling_document() if name == "scaling.json" else bias_document()


def _page_files(document: str, page: str, relative: str, folder: Path) -> list[Path]:
    """The files a page writes, less the link ``relative`` and what lies behind it."""
    files = [
        page,
        "static/report.css",
        "scaling/sphere.png" if page == "scaling.html" else "bias/0.png",
    ]
    return [folder / f for f in files if f != relative and not f.startswith(relative + "/")]


def _page_link(cid: str, document: str, page: str, relative: str, root: Path) -> Case:
    folder = analysis_folder(root, document, _document(document))
    is_folder = "." not in relative
    target = victim_folder(root) if is_folder else victim(root)
    at = link(folder / relative, target)
    return Case(
        cid,
        ["report", str(folder)],
        root=root,
        victims={} if is_folder else _victims(target),
        folders={target: listing(target)} if is_folder else {},
        absent=_page_files(document, page, relative, folder),  # refused before any is drawn
        **_error(LINK_FRAGMENT, at),
    )


for _document_name, _page, _relative in PAGE_LINKS:
    _add(
        3, f"{_document_name}: {_relative} a symlink", _page_link, _document_name, _page, _relative
    )


def _fixed_temporary(cid: str, document: str, page: str, root: Path) -> Case:
    """The old writer's fixed temporary name: never used now, so a link there stays."""
    folder = analysis_folder(root, document, _document(document))
    target = victim(root)
    link(folder / f"{page}.tmp", target)
    return Case(cid, ["report", str(folder)], 0, root=root, victims=_victims(target))


for _document_name, _page in (("scaling.json", "scaling.html"), ("bias.json", "bias.html")):
    _add(4, f"{_document_name}: {_page}.tmp a symlink", _fixed_temporary, _document_name, _page)


# --------------------------------------------------------------------------- 5: bounds


def _bound(cid: str, name: str, make, fragment, root: Path) -> Case:
    from shadowproof.reports import documents

    folder = analysis_folder(root, name, make(documents))
    images = folder / ("bias" if name == "bias.json" else "scaling")
    return Case(
        cid,
        ["report", str(folder)],
        root=root,
        absent=[images, folder / name.replace(".json", ".html")],  # nothing drawn
        **_error(fragment(documents), folder / name),
    )


def _many_values(d):
    doc = bias_document()
    for entry in doc["lights"][0]["kinds"].values():
        entry["values"] = [0.001 * k for k in range(d.MAX_BIAS_VALUES + 1)]
    return doc


def _many_points(d):
    doc = scaling_document()
    measured = doc["families"][0]["measured"]
    measured[SILHOUETTES] = measured[SILHOUETTES] * (d.MAX_SCALING_POINTS // 2 + 1)
    return doc


def _many_samples(d):
    doc = scaling_document()
    samples = doc["families"][0]["measured"][SILHOUETTES][0]["samples"]
    samples["gpu_ms"] = [1.0] * (d.MAX_SCALING_SAMPLES + 1)
    return doc


BOUNDS = (
    (
        "bias.json: 3000 records",
        "bias.json",
        lambda d: bias_document(3000),
        lambda d: f": lights: 3000 entries, more than the {d.MAX_BIAS_RECORDS} (MAX_BIAS_RECORDS)",
    ),
    (
        "scaling.json: 2000 families",
        "scaling.json",
        lambda d: scaling_document(2000),
        lambda d: (
            f": families: 2000 entries, more than the {d.MAX_SCALING_FAMILIES} "
            "(MAX_SCALING_FAMILIES)"
        ),
    ),
    (
        "bias.json: a curve of MAX_BIAS_VALUES + 1 values",
        "bias.json",
        _many_values,
        lambda d: (
            f".values: {d.MAX_BIAS_VALUES + 1} entries, more than the "
            f"{d.MAX_BIAS_VALUES} (MAX_BIAS_VALUES)"
        ),
    ),
    (
        "scaling.json: more sizes than MAX_SCALING_POINTS",
        "scaling.json",
        _many_points,
        lambda d: "(MAX_SCALING_POINTS)",
    ),
    (
        "scaling.json: MAX_SCALING_SAMPLES + 1 samples",
        "scaling.json",
        _many_samples,
        lambda d: f".samples.gpu_ms: {d.MAX_SCALING_SAMPLES + 1} entries",
    ),
)

for _cid, _name, _make, _fragment in BOUNDS:
    _add(5, _cid, _bound, _name, _make, _fragment)


@_case(5, "scaling.json: over MAX_DOCUMENT_BYTES (a sparse file, never read)")
def _document_bytes(root: Path) -> Case:
    from shadowproof.reports import documents

    folder = root / "scale"
    folder.mkdir(parents=True)
    with open(folder / "scaling.json", "wb") as fh:  # sparse: never read
        fh.truncate(documents.MAX_DOCUMENT_BYTES + 1)
    return Case(
        "scaling.json: over MAX_DOCUMENT_BYTES",
        ["report", str(folder)],
        root=root,
        **_error("(MAX_DOCUMENT_BYTES)", folder / "scaling.json"),
    )


# --------------------------------------------------------------------------- 6: malformed


def _change(make, change):
    doc = make()
    change(doc)
    return doc


def _at(doc, path):
    for key in path:
        doc = doc[key]
    return doc


def _drop(*path):
    return lambda doc: _at(doc, path[:-1]).pop(path[-1])


def _put(path, value):
    return lambda doc: _at(doc, path[:-1]).__setitem__(path[-1], value)


#: Nesting of the deep documents (Python's recursion limit is 1000).
DEEP = 10_000
_s, _b = scaling_document, bias_document
_KINDS = ("lights", 0, "kinds")
_DEPTH = ("lights", 0, "kinds", "depth_bias")
_POINTS = ("families", 0, "measured", SILHOUETTES)


def _no_gpu_samples_at_the_first_size(doc):
    _at(doc, _POINTS)[0]["samples"]["gpu_ms"] = []
    doc["exponents"][0]["first"] = None


def _mathtext_label(doc):
    measured = _at(doc, ("families", 0, "measured"))
    measured["$\\sqrt{$ <b>x</b>"] = measured[SILHOUETTES]


#: ``(id, document, content, exit code, fragment)``: the issue's ten faults first, then
#: more of their kind, then valid oddities that must draw (exit 0).
MALFORMED = (
    # The ten "internal failure" cases.
    ("KeyError families", "scaling.json", _change(_s, _drop("families")), 2, ": families: missing; expected a list"),
    ("KeyError lights", "bias.json", _change(_b, _drop("lights")), 2, ": lights: missing; expected a list"),
    ("KeyError measured", "scaling.json", _change(_s, _drop("families", 0, "measured")), 2, ": families[0].measured: missing; expected an object"),
    ("KeyError scene", "bias.json", _change(_b, _drop("lights", 0, "scene")), 2, ": lights[0].scene: missing; expected a string"),
    ("TypeError string indices", "scaling.json", _change(_s, _put(("families",), ["sphere"])), 2, ": families[0]: a string; expected an object"),
    ("ValueError no kinds", "bias.json", _change(_b, _put(_KINDS, {})), 2, ": lights[0].kinds: 0 entries; expected at least 1"),
    ("not JSON", "scaling.json", b"{families: [}", 2, ": not JSON (at line 1, column 2"),
    ("not UTF-8", "bias.json", b'{"kind": "bias\xff\xfe"}', 2, ": not UTF-8 (at byte 14)"),
    ("nested 10,000 deep (lists)", "scaling.json", b"[" * DEEP + b"]" * DEEP, 2, ": nested too deeply to parse"),
    ("nested 10,000 deep (objects)", "bias.json", b'{"a":' * DEEP + b"1" + b"}" * DEEP, 2, ": nested too deeply to parse"),
    # More of their kind.
    ("a list, not an object", "bias.json", b"[]", 2, ": a list; expected a JSON object"),
    ("the other verb's document", "bias.json", _s(), 2, ": kind: 'scaling'; expected 'bias'"),
    ("schema_version a string", "scaling.json", _change(_s, _put(("schema_version",), "1")), 2, ": schema_version: '1'; this shadowproof reads version 1"),
    ("NaN", "scaling.json", json.dumps(_s()).replace("0.5", "NaN", 1).encode(), 2, "NaN is not a JSON number"),
    ("a key twice", "bias.json", b'{"kind": "bias", "kind": "bias"}', 2, "key 'kind' appears twice"),
    ("environment missing", "scaling.json", _change(_s, _drop("environment")), 2, ": environment: missing; expected an object"),
    ("an exponent a string", "scaling.json", _change(_s, _put(("exponents", 0, "growth", "exponent"), "0.5")), 2, ": exponents[0].growth.exponent: a string; expected a finite number"),
    ("a verdict without holds", "scaling.json", _change(_s, _drop("verdicts", 0, "holds")), 2, ": verdicts[0].holds: missing; expected true or false"),
    ("a sample a string", "scaling.json", _change(_s, _put((*_POINTS, 0, "samples", "gpu_ms", 0), "1")), 2, f".{SILHOUETTES}[0].samples.gpu_ms[0]: a string; expected a finite number"),
    ("a size without x", "scaling.json", _change(_s, _drop(*_POINTS, 1, "x")), 2, f".{SILHOUETTES}[1].x: missing; expected a finite number"),
    ("a window of one number", "bias.json", _change(_b, _put((*_DEPTH, "window"), [0.1])), 2, ".kinds.depth_bias.window: [0.1]; expected null (empty) or [low, high]"),
    ("a window missing", "bias.json", _change(_b, _drop(*_DEPTH, "window")), 2, ".kinds.depth_bias.window: missing; expected null"),
    ("a curve shorter than its values", "bias.json", _change(_b, _put((*_DEPTH, "predicted", "acne_rate"), [0.1])), 2, ".predicted.acne_rate: 1 rates for 4 bias values"),
    ("no values", "bias.json", _change(_b, _put((*_DEPTH, "values"), [])), 2, ".kinds.depth_bias.values: 0 entries; expected at least 1"),
    ("max_rate over 1", "bias.json", _change(_b, _put(("lights", 0, "max_rate"), 2)), 2, ": lights[0].max_rate: a number; expected a share in [0, 1]"),
    ("verified without the sweep", "bias.json", _change(_b, _put(("verified",), True)), 2, ".kinds.depth_bias.measured: missing; expected an object"),
    ("a light index true", "bias.json", _change(_b, _put(("lights", 0, "light"), True)), 2, ": lights[0].light: a boolean; expected a light index"),
    # Valid oddities that must draw.
    ("one bias kind (one axes, not a row of them)", "bias.json", _change(_b, _put(_KINDS, {"depth_bias": bias_record()["kinds"]["depth_bias"]})), 0, ""),
    ("mathtext and markup in a scene name", "bias.json", _change(_b, _put(("lights", 0, "scene"), "$\\frac{1}{$ <b>x</b>")), 0, ""),
    ("mathtext and markup in a label", "scaling.json", _change(_s, _mathtext_label), 0, ""),
    ("a size without GPU samples (first null)", "scaling.json", _change(_s, _no_gpu_samples_at_the_first_size), 0, ""),
    ("no families at all", "scaling.json", _change(_s, lambda d: d.update(families=[], exponents=[], verdicts=[])), 0, ""),
)  # fmt: skip


def _malformed(cid: str, name: str, content, code: int, fragment: str, root: Path) -> Case:
    text = content if isinstance(content, bytes) else None
    folder = analysis_folder(root, name, None if text else content, text=text)
    page = folder / name.replace(".json", ".html")
    return Case(
        cid,
        ["report", str(folder)],
        code,
        fragment,
        folder / name if code else None,
        root=root,
        absent=[] if code == 0 else [page],
    )


for _cid, _name, _content, _code, _fragment in MALFORMED:
    _add(6, f"{_name}: {_cid}", _malformed, _name, _content, _code, _fragment)


# --------------------------------------------------------------------------- 7: camera.json


def export_folder(root: Path, camera: bytes | None) -> Path:
    """An export folder holding ``camera`` as its camera.json (None: a sparse 17 MiB)."""
    folder = root / "exported"
    folder.mkdir(parents=True)
    if camera is None:
        with open(folder / "camera.json", "wb") as fh:  # sparse: never read
            fh.truncate(17 * 2**20)
    else:
        (folder / "camera.json").write_bytes(camera)
    return folder


def score_argv(folder: Path, root: Path) -> list[str]:
    """``score --export-dir FOLDER`` with an image that camera.json is checked before."""
    return ["score", "--export-dir", str(folder), "--visibility", str(root / "v.exr")] + [
        "-o",
        str(root / "scored"),
    ]


def _camera(cid: str, camera: bytes | None, fragment: str, root: Path) -> Case:
    folder = export_folder(root, camera)
    return Case(
        cid,
        score_argv(folder, root),
        root=root,
        absent=[root / "scored"],
        **_error(fragment, folder / "camera.json"),
    )


CAMERAS = (
    ("nested 10,000 deep (lists)", b"[" * DEEP + b"]" * DEEP, "nested too deeply to parse"),
    ("nested 10,000 deep (objects)", b'{"a":' * DEEP + b"1" + b"}" * DEEP, "nested too deeply"),
    ("not UTF-8", b'{"scene": "\xff"}', "not UTF-8 (at byte 11)"),
    ("a list", b"[1, 2]", "not a JSON object"),
    ("scene a number", b'{"scene": 1, "content_hash": "x"}', ": scene: not a string"),
    ("17 MiB (a sparse file, never read)", None, "bytes of any camera.json"),
)

for _cid, _camera_bytes, _fragment in CAMERAS:
    _add(7, f"camera.json: {_cid}", _camera, _camera_bytes, _fragment)


# --------------------------------------------------------------------------- FIFOs


def fifo_case(cid: str, root: Path) -> Case:
    """A FIFO where a document is read (``scaling.json``, ``bias.json`` or camera.json):
    refused from its ``stat``, never opened to block. Run it in a child process."""
    if cid == "camera.json":
        folder = root / "exported"
        folder.mkdir(parents=True)
        os.mkfifo(folder / "camera.json")
        argv = score_argv(folder, root)
    else:
        folder = root / ANALYSIS_FOLDERS[cid]
        folder.mkdir(parents=True)
        os.mkfifo(folder / cid)
        argv = ["report", str(folder)]
    where = folder / ("camera.json" if cid == "camera.json" else cid)
    return Case(f"{cid}: a FIFO", argv, root=root, **_error("not a regular file", where))


FIFOS = ("scaling.json", "bias.json", "camera.json")
