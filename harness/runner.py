"""Runs a plan: reference frames first (cached), then every case through an executor.

A *case* is one scene, one light, one technique configuration, one effect. Cases go
through a ``concurrent.futures.Executor``: in this process for ``--jobs 1``, else in
spawned worker processes, each with its own GL context; a distributed executor with the
same interface can take the same tasks.
"""

from __future__ import annotations

import dataclasses
import tempfile
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import multiprocessing
import numpy as np

from shadowproof import scenes
from shadowproof.raster import registry
from shadowproof.raster.context import describe, get_context
from shadowproof.raster.gpu_scene import GPUScene
from shadowproof.scenes.errors import UserError
from shadowproof.scenes.limits import require_scored_pixels
from shadowproof.scenes.transform import transformed
from shadowproof.reference import Reference, ReferenceCache, make_pool
from shadowproof.reference.embree import require_embree

from . import animation, images
from .results import (DEFAULT_REPETITIONS, case_artifacts, case_record, results_document,
                      scene_summary, write_case_images, write_results)
from .results import environment as results_environment
from .scoring import SCORERS, case_effects
# Re-exported for callers that know them from here (tests, benchmarks, docs/make_figures.py).
from .results import TechniqueConfig, case_id, params_hash  # noqa: F401
from .scoring import case_effect, score_hard as score  # noqa: F401
from .suite import Plan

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
    animated: bool = False  # an animated scene: every frame is a case's (harness.animation)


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
        frame = Reference(ReferenceCache(task.cache_dir), samples=task.reference_samples,
                          target_stderr=task.reference_stderr).frame(scene)
        _memo.update(target=(task.scene_target, task.cache_dir), scene=scene, frame=frame,
                     gpu_scene=GPUScene(get_context(), scene))
    return _memo["scene"], _memo["frame"], _memo["gpu_scene"]


def release_worker_state() -> None:
    if "gpu_scene" in _memo:
        _memo["gpu_scene"].release()
    _memo.clear()


def run_case(task: CaseTask) -> dict:
    """Render, score and write the artifacts of one case; return its results.json record."""
    if task.animated:
        return animation.run_case(task)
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


def environment() -> dict:
    """results.json's ``environment`` of a run in this process (its GL context)."""
    return results_environment(describe(get_context()))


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
                                              tuple(offset), float(scale),
                                              animated=scene.animation is not None))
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
                if scene.animation is not None:  # every frame's reference: harness.animation
                    status = animation.trace_references(reference, scene, offset, scale)
                else:
                    frame = reference.frame(scene)
                    require_scored_pixels(scene, frame.hit,
                                          [lv and lv.receives for lv in frame.lights])
                    status = frame.cache["status"]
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
