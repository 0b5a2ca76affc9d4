"""Running an animated case: every frame's reference and render, scored, and the sequence.

An animated scene (scene-format.md 1.1) is a sequence of v1 scenes, ``scene.frame(k)``.
Its references are traced (and cached) per frame by :func:`trace_references`, before any
case runs, like a still scene's one frame. :func:`run_case` then renders the technique on
every frame, scores each frame as a still case would be scored, and pairs consecutive
frames for the temporal metrics (:mod:`harness.scoring.temporal`).

A case's ``metrics`` hold, for every per-frame metric, its mean over the frames (so the
gate, pareto and the summary read an animated case like any other), the temporal metrics
and ``near_aliasing_rate`` / ``near_boundary_mean_px`` (the near half of the view). The
case's ``sequence`` holds every per-frame value, and each one's mean and max.
"""

from __future__ import annotations

import dataclasses

import hashlib
import statistics
from pathlib import Path

import numpy as np

from shadowproof import scenes
from shadowproof.raster import registry
from shadowproof.raster.context import get_context
from shadowproof.raster.gpu_scene import GPUScene
from shadowproof.reference import Reference, ReferenceCache
from shadowproof.scenes.errors import UserError
from shadowproof.scenes.limits import require_scored_pixels

from shadowproof.harness.records import images
from shadowproof.harness.scoring import metrics
from shadowproof.harness.run.oracle import ReferenceOracle
from shadowproof.harness.records.results import (
    case_artifacts,
    case_record,
    output_path,
    write_case_images,
)
from shadowproof.harness.scoring.scorers import SCORERS
from shadowproof.harness.scoring.temporal import (
    LIT_THRESHOLD,
    TemporalAccumulator,
    TemporalFrame,
    summarise_sequence,
)

#: Metrics over the near half of the view: the scored pixels at or below the median view
#: depth of the frame's scored pixels (where a single map's texels are largest on screen).
NEAR_HALF_METRICS = ("aliasing_rate", "boundary_mean_px")
NEAR_PREFIX = "near_"
#: Every key :func:`near_half_metrics` returns.
NEAR_METRIC_NAMES = tuple(NEAR_PREFIX + name for name in NEAR_HALF_METRICS)
#: Largest flicker count the flicker-heat image shows at full brightness.
FLICKER_HEAT_FULL = 8


def trace_references(reference: Reference, scene, offset=(0.0, 0.0, 0.0),
                     scale: float = 1.0) -> str:
    """Trace (or load from the cache) the reference of every frame of ``scene``.

    ``offset`` and ``scale`` are the run's ``--translate`` / ``--scale``: animated scenes
    do not move (their keyframes would have to move too), so anything else is refused.

    Returns
    -------
    str
        The cache status: ``hit`` when every frame came from the cache, ``miss`` when
        every frame was traced, else ``partial``.

    Raises
    ------
    UserError
        A frame with no scored pixel (:func:`~scenes.limits.require_scored_pixels`), or
        the run moves or scales the scene.
    """
    if tuple(offset) != (0.0, 0.0, 0.0) or scale != 1.0:
        raise UserError(f"{scene.source_path or scene.name}: animation: --translate and "
                        "--scale move still scenes only; run the animated scene unmoved")
    statuses = set()
    for k in range(scene.frame_count):
        still = scene.frame(k)
        frame = reference.frame(still)
        require_scored_pixels(still, frame.hit, [lv and lv.receives for lv in frame.lights])
        statuses.add(frame.cache["status"])
    return statuses.pop() if len(statuses) == 1 else "partial"


def near_half_metrics(scene, frame, light: int, result) -> dict:
    """``near_aliasing_rate`` and ``near_boundary_mean_px`` of one frame."""
    lv = frame.lights[light]
    scored = frame.hit & lv.receives & (result.primitive_id == frame.primitive_id)
    forward = scene.camera.basis()[0]
    depth = np.nan_to_num((frame.position - scene.camera.position) @ forward, nan=np.inf)
    near = scored & (depth <= np.median(depth[scored])) if scored.any() else scored
    tolerance = np.full(lv.visibility.shape, scene.scoring.edge_tolerance_px, np.float32)
    if result.texel_footprint_px is not None:
        tolerance = np.maximum(tolerance, np.nan_to_num(result.texel_footprint_px))
    values, _ = metrics.score_hard_shadows(metrics.HardShadowInputs(
        reference_visibility=lv.visibility, technique_visibility=result.visibility,
        scored=frame.hit & lv.receives & near, geometry_match=result.primitive_id ==
        frame.primitive_id, occluder_distance=lv.occluder_distance,
        edge_tolerance_px=tolerance, contact_distance=scene.contact_distance))
    return {NEAR_PREFIX + name: values[name] for name in NEAR_HALF_METRICS}


def temporal_frame(scene, frame, light: int, result) -> TemporalFrame:
    """What the temporal metrics read of one scored frame."""
    lv = frame.lights[light]
    tolerance = np.full(lv.visibility.shape, scene.scoring.edge_tolerance_px)
    if result.texel_footprint_px is not None:
        tolerance = np.maximum(tolerance, np.nan_to_num(result.texel_footprint_px))
    return TemporalFrame(
        camera=scene.camera, position=frame.position, primitive_id=frame.primitive_id,
        reference_lit=np.nan_to_num(lv.visibility) >= LIT_THRESHOLD,
        technique_lit=result.visibility >= LIT_THRESHOLD,
        scored=frame.hit & lv.receives & (result.primitive_id == frame.primitive_id),
        edge_tolerance_px=tolerance)


def _frame_mean(sequence: list, mean):
    """A per-frame metric's value for the case: its mean, rounded for a pixel count (an
    integer in every frame), so counts stay integers."""
    present = [v for v in sequence if v is not None]
    if mean is not None and present and all(isinstance(v, int) and not isinstance(v, bool)
                                            for v in present):
        return int(round(mean))
    return mean


def _median_timing(timings: list[dict]) -> dict:
    """Each timing figure's median over the frames (``repetitions`` as it was)."""
    out = dict(timings[0])
    for key, value in timings[0].items():
        if isinstance(value, float):
            out[key] = statistics.median(t[key] for t in timings)
    return out


def flicker_heat_image(count: np.ndarray) -> np.ndarray:
    """How often each pixel flickered, as an (H, W, 3) uint8 image: black never, rising
    through red to yellow at :data:`FLICKER_HEAT_FULL` or more."""
    share = np.clip(count / FLICKER_HEAT_FULL, 0.0, 1.0)
    rgb = np.stack([np.clip(2.0 * share, 0, 1), np.clip(2.0 * share - 1.0, 0, 1),
                    np.zeros_like(share)], axis=-1)
    return (255.0 * rgb + 0.5).astype(np.uint8)


def cascade_index_image(index: np.ndarray) -> np.ndarray:
    """A cascade-index image as (H, W, 3) uint8: one colour per cascade, black none."""
    palette = np.array([[27, 158, 119], [217, 95, 2], [117, 112, 179], [231, 41, 138],
                        [102, 166, 30], [230, 171, 2], [166, 118, 29], [102, 102, 102],
                        [0, 0, 0]], np.uint8)
    return palette[np.where(index >= 0, index, len(palette) - 1)]


def run_case(task) -> dict:
    """Render and score every frame of an animated case (a :class:`runner.CaseTask`);
    write its artifacts and return its results.json record."""
    scene = scenes.resolve_scene(task.scene_target, allow_outside=task.allow_outside)
    reference = Reference(ReferenceCache(task.cache_dir), samples=task.reference_samples,
                          target_stderr=task.reference_stderr)
    technique = registry.get(task.technique.name)()
    ctx = get_context()
    out = Path(task.out_dir)
    artifacts = case_artifacts(scene.name, task.light, task.technique)
    case_dir = Path(artifacts["technique_visibility"]).parent
    hard = task.effect == "hard_shadows"
    accumulator = TemporalAccumulator() if hard else None
    per_frame, timings, first = [], [], None
    frame_images = {"error_classes": [], "cascade_index": []}
    baked_lights = scene.frame(0).lights  # what a precomputed technique baked (frame 0)
    for k in range(scene.frame_count):
        still = scene.frame(k)
        frame = reference.frame(still)
        shown = (dataclasses.replace(still, lights=baked_lights) if technique.precomputed
                 else still)
        gpu_scene = GPUScene(ctx, shown, oracle=ReferenceOracle(shown))
        try:
            result = technique.render(ctx, gpu_scene, task.light, task.technique.params,
                                      task.repetitions)
        finally:
            gpu_scene.release()
        values, error_image = SCORERS[task.effect](still, frame, task.light, result)
        if hard:
            values.update(near_half_metrics(still, frame, task.light, result))
            accumulator.add(temporal_frame(still, frame, task.light, result))
        per_frame.append(values)
        timings.append(result.timing)
        path = case_dir / "frames" / f"error_classes_{k:04d}.png"
        images.write_png(output_path(out, path), error_image)
        frame_images["error_classes"].append(str(path))
        if result.cascade_index is not None:
            path = case_dir / "frames" / f"cascade_index_{k:04d}.png"
            images.write_png(output_path(out, path), cascade_index_image(result.cascade_index))
            frame_images["cascade_index"].append(str(path))
        if first is None:  # frame 0's images are the case's own, as for a still case
            first = (still, frame, result)
            technique_vis = np.where(frame.hit | (result.primitive_id >= 0), result.visibility,
                                     np.nan)
            write_case_images(out, frame, task.light, artifacts, technique_vis, error_image)
    sequences, summary = summarise_sequence(per_frame)
    values = {name: _frame_mean(sequences[name], s["mean"]) for name, s in summary.items()}
    if hard:
        temporal, heat = accumulator.result()
        values.update(temporal)
        artifacts["flicker_heat"] = str(case_dir / "flicker_heat.png")
        images.write_png(output_path(out, artifacts["flicker_heat"]), flicker_heat_image(heat))
        artifacts["flicker_count"] = str(case_dir / "flicker_count.exr")
        images.write_exr(output_path(out, artifacts["flicker_count"]), heat.astype(np.float32))
    artifacts["frames"] = {k: v for k, v in frame_images.items() if v}
    still, frame, result = first
    diagnostics = {**result.diagnostics, "frames": scene.frame_count}
    record = case_record(still, frame, task.light, task.technique, task.effect, values,
                         _median_timing(timings), diagnostics, artifacts)
    record["scene_hash"] = _sequence_hash(scene)
    record["sequence"] = {"frames": scene.frame_count, "metrics": sequences,
                          "summary": summary}
    return record


def _sequence_hash(scene) -> str:
    """A hash over every frame's content hash: what a sequence's results depend on."""
    h = hashlib.sha256()
    for k in range(scene.frame_count):
        h.update(scene.frame(k).content_hash().encode())
    return h.hexdigest()[:16]
