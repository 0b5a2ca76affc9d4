"""The run's files: ``results.json``, its cases and artifacts, and baseline files.

Everything that fixes what a results file or a baseline file holds is here, with the
reading (version checks) and the atomic writing of both; the runner, ``shadowproof
score``, the gate and the report all go through it. Nothing here renders or imports
OpenGL: the GL description of a run's environment is handed in.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import tempfile
from dataclasses import dataclass
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

import numpy as np

from shadowproof.scenes.errors import UserError

from . import images

SCHEMA_VERSION = 1

#: ``kind`` of a baseline file, which tells it from a ``results.json``.
BASELINE_KIND = "shadowproof-baseline"
#: Version of the baseline file layout (its ``baseline_version``).
BASELINE_VERSION = 1
#: Timed repetitions per case unless a run asks for others: a case's ``timing`` holds their
#: median and range (the gate needs at least three to judge a timing).
DEFAULT_REPETITIONS = 5

#: What a baseline keeps of each case: its identity, metrics and timing.
BASELINE_CASE_KEYS = ("id", "scene", "light", "effect", "technique", "params", "metrics",
                      "timing")


class ResultsError(UserError):
    """A results.json or baseline file that is missing, corrupted or of an unknown schema."""


# --------------------------------------------------------------------------- case identity

@dataclass(frozen=True)
class TechniqueConfig:
    """One technique with fully resolved parameters."""

    name: str
    params: dict

    @property
    def label(self) -> str:
        return f"{self.name}({', '.join(f'{k}={v}' for k, v in self.params.items())})"


def params_hash(config: TechniqueConfig) -> str:
    text = json.dumps([config.name, config.params], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:6]


def case_id(scene_name: str, light: int, config: TechniqueConfig) -> str:
    return f"{scene_name}/light{light}/{config.name}-{params_hash(config)}"


# --------------------------------------------------------------------------- case records

def case_artifacts(scene_name: str, light: int, config: TechniqueConfig) -> dict:
    """Paths (relative to OUT) of a case's images: reference ones shared per scene and light."""
    scene_dir = Path("cases") / scene_name
    light_dir = scene_dir / f"light{light}"
    case_dir = light_dir / f"{config.name}-{params_hash(config)}"
    return {
        "reference_visibility": str(light_dir / "reference_visibility.exr"),
        "reference_position": str(scene_dir / "reference_position.exr"),
        "technique_visibility": str(case_dir / "technique_visibility.exr"),
        "error_classes": str(case_dir / "error_classes.png"),
    }


def write_case_images(out: Path, frame, light: int, artifacts: dict,
                      technique_visibility: np.ndarray, error_image: np.ndarray) -> None:
    """Write a case's images; reference images only once per run (they are shared)."""
    shared = {"reference_position": frame.position.astype(np.float32)}
    if frame.lights[light] is not None:
        shared["reference_visibility"] = frame.lights[light].visibility
        if getattr(frame.lights[light], "stderr", None) is not None:  # area lights: how exact
            artifacts["reference_stderr"] = str(  # the truth is, beside the error image
                Path(artifacts["reference_visibility"]).with_name("reference_stderr.exr"))
            shared["reference_stderr"] = frame.lights[light].stderr
    else:  # the scene does not simulate this light's shadows (reflection cases only)
        artifacts.pop("reference_visibility")
    for key, image in shared.items():
        if not (out / artifacts[key]).exists():
            images.write_exr(out / artifacts[key], image)
    images.write_exr(out / artifacts["technique_visibility"], technique_visibility)
    images.write_png(out / artifacts["error_classes"], error_image)


def case_record(scene, frame, light: int, config: TechniqueConfig, effect: str, values: dict,
                timing: dict, diagnostics: dict, artifacts: dict) -> dict:
    """A case as results.json stores it (cli.md)."""
    lv = frame.lights[light]
    return {
        "id": case_id(scene.name, light, config),
        "scene": scene.name,
        "scene_file": str(scene.source_path) if scene.source_path else None,
        "scene_hash": scene.content_hash()[:16],
        "light": light,
        "light_type": scene.lights[light].type,
        "effect": effect,
        "technique": config.name,
        "params": config.params,
        "metrics": values,
        "timing": {**timing, "reference_ms": frame.reference_ms},
        "counters": {"primary_rays": frame.primary_rays,
                     "shadow_rays": lv.shadow_rays if lv is not None else 0,
                     "reflection_rays": frame.reflection_rays,
                     "reflected_shadow_rays": frame.mirror.shadow_rays if frame.mirror else 0,
                     "reflection_passes": int(diagnostics.get("reflection_passes", 0)),
                     "area_light_samples": getattr(lv, "area_light_samples", 0) or 0},
        "diagnostics": {**diagnostics, "reference_cache": frame.cache.get("status")},
        "artifacts": artifacts,
    }


def scene_summary(scene, cache_status) -> dict:
    """A scene's entry in results.json's ``scenes``: what was simulated, from where."""
    return {"file": str(scene.source_path) if scene.source_path else None,
            "effects": list(scene.effects), "description": scene.description,
            "reference_cache": cache_status}


def environment(gl_info: dict) -> dict:
    """results.json's ``environment``: ``gl_info`` (the GL renderer and version) and the rest."""
    info = dict(gl_info)
    info.update(embree=f"embreex {metadata.version('embreex')}",
                python=platform.python_version(), cpu=_cpu_name(),
                platform=platform.platform())
    return info


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()} x{os.cpu_count()}"
    except OSError:
        pass
    return f"{platform.processor() or platform.machine()} x{os.cpu_count()}"


def results_document(environment_info: dict, scenes_info: dict, cases: list) -> dict:
    """The whole results.json (schema 1)."""
    return {
        "schema_version": SCHEMA_VERSION,
        "shadowproof_version": metadata.version("shadowproof"),
        "created": _now(),
        "environment": environment_info,
        "scenes": scenes_info,
        "cases": cases,
    }


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


# --------------------------------------------------------------------------- results.json

def _write_atomically(path: Path, text: str, prefix: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=prefix, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_results(path: Path, results: dict) -> None:
    """Write ``results`` to ``path`` atomically: a temporary file renamed into place."""
    _write_atomically(path, json.dumps(results, indent=1, allow_nan=False) + "\n", ".results-")


def read_results(path: Path) -> dict:
    """Load a run's results (a run directory or its results.json), checking its schema."""
    path = Path(path)
    if path.is_dir():
        path = path / "results.json"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ResultsError(f"{path}: no such results file (run `shadowproof run` first)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ResultsError(f"{path}: cannot read results: {exc}") from None
    except json.JSONDecodeError as exc:
        raise ResultsError(f"{path}: corrupted results (invalid JSON at line {exc.lineno}, "
                           f"column {exc.colno}); re-run `shadowproof run`") from None
    if not isinstance(data, dict) or "schema_version" not in data:
        raise ResultsError(f"{path}: schema_version: missing; this is not a shadowproof results file")
    version = data["schema_version"]
    if version != SCHEMA_VERSION:
        raise ResultsError(f"{path}: schema_version: {version!r} is not supported (this shadowproof "
                           f"reads version {SCHEMA_VERSION}); re-run `shadowproof run` to regenerate it")
    if not isinstance(data.get("cases"), list):
        raise ResultsError(f"{path}: cases: expected a list of cases")
    return data


# --------------------------------------------------------------------------- baseline files

def load_run_or_baseline(path) -> dict:
    """A run (directory or results.json) or a baseline file, checked; cases validated."""
    path = Path(path)
    data = read_results(path)
    where = path / "results.json" if path.is_dir() else path
    if data.get("kind") == BASELINE_KIND:
        version = data.get("baseline_version")
        if version != BASELINE_VERSION:
            raise ResultsError(f"{where}: baseline_version: {version!r} is not supported (this "
                               f"shadowproof reads {BASELINE_VERSION}); rewrite it with "
                               "`shadowproof gate RUN_DIR --baseline FILE --update-baseline`")
    for k, case in enumerate(data["cases"]):
        if not isinstance(case, dict):
            raise ResultsError(f"{where}: cases[{k}]: expected a table")
        for key, kind in (("id", str), ("scene", str), ("light", int), ("technique", str),
                          ("metrics", dict)):
            if not isinstance(case.get(key), kind):
                raise ResultsError(f"{where}: cases[{k}].{key}: missing or not a "
                                   f"{kind.__name__}")
    return data


def baseline_record(results: dict, source: str) -> dict:
    """The compact baseline of a run: per case its identity, metrics and timing only."""
    return {
        "kind": BASELINE_KIND,
        "schema_version": SCHEMA_VERSION,
        "baseline_version": BASELINE_VERSION,
        "shadowproof_version": results.get("shadowproof_version"),
        "created": _now(),
        "source": source,
        "source_created": results.get("created"),
        "environment": results.get("environment", {}),
        "cases": [{k: case[k] for k in BASELINE_CASE_KEYS if k in case}
                  for case in results["cases"]],
    }


def write_baseline(path, record: dict) -> None:
    """Write a baseline file atomically: one line per case, so diffs read case by case."""
    head = {k: v for k, v in record.items() if k != "cases"}
    lines = [json.dumps(head, allow_nan=False, separators=(",", ":"))[:-1] + ',"cases":[']
    cases = [json.dumps(c, allow_nan=False, separators=(",", ":"), sort_keys=True)
             for c in record["cases"]]
    lines.append(",\n".join(cases))
    lines.append("]}")
    _write_atomically(path, "\n".join(lines) + "\n", ".baseline-")
