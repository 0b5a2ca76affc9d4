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
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shadowproof import scenes
from shadowproof.harness.records import images
from shadowproof.harness.records.results import (
    case_record,
    output_path,
    write_reference_images,
)
from shadowproof.harness.run.oracle import ReferenceOracle
from shadowproof.harness.scoring import masks, metrics
from shadowproof.harness.scoring.cascades import cascade_index_image
from shadowproof.harness.scoring.scorers import SCORERS, edge_tolerance
from shadowproof.harness.scoring.temporal import (
    LIT_THRESHOLD,
    TemporalAccumulator,
    TemporalFrame,
    flicker_heat_image,
    summarise_sequence,
)
from shadowproof.raster import registry
from shadowproof.raster.context import get_context
from shadowproof.raster.gpu_scene import GPUScene
from shadowproof.reference import Reference, ReferenceCache, SequenceTracer
from shadowproof.scenes.limits import require_scored_pixels
from shadowproof.scenes.model import Effect

#: Metrics over the near half of the view: the scored pixels at or below the median view
#: depth of the frame's scored pixels (where a single map's texels are largest on screen).
NEAR_HALF_METRICS = ("aliasing_rate", "boundary_mean_px")
NEAR_PREFIX = "near_"
#: Every key :func:`near_half_metrics` returns.
NEAR_METRIC_NAMES = tuple(NEAR_PREFIX + name for name in NEAR_HALF_METRICS)


def trace_references(reference: Reference, scene, progress=None) -> tuple[str, object]:
    """Trace (or load from the cache) the reference of every frame of ``scene``;
    ``progress("frame", (scene name, frame number from 1, frames))`` after each.

    The frames not in the cache are traced in order by one
    :class:`~reference.SequenceTracer`: a frame reuses the BVHs, triangle table and
    primary hits it shares with the one before and traces only the shadow rays of the
    lights that moved (bit-identical to tracing each frame alone).

    Returns
    -------
    status : str
        The cache status: ``hit`` when every frame came from the cache, ``miss`` when
        every frame was traced, else ``partial``.
    first : ReferenceFrame
        Frame 0's reference (the scene's shared reference images are frame 0's).

    Raises
    ------
    UserError
        A frame with no scored pixel (:func:`~scenes.limits.require_scored_pixels`).
    """
    statuses, first = set(), None
    for k, frame in enumerate(reference.sequence(scene)):
        still = scene.frame(k)
        require_scored_pixels(still, frame.hit, [lv and lv.receives for lv in frame.lights])
        statuses.add(frame.cache["status"])
        first = frame if first is None else first
        if progress is not None:
            progress("frame", (scene.name, k + 1, scene.frame_count))
    return sequence_status(statuses), first


def sequence_status(statuses: set) -> str:
    """A sequence's cache status from its frames': theirs when all agree, else
    ``partial``."""
    return statuses.pop() if len(statuses) == 1 else "partial"


def near_half_metrics(scene, frame, light: int, result) -> dict:
    """``near_aliasing_rate`` and ``near_boundary_mean_px`` of one frame."""
    lv = frame.lights[light]
    scored = frame.hit & lv.receives & (result.primitive_id == frame.primitive_id)
    forward = scene.camera.basis()[0]
    depth = np.nan_to_num((frame.position - scene.camera.position) @ forward, nan=np.inf)
    near = scored & (depth <= np.median(depth[scored])) if scored.any() else scored
    tolerance = edge_tolerance(scene, result, lv.visibility.shape)
    values, _ = metrics.score_hard_shadows(
        masks.HardShadowInputs(
            reference_visibility=lv.visibility,
            technique_visibility=result.visibility,
            scored=frame.hit & lv.receives & near,
            geometry_match=result.primitive_id == frame.primitive_id,
            occluder_distance=lv.occluder_distance,
            edge_tolerance_px=tolerance,
            contact_distance=scene.contact_distance,
        )
    )
    return {NEAR_PREFIX + name: values[name] for name in NEAR_HALF_METRICS}


def temporal_frame(scene, frame, light: int, result) -> TemporalFrame:
    """What the temporal metrics read of one scored frame."""
    lv = frame.lights[light]
    tolerance = edge_tolerance(scene, result, lv.visibility.shape, dtype=np.float64)
    return TemporalFrame(
        camera=scene.camera,
        position=frame.position,
        primitive_id=frame.primitive_id,
        reference_lit=np.nan_to_num(lv.visibility) >= LIT_THRESHOLD,
        technique_lit=result.visibility >= LIT_THRESHOLD,
        scored=frame.hit & lv.receives & (result.primitive_id == frame.primitive_id),
        edge_tolerance_px=tolerance,
    )


def _frame_mean(sequence: list, mean):
    """A per-frame metric's value for the case: its mean, rounded for a pixel count (an
    integer in every frame), so counts stay integers."""
    present = [v for v in sequence if v is not None]
    if (
        mean is not None
        and present
        and all(isinstance(v, int) and not isinstance(v, bool) for v in present)
    ):
        return int(round(mean))
    return mean


def _median_timing(timings: list[dict]) -> dict:
    """Each timing figure's median over the frames that have it (``repetitions`` as it
    was); the sequence's GPU timing is reliable only when every frame's is, and its note
    is the first unreliable frame's."""
    out = dict(timings[0])
    for key in timings[0]:
        if key in ("repetitions", "gpu_timing_reliable", "gpu_timing_note"):
            continue
        present = [
            t[key]
            for t in timings
            if isinstance(t.get(key), (int, float)) and not isinstance(t.get(key), bool)
        ]
        out[key] = statistics.median(present) if present else None
    unreliable = [(k, t) for k, t in enumerate(timings) if t.get("gpu_timing_reliable") is False]
    if "gpu_timing_reliable" in out or unreliable:
        out["gpu_timing_reliable"] = not unreliable
        out.pop("gpu_timing_note", None)
        if unreliable:
            k, first = unreliable[0]
            out["gpu_timing_note"] = (
                f"{len(unreliable)} of {len(timings)} frames; frame "
                f"{k}: {first.get('gpu_timing_note', '')}"
            )
    return out


@dataclass(eq=False)
class RenderedSequence:
    """What :func:`render_sequence` hands to :func:`write_sequence` (picklable: on a
    cluster the first runs on a worker, the second where ``-o`` is).

    Attributes
    ----------
    per_frame : list of dict
        Each frame's metrics, as a still case of that frame would score them.
    error_images, cascade_images : list of (H, W, 3) uint8
        Each frame's error-class image, and its cascade-index image (empty list for a
        technique without cascades).
    timings : list of dict
        Each frame's timing.
    shown : int
        The frame the case's own images show: its worst (:data:`SHOWN_BY`).
    result : TechniqueResult
        That frame's result: its images are the case's own, as a still case's are.
    reference : ReferenceFrame
        That frame's reference: its images are the case's too (:func:`write_sequence`).
    temporal : dict or None
        The temporal metrics (hard shadows only).
    flicker_count : (H, W) int or None
    reference_ms : float
        The whole sequence's reference time (every frame's, traced or read).
    """

    per_frame: list
    error_images: list
    cascade_images: list
    timings: list
    shown: int
    result: object
    reference: object
    temporal: dict | None
    flicker_count: np.ndarray | None
    reference_ms: float


def render_sequence(
    ctx, scene, frame_at, light: int, *, config, effect: str, repetitions: int
) -> RenderedSequence:
    """Render the technique on every frame of the animated ``scene`` and score each frame.

    ``frame_at(k)`` gives frame ``k``'s reference frame (read from a cache, or handed over
    by a cluster). The one function every runner calls for an animated case.
    """
    technique = registry.get(config.name)()
    hard = effect == Effect.HARD_SHADOWS
    accumulator = TemporalAccumulator() if hard else None
    per_frame, timings, error_images, cascade_images = [], [], [], []
    worst, worst_count, worst_result, worst_frame, reference_ms = 0, None, None, None, 0.0
    baked_lights = scene.frame(0).lights  # what a precomputed technique baked (frame 0)
    for k in range(scene.frame_count):
        still = scene.frame(k)
        frame = frame_at(k)
        reference_ms += frame.reference_ms
        shown = dataclasses.replace(still, lights=baked_lights) if technique.precomputed else still
        gpu_scene = GPUScene(ctx, shown, oracle=ReferenceOracle(shown))
        try:
            result = technique.render(ctx, gpu_scene, light, config.params, repetitions)
        finally:
            gpu_scene.release()
        values, error_image = SCORERS[effect](still, frame, light, result)
        if hard:
            values.update(near_half_metrics(still, frame, light, result))
            accumulator.add(temporal_frame(still, frame, light, result))
        per_frame.append(values)
        timings.append(result.timing)
        error_images.append(error_image)
        if result.cascade_index is not None:
            cascade_images.append(cascade_index_image(result.cascade_index))
        count = _shown_count(values, effect)
        if worst_result is None or count > worst_count:  # the first of equals stays
            worst, worst_count, worst_result, worst_frame = k, count, result, frame
    temporal, heat = accumulator.result() if hard else (None, None)
    return RenderedSequence(
        per_frame,
        error_images,
        cascade_images,
        timings,
        worst,
        worst_result,
        worst_frame,
        temporal,
        heat,
        reference_ms,
    )


#: The per-frame metric, by effect, that picks the frame an animated case's own images
#: show: the frame with the largest (the first of equals). The report's big picture and
#: cut-outs are then where the sequence is worst, not wherever frame 0 happens to be.
#: Hard shadows and mirrors count their error pixels; soft shadows, which count none,
#: take the mean visibility error.
SHOWN_BY = {
    Effect.HARD_SHADOWS: "error_pixels",
    Effect.PLANAR_REFLECTIONS: "reflected_error_pixels",
    Effect.SOFT_SHADOWS: "visibility_mae",
}


def _shown_count(values: dict, effect: str) -> float:
    """A frame's :data:`SHOWN_BY` metric, -1 where it has none (or NaN)."""
    count = values.get(SHOWN_BY.get(effect))
    ok = isinstance(count, (int, float)) and not isinstance(count, bool) and count == count
    return count if ok else -1


def write_sequence(
    out: Path, scene, light: int, *, config, effect: str, rendered: RenderedSequence
) -> dict:
    """Write an animated case's images under ``out`` and return its results.json record.

    The case's own images are those of its shown frame (its worst, ``rendered.shown``),
    through the still cases' writer; then each frame's error classes (and cascade
    indices). The scene's reference images (:func:`harness.run.case.write_references`')
    are frame 0's: where the shown frame is another, the case writes that frame's
    reference images (``rendered.reference``) in its own folder and its artifacts name
    them, so every picture of the case page is of one frame.
    """
    from .case import write_technique_images

    out = Path(out)
    shown = rendered.shown
    still, frame = scene.frame(shown), rendered.reference
    artifacts = write_technique_images(out, still, frame, light, config, effect, rendered.result)
    images.write_png(output_path(out, artifacts["error_classes"]), rendered.error_images[shown])
    case_dir = Path(artifacts["technique_visibility"]).parent
    if shown != 0:
        folder = case_dir / f"frame_{shown:04d}"
        own_reference_images(out, still, frame, light, artifacts, folder)
    frame_images = {"error_classes": [], "cascade_index": []}
    for kind, pictures in (
        ("error_classes", rendered.error_images),
        ("cascade_index", rendered.cascade_images),
    ):
        for k, picture in enumerate(pictures):
            path = case_dir / "frames" / f"{kind}_{k:04d}.png"
            images.write_png(output_path(out, path), picture)
            frame_images[kind].append(str(path))
    sequences, summary = summarise_sequence(rendered.per_frame)
    values = {name: _frame_mean(sequences[name], s["mean"]) for name, s in summary.items()}
    if rendered.temporal is not None:
        values.update(rendered.temporal)
        heat = rendered.flicker_count
        artifacts["flicker_heat"] = str(case_dir / "flicker_heat.png")
        images.write_png(output_path(out, artifacts["flicker_heat"]), flicker_heat_image(heat))
        artifacts["flicker_count"] = str(case_dir / "flicker_count.exr")
        images.write_exr(output_path(out, artifacts["flicker_count"]), heat.astype(np.float32))
    artifacts["frames"] = {k: v for k, v in frame_images.items() if v}
    diagnostics = {**rendered.result.diagnostics, "frames": scene.frame_count}
    record = case_record(
        still,
        frame,
        light,
        config,
        effect,
        values,
        _median_timing(rendered.timings),
        diagnostics,
        artifacts,
    )
    record["timing"]["reference_ms"] = rendered.reference_ms  # the whole sequence's
    record["scene_hash"] = _sequence_hash(scene)
    record["sequence"] = {
        "frames": scene.frame_count,
        "shown_frame": shown,
        "shown_because": SHOWN_BY.get(effect),
        "metrics": sequences,
        "summary": summary,
    }
    return record


def own_reference_images(out: Path, still, frame, light: int, artifacts: dict, folder: Path):
    """Point ``artifacts``' reference images at ``folder`` and write ``frame``'s there: a
    case whose pictures are of another frame than the scene's shared reference images
    (:func:`~harness.records.results.reference_images` names the shading and standard
    error beside the visibility; a reflection case's reflected visibility is written too)."""
    for key in ("reference_visibility", "reference_position"):
        artifacts[key] = str(folder / f"{key}.exr")
    write_reference_images(out, frame, light, artifacts, still.lights[light])
    if "reference_reflected_visibility" in artifacts:
        artifacts["reference_reflected_visibility"] = str(
            folder / "reference_reflected_visibility.exr"
        )
        images.write_exr(
            output_path(out, artifacts["reference_reflected_visibility"]),
            frame.mirror.light(light).visibility,
        )


def run_case(task) -> dict:
    """Render, score and write an animated case in this process (a
    :class:`runner.CaseTask`); its frames' references come from the run's cache."""
    scene = scenes.resolve_scene(task.scene_target, allow_outside=task.allow_outside)
    reference = Reference(
        ReferenceCache(task.cache_dir),
        samples=task.reference_samples,
        target_stderr=task.reference_stderr,
    )

    tracer = SequenceTracer()  # a frame the cache lacks is traced reusing the last one's

    def frame_at(k):
        return reference.frame(scene.frame(k), tracer)

    rendered = render_sequence(
        get_context(),
        scene,
        frame_at,
        task.light,
        config=task.technique,
        effect=task.effect,
        repetitions=task.repetitions,
    )
    return write_sequence(
        Path(task.out_dir),
        scene,
        task.light,
        config=task.technique,
        effect=task.effect,
        rendered=rendered,
    )


def _sequence_hash(scene) -> str:
    """A hash over every frame's content hash: what a sequence's results depend on."""
    h = hashlib.sha256()
    for k in range(scene.frame_count):
        h.update(scene.frame(k).content_hash().encode())
    return h.hexdigest()[:16]
