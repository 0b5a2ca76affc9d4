"""Scoring a visibility image that another renderer made (``shadowproof score``).

The other renderer draws the scene that ``shadowproof export`` wrote, from exactly the
exported camera, and saves the light's visibility per pixel. This module checks that image
against the camera, scores it with the same hard-shadow scorer as the built-in techniques
and writes ``OUT/results.json`` in the usual schema, with technique ``external``.

Image rules
-----------
- Size: exactly the camera's ``W x H``; row 0 is the top row (scene-format.md).
- Channels: 1 (grey), 2 (grey + alpha), 3 (RGB) or 4 (RGBA); the **first channel** is the
  visibility (a grey image saved as RGB has the same value in every channel; alpha is
  ignored). It is not a luminance: a renderer writes visibility, not a lit colour.
- Values: 1 lit, 0 shadowed, fractions allowed (binarised at 0.5 as for every technique).
  8- and 16-bit files (PNG) are scaled to [0, 1]; float files (EXR) are taken as they are
  and must lie in [0, 1] where scored.
- NaN (or inf) at a pixel means the renderer saw no surface there.

Geometry match
--------------
An outside renderer reports no primitive IDs, so rule 2 of metrics.md cannot compare
primitives. The reference's own hit mask stands in for it: a pixel where the reference
hits geometry counts as matching unless the image is NaN or inf there (the renderer saw
nothing), which counts as ``geometry_mismatch`` and is not scored.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shadowproof.scenes.errors import UserError

from . import images, metrics
from .results import (TechniqueConfig, case_artifacts, case_record, environment,
                      results_document, scene_summary, write_case_images, write_results)
from .scoring import score_hard

#: The technique name of externally rendered cases in results.json.
EXTERNAL_TECHNIQUE = "external"

#: Float images may overshoot [0, 1] by this much (filtering, half-float rounding) before
#: they are called out of range; values within it are clipped.
VISIBILITY_RANGE_SLACK = 1e-3


class ExternalImageError(UserError):
    """A visibility image of the wrong size, channels or values."""


@dataclass(eq=False)
class ExternalResult:
    """The TechniqueResult-like record of an outside render, for :func:`harness.scoring.score_hard`.

    Attributes
    ----------
    visibility : (H, W) float32
        First channel of the image, 0 where the renderer saw nothing.
    primitive_id : (H, W) int32
        The reference's primitive IDs where the image is finite, -1 elsewhere (so the
        scorer's ``primitive_id == reference`` test is the hit mask less unseen pixels).
    """

    visibility: np.ndarray
    primitive_id: np.ndarray
    texel_footprint_px: None = None


def load_visibility(path, width: int, height: int) -> np.ndarray:
    """Read a visibility image and check it against a ``width x height`` camera.

    Returns
    -------
    visibility : (H, W) float32
        First channel; NaN where the file says the renderer saw nothing.

    Raises
    ------
    ImageError, ExternalImageError
        Missing or unreadable file, wrong size, wrong number of channels.
    """
    pixels = images.read_image(path)
    h, w, channels = pixels.shape
    if (w, h) != (width, height):
        raise ExternalImageError(
            f"{path}: size: the image is {w}x{h}, the scene's camera is {width}x{height}; "
            "render at camera.json's resolution with its projection")
    if not 1 <= channels <= 4:
        raise ExternalImageError(
            f"{path}: channels: the image has {channels}; expected 1 (grey), 2 (grey + alpha), "
            "3 (RGB) or 4 (RGBA), visibility in the first")
    return np.ascontiguousarray(pixels[:, :, 0], np.float32)


def external_result(path, visibility: np.ndarray, frame) -> ExternalResult:
    """Check values where the reference sees geometry and build the scorer's input."""
    seen = np.isfinite(visibility)
    checked = frame.hit & seen
    values = visibility[checked]
    out_of_range = (values < -VISIBILITY_RANGE_SLACK) | (values > 1 + VISIBILITY_RANGE_SLACK)
    if np.any(out_of_range):
        bad = float(values[out_of_range][0])
        row, col = np.argwhere(checked)[np.flatnonzero(out_of_range)[0]]
        raise ExternalImageError(
            f"{path}: pixel (column {col}, row {row}): visibility {bad:g} is outside [0, 1]; "
            "write 1 for lit, 0 for shadowed (not a shaded colour)")
    return ExternalResult(
        visibility=np.clip(np.where(seen, visibility, 0.0), 0.0, 1.0).astype(np.float32),
        primitive_id=np.where(seen, frame.primitive_id, -1).astype(np.int32),
    )


def score_image(scene, frame, light: int, path) -> tuple[dict, np.ndarray, ExternalResult]:
    """Score the image at ``path`` as light ``light``'s visibility in ``scene``.

    Returns
    -------
    metrics : dict
        The hard-shadow metrics of metrics.md.
    classes : (H, W) uint8
        :class:`harness.metrics.ErrorClass` per pixel.
    result : ExternalResult
    """
    check_light(scene, light)
    visibility = load_visibility(path, scene.camera.width, scene.camera.height)
    result = external_result(path, visibility, frame)
    values, classes = score_hard(scene, frame, light, result)
    return values, classes, result


def check_light(scene, light: int) -> None:
    label = scene.source_path or scene.name
    if not 0 <= light < len(scene.lights):
        raise ExternalImageError(f"{label}: lights: --light {light} does not exist; the scene "
                                 f"has lights 0 to {len(scene.lights) - 1}")
    if scene.lights[light].is_area:
        raise ExternalImageError(f"{label}: lights[{light}]: an area light; `shadowproof score` "
                                 "scores hard shadows (directional, point, spot lights) only")


def score_external(scene, frame, light: int, image_path, out_dir) -> dict:
    """Score an outside render and write ``out_dir/results.json`` with one case.

    The case's artifacts follow a run's layout: reference visibility and position, the
    image's visibility as ``technique_visibility.exr`` (NaN where the reference misses or
    the renderer saw nothing) and the error-class picture.
    """
    values, classes, result = score_image(scene, frame, light, image_path)
    config = TechniqueConfig(EXTERNAL_TECHNIQUE, {})
    out = Path(out_dir)
    artifacts = case_artifacts(scene.name, light, config)
    seen = result.primitive_id >= 0
    write_case_images(out, frame, light, artifacts, np.where(seen, result.visibility, np.nan),
                      metrics.error_class_image(classes))
    diagnostics = {"visibility_image": str(Path(image_path).resolve()),
                   "geometry_match": "reference hit mask, less pixels the image leaves NaN "
                                     "(no primitive IDs from an outside renderer)"}
    case = case_record(scene, frame, light, config, "hard_shadows", values, {}, diagnostics,
                       artifacts)
    external_gl = {"gl_renderer": "external renderer", "gl_version": "external renderer"}
    results = results_document(environment(external_gl),
                               {scene.name: scene_summary(scene, frame.cache.get("status"))},
                               [case])
    write_results(out / "results.json", results)
    return results
