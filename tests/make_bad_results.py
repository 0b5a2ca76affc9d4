"""Write the malformed and hostile run folders of issue 12 (items 1, 9, 10) into tests/data.

    python tests/make_bad_results.py            # rewrite tests/data/bad_results/
    python tests/make_bad_results.py --check    # exit 1 if the folder is out of date

Each case is a folder holding the ``results.json`` a reader of run folders meets (``report``,
``gate`` on either side, ``pareto``), derived from one valid run document
(:data:`VALID`). What cannot live in git (a FIFO, a symlink to a device, a sparse file of
gigabytes) is a ``setup`` step in ``cases.json`` that tests/test_run_folders.py carries
out in a temporary copy. ``cases.json`` says, per case and reader, what it must get:
``error`` (exit 2, one line holding ``fragment``, which names the key or the file) or
``ok`` (exit 0: the reader runs correctly). The output is deterministic, and the test
regenerates it and compares, so the committed files and the counts cannot drift.
"""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path

from make_bad_inputs import generator_main

FOLDER = Path(__file__).resolve().parent / "data" / "bad_results"
#: The readers of a run folder, as tests/test_run_folders.py calls them. ``score`` reads
#: no run folder yet (it writes a fresh one); when it does, it goes through the same
#: ``harness.records.results.read_run_folder``.
READERS = ("report", "gate_run", "gate_baseline", "pareto")
#: Larger than ``harness.records.results.MAX_ARTIFACT_BYTES`` and ``MAX_RESULTS_BYTES``: a sparse
#: file that is never read.
HUGE_BYTES = 3 * 2**30

CASE_DIR = "cases/box/light0/shadow_map-5b3aed"
ARTIFACTS = {
    "reference_visibility": "cases/box/light0/reference_visibility.exr",
    "reference_position": "cases/box/reference_position.exr",
    "technique_visibility": f"{CASE_DIR}/technique_visibility.exr",
    "error_classes": f"{CASE_DIR}/error_classes.png",
}
#: Width and height of the images tests/test_run_folders.py writes at ARTIFACTS.
IMAGE_SIZE = (8, 6)

#: A valid run's results.json: one case, as `shadowproof run` writes it (metrics cut to
#: those the readers use).
VALID = {
    "schema_version": 1,
    "shadowproof_version": "0.1.0",
    "created": "2026-01-01T00:00:00Z",
    "environment": {
        "gl_renderer": "llvmpipe",
        "gl_version": "4.5",
        "embree": "embreex 4.4",
        "python": "3.11",
        "cpu": "test x2",
        "platform": "Linux",
    },
    "scenes": {
        "box": {
            "file": None,
            "effects": ["hard_shadows"],
            "description": "a box",
            "reference_cache": "miss",
        }
    },
    "cases": [
        {
            "id": "box/light0/shadow_map-5b3aed",
            "scene": "box",
            "scene_file": None,
            "scene_hash": "0123456789abcdef",
            "light": 0,
            "light_type": "directional",
            "effect": "hard_shadows",
            "technique": "shadow_map",
            "params": {"resolution": 2048, "depth_bias": 0.0},
            "metrics": {
                "scored_pixels": 40,
                "agreement": 0.975,
                "false_lit_rate": 0.025,
                "false_shadow_rate": 0.0,
                "acne_rate": 0.0,
                "iou": 0.9,
                "boundary_mean_px": None,
            },
            "timing": {
                "technique_gpu_ms": 1.5,
                "technique_gpu_ms_min": 1.4,
                "technique_gpu_ms_max": 1.6,
                "technique_cpu_ms": 1.7,
                "technique_cpu_ms_min": 1.6,
                "technique_cpu_ms_max": 1.8,
                "repetitions": 5,
                "reference_ms": 10.0,
            },
            "counters": {"primary_rays": 48},
            "diagnostics": {"reference_cache": "miss"},
            "artifacts": dict(ARTIFACTS),
        }
    ],
}

ERROR = {r: "error" for r in READERS}
#: What a reader that opens no image does with a run folder it can compare.
READ_WITHOUT_IMAGES = {"report": "error", "gate_run": "ok", "gate_baseline": "ok", "pareto": "ok"}


def _doc(change=None) -> dict:
    doc = copy.deepcopy(VALID)
    if change is not None:
        change(doc)
    return doc


def _case(**keys):
    def change(doc):
        for key, value in keys.items():
            if value is _DROP:
                doc["cases"][0].pop(key)
            else:
                doc["cases"][0][key] = value

    return change


def _set(path, value):
    """Set (or, with _DROP, remove) a nested key of case 0, e.g. ("metrics", "iou")."""

    def change(doc):
        table = doc["cases"][0]
        for key in path[:-1]:
            table = table[key]
        if value is _DROP:
            table.pop(path[-1])
        else:
            table[path[-1]] = value

    return change


def _top(**keys):
    def change(doc):
        for key, value in keys.items():
            if value is _DROP:
                doc.pop(key)
            else:
                doc[key] = value

    return change


_DROP = object()


def _text(doc) -> bytes:
    return (json.dumps(doc, indent=1) + "\n").encode()


def _replace_text(old: str, new: str) -> bytes:
    text = _text(VALID).decode()
    assert old in text, old
    return text.replace(old, new, 1).encode()


def _baseline(**changes) -> dict:
    doc = {
        "kind": "shadowproof-baseline",
        "schema_version": 1,
        "baseline_version": 1,
        "shadowproof_version": "0.1.0",
        "created": "2026-01-01T00:00:00Z",
        "source": "run",
        "source_created": VALID["created"],
        "environment": VALID["environment"],
        "cases": [
            {
                k: VALID["cases"][0][k]
                for k in (
                    "id",
                    "scene",
                    "light",
                    "effect",
                    "technique",
                    "params",
                    "metrics",
                    "timing",
                )
            }
        ],
    }
    doc.update(changes)
    return doc


def cases() -> list[dict]:
    """Every case: id, what, results.json bytes (or None), setup steps, expect, fragment."""
    out = []

    def add(cid, what, data, fragment, expect=ERROR, setup=(), report=None):
        """``report``: what the report's line holds where it differs from ``fragment``."""
        fragments = {
            r: (report if r == "report" and report else fragment)
            for r in READERS
            if expect[r] == "error"
        }
        out.append(
            {
                "id": cid,
                "what": what,
                "data": data,
                "setup": list(setup),
                "expect": dict(expect),
                "fragment": fragments,
            }
        )

    ok = {r: "ok" for r in READERS}
    add("valid", "the valid run folder every case is made from", _text(VALID), "", ok)
    tech = "cases[0].artifacts.technique_visibility"
    # --- item 1: artifact paths that leave the run folder, symlinks, special files, size
    add(
        "artifact-dotdot",
        "an artifact path with ../ to the password-hash file",
        _text(_doc(_set(("artifacts", "error_classes"), "../../../../../../etc/shadow"))),
        "cases[0].artifacts.error_classes: '../../../../../../etc/shadow' points outside",
    )
    add(
        "artifact-absolute",
        "an absolute artifact path",
        _text(_doc(_set(("artifacts", "error_classes"), "/etc/shadow"))),
        "cases[0].artifacts.error_classes: '/etc/shadow' points outside",
    )
    add(
        "artifact-symlink-file",
        "the error image a symlink to /etc/shadow",
        _text(VALID),
        "error_classes.png: a symlink",
        setup=[{"op": "symlink", "path": ARTIFACTS["error_classes"], "to": "/etc/shadow"}],
    )
    add(
        "artifact-symlink-relative",
        "the error image a relative symlink to a file beside the run folder",
        _text(VALID),
        "error_classes.png: a symlink",
        setup=[
            {
                "op": "symlink",
                "path": ARTIFACTS["error_classes"],
                "to": "../../../../../outside.png",
            }
        ],
    )
    add(
        "artifact-symlink-folder",
        "the scene's folder cases/box a symlink elsewhere",
        _text(VALID),
        "cases/box: a symlink",
        setup=[{"op": "symlink", "path": "cases/box", "to": "/etc"}],
    )
    add(
        "artifact-symlink-device",
        "the error image a symlink to /dev/zero",
        _text(VALID),
        "error_classes.png: a symlink",
        setup=[{"op": "symlink", "path": ARTIFACTS["error_classes"], "to": "/dev/zero"}],
    )
    add(
        "artifact-fifo",
        "the error image a FIFO",
        _text(VALID),
        "error_classes.png: a FIFO, not an image file",
        setup=[{"op": "fifo", "path": ARTIFACTS["error_classes"]}],
    )
    add(
        "artifact-folder",
        "the technique image a folder",
        _text(VALID),
        "technique_visibility.exr: a folder, not an image file",
        setup=[{"op": "folder", "path": ARTIFACTS["technique_visibility"]}],
    )
    add(
        "artifact-huge",
        "a 3 GB (sparse) error image",
        _text(VALID),
        f"error_classes.png: {HUGE_BYTES} bytes, more than",
        setup=[{"op": "sparse", "path": ARTIFACTS["error_classes"], "bytes": HUGE_BYTES}],
    )
    add(
        "artifact-through-a-file",
        "an artifact path that runs through a file",
        _text(
            _doc(_set(("artifacts", "error_classes"), f"{ARTIFACTS['technique_visibility']}/x.png"))
        ),
        "technique_visibility.exr: not a folder",
    )
    add(
        "artifacts-null",
        "artifacts: null",
        _text(_doc(_case(artifacts=None))),
        "cases[0].artifacts: null; expected an object",
    )
    add(
        "artifacts-list",
        "artifacts as a list",
        _text(_doc(_case(artifacts=["a.png"]))),
        "cases[0].artifacts: a list; expected an object",
    )
    add(
        "artifacts-missing",
        "no artifacts (as a baseline case): the gate and pareto need none",
        _text(_doc(_case(artifacts=_DROP))),
        "cases[0].artifacts: missing",
        READ_WITHOUT_IMAGES,
    )
    add(
        "artifact-key-missing",
        "no technique_visibility artifact",
        _text(_doc(_set(("artifacts", "technique_visibility"), _DROP))),
        f"{tech}: missing",
        READ_WITHOUT_IMAGES,
    )
    add(
        "artifact-number",
        "an artifact path that is a number",
        _text(_doc(_set(("artifacts", "technique_visibility"), 7))),
        f"{tech}: 7 is not a path",
    )
    add(
        "artifact-empty",
        "an empty artifact path",
        _text(_doc(_set(("artifacts", "technique_visibility"), ""))),
        f"{tech}: '' is not",
    )
    add(
        "artifact-nul",
        "a NUL byte in an artifact path",
        _text(_doc(_set(("artifacts", "technique_visibility"), "cases/a\u0000.exr"))),
        f"{tech}: not a usable path",
    )
    add(
        "artifact-missing-file",
        "an artifact named but not there (a results.json kept without its images)",
        _text(VALID),
        "technique_visibility.exr: no such artifact",
        READ_WITHOUT_IMAGES,
        setup=[{"op": "remove", "path": ARTIFACTS["technique_visibility"]}],
    )
    # --- item 9: the document's shape
    add(
        "cases-numbers",
        "cases as numbers",
        _text(_doc(_top(cases=[1, 2]))),
        "cases[0]: expected an object, found a number",
    )
    add(
        "cases-number",
        "cases a number",
        _text(_doc(_top(cases=3))),
        "cases: expected a list of cases, found a number",
    )
    add(
        "cases-object",
        "cases an object",
        _text(_doc(_top(cases={"a": 1}))),
        "cases: expected a list of cases, found an object",
    )
    add(
        "cases-missing",
        "no cases",
        _text(_doc(_top(cases=_DROP))),
        "cases: expected a list of cases, found missing",
    )
    add(
        "case-string",
        "a case that is a string",
        _text(_doc(_top(cases=["box"]))),
        "cases[0]: expected an object, found a string",
    )
    add(
        "metrics-list",
        "metrics as a list",
        _text(_doc(_case(metrics=[0.5]))),
        "cases[0].metrics: a list; expected an object",
    )
    add(
        "metrics-null",
        "metrics: null",
        _text(_doc(_case(metrics=None))),
        "cases[0].metrics: null; expected an object",
    )
    add(
        "metric-string",
        "a string metric",
        _text(_doc(_set(("metrics", "acne_rate"), "0.01"))),
        "cases[0].metrics.acne_rate: '0.01' is not a number",
    )
    add(
        "metric-bool",
        "a boolean metric",
        _text(_doc(_set(("metrics", "acne_rate"), True))),
        "cases[0].metrics.acne_rate: True is not a number",
    )
    add(
        "metric-object",
        "a metric that is an object",
        _text(_doc(_set(("metrics", "acne_rate"), {"v": 1}))),
        "cases[0].metrics.acne_rate: {'v': 1} is not a number",
    )
    add(
        "metric-nan",
        "a NaN literal",
        _replace_text('"acne_rate": 0.0', '"acne_rate": NaN'),
        "NaN is not a JSON number",
    )
    add(
        "metric-infinity",
        "an Infinity literal",
        _replace_text('"acne_rate": 0.0', '"acne_rate": Infinity'),
        "Infinity is not a JSON",
    )
    add(
        "metric-minus-infinity",
        "a -Infinity literal",
        _replace_text('"acne_rate": 0.0', '"acne_rate": -Infinity'),
        "-Infinity is not a JSON",
    )
    add(
        "metric-overflow",
        "1e999, which parses as infinity",
        _replace_text('"acne_rate": 0.0', '"acne_rate": 1e999'),
        "cases[0].metrics.acne_rate: inf is not a number",
    )
    add(
        "id-missing",
        "a case without id",
        _text(_doc(_case(id=_DROP))),
        "cases[0].id: missing; expected a string",
    )
    add(
        "id-number",
        "an id that is a number",
        _text(_doc(_case(id=5))),
        "cases[0].id: a number; expected a string",
    )
    add(
        "id-empty",
        "an empty id",
        _text(_doc(_case(id=""))),
        "cases[0].id: an empty string; expected a string",
    )
    add(
        "scene-missing",
        "a case without scene",
        _text(_doc(_case(scene=_DROP))),
        "cases[0].scene: missing",
    )
    add(
        "technique-missing",
        "a case without technique",
        _text(_doc(_case(technique=_DROP))),
        "cases[0].technique: missing",
    )
    add(
        "light-missing",
        "a case without light",
        _text(_doc(_case(light=_DROP))),
        "cases[0].light: missing; expected a light index",
    )
    add(
        "light-string",
        "light as a string",
        _text(_doc(_case(light="0"))),
        "cases[0].light: '0'; expected a light index",
    )
    add(
        "light-bool",
        "light: true",
        _text(_doc(_case(light=True))),
        "cases[0].light: True; expected a light index",
    )
    add(
        "light-negative",
        "light -1",
        _text(_doc(_case(light=-1))),
        "cases[0].light: -1; expected a light index",
    )
    add(
        "effect-number",
        "effect a number",
        _text(_doc(_case(effect=3))),
        "cases[0].effect: 3; expected a string",
    )
    add(
        "timing-missing",
        "a case without timing",
        _text(_doc(_case(timing=_DROP))),
        "cases[0].timing: missing",
    )
    add(
        "timing-list",
        "timing as a list",
        _text(_doc(_case(timing=[1.5]))),
        "cases[0].timing: a list; expected an object",
    )
    add(
        "timing-string",
        "a timing that is a string",
        _text(_doc(_set(("timing", "technique_gpu_ms"), "fast"))),
        "cases[0].timing.technique_gpu_ms: 'fast' is not a number",
    )
    add(
        "timing-gpu-missing",
        "no technique_gpu_ms",
        _text(_doc(_set(("timing", "technique_gpu_ms"), _DROP))),
        "cases[0].timing.technique_gpu_ms: missing",
    )
    add(
        "params-null",
        "params: null",
        _text(_doc(_case(params=None))),
        "cases[0].params: null; expected an object",
    )
    add(
        "params-list",
        "params as a list",
        _text(_doc(_case(params=[2048]))),
        "cases[0].params: a list; expected an object",
    )
    add(
        "diagnostics-string",
        "diagnostics a string",
        _text(_doc(_case(diagnostics="x"))),
        "cases[0].diagnostics: a string; expected an object",
    )
    add(
        "deep-nesting",
        "200,000-deep nesting",
        b'{"schema_version": 1, "cases": ' + b"[" * 200_000 + b"]" * 200_000 + b"}\n",
        "nested too deeply to parse",
    )
    add("top-list", "a list, not an object", b"[1, 2, 3]\n", "expected a JSON object, found a list")
    add("top-null", "null", b"null\n", "expected a JSON object, found null")
    add("empty-file", "an empty file", b"", "invalid JSON at line 1, column 1")
    add("truncated", "a file cut short", _text(VALID)[:300], "corrupted results (invalid JSON")
    add(
        "not-utf8",
        "bytes that are not UTF-8",
        b'{"schema_version": 1, "\xff\xfe": 1}',
        "not UTF-8 at byte",
    )
    add(
        "bom",
        "a byte-order mark",
        b"\xef\xbb\xbf" + _text(VALID),
        "corrupted results (invalid JSON at line 1, column 1)",
    )
    add(
        "duplicate-key",
        "a key twice in one object",
        _replace_text('"light": 0,', '"light": 0,\n  "light": 1,'),
        "key 'light' appears twice in one object",
    )
    add(
        "environment-list",
        "environment a list",
        _text(_doc(_top(environment=[]))),
        "environment: a list; expected an object",
    )
    add(
        "scenes-list",
        "scenes a list",
        _text(_doc(_top(scenes=["box"]))),
        "scenes: a list; expected an object",
    )
    add(
        "scene-entry-string",
        "a scene entry that is a string",
        _text(_doc(_top(scenes={"box": "a box"}))),
        "scenes.box: a string; expected an object",
    )
    add(
        "created-number",
        "created a number",
        _text(_doc(_top(created=2026))),
        "created: 2026; expected a string",
    )
    # --- item 10: what the gate could not compare
    add(
        "schema-true",
        "schema_version: true",
        _text(_doc(_top(schema_version=True))),
        "schema_version: True is not supported",
    )
    add(
        "schema-float",
        "schema_version: 1.0",
        _text(_doc(_top(schema_version=1.0))),
        "schema_version: 1.0 is not supported",
    )
    add(
        "schema-string",
        'schema_version: "1"',
        _text(_doc(_top(schema_version="1"))),
        "schema_version: '1' is not supported",
    )
    add(
        "schema-2",
        "schema_version: 2",
        _text(_doc(_top(schema_version=2))),
        "schema_version: 2 is not supported",
    )
    add(
        "schema-missing",
        "no schema_version",
        _text(_doc(_top(schema_version=_DROP))),
        "schema_version: missing",
    )

    def duplicated(doc):
        doc["cases"].append(copy.deepcopy(doc["cases"][0]))

    add(
        "duplicate-ids",
        "two cases with one id (a false 'case missing' in the gate)",
        _text(_doc(duplicated)),
        "cases[1].id: 'box/light0/shadow_map-5b3aed' is also the id of cases[0]",
    )
    add(
        "baseline-file",
        "a real baseline file (gate --update-baseline) where a run folder is "
        "expected: the report needs images",
        _text(_baseline()),
        "kind: 'shadowproof-baseline': a baseline file",
        READ_WITHOUT_IMAGES,
    )
    add(
        "baseline-version-2",
        "a baseline of an unknown baseline_version",
        _text(_baseline(baseline_version=2)),
        "baseline_version: 2 is not supported",
        report="kind: 'shadowproof-baseline': a baseline file",
    )
    add(
        "baseline-version-float",
        "baseline_version: 1.0",
        _text(_baseline(baseline_version=1.0)),
        "baseline_version: 1.0 is not supported",
        report="kind: 'shadowproof-baseline': a baseline file",
    )
    add(
        "kind-unknown",
        "a kind that is not a baseline",
        _text(_doc(_top(kind="other"))),
        "kind: 'other' is not 'shadowproof-baseline'",
    )
    # --- item 9: results.json that is not a regular file of bounded size
    add(
        "results-fifo",
        "results.json a FIFO (a reader must not hang)",
        None,
        "not a regular file (a FIFO)",
        setup=[{"op": "fifo", "path": "results.json"}],
    )
    add(
        "results-zero-device",
        "results.json a symlink to /dev/zero",
        None,
        "not a regular file (a character device)",
        setup=[{"op": "symlink", "path": "results.json", "to": "/dev/zero"}],
    )
    add(
        "results-folder",
        "results.json a folder",
        None,
        "not a regular file (a folder)",
        setup=[{"op": "folder", "path": "results.json"}],
    )
    add(
        "results-huge",
        "a 3 GB (sparse) results.json",
        None,
        f"{HUGE_BYTES} bytes, more than",
        setup=[{"op": "sparse", "path": "results.json", "bytes": HUGE_BYTES}],
    )
    add("results-missing", "a folder without results.json", None, "no such results file")
    return out


def write_all(folder: Path) -> list[dict]:
    """Write every case's folder and ``cases.json``; return the index."""
    folder.mkdir(parents=True, exist_ok=True)
    index = []
    for case in cases():
        case_dir = folder / case["id"]
        case_dir.mkdir()
        data = case.pop("data")
        if data is not None:
            (case_dir / "results.json").write_bytes(data)
        else:
            (case_dir / ".keep").write_text("results.json is made by the test (setup)\n")
        index.append(case)
    (folder / "cases.json").write_text(json.dumps(index, indent=1) + "\n")
    return index


def main(argv: list[str]) -> int:
    return generator_main(
        argv,
        FOLDER,
        write_all,
        "tests/make_bad_results.py",
        lambda index: f"{len(index)} run folders",
    )


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
