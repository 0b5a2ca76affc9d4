"""Runs a plan: reference frames first (cached), then every case through an executor.

A *case* is one scene, one light, one technique configuration, one effect. Cases go
through a ``concurrent.futures.Executor``: in this process for ``--jobs 1``, else in
spawned worker processes, each with its own GL context; a distributed executor with the
same interface can take the same tasks.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import tempfile
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from dataclasses import dataclass
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

import multiprocessing
import numpy as np

from shadowproof import scenes
from shadowproof.raster import registry
from shadowproof.raster.context import describe, get_context
from shadowproof.raster.gpu_scene import GPUScene
from shadowproof.scenes.errors import UserError
from shadowproof.scenes.transform import transformed
from shadowproof.reference import Reference, ReferenceCache, make_pool
from shadowproof.reference.embree import require_embree

from . import images, metrics, reflection, soft
from .results import SCHEMA_VERSION, write_results
from .suite import Plan, TechniqueConfig

#: Timed repetitions per case; the median is reported.
DEFAULT_REPETITIONS = 5


class InlineExecutor(Executor):
    """An Executor that runs each task when it is submitted, in this process."""

    def submit(self, fn, /, *args, **kwargs):
        future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # handed to the caller through the future
            if isinstance(exc, KeyboardInterrupt):
                raise
            future.set_exception(exc)
        return future


@dataclass(frozen=True)
class CaseTask:
    """Everything a worker needs to run one case (picklable)."""

    scene_target: str
    allow_outside: bool
    light: int
    technique: TechniqueConfig
    out_dir: str
    cache_dir: str
    repetitions: int
    effect: str = "hard_shadows"
    offset: tuple = (0.0, 0.0, 0.0)
    scale: float = 1.0
    reference_samples: int | None = None  # area-light overrides (see reference.area)
    reference_stderr: float | None = None


def params_hash(config: TechniqueConfig) -> str:
    text = json.dumps([config.name, config.params], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:6]


def case_id(scene_name: str, light: int, config: TechniqueConfig) -> str:
    return f"{scene_name}/light{light}/{config.name}-{params_hash(config)}"


def load_target(target: str, allow_outside: bool, offset=(0.0, 0.0, 0.0), scale: float = 1.0):
    """Load a scene target, moved by ``offset`` and scaled by ``scale`` (see --translate)."""
    scene = scenes.resolve_scene(target, allow_outside=allow_outside)
    if tuple(offset) == (0.0, 0.0, 0.0) and scale == 1.0:
        return scene
    return transformed(scene, offset, scale)


# Per-process memo: a worker runs many cases of the same scene in a row.
_memo: dict = {}


def _scene_state(task: CaseTask):
    if _memo.get("target") != (task.scene_target, task.cache_dir):
        if "gpu_scene" in _memo:
            _memo["gpu_scene"].release()
        _memo.clear()
        scene = load_target(task.scene_target, task.allow_outside, task.offset, task.scale)
        # Read only: the reference pass of `run` stored every frame; a frame it could not
        # store (a full disk) is traced again here, not written again by every worker.
        frame = Reference(ReferenceCache(task.cache_dir, read_only=True),
                          samples=task.reference_samples,
                          target_stderr=task.reference_stderr).frame(scene)
        _memo.update(target=(task.scene_target, task.cache_dir), scene=scene, frame=frame,
                     gpu_scene=GPUScene(get_context(), scene))
    return _memo["scene"], _memo["frame"], _memo["gpu_scene"]


def release_worker_state() -> None:
    if "gpu_scene" in _memo:
        _memo["gpu_scene"].release()
    _memo.clear()


def score(scene, frame, light: int, result) -> tuple[dict, np.ndarray]:
    """Hard-shadow metrics and the error-class map of a technique's result for one light."""
    lv = frame.lights[light]
    tolerance = np.full(lv.visibility.shape, scene.scoring.edge_tolerance_px, np.float32)
    if result.texel_footprint_px is not None:
        # Never below the scene's tolerance: a sub-pixel texel would otherwise make the
        # camera's own pixel-level sampling of an edge count as acne or peter-panning.
        tolerance = np.maximum(tolerance, np.nan_to_num(result.texel_footprint_px))
    return metrics.score_hard_shadows(metrics.HardShadowInputs(
        reference_visibility=lv.visibility,
        technique_visibility=result.visibility,
        scored=frame.hit & lv.receives,
        geometry_match=result.primitive_id == frame.primitive_id,
        occluder_distance=lv.occluder_distance,
        edge_tolerance_px=tolerance,
        contact_distance=scene.contact_distance,
    ))


def _score_hard_case(scene, frame, light, result):
    values, classes = score(scene, frame, light, result)
    return values, metrics.error_class_image(classes)


#: Effect -> ``scorer(scene, frame, light, result) -> (metrics, error image (H, W, 3) uint8)``.
SCORERS = {"hard_shadows": _score_hard_case, "soft_shadows": soft.score_case,
           "planar_reflections": reflection.score_case}


def case_effect(scene, light) -> str | None:
    """The effect a light's cases score, or None when the scene does not simulate it."""
    effect = "soft_shadows" if light.is_area else "hard_shadows"
    return effect if effect in scene.effects and effect in SCORERS else None


def case_effects(scene, light) -> list[str]:
    """Every effect a light's cases score: its shadows (:func:`case_effect`) and, in a scene
    that simulates ``planar_reflections``, the reflections (hard lights: the reference
    traces no area lights from reflected points)."""
    effects = [e for e in (case_effect(scene, light),) if e is not None]
    if "planar_reflections" in scene.effects and not light.is_area:
        effects.append("planar_reflections")
    return effects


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


def run_case(task: CaseTask) -> dict:
    """Render, score and write the artifacts of one case; return its results.json record."""
    scene, frame, gpu_scene = _scene_state(task)
    technique = registry.get(task.technique.name)()
    result = technique.render(gpu_scene.ctx, gpu_scene, task.light, task.technique.params,
                              task.repetitions)
    values, error_image = SCORERS[task.effect](scene, frame, task.light, result)
    out = Path(task.out_dir)
    artifacts = case_artifacts(scene.name, task.light, task.technique)
    case_dir = Path(artifacts["technique_visibility"]).parent
    light_dir = Path(artifacts["reference_visibility"]).parent
    technique_vis = np.where(frame.hit | (result.primitive_id >= 0), result.visibility, np.nan)
    write_case_images(out, frame, task.light, artifacts, technique_vis, error_image)
    if result.texel_footprint_px is not None:
        artifacts["texel_footprint"] = str(case_dir / "texel_footprint.exr")
        images.write_exr(out / artifacts["texel_footprint"], result.texel_footprint_px)
    if task.effect == "planar_reflections":
        artifacts["reference_reflected_visibility"] = str(
            light_dir / "reference_reflected_visibility.exr")
        artifacts["technique_reflected_visibility"] = str(
            case_dir / "technique_reflected_visibility.exr")
        if not (out / artifacts["reference_reflected_visibility"]).exists():
            images.write_exr(out / artifacts["reference_reflected_visibility"],
                             frame.mirror.light(task.light).visibility)
        images.write_exr(out / artifacts["technique_reflected_visibility"],
                         result.reflected_visibility)
    return case_record(scene, frame, task.light, task.technique, task.effect, values,
                       result.timing, result.diagnostics, artifacts)


def scene_summary(scene, cache_status) -> dict:
    """A scene's entry in results.json's ``scenes``: what was simulated, from where."""
    return {"file": str(scene.source_path) if scene.source_path else None,
            "effects": list(scene.effects), "description": scene.description,
            "reference_cache": cache_status}


def results_document(environment_info: dict, scenes_info: dict, cases: list) -> dict:
    """The whole results.json (schema 1)."""
    return {
        "schema_version": SCHEMA_VERSION,
        "shadowproof_version": metadata.version("shadowproof"),
        "created": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "environment": environment_info,
        "scenes": scenes_info,
        "cases": cases,
    }


def environment(gl_info: dict | None = None) -> dict:
    """results.json's ``environment``; ``gl_info`` defaults to this process's GL context."""
    info = dict(gl_info) if gl_info is not None else describe(get_context())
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


def plan_tasks(plan: Plan, loaded: dict, out_dir: Path, cache_dir: Path,
               allow_outside: bool, repetitions: int, offset=(0.0, 0.0, 0.0),
               scale: float = 1.0) -> list[CaseTask]:
    tasks = []
    for target in plan.scene_targets:
        scene = loaded[target]
        for k, light in enumerate(scene.lights):
            for effect in case_effects(scene, light):
                for config in plan.techniques[target]:
                    if effect in registry.get(config.name).effects:
                        tasks.append(CaseTask(target, allow_outside, k, config, str(out_dir),
                                              str(cache_dir), repetitions, effect,
                                              tuple(offset), float(scale)))
    return tasks


def _make_executor(jobs: int) -> Executor:
    if jobs <= 1:
        return InlineExecutor()
    return ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"))


def run(plan: Plan, out_dir: Path, *, jobs: int = 1, cache_dir: Path | None = None,
        use_cache: bool = True, allow_outside: bool = False,
        repetitions: int = DEFAULT_REPETITIONS, offset=(0.0, 0.0, 0.0), scale: float = 1.0,
        progress=None, reference_samples: int | None = None,
        reference_stderr: float | None = None) -> dict:
    """Run every case of ``plan`` and write ``out_dir/results.json``.

    Parameters
    ----------
    reference_samples, reference_stderr : int, float or None
        Area-light reference overrides: cap of samples per pixel and target standard
        error (``--reference-samples``, ``--reference-stderr``; see ``reference.area``).
    progress : callable or None
        Called as ``progress(kind, payload)``: ``("scenes", n_scenes)``, ``("reference",
        scene_name)`` before each scene's reference, ``("plan", n_cases)`` and ``("case",
        record)`` after each case. Library code prints nothing itself.
    """
    out_dir = Path(out_dir)
    progress = progress or (lambda kind, payload: None)
    loaded = {t: load_target(t, allow_outside, offset, scale)  # fail early, before any work
              for t in plan.scene_targets}
    seen = {}
    for target, scene in loaded.items():
        if scene.name in seen:
            raise UserError(f"{target}: name: {scene.name!r} is also the name of "
                            f"{seen[scene.name]}; scenes in one run need distinct names "
                            "(case ids and artifact folders are named after them)")
        seen[scene.name] = target
    require_embree()
    env = environment()
    with tempfile.TemporaryDirectory(prefix="shadowproof-cache-") as scratch:
        cache_root = Path(cache_dir) if use_cache and cache_dir else None
        if use_cache and cache_root is None:
            cache_root = ReferenceCache().directory.parent
        if not use_cache:
            cache_root = Path(scratch)  # this run's frames only; the user's cache untouched
        cache = ReferenceCache(cache_root)
        pool = make_pool()
        try:
            reference = Reference(cache, pool, samples=reference_samples,
                                  target_stderr=reference_stderr)
            statuses = {}
            progress("scenes", len(loaded))
            for target, scene in loaded.items():
                progress("reference", scene.name)
                status = reference.frame(scene).cache["status"]
                statuses[scene.name] = status if use_cache else "off"
        finally:
            if pool is not None:
                pool.shutdown()
        tasks = plan_tasks(plan, loaded, out_dir, cache_root, allow_outside, repetitions,
                           offset, scale)
        tasks = [dataclasses.replace(t, reference_samples=reference_samples,
                                     reference_stderr=reference_stderr) for t in tasks]
        progress("plan", len(tasks))
        cases = []
        executor = _make_executor(jobs)
        try:
            if isinstance(executor, InlineExecutor):
                # One case at a time, so each reports as it finishes and a failure stops
                # the run at once.
                futures = (executor.submit(run_case, task) for task in tasks)
            else:
                futures = [executor.submit(run_case, task) for task in tasks]
            for future in futures:
                record = future.result()
                record["diagnostics"]["reference_cache"] = statuses[record["scene"]]
                cases.append(record)
                progress("case", record)
        finally:
            executor.shutdown(cancel_futures=True)
            release_worker_state()
    results = results_document(
        env, {s.name: scene_summary(s, statuses[s.name]) for s in loaded.values()}, cases)
    write_results(out_dir / "results.json", results)
    return results
