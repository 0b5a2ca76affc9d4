"""One case, in two halves that may run on different machines: render and score it
(:func:`render_case`, where the GL context is), then write its images and make its
results.json record (:func:`write_case`, where ``-o`` is)."""

from __future__ import annotations

import concurrent.futures
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shadowproof.harness.records import images
from shadowproof.harness.records.results import (
    TechniqueConfig,
    case_artifacts,
    case_record,
    output_path,
    reference_images,
    write_reference_images,
)
from shadowproof.harness.scoring.scorers import SCORERS
from shadowproof.scenes.model import Effect


@dataclass(eq=False)
class RenderedCase:
    """What :func:`render_case` hands to :func:`write_case` (picklable).

    Attributes
    ----------
    values : dict
        The case's metrics.
    error_image : (H, W, 3) uint8
    result : TechniqueResult
        The technique's images, timing and diagnostics.
    """

    values: dict
    error_image: np.ndarray
    result: object


def render_case(
    scene, frame, gpu_scene, light: int, config: TechniqueConfig, effect: str, repetitions: int
) -> RenderedCase:
    """Render one technique configuration for one light and score it against ``frame``."""
    return score_case(
        scene, frame, light, effect, render_technique(gpu_scene, light, config, repetitions)
    )


def render_technique(gpu_scene, light: int, config: TechniqueConfig, repetitions: int):
    """The GL half of :func:`render_case`: the technique's timed passes and read-back
    images (a ``TechniqueResult``)."""
    from shadowproof.raster import registry

    technique = registry.get(config.name)()
    return technique.render(gpu_scene.ctx, gpu_scene, light, config.params, repetitions)


def score_case(scene, frame, light: int, effect: str, result) -> RenderedCase:
    """The CPU half of :func:`render_case`: ``result`` scored against ``frame``."""
    values, error_image = SCORERS[effect](scene, frame, light, result)
    return RenderedCase(values, error_image, result)


def score_and_write_case(
    out: Path,
    scene,
    frame,
    light: int,
    config: TechniqueConfig,
    effect: str,
    result,
    write_first=None,
) -> dict:
    """:func:`score_case` then :func:`write_case`, with the technique's own images (which
    do not depend on the score) written on a second thread while it is scored: the same
    files and record, in less time. ``write_first`` (a callable, optional) runs on that
    thread first: a run hands its scene's :func:`write_references` to the scene's first
    case. Returns the case's results.json record."""

    def write():
        if write_first is not None:
            write_first()
        return write_technique_images(out, scene, frame, light, config, effect, result)

    with concurrent.futures.ThreadPoolExecutor(1) as writer:
        written = writer.submit(write)
        rendered = score_case(scene, frame, light, effect, result)
        artifacts = written.result()
    return write_scored_case(out, scene, frame, light, config, effect, rendered, artifacts)


def write_references(out_dir: Path, scene, frame, cases) -> None:
    """Write (or rewrite) the reference images the ``cases`` of ``scene`` show (anything
    with ``light``, ``effect`` and ``technique``, such as a runner's CaseTask).

    Written once per run, before its cases are recorded (an in-process run writes them
    with the scene's first case, while it is scored; a run with workers before they
    start), and never skipped because a file is there: a scene edited under the same name
    keeps no stale reference images in the same ``-o``.
    """
    done = set()
    for case in cases:
        if (case.light, case.effect) in done:
            continue
        done.add((case.light, case.effect))
        artifacts = case_artifacts(scene.name, case.light, case.technique)
        write_reference_images(out_dir, frame, case.light, artifacts, scene.lights[case.light])
        if case.effect == Effect.PLANAR_REFLECTIONS:
            light_dir = Path(artifacts["technique_visibility"]).parent.parent
            images.write_exr(
                output_path(out_dir, light_dir / "reference_reflected_visibility.exr"),
                frame.mirror.light(case.light).visibility,
            )


def write_case(
    out: Path,
    scene,
    frame,
    light: int,
    config: TechniqueConfig,
    effect: str,
    rendered: RenderedCase,
) -> dict:
    """Write a rendered case's own images under ``out`` (its scene's reference images are
    :func:`write_references`'); return its results.json record."""
    artifacts = write_technique_images(out, scene, frame, light, config, effect, rendered.result)
    return write_scored_case(out, scene, frame, light, config, effect, rendered, artifacts)


def write_scored_case(
    out: Path,
    scene,
    frame,
    light: int,
    config: TechniqueConfig,
    effect: str,
    rendered: RenderedCase,
    artifacts: dict,
) -> dict:
    """The second half of :func:`write_case`: the error image, then the record."""
    images.write_png(output_path(Path(out), artifacts["error_classes"]), rendered.error_image)
    result = rendered.result
    return case_record(
        scene,
        frame,
        light,
        config,
        effect,
        rendered.values,
        result.timing,
        result.diagnostics,
        artifacts,
    )


def write_technique_images(
    out: Path, scene, frame, light: int, config: TechniqueConfig, effect: str, result
) -> dict:
    """The first half of :func:`write_case`: the technique's images (visibility, texel
    footprint, reflected visibility), which the score does not change. Returns the case's
    artifacts (paths relative to ``out``)."""
    out = Path(out)
    artifacts = case_artifacts(scene.name, light, config)
    case_dir = Path(artifacts["technique_visibility"]).parent
    light_dir = Path(artifacts["reference_visibility"]).parent
    reference_images(frame, light, artifacts, scene.lights[light])  # only the keys it names
    technique_vis = np.where(frame.hit | (result.primitive_id >= 0), result.visibility, np.nan)
    images.write_exr(output_path(out, artifacts["technique_visibility"]), technique_vis)
    if result.texel_footprint_px is not None:
        artifacts["texel_footprint"] = str(case_dir / "texel_footprint.exr")
        images.write_exr(output_path(out, artifacts["texel_footprint"]), result.texel_footprint_px)
    if effect == Effect.PLANAR_REFLECTIONS:
        artifacts["reference_reflected_visibility"] = str(
            light_dir / "reference_reflected_visibility.exr"
        )
        artifacts["technique_reflected_visibility"] = str(
            case_dir / "technique_reflected_visibility.exr"
        )
        images.write_exr(
            output_path(out, artifacts["technique_reflected_visibility"]),
            result.reflected_visibility,
        )
    return artifacts
