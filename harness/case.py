"""One case, in two halves that may run on different machines: render and score it
(:func:`render_case`, where the GL context is), then write its images and make its
results.json record (:func:`write_case`, where ``-o`` is)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import images
from .results import (TechniqueConfig, case_artifacts, case_record, output_path,
                      write_case_images, write_reference_images)
from .scoring import SCORERS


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


def render_case(scene, frame, gpu_scene, light: int, config: TechniqueConfig, effect: str,
                repetitions: int) -> RenderedCase:
    """Render one technique configuration for one light and score it against ``frame``."""
    from shadowproof.raster import registry

    technique = registry.get(config.name)()
    result = technique.render(gpu_scene.ctx, gpu_scene, light, config.params, repetitions)
    values, error_image = SCORERS[effect](scene, frame, light, result)
    return RenderedCase(values, error_image, result)


def write_references(out_dir: Path, scene, frame, cases) -> None:
    """Write (or rewrite) the reference images the ``cases`` of ``scene`` show (anything
    with ``light``, ``effect`` and ``technique``, such as a runner's CaseTask).

    Written once per run, before its cases, and never skipped because a file is there: a
    scene edited under the same name keeps no stale reference images in the same ``-o``.
    """
    done = set()
    for case in cases:
        if (case.light, case.effect) in done:
            continue
        done.add((case.light, case.effect))
        artifacts = case_artifacts(scene.name, case.light, case.technique)
        write_reference_images(out_dir, frame, case.light, artifacts)
        if case.effect == "planar_reflections":
            light_dir = Path(artifacts["technique_visibility"]).parent.parent
            images.write_exr(output_path(out_dir, light_dir / "reference_reflected_visibility.exr"),
                             frame.mirror.light(case.light).visibility)


def write_case(out: Path, scene, frame, light: int, config: TechniqueConfig, effect: str,
               rendered: RenderedCase) -> dict:
    """Write a rendered case's own images under ``out`` (its scene's reference images are
    :func:`write_references`'); return its results.json record."""
    out = Path(out)
    result = rendered.result
    artifacts = case_artifacts(scene.name, light, config)
    case_dir = Path(artifacts["technique_visibility"]).parent
    light_dir = Path(artifacts["reference_visibility"]).parent
    technique_vis = np.where(frame.hit | (result.primitive_id >= 0), result.visibility, np.nan)
    write_case_images(out, frame, light, artifacts, technique_vis, rendered.error_image,
                      reference=False)
    if result.texel_footprint_px is not None:
        artifacts["texel_footprint"] = str(case_dir / "texel_footprint.exr")
        images.write_exr(output_path(out, artifacts["texel_footprint"]),
                         result.texel_footprint_px)
    if effect == "planar_reflections":
        artifacts["reference_reflected_visibility"] = str(
            light_dir / "reference_reflected_visibility.exr")
        artifacts["technique_reflected_visibility"] = str(
            case_dir / "technique_reflected_visibility.exr")
        images.write_exr(output_path(out, artifacts["technique_reflected_visibility"]),
                         result.reflected_visibility)
    return case_record(scene, frame, light, config, effect, rendered.values, result.timing,
                       result.diagnostics, artifacts)
