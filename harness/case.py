"""One case, in two halves that may run on different machines: render and score it
(:func:`render_case`, where the GL context is), then write its images and make its
results.json record (:func:`write_case`, where ``-o`` is)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import images
from .results import TechniqueConfig, case_artifacts, case_record, write_case_images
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


def write_case(out: Path, scene, frame, light: int, config: TechniqueConfig, effect: str,
               rendered: RenderedCase) -> dict:
    """Write a rendered case's images under ``out``; return its results.json record."""
    out = Path(out)
    result = rendered.result
    artifacts = case_artifacts(scene.name, light, config)
    case_dir = Path(artifacts["technique_visibility"]).parent
    light_dir = Path(artifacts["reference_visibility"]).parent
    technique_vis = np.where(frame.hit | (result.primitive_id >= 0), result.visibility, np.nan)
    write_case_images(out, frame, light, artifacts, technique_vis, rendered.error_image)
    if result.texel_footprint_px is not None:
        artifacts["texel_footprint"] = str(case_dir / "texel_footprint.exr")
        images.write_exr(out / artifacts["texel_footprint"], result.texel_footprint_px)
    if effect == "planar_reflections":
        artifacts["reference_reflected_visibility"] = str(
            light_dir / "reference_reflected_visibility.exr")
        artifacts["technique_reflected_visibility"] = str(
            case_dir / "technique_reflected_visibility.exr")
        if not (out / artifacts["reference_reflected_visibility"]).exists():
            images.write_exr(out / artifacts["reference_reflected_visibility"],
                             frame.mirror.light(light).visibility)
        images.write_exr(out / artifacts["technique_reflected_visibility"],
                         result.reflected_visibility)
    return case_record(scene, frame, light, config, effect, rendered.values, result.timing,
                       result.diagnostics, artifacts)
