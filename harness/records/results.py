"""The run's files: ``results.json``, its cases and artifacts, and baseline files.

Everything that fixes what a results file or a baseline file holds is here, with the
reading (version checks) and the atomic writing of both; the runner, ``shadowproof
score``, the gate and the report all go through it. Nothing here renders or imports
OpenGL: the GL description of a run's environment is handed in.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import stat
from dataclasses import dataclass
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

import numpy as np

from shadowproof.harness.records import images
from shadowproof.scenes.errors import UserError
from shadowproof.scenes.files import (
    BoundedReadError,
    StrictJSONError,
    parse_strict_json,
    read_bounded,
    replacing,
)
from shadowproof.scenes.limits import MAX_PIXELS
from shadowproof.scenes.spelling import value_text

SCHEMA_VERSION = 1

#: ``kind`` of a baseline file, which tells it from a ``results.json``.
BASELINE_KIND = "shadowproof-baseline"
#: Version of the baseline file layout (its ``baseline_version``).
BASELINE_VERSION = 1
#: What a baseline keeps of each case: its identity, metrics and timing.
BASELINE_CASE_KEYS = ("id", "scene", "light", "effect", "technique", "params", "metrics", "timing")


#: Largest results.json or baseline file read: about 100,000 cases of some 2.5 kB each,
#: far more than any suite holds; a bigger file is refused before it is read.
MAX_RESULTS_BYTES = 256 * 2**20
#: Largest artifact a reader opens: the biggest image a run writes (MAX_PIXELS pixels of
#: four float32 channels, uncompressed) plus room for the file's header. A run folder
#: naming a bigger file names something a run never wrote.
MAX_ARTIFACT_BYTES = MAX_PIXELS * 4 * 4 + 2**20
#: Longest artifact path accepted (Linux's PATH_MAX).
MAX_ARTIFACT_PATH = 4096
#: Artifacts every case of a run names (a reflection-only case names the reflected
#: reference instead of ``reference_visibility``).
REQUIRED_ARTIFACTS = ("technique_visibility", "error_classes")


#: Timing entries that are not numbers: whether the GL timer's readings were plausible
#: (``raster.gpu_scene.timed``) and, when not, why.
TIMING_FLAGS = {"gpu_timing_reliable": bool, "gpu_timing_note": str}
TIMING_FLAG_WORDS = {"gpu_timing_reliable": "true or false", "gpu_timing_note": "a string"}


def gpu_timing_unreliable(case: dict) -> str | None:
    """Why a case's GPU timing cannot be judged (its note), or None when it can."""
    timing = case.get("timing") or {}
    if timing.get("gpu_timing_reliable") is False:
        return timing.get("gpu_timing_note") or "the GL timer's readings were implausible"
    return None


class ResultsError(UserError):
    """A results.json or baseline file that is missing, corrupted or of an unknown schema."""


class OutputPathError(UserError):
    """A path under an output folder that is a symlink or escapes the folder."""


# --------------------------------------------------------------------------- case identity


@dataclass(frozen=True)
class TechniqueConfig:
    """One technique with fully resolved parameters."""

    name: str
    params: dict

    @property
    def label(self) -> str:
        return f"{self.name}({', '.join(f'{k}={value_text(v)}' for k, v in self.params.items())})"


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


def reference_images(frame, light: int, artifacts: dict, scene_light=None) -> dict:
    """The reference images a case shows, by artifact key: shared by every case of its
    scene (position) or of its scene light (visibility).

    A light whose shadows the scene does not simulate (reflection cases only) has no
    reference visibility: its key is dropped from ``artifacts``. With ``scene_light`` (the
    scene's :class:`~shadowproof.scenes.model.Light` number ``light``) ``artifacts`` also
    names the light's shading, which :func:`write_reference_images` makes (a case needs
    only its name).
    """
    shared = {"reference_position": frame.position.astype(np.float32)}
    if scene_light is not None:  # the report's shaded view of the scene (docs/reports.md)
        artifacts["reference_shading"] = str(
            Path(artifacts["reference_visibility"]).with_name("reference_shading.exr")
        )
    if frame.lights[light] is not None:
        shared["reference_visibility"] = frame.lights[light].visibility
        if getattr(frame.lights[light], "stderr", None) is not None:  # area lights: how exact
            artifacts["reference_stderr"] = str(  # the truth is, beside the error image
                Path(artifacts["reference_visibility"]).with_name("reference_stderr.exr")
            )
            shared["reference_stderr"] = frame.lights[light].stderr
    else:
        artifacts.pop("reference_visibility", None)
    return shared


def lambert_shading(frame, scene_light) -> np.ndarray:
    """The cosine between each seen surface's normal and the direction to the light.

    A picture of the scene's shape for the report's shaded view, from the reference's
    traced normals and positions, no new rays; no metric reads it.

    Parameters
    ----------
    frame : ReferenceFrame
    scene_light : Light
        The scene's light (an area light is taken at its centre).

    Returns
    -------
    (H, W) float32
        ``max(N . L, 0)`` with ``N`` the camera-facing unit normal and ``L`` the unit
        direction to the light: 0 where the surface faces away, NaN where the primary ray
        missed.
    """
    # The reference's own light directions (the shadow rays'), imported with the frame.
    from shadowproof.reference.rays import dot3, light_directions

    height, width = frame.primitive_id.shape
    points = np.asarray(frame.position, np.float64).reshape(-1, 3)
    to_light, _ = light_directions(scene_light, points, np.zeros(3))  # positions are world
    cosine = dot3(np.asarray(frame.normal, np.float64).reshape(-1, 3), to_light)
    return np.maximum(cosine, 0.0).astype(np.float32).reshape(height, width)


def write_reference_images(out: Path, frame, light: int, artifacts: dict, scene_light=None) -> None:
    """Write (or rewrite) the shared reference images of a case (with ``scene_light``,
    its shading: :func:`reference_images`).

    Always written, never skipped because a file is there: a scene edited under the same
    name and run into the same folder must not keep the old scene's reference images.
    """
    for key, image in reference_images(frame, light, artifacts, scene_light).items():
        images.write_exr(output_path(out, artifacts[key]), image)
    if scene_light is not None:
        shading = lambert_shading(frame, scene_light)
        images.write_exr(output_path(out, artifacts["reference_shading"]), shading)


def write_case_images(
    out: Path,
    frame,
    light: int,
    artifacts: dict,
    technique_visibility: np.ndarray,
    error_image: np.ndarray,
    *,
    reference: bool = True,
    scene_light=None,
) -> None:
    """Write a case's images; ``reference=False`` leaves out the shared reference images
    (a run writes them once per scene light, :func:`write_reference_images`)."""
    if reference:
        write_reference_images(out, frame, light, artifacts, scene_light)
    else:
        reference_images(frame, light, artifacts, scene_light)  # only the artifact keys
    images.write_exr(output_path(out, artifacts["technique_visibility"]), technique_visibility)
    images.write_png(output_path(out, artifacts["error_classes"]), error_image)


def case_record(
    scene,
    frame,
    light: int,
    config: TechniqueConfig,
    effect: str,
    values: dict,
    timing: dict,
    diagnostics: dict,
    artifacts: dict,
) -> dict:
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
        "counters": {
            "primary_rays": frame.primary_rays,
            "shadow_rays": lv.shadow_rays if lv is not None else 0,
            "reflection_rays": frame.reflection_rays,
            "reflected_shadow_rays": frame.mirror.shadow_rays if frame.mirror else 0,
            "reflection_passes": int(diagnostics.get("reflection_passes", 0)),
            "area_light_samples": getattr(lv, "area_light_samples", 0) or 0,
        },
        "diagnostics": {**diagnostics, "reference_cache": frame.cache.get("status")},
        "artifacts": artifacts,
    }


def scene_summary(scene, cache_status) -> dict:
    """A scene's entry in results.json's ``scenes``: what was simulated, from where."""
    return {
        "file": str(scene.source_path) if scene.source_path else None,
        "effects": list(scene.effects),
        "description": scene.description,
        "reference_cache": cache_status,
    }


#: GL renderers that rasterise on the CPU (Mesa's): their timings rank techniques on that
#: machine only, not as a GPU would.
SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast")


def is_software_renderer(gl_renderer: str) -> bool:
    """Whether ``gl_renderer`` (``GL_RENDERER``) is a software rasteriser."""
    return any(name in str(gl_renderer).lower() for name in SOFTWARE_RENDERERS)


def environment(gl_info: dict) -> dict:
    """The ``environment`` of every file a verb writes (results.json, scaling.json):
    ``gl_info`` (the GL renderer and version) and the machine. The one place it is made."""
    info = dict(gl_info)
    info.update(
        embree=f"embreex {metadata.version('embreex')}",
        python=platform.python_version(),
        cpu=_cpu_name(),
        platform=platform.platform(),
    )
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
    """Write ``text`` to ``path`` through a temporary file renamed into place.

    The file gets the permissions of any new file (0666 less the umask), not mkstemp's 0600
    (:func:`~shadowproof.scenes.files.replacing`).
    """
    with replacing(path, prefix=prefix) as tmp:
        tmp.write_text(text)


def write_results(path: Path, results: dict) -> None:
    """Write ``results`` to ``path`` atomically: a temporary file renamed into place."""
    _write_atomically(path, json.dumps(results, indent=1, allow_nan=False) + "\n", ".results-")


def _unread_results(path: Path, exc: BoundedReadError) -> str:
    """The one line for a results file :func:`read_bounded` would not read."""
    if exc.kind == "missing":
        return f"{path}: no such results file (run `shadowproof run` first)"
    if exc.kind == "not_regular":
        return (
            f"{path}: not a regular file ({exc.detail}); a results file is a plain file "
            "written by `shadowproof run`"
        )
    if exc.kind == "too_large":
        size = f"{exc.detail} bytes, more than" if exc.detail is not None else "more than"
        return f"{path}: {size} the {MAX_RESULTS_BYTES} bytes a results file may hold"
    return f"{path}: cannot read results: {exc.detail}"


def _json_fault(path: Path, exc: StrictJSONError) -> str:
    """The one line for a results file :func:`parse_strict_json` refused."""
    rerun = "; re-run `shadowproof run`"
    if exc.kind == "not_utf8":
        return f"{path}: corrupted results (not UTF-8 at byte {exc.detail}){rerun}"
    if exc.kind == "invalid":
        line, column, _ = exc.detail
        return f"{path}: corrupted results (invalid JSON at line {line}, column {column}){rerun}"
    if exc.kind == "too_deep":
        return f"{path}: corrupted results (nested too deeply to parse)"
    return f"{path}: corrupted results ({exc.detail})"


def read_document(path) -> tuple[Path, dict]:
    """Read the JSON object of a results or baseline file: a run folder or the file itself.

    Only a regular file of at most :data:`MAX_RESULTS_BYTES` is opened (a FIFO or a device
    is refused from its ``stat``, never read); NaN and Infinity literals, duplicate keys and
    nesting deeper than Python's recursion limit are refused. Returns the file read and its
    top-level object (whose schema is not checked yet).

    Raises
    ------
    ResultsError
        With the file and what is wrong.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "results.json"
    try:
        data = parse_strict_json(read_bounded(path, MAX_RESULTS_BYTES))
    except BoundedReadError as exc:
        raise ResultsError(_unread_results(path, exc)) from None
    except StrictJSONError as exc:
        raise ResultsError(_json_fault(path, exc)) from None
    if not isinstance(data, dict):
        raise ResultsError(
            f"{path}: expected a JSON object, found {_json_type(data)}; this is "
            "not a shadowproof results file"
        )
    return path, data


def _file_kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISLNK, "a symlink"),
    ):
        if test(mode):
            return name
    return "a special file"


def _json_type(value) -> str:
    if value is None:
        return "null"
    return {
        bool: "a boolean",
        int: "a number",
        float: "a number",
        str: "a string",
        list: "a list",
        dict: "an object",
    }.get(type(value), type(value).__name__)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def flat_artifacts(artifacts: dict):
    """``(key, path)`` for every path a case's artifacts name: a value is a path, or (an
    animated case's ``frames``) an object of lists of paths, one a frame."""
    for key, value in artifacts.items():
        if isinstance(value, dict):
            for name, paths in value.items():
                for n, relative in enumerate(paths if isinstance(paths, list) else [paths]):
                    yield f"{key}.{name}[{n}]", relative
        else:
            yield key, value


def check_artifact_name(where: str, key: str, relative) -> None:
    """Refuse an artifact path that is not a plain relative path inside its run folder."""
    if not isinstance(relative, str) or not relative:
        raise ResultsError(
            f"{where}: {key}: {relative!r} is not a path (a non-empty string "
            "relative to the run folder)"
        )
    if len(relative) > MAX_ARTIFACT_PATH or "\0" in relative:
        raise ResultsError(f"{where}: {key}: not a usable path (too long or a NUL byte)")
    parts = Path(relative).parts
    if Path(relative).is_absolute() or ".." in parts:
        raise ResultsError(
            f"{where}: {key}: {relative!r} points outside the run folder; "
            "artifact paths are relative to it, without '..'"
        )


def _check_case(where: str, k: int, case, *, artifacts_required: bool) -> None:
    at = f"cases[{k}]"
    if not isinstance(case, dict):
        raise ResultsError(f"{where}: {at}: expected an object, found {_json_type(case)}")
    for key, kind, name in (
        ("id", str, "a string"),
        ("scene", str, "a string"),
        ("technique", str, "a string"),
        ("metrics", dict, "an object"),
    ):
        if not isinstance(case.get(key), kind) or (kind is str and not case[key]):
            found = (
                "missing"
                if key not in case
                else "an empty string"
                if case[key] == ""
                else _json_type(case[key])
            )
            raise ResultsError(f"{where}: {at}.{key}: {found}; expected {name}")
    light = case.get("light")
    if isinstance(light, bool) or not isinstance(light, int) or light < 0:
        found = "missing" if "light" not in case else repr(light)
        raise ResultsError(
            f"{where}: {at}.light: {found}; expected a light index (an integer, 0 or more)"
        )
    for key in ("effect", "light_type"):
        if key in case and not isinstance(case[key], str):
            raise ResultsError(f"{where}: {at}.{key}: {case[key]!r}; expected a string")
    for key in ("params", "counters", "diagnostics"):
        if key in case and not isinstance(case[key], dict):
            raise ResultsError(f"{where}: {at}.{key}: {_json_type(case[key])}; expected an object")
    for name, value in case["metrics"].items():
        # A list is one value per part (cascade_error_rate: per cascade, metrics.md 1.1).
        parts = value if isinstance(value, list) else [value]
        if not all(v is None or _is_number(v) for v in parts):
            raise ResultsError(
                f"{where}: {at}.metrics.{name}: {value!r} is not a number; a "
                "metric is a finite number, or null when it has no pixels (or "
                "a list of those, one a part)"
            )
    _check_timing(where, at, case)
    if "artifacts" not in case and not artifacts_required:
        return  # a baseline file's case, or a reader that opens no image
    _check_artifacts(where, at, case, artifacts_required)


def _check_timing(where: str, at: str, case: dict) -> None:
    """A case's ``timing``: numbers of milliseconds (null where none could be read) and
    the two flags of :data:`TIMING_FLAGS`."""
    if "timing" not in case:
        raise ResultsError(f"{where}: {at}.timing: missing; expected an object of timings")
    timing = case.get("timing", {})
    if not isinstance(timing, dict):
        raise ResultsError(f"{where}: {at}.timing: {_json_type(timing)}; expected an object")
    for name, value in timing.items():
        if name in TIMING_FLAGS:
            if not isinstance(value, TIMING_FLAGS[name]):
                raise ResultsError(
                    f"{where}: {at}.timing.{name}: {value!r}; expected {TIMING_FLAG_WORDS[name]}"
                )
        elif value is not None and not _is_number(value):
            raise ResultsError(
                f"{where}: {at}.timing.{name}: {value!r} is not a number of "
                "milliseconds (or repetitions)"
            )
    if (
        case["technique"] != "external"
        and timing.get("gpu_timing_reliable") is not False
        and timing.get("repetitions") != 0
        and not _is_number(timing.get("technique_gpu_ms"))
    ):
        raise ResultsError(
            f"{where}: {at}.timing.technique_gpu_ms: missing; every rendered "
            "case records its GPU time, or says it is not reliable "
            "(gpu_timing_reliable: false)"
        )


def _check_artifacts(where: str, at: str, case: dict, artifacts_required: bool) -> None:
    """A case's ``artifacts``: the images every case names, as paths inside its run."""
    artifacts = case.get("artifacts")
    if not isinstance(artifacts, dict):
        found = "missing" if "artifacts" not in case else _json_type(artifacts)
        raise ResultsError(
            f"{where}: {at}.artifacts: {found}; expected an object of image "
            "paths (a baseline file keeps no artifacts: give the report a run "
            "folder)"
        )
    shown = (
        "reflected_visibility" if "reference_reflected_visibility" in artifacts else "visibility"
    )
    for key in (*REQUIRED_ARTIFACTS, f"reference_{shown}", f"technique_{shown}"):
        if key not in artifacts and artifacts_required:
            raise ResultsError(
                f"{where}: {at}.artifacts.{key}: missing; expected the path of the case's image"
            )
    for key, relative in flat_artifacts(artifacts):
        check_artifact_name(where, f"{at}.artifacts.{key}", relative)


def check_document(where, data: dict, *, artifacts: bool) -> None:
    """Check a results or baseline document against its schema (cli.md).

    ``artifacts``: every case must name its images (a reader that shows them); else a
    case's artifacts, where present, are still checked to be paths inside the run folder.

    Raises
    ------
    ResultsError
        Naming ``where``, the key and the bad value.
    """
    if "schema_version" not in data:
        raise ResultsError(
            f"{where}: schema_version: missing; this is not a shadowproof results file"
        )
    version = data["schema_version"]
    if type(version) is not int or version != SCHEMA_VERSION:
        raise ResultsError(
            f"{where}: schema_version: {version!r} is not supported (this "
            f"shadowproof reads version {SCHEMA_VERSION}, an integer); re-run "
            "`shadowproof run` to regenerate it"
        )
    if "kind" in data and data["kind"] != BASELINE_KIND:
        raise ResultsError(
            f"{where}: kind: {data['kind']!r} is not {BASELINE_KIND!r}; this "
            "is not a shadowproof results or baseline file"
        )
    for key in ("created", "shadowproof_version", "source", "source_created"):
        if data.get(key) is not None and not isinstance(data[key], str):
            raise ResultsError(f"{where}: {key}: {data[key]!r}; expected a string")
    for key in ("environment", "scenes"):
        if key in data and not isinstance(data[key], dict):
            raise ResultsError(f"{where}: {key}: {_json_type(data[key])}; expected an object")
    for name, info in data.get("scenes", {}).items():
        if not isinstance(info, dict):
            raise ResultsError(f"{where}: scenes.{name}: {_json_type(info)}; expected an object")
        if "description" in info and not isinstance(info["description"], str):
            raise ResultsError(f"{where}: scenes.{name}.description: expected a string")
        effects = info.get("effects", [])
        if not isinstance(effects, list) or not all(isinstance(e, str) for e in effects):
            raise ResultsError(f"{where}: scenes.{name}.effects: expected a list of names")
    cases = data.get("cases")
    if not isinstance(cases, list):
        found = "missing" if "cases" not in data else _json_type(cases)
        raise ResultsError(f"{where}: cases: expected a list of cases, found {found}")
    seen = {}
    for k, case in enumerate(cases):
        _check_case(where, k, case, artifacts_required=artifacts)
        if case["id"] in seen:
            raise ResultsError(
                f"{where}: cases[{k}].id: {case['id']!r} is also the id of "
                f"cases[{seen[case['id']]}]; every case id is unique"
            )
        seen[case["id"]] = k


def read_results(path) -> dict:
    """Load a run's results (a run folder or its results.json), checked against the schema.

    A baseline file is refused: it keeps no artifacts (use :func:`load_run_or_baseline`).
    """
    where, data = read_document(path)
    if data.get("kind") == BASELINE_KIND:
        raise ResultsError(
            f"{where}: kind: {BASELINE_KIND!r}: a baseline file, which keeps "
            "no images; give a run folder (its results.json) instead"
        )
    check_document(where, data, artifacts=True)
    check_artifact_files(where.parent, data)
    return data


def read_run_folder(path) -> tuple[Path, dict]:
    """A run folder and its checked results: ``(folder, results)``.

    ``path`` is the folder or its results.json. Artifacts of the results are opened through
    :func:`artifact_path` with the folder returned here.
    """
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    return folder, read_results(path)


def artifact_path(
    run_dir, relative, *, max_bytes: int = MAX_ARTIFACT_BYTES, missing_ok: bool = False
) -> Path | None:
    """The file an artifact path of a run names, checked: inside ``run_dir``, no symlink on
    the way, a regular file of at most ``max_bytes``.

    Every reader of a run folder (report, gate, pareto, score) goes through this; with
    ``missing_ok`` a missing file gives None (a reader that does not open it: the gate and
    pareto read a results.json kept without its images), anything else there is checked.

    Raises
    ------
    ResultsError
        An absolute path, ``..``, a symlink (the file or a folder on the way), a missing
        file, a FIFO, device or folder, or a file larger than ``max_bytes``.
    """
    run_dir = Path(run_dir)
    where = run_dir / "results.json"
    check_artifact_name(str(where), "artifact", relative)
    current = run_dir
    parts = Path(relative).parts
    for n, part in enumerate(parts):
        current = current / part
        try:
            info = os.lstat(current)
        except (FileNotFoundError, NotADirectoryError):
            if missing_ok:
                return None
            raise ResultsError(
                f"{current}: no such artifact (named in {where}); the run "
                "folder is incomplete: re-run `shadowproof run`"
            ) from None
        except OSError as exc:
            raise ResultsError(f"{current}: cannot read artifact: {exc.strerror}") from None
        if stat.S_ISLNK(info.st_mode):
            raise ResultsError(
                f"{current}: a symlink (named in {where}); a run's artifacts are "
                "plain files inside its folder, and symlinks are not followed"
            )
        last = n == len(parts) - 1
        if not last and not stat.S_ISDIR(info.st_mode):
            raise ResultsError(
                f"{current}: not a folder (on the path of artifact {relative!r} named in {where})"
            )
    if not stat.S_ISREG(info.st_mode):
        raise ResultsError(
            f"{current}: {_file_kind(info.st_mode)}, not an image file (named in {where})"
        )
    if info.st_size > max_bytes:
        raise ResultsError(
            f"{current}: {info.st_size} bytes, more than the {max_bytes} bytes "
            f"of the largest image a run writes (named in {where})"
        )
    return current


def check_artifact_files(run_dir, data: dict) -> None:
    """Refuse a run folder whose artifacts include a symlink, a special file or an oversized
    file (missing ones are allowed: see :func:`artifact_path`)."""
    for case in data["cases"]:
        for _, relative in flat_artifacts(case.get("artifacts") or {}):
            artifact_path(run_dir, relative, missing_ok=True)


def output_path(out_dir, relative) -> Path:
    """``out_dir / relative`` for writing, after refusing symlinks already under ``out_dir``.

    A symlink at any folder or file on the way (``cases/<scene>`` pointing elsewhere) would
    send the write outside the output folder; ``out_dir`` itself may be a symlink (the user
    named it).

    Raises
    ------
    OutputPathError
        Naming the symlink.
    """
    out_dir = Path(out_dir)
    parts = Path(relative).parts
    if Path(relative).is_absolute() or ".." in parts:
        raise OutputPathError(f"{out_dir}: {relative}: not a path inside the output folder")
    current = out_dir
    for part in parts:
        current = current / part
        if current.is_symlink():
            raise OutputPathError(
                f"{current}: a symlink inside the output folder {out_dir}; "
                "shadowproof writes only into plain folders there (remove "
                "the link or choose another -o)"
            )
    return current


def write_output(out_dir, relative, data: bytes | str) -> Path:
    """Write ``data`` (text as UTF-8) to ``out_dir / relative``: symlinks under ``out_dir``
    refused (:func:`output_path`), the file replaced atomically (:func:`replacing`).
    Returns the path written.

    Raises
    ------
    OutputPathError
        A symlink on the way, or a ``relative`` that leaves ``out_dir``.
    """
    path = output_path(out_dir, relative)
    with replacing(path) as tmp:
        tmp.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)
    return path


# --------------------------------------------------------------------------- baseline files


def load_run_or_baseline(path) -> dict:
    """A run (directory or results.json) or a baseline file, checked against its schema."""
    where, data = read_document(path)
    if data.get("kind") == BASELINE_KIND:
        version = data.get("baseline_version")
        if type(version) is not int or version != BASELINE_VERSION:
            raise ResultsError(
                f"{where}: baseline_version: {version!r} is not supported (this "
                f"shadowproof reads {BASELINE_VERSION}); rewrite it with "
                "`shadowproof gate RUN_DIR --baseline FILE --update-baseline`"
            )
    check_document(where, data, artifacts=False)
    check_artifact_files(where.parent, data)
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
        "cases": [
            {k: case[k] for k in BASELINE_CASE_KEYS if k in case} for case in results["cases"]
        ],
    }


def write_baseline(path, record: dict) -> None:
    """Write a baseline file atomically: one line per case, so diffs read case by case."""
    head = {k: v for k, v in record.items() if k != "cases"}
    lines = [json.dumps(head, allow_nan=False, separators=(",", ":"))[:-1] + ',"cases":[']
    cases = [
        json.dumps(c, allow_nan=False, separators=(",", ":"), sort_keys=True)
        for c in record["cases"]
    ]
    lines.append(",\n".join(cases))
    lines.append("]}")
    _write_atomically(path, "\n".join(lines) + "\n", ".baseline-")
