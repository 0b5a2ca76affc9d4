"""Scoring images that another renderer made (``shadowproof score``).

The other renderer draws the scene that ``shadowproof export`` wrote, from exactly the
exported camera, and saves what it can: a visibility image, or the light's picture rendered
twice, with and without shadows (visibility = shadowed / unshadowed). This module reads
those images, checks them against the camera, diagnoses the usual wrong inputs, scores them
with the same hard-shadow scorer as the built-in techniques and writes the cases into
``OUT/results.json`` in the usual schema, with technique ``external``.

Image rules
-----------
- Size: exactly the camera's ``W x H``; row 0 is the top row (scene-format.md).
- Channels: 1 (grey), 2 (grey + alpha), 3 (RGB) or 4 (RGBA); the **first channel** is the
  value used (a grey image saved as RGB has the same value in every channel).
- ``--visibility``: 1 lit, 0 shadowed, fractions allowed (binarised at 0.5 as for every
  technique), taken as written (transfer ``linear`` unless ``--transfer`` says otherwise).
- ``--shadowed`` / ``--unshadowed``: the light alone (no ambient), with and without its
  shadows; their transfer curve is undone first (default ``linear`` for float files such
  as EXR, ``srgb`` for 8- and 16-bit files such as PNG), then divided per pixel.
- Coverage: NaN (or inf) in the image, alpha below one half (``--coverage alpha``) or a
  mask image below one half (``--coverage MASK``) means the renderer saw no surface there.

Geometry match
--------------
An outside renderer reports no primitive IDs, so rule 2 of metrics.md cannot compare
primitives. The reference's own hit mask stands in for it: a pixel where the reference
hits geometry counts as matching unless the renderer saw nothing there, which counts as
``geometry_mismatch`` and is not scored. Coverage disagreements are also counted both ways
(``coverage_missing_pixels``: surface in the reference only; ``coverage_extra_pixels``:
surface in the image only; ``coverage_mismatch``: their sum).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

from shadowproof.harness.interop import findings, prescriptions
from shadowproof.harness.records import images
from shadowproof.harness.records.results import (
    ResultsError,
    TechniqueConfig,
    case_artifacts,
    case_record,
    environment,
    read_results,
    results_document,
    scene_summary,
    write_case_images,
    write_results,
)
from shadowproof.harness.scoring import error_classes, masks, texels
from shadowproof.harness.scoring.light_texels import light_texel_coordinates
from shadowproof.harness.scoring.scorers import edge_tolerance, score_hard
from shadowproof.scenes.errors import UserError
from shadowproof.scenes.files import BoundedReadError, read_bounded
from shadowproof.scenes.model import Effect

#: The technique name of externally rendered cases in results.json.
EXTERNAL_TECHNIQUE = "external"

#: Float images may overshoot [0, 1] by this much (filtering, half-float rounding) before
#: they are called out of range; values within it are clipped.
VISIBILITY_RANGE_SLACK = 1e-3

#: Below this unshadowed value (after undoing the transfer) a pixel is unlit in both
#: pictures (facing away, outside a spot cone): visibility 0 rather than a ratio of noise.
#: An 8-bit sRGB code 1 decodes to 3.0e-4, above it.
UNLIT_VALUE = 1e-4


#: Alpha or mask values below this mean "no surface here".
COVERAGE_THRESHOLD = 0.5

#: Case names: what a case id and an artifact folder can hold.
NAME_PATTERN = re.compile(r"[A-Za-z0-9_.-]{1,64}")

# -- diagnostics -------------------------------------------------------------------------

#: A flip is diagnosed when flipping the image back removes at least this share of its
#: mismatches (coverage mismatches plus disagreeing scored pixels), and at least
#: :data:`FLIP_MIN_PIXELS` of them.
FLIP_GAIN = 0.5
FLIP_MIN_PIXELS = 50
#: Coverage disagreements farther than this (pixels) from any reference outline cannot be
#: a silhouette's rasterisation or antialiasing: they are another picture.
OUTLINE_REACH_PX = 3.0
#: More of them than this share of the reference's surface pixels is the wrong scene (exit 2).
WRONG_SCENE_SHARE = 0.05
#: A visibility is near 0 or 1 on a hard-light scene except within a few pixels of its
#: edges (PCF, antialiasing): values in [SHADED_LOW, SHADED_HIGH] on more than
#: SHADED_SHARE of the scored pixels are a shaded colour, not a visibility.
SHADED_LOW, SHADED_HIGH = 0.05, 0.95
SHADED_SHARE = 0.2


class ExternalImageError(UserError):
    """A visibility image of the wrong size, channels or values, or of another scene."""


@dataclass(frozen=True)
class Transfer:
    """How an image's values encode linear light: ``linear``, ``srgb`` or ``gamma:G``."""

    name: str
    gamma: float = 1.0

    def decode(self, values: np.ndarray) -> np.ndarray:
        """Linear values of encoded ones in [0, 1] (float64)."""
        v = np.asarray(values, np.float64)
        if self.name == "srgb":  # IEC 61966-2-1
            return np.where(v <= 0.04045, v / 12.92, ((np.maximum(v, 0.0) + 0.055) / 1.055) ** 2.4)
        if self.name == "gamma":
            return np.sign(v) * np.abs(v) ** self.gamma
        return v

    def __str__(self) -> str:
        return f"gamma:{self.gamma:g}" if self.name == "gamma" else self.name


def parse_transfer(text: str) -> Transfer:
    """``linear``, ``srgb`` or ``gamma:G`` (G finite, within (0, 10]).

    Raises
    ------
    ExternalImageError
    """
    if text in ("linear", "srgb"):
        return Transfer(text)
    if text.startswith("gamma:"):
        try:
            g = float(text[len("gamma:") :])
        except ValueError:
            g = math.nan
        if math.isfinite(g) and 0.0 < g <= 10.0:
            return Transfer("gamma", g)
    raise ExternalImageError(
        f"--transfer: {text!r} is not linear, srgb or gamma:G "
        "(G a number in (0, 10], e.g. gamma:2.2)"
    )


@dataclass(frozen=True)
class ScoreInputs:
    """What ``score`` was given for one light: a visibility, or a shadowed/unshadowed pair."""

    visibility: Path | None = None
    shadowed: Path | None = None
    unshadowed: Path | None = None
    transfer: Transfer | None = None  # None: the default per file
    coverage: str | None = None  # None, "alpha" or a mask image's path

    @property
    def label(self) -> str:
        if self.visibility is not None:
            return str(self.visibility)
        return f"{self.shadowed} / {self.unshadowed}"


@dataclass(frozen=True)
class Footprint:
    """What ``score`` knows of the renderer's shadow-map texels: nothing, a size in pixels,
    a footprint image, or its light projection per light index
    (:func:`harness.scoring.light_texels.projection_record`; ``score --shadow-map`` fits them as
    the built-in ``shadow_map`` fits its own)."""

    pixels: float | None = None
    image: Path | None = None
    projections: dict | None = None
    #: Light index -> its map's bias windows and rate curves (``score --shadow-map``
    #: builds a :class:`harness.analysis.prescription.MapBias` per light): the acne and
    #: peter-panning findings prescribe the window (:mod:`harness.interop.prescriptions`).
    bias: dict | None = None


@dataclass(eq=False)
class ExternalResult:
    """The TechniqueResult-like record of an outside render, for :func:`harness.scoring.scorers.score_hard`.

    Attributes
    ----------
    visibility : (H, W) float32
        Linear visibility in [0, 1], 0 where the renderer saw nothing.
    primitive_id : (H, W) int32
        The reference's primitive IDs where the renderer saw a surface, -1 elsewhere (so
        the scorer's ``primitive_id == reference`` test is the hit mask less unseen pixels).
    covered : (H, W) bool
        Where the renderer saw a surface.
    coverage_known : bool
        False when the images say nothing about coverage (no NaN, no alpha or mask): then
        every pixel counts as covered and the coverage counts are null.
    texel_footprint_px : (H, W) float32 or None
    notes : list of str
        Warnings found while reading the images (clipped ratios).
    """

    visibility: np.ndarray
    primitive_id: np.ndarray
    covered: np.ndarray
    texel_footprint_px: np.ndarray | None = None
    notes: list = field(default_factory=list)
    coverage_known: bool = True
    findings: list = field(default_factory=list)


def _read(path, width: int, height: int) -> np.ndarray:
    """An image checked against a ``width x height`` camera: (H, W, C) float32."""
    pixels = images.read_image(path)
    h, w, channels = pixels.shape
    if (w, h) != (width, height):
        raise ExternalImageError(
            f"{path}: size: the image is {w}x{h}, the scene's camera is {width}x{height}; "
            "render at camera.json's resolution with its projection"
        )
    if not 1 <= channels <= 4:
        raise ExternalImageError(
            f"{path}: channels: the image has {channels}; expected 1 (grey), 2 (grey + alpha), "
            "3 (RGB) or 4 (RGBA), the value in the first"
        )
    return pixels


def _is_integer_file(path) -> bool:
    """Whether the file stores integers (8- or 16-bit PNG, ...), not floats (EXR)."""
    import OpenImageIO as oiio

    spec = oiio.ImageBuf(str(path)).spec()
    return spec.format.basetype not in (oiio.FLOAT, oiio.HALF, oiio.DOUBLE)


def _alpha(path, pixels: np.ndarray) -> np.ndarray:
    channels = pixels.shape[2]
    if channels not in (2, 4):
        raise ExternalImageError(
            f"{path}: --coverage alpha: the image has {channels} "
            "channel(s) and no alpha; save grey + alpha or RGBA, or pass "
            "a mask image with --coverage MASK"
        )
    return pixels[:, :, channels - 1]


def load_visibility(path, width: int, height: int) -> np.ndarray:
    """Read a visibility image (first channel) and check it against a ``width x height``
    camera: (H, W) float32, NaN where the file says the renderer saw nothing.

    Raises
    ------
    ImageError, ExternalImageError
        Missing or unreadable file, wrong size, wrong number of channels.
    """
    return np.ascontiguousarray(_read(path, width, height)[:, :, 0], np.float32)


@dataclass
class Pictures:
    """What :func:`load_inputs` read, for the diagnoses (:mod:`harness.interop.findings`).

    Attributes
    ----------
    images : list of (label, (H, W, C) float32 pixels, integer file)
        The pictures as read (8- and 16-bit files scaled to [0, 1]).
    transfer : str
        The transfer curve undone (given, or the default).
    overshoot : tuple or None
        ``(pixels, peak ratio)`` of a shadowed picture brighter than the unshadowed one.
    """

    images: list = field(default_factory=list)
    transfer: str = "linear"
    overshoot: tuple | None = None


def ratio_visibility(on: np.ndarray, off: np.ndarray, transfer: Transfer) -> np.ndarray:
    """Visibility as shadowed / unshadowed of two pictures' first channels, decoded by
    ``transfer``; 0 where unlit in both, NaN where either is not finite (unclipped)."""
    shadowed, unshadowed = transfer.decode(on[:, :, 0]), transfer.decode(off[:, :, 0])
    lit = unshadowed > UNLIT_VALUE
    with np.errstate(divide="ignore", invalid="ignore"):
        visibility = np.where(lit, shadowed / np.where(lit, unshadowed, 1.0), 0.0)
    visibility[~(np.isfinite(shadowed) & np.isfinite(unshadowed))] = np.nan
    return visibility


def load_inputs(inputs: ScoreInputs, width: int, height: int):
    """The linear visibility and coverage the inputs describe.

    Returns
    -------
    visibility : (H, W) float64
        Linear; NaN where not covered. A ratio is clipped to [0, 1].
    notes : list of str
        Warnings (none today: the diagnoses are findings, from ``pictures``).
    pictures : Pictures
        What was read, for :mod:`harness.interop.findings`.
    """
    notes = []
    pictures = Pictures()
    if inputs.visibility is not None:
        pixels = _read(inputs.visibility, width, height)
        transfer = inputs.transfer or Transfer("linear")
        visibility = transfer.decode(pixels[:, :, 0])
        alpha_source = (inputs.visibility, pixels)
        pictures.images = [(str(inputs.visibility), pixels, _is_integer_file(inputs.visibility))]
        pictures.transfer = str(transfer)
    else:
        on = _read(inputs.shadowed, width, height)
        off = _read(inputs.unshadowed, width, height)
        integer = _is_integer_file(inputs.shadowed)
        transfer = inputs.transfer or Transfer("srgb" if integer else "linear")
        visibility = ratio_visibility(on, off, transfer)
        pictures.images = [
            (str(inputs.shadowed), on, integer),
            (str(inputs.unshadowed), off, _is_integer_file(inputs.unshadowed)),
        ]
        pictures.transfer = str(transfer)
        over = np.isfinite(visibility) & (visibility > 1.0 + VISIBILITY_RANGE_SLACK)
        if over.any():
            pictures.overshoot = (int(over.sum()), float(np.nanmax(visibility)))
        visibility = np.where(np.isfinite(visibility), np.clip(visibility, 0.0, 1.0), np.nan)
        alpha_source = (inputs.unshadowed, off)
    if inputs.coverage == "alpha":
        covered = _alpha(*alpha_source) >= COVERAGE_THRESHOLD
        visibility = np.where(covered, visibility, np.nan)
    elif inputs.coverage is not None:
        mask = _read(inputs.coverage, width, height)[:, :, 0]
        visibility = np.where(np.nan_to_num(mask) >= COVERAGE_THRESHOLD, visibility, np.nan)
    return visibility, notes, pictures


def external_result(
    label, visibility: np.ndarray, frame, notes=(), coverage_given: bool = False
) -> ExternalResult:
    """Check values where the reference sees geometry and build the scorer's input.
    ``coverage_given``: an alpha or mask said where the surface is (even if everywhere)."""
    seen = np.isfinite(visibility)
    checked = frame.hit & seen
    values = visibility[checked]
    out_of_range = (values < -VISIBILITY_RANGE_SLACK) | (values > 1 + VISIBILITY_RANGE_SLACK)
    if np.any(out_of_range):
        bad = float(values[out_of_range][0])
        row, col = np.argwhere(checked)[np.flatnonzero(out_of_range)[0]]
        raise ExternalImageError(
            f"{label}: pixel (column {col}, row {row}): visibility {bad:g} is outside [0, 1]; "
            "write 1 for lit, 0 for shadowed (not a shaded colour), or pass the picture "
            "with and without shadows as --shadowed and --unshadowed"
        )
    return ExternalResult(
        visibility=np.clip(np.where(seen, visibility, 0.0), 0.0, 1.0).astype(np.float32),
        primitive_id=np.where(seen, frame.primitive_id, -1).astype(np.int32),
        covered=seen,
        notes=list(notes),
        coverage_known=coverage_given or not seen.all(),
    )


# -- diagnostics -------------------------------------------------------------------------


def _mismatches(visibility: np.ndarray, frame, lv) -> int:
    """Coverage mismatches plus scored pixels whose binarised value disagrees."""
    seen = np.isfinite(visibility)
    coverage = int(np.count_nonzero(seen != frame.hit))
    scored = frame.hit & lv.receives & seen
    lit = np.nan_to_num(visibility) >= masks.BINARISE_THRESHOLD
    disagree = int(np.count_nonzero(scored & (lit != (lv.visibility == 1.0))))
    return coverage + disagree


def flip_diagnosis(label, visibility: np.ndarray, frame, light: int) -> str | None:
    """One line when the image matches the reference far better flipped (vertically or
    horizontally), else None."""
    lv = frame.lights[light]
    as_given = _mismatches(visibility, frame, lv)
    best = None
    for axis, how in ((0, "vertically"), (1, "horizontally")):
        flipped = _mismatches(np.flip(visibility, axis), frame, lv)
        if as_given - flipped >= max(FLIP_MIN_PIXELS, FLIP_GAIN * as_given) and (
            best is None or flipped < best[1]
        ):
            best = (how, flipped)
    if best is None:
        return None
    how, flipped = best
    hint = (
        " (OpenGL reads framebuffers bottom row first: flip rows before saving)"
        if how == "vertically"
        else ""
    )
    return (
        f"{label}: the image looks flipped {how}: flipped back, its {as_given} "
        f"mismatching pixels become {flipped}; row 0 is the top row, column 0 the left"
        f"{hint}"
    )


def wrong_scene_check(
    label, visibility: np.ndarray, frame, scene_name: str, coverage_given: bool = False
) -> None:
    """Raise when the image's coverage disagrees with the reference's far from any outline,
    counted both ways: a surface the image lacks, and one it has where the reference sees
    nothing (with ``coverage_given``, an image covered everywhere says so).

    Raises
    ------
    ExternalImageError
    """
    seen = np.isfinite(visibility)
    if seen.all() and not coverage_given:
        return  # the image says nothing about coverage (the coverage_unknown finding)
    outline = frame.hit & ~ndimage.binary_erosion(frame.hit, border_value=1)
    outline |= ~frame.hit & ndimage.binary_dilation(frame.hit)
    far = (
        ndimage.distance_transform_edt(~outline) > OUTLINE_REACH_PX
        if outline.any()
        else np.ones(seen.shape, bool)
    )
    extra = int(np.count_nonzero(seen & ~frame.hit & far))
    missing = int(np.count_nonzero(~seen & frame.hit & far))
    disagree = extra + missing
    surface = max(int(np.count_nonzero(frame.hit)), 1)
    if disagree > WRONG_SCENE_SHARE * surface:
        raise ExternalImageError(
            f"{label}: coverage: {disagree} pixels ({100.0 * disagree / surface:.1f} % of the "
            f"reference's surface) disagree about where there is a surface, more than "
            f"{OUTLINE_REACH_PX:g} px from any outline ({extra} where the image has a surface "
            f"and the reference sees none, {missing} the other way): this is not an image of "
            f"scene {scene_name!r} from its exported camera (pass the right --scene, or "
            "re-export it and render again)"
        )


def shaded_diagnosis(label, result: ExternalResult, scored: np.ndarray) -> str | None:
    """One line when most scored values are far from 0 and 1: a shaded colour."""
    n = int(np.count_nonzero(scored))
    if not n:
        return None
    values = result.visibility[scored]
    middle = int(np.count_nonzero((values >= SHADED_LOW) & (values <= SHADED_HIGH)))
    if middle <= SHADED_SHARE * n:
        return None
    return (
        f"{label}: {100.0 * middle / n:.0f} % of the scored pixels have values between "
        f"{SHADED_LOW:g} and {SHADED_HIGH:g}; a hard light's visibility is 0 or 1 but "
        "near edges: this looks like a shaded colour, not a visibility (pass the picture "
        "with and without shadows as --shadowed and --unshadowed)"
    )


# -- scoring -----------------------------------------------------------------------------


def check_light(scene, light: int) -> None:
    label = scene.source_path or scene.name
    if not 0 <= light < len(scene.lights):
        raise ExternalImageError(
            f"{label}: lights: --light {light} does not exist; the scene "
            f"has lights 0 to {len(scene.lights) - 1}"
        )
    if scene.lights[light].is_area:
        raise ExternalImageError(
            f"{label}: lights[{light}]: an area light; `shadowproof score` "
            "scores hard shadows (directional, point, spot lights) only"
        )


def check_name(name: str) -> None:
    if not NAME_PATTERN.fullmatch(name):
        raise ExternalImageError(f"--name: {name!r}: use 1 to 64 of A-Z a-z 0-9 _ . -")


def _footprint_inputs(scene, frame, light: int, footprint: Footprint):
    """(texel footprint image or None, light texel coordinates or None)."""
    shape = frame.primitive_id.shape
    if footprint.pixels is not None:
        return np.full(shape, footprint.pixels, np.float32), None
    if footprint.image is not None:
        image = load_visibility(footprint.image, scene.camera.width, scene.camera.height)
        bad = frame.hit & ~(np.isfinite(image) & (image >= 0))
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise ExternalImageError(
                f"{footprint.image}: pixel (column {col}, row {row}): "
                f"footprint {image[row, col]:g} is not a size in pixels "
                "(finite, >= 0)"
            )
        return np.nan_to_num(image).astype(np.float32), None
    if footprint.projections is not None:
        coordinates = light_texel_coordinates(scene, frame, light, footprint.projections[light])
        return texels.texel_footprint_px(coordinates).astype(np.float32), coordinates
    return None, None


def _footprint_record(footprint: Footprint) -> dict:
    if footprint.projections is not None:
        return {
            "shadow_map_resolution": next(iter(footprint.projections.values()))["resolution"],
            "fit": "scene",
        }
    if footprint.image is not None:
        return {"image": str(Path(footprint.image).resolve())}
    return {} if footprint.pixels is None else {"pixels": footprint.pixels}


def score_image(
    scene,
    frame,
    light: int,
    path=None,
    *,
    inputs: ScoreInputs | None = None,
    edge_tolerance_px: float | None = None,
    footprint: Footprint = Footprint(),
) -> tuple[dict, np.ndarray, ExternalResult]:
    """Score an outside render as light ``light``'s visibility in ``scene``.

    Parameters
    ----------
    path : path, optional
        A visibility image (the same as ``inputs=ScoreInputs(visibility=path)``).

    Returns
    -------
    metrics : dict
        The hard-shadow metrics of metrics.md, plus the coverage counts.
    classes : (H, W) uint8
        :class:`harness.scoring.error_classes.ErrorClass` per pixel.
    result : ExternalResult
        With ``notes``: every diagnostic line (flip, shaded colour, clipped ratio, missing
        shadow, misregistration).

    Raises
    ------
    ExternalImageError
        Wrong size or channels, values out of range, or the wrong scene.
    """
    if inputs is None:
        inputs = ScoreInputs(visibility=Path(path))
    check_light(scene, light)
    visibility, notes, pictures = load_inputs(inputs, scene.camera.width, scene.camera.height)
    flipped = flip_diagnosis(inputs.label, visibility, frame, light)
    if flipped:
        notes.append(flipped)
    else:
        wrong_scene_check(inputs.label, visibility, frame, scene.name, inputs.coverage is not None)
    result = external_result(
        inputs.label, visibility, frame, notes, coverage_given=inputs.coverage is not None
    )
    result.texel_footprint_px, coordinates = _footprint_inputs(scene, frame, light, footprint)
    values, classes = score_hard(
        scene, frame, light, result, edge_tolerance_px=edge_tolerance_px, light_texels=coordinates
    )
    lv = frame.lights[light]
    shaded = shaded_diagnosis(inputs.label, result, frame.hit & lv.receives & result.covered)
    if shaded:
        result.notes.append(shaded)
    result.findings = diagnose(
        inputs,
        pictures,
        scene,
        frame,
        light,
        result,
        values,
        edge_tolerance_px,
        classes,
        map_bias=(footprint.bias or {}).get(light),
    )
    result.notes.extend(finding.line() for finding in result.findings)
    return values, classes, result


def diagnose(
    inputs,
    pictures,
    scene,
    frame,
    light: int,
    result,
    values,
    edge_tolerance_px,
    classes,
    map_bias=None,
):
    """Every finding of :mod:`harness.interop.findings` (and the bias findings of
    :mod:`harness.interop.prescriptions`, with the window of ``map_bias`` when the
    renderer's map is known) that the evidence supports."""
    lv = frame.lights[light]
    scored = frame.hit & lv.receives & result.covered
    tolerance = edge_tolerance(scene, result, lv.visibility.shape, edge_tolerance_px)
    found = []
    if not result.coverage_known and not frame.hit.all():  # the view has sky to tell by
        found.append(findings.coverage_unknown())
    elif inputs.shadowed is None:  # a visibility: its coverage is all it shows of the view
        found.append(findings.picture_moved(frame.hit, result.covered.astype(np.float64)))
    if inputs.shadowed is not None:  # the unshadowed picture shows the geometry
        off_linear = parse_transfer(pictures.transfer).decode(pictures.images[1][1][:, :, 0])
        found.append(findings.picture_moved(frame.hit & lv.receives, off_linear))
    for label, pixels, integer in pictures.images:
        if integer:
            found.append(findings.saturated_input(label, pixels, result.covered))
    if inputs.shadowed is not None:
        (on_label, on, _), (off_label, off, _) = pictures.images
        found.append(findings.not_the_same_view(on[:, :, 0], off[:, :, 0]))
        if pictures.overshoot is not None:
            count, peak = pictures.overshoot
            found.append(
                findings.overshoot(on_label, count, int(np.count_nonzero(scored)), peak, off_label)
            )
        found.append(_transfer_finding(pictures, on, off, lv, scored))
    faint = findings.faint_shadow(lv.visibility, result.visibility, scored, tolerance)
    found += [
        faint,
        findings.dimmed_lit(lv.visibility, result.visibility, scored, tolerance),
        findings.all_dark(result.visibility, lv.visibility, scored),
        findings.shadow_missing(values, faint is not None),
    ]
    found.append(findings.misregistration(values))
    found.append(findings.projection_fault(classes, lv.visibility, scored))
    found.append(findings.frustum_cut_off(values))
    found += prescriptions.bias_findings(values, map_bias)
    return findings.explained(found)


#: The transfer curves a pair of integer pictures is tried with (``transfer_mismatch``).
CANDIDATE_TRANSFERS = ("linear", "srgb", "gamma:2.2")


def _transfer_finding(pictures, on, off, lv, scored):
    """``transfer_mismatch`` when another curve makes the ratio agree far better."""
    if not scored.any():
        return None
    reference_lit = lv.visibility[scored] == 1.0
    if reference_lit.all() or not reference_lit.any():
        return None
    agreements = {}
    for text in dict.fromkeys((pictures.transfer, *CANDIDATE_TRANSFERS)):
        ratio = np.nan_to_num(ratio_visibility(on, off, parse_transfer(text)))[scored]
        lit = ratio >= masks.BINARISE_THRESHOLD
        agreements[text] = 0.5 * float(np.mean(lit[reference_lit])) + 0.5 * float(
            np.mean(~lit[~reference_lit])
        )
    return findings.transfer_mismatch(pictures.transfer, agreements)


@dataclass(frozen=True)
class LightImages:
    """One light of a ``score`` call: its index and its images."""

    light: int
    inputs: ScoreInputs


def _existing(out: Path) -> dict | None:
    if not (out / "results.json").exists():
        return None
    try:
        return read_results(out)
    except ResultsError as exc:
        raise ExternalImageError(f"{exc}; score into an empty -o folder") from None


def external_case_id(scene_name: str, light: int, name: str) -> str:
    return f"{scene_name}/light{light}/{EXTERNAL_TECHNIQUE}-{name}"


def default_name(inputs: ScoreInputs) -> str:
    """The case name when ``--name`` is not given: the image's file stem, sanitised."""
    stem = Path(inputs.visibility or inputs.shadowed).stem
    return re.sub(r"[^A-Za-z0-9_.-]", "_", stem)[:64] or "image"


def check_cases(out, scene, lights: list[LightImages], name: str, replace: bool) -> None:
    """Refuse, before any work, to replace a case of ``out`` unless ``replace``.

    Raises
    ------
    ExternalImageError
    """
    check_name(name)
    existing = _existing(Path(out))
    if existing is None or replace:
        return
    ids = {c.get("id") for c in existing["cases"]}
    for item in lights:
        case = external_case_id(scene.name, item.light, name)
        if case in ids:
            raise ExternalImageError(
                f"{Path(out) / 'results.json'}: cases: {case!r} exists; pass another --name "
                "to add a case, or --replace to replace it"
            )


def score_external(
    scene,
    frame,
    lights: list[LightImages],
    out_dir,
    *,
    name: str,
    replace: bool = False,
    edge_tolerance_px: float | None = None,
    footprint: Footprint = Footprint(),
) -> tuple[dict, list[dict]]:
    """Score outside renders of one or more lights and add them to ``out_dir/results.json``.

    Each case's id is ``<scene>/light<K>/external-<name>``. A results.json already in
    ``out_dir`` keeps its other cases; a case of the same id is refused unless ``replace``.
    The case's artifacts follow a run's layout: reference visibility and position, the
    image's visibility as ``technique_visibility.exr`` (NaN where the reference misses or
    the renderer saw nothing) and the error-class picture.

    Returns
    -------
    results : dict
        The whole results.json written.
    cases : list of dict
        The cases this call added, in ``lights`` order; each has ``diagnostics.warnings``.
    """
    out = Path(out_dir)
    check_cases(out, scene, lights, name, replace)
    scored = []
    for item in lights:  # everything is checked before anything is written
        values, classes, result = score_image(
            scene,
            frame,
            item.light,
            inputs=item.inputs,
            edge_tolerance_px=edge_tolerance_px,
            footprint=footprint,
        )
        scored.append((item, values, classes, result))
    cases = []
    for item, values, classes, result in scored:
        config = TechniqueConfig(EXTERNAL_TECHNIQUE, {"name": name})
        artifacts = _external_artifacts(scene, item.light, config, name)
        seen = result.primitive_id >= 0
        write_case_images(
            out,
            frame,
            item.light,
            artifacts,
            np.where(seen, result.visibility, np.nan),
            error_classes.error_class_image(classes),
            scene_light=scene.lights[item.light],
        )
        diagnostics = _external_diagnostics(
            scene, item, result, edge_tolerance_px=edge_tolerance_px, footprint=footprint
        )
        case = case_record(
            scene,
            frame,
            item.light,
            config,
            Effect.HARD_SHADOWS,
            values,
            {},
            diagnostics,
            artifacts,
        )
        case["id"] = external_case_id(scene.name, item.light, name)
        cases.append(case)
    results = _merged_results(out, scene, frame, cases)
    write_results(out / "results.json", results)
    return results, cases


def _external_artifacts(scene, light: int, config: TechniqueConfig, name: str) -> dict:
    """A run's artifact paths for an external case, its own in ``external-<name>``."""
    artifacts = case_artifacts(scene.name, light, config)
    case_dir = Path(artifacts["technique_visibility"]).parent.with_name(
        f"{EXTERNAL_TECHNIQUE}-{name}"
    )
    artifacts["technique_visibility"] = str(case_dir / "technique_visibility.exr")
    artifacts["error_classes"] = str(case_dir / "error_classes.png")
    return artifacts


def _external_diagnostics(
    scene, item: LightImages, result, *, edge_tolerance_px: float | None, footprint: Footprint
) -> dict:
    """The ``diagnostics`` of an external case: its inputs, how it was scored, findings."""
    return {
        "images": {
            k: str(Path(v).resolve())
            for k, v in (
                ("visibility", item.inputs.visibility),
                ("shadowed", item.inputs.shadowed),
                ("unshadowed", item.inputs.unshadowed),
            )
            if v is not None
        },
        "transfer": str(item.inputs.transfer) if item.inputs.transfer else "default",
        "coverage": item.inputs.coverage or "NaN pixels",
        "edge_tolerance_px": (
            edge_tolerance_px if edge_tolerance_px is not None else scene.scoring.edge_tolerance_px
        ),
        "texel_footprint": _footprint_record(footprint),
        "geometry_match": "reference hit mask, less pixels the renderer saw nothing at "
        "(no primitive IDs from an outside renderer)",
        "warnings": list(result.notes),
        "findings": [finding.record() for finding in result.findings],
    }


def _merged_results(out: Path, scene, frame, cases: list[dict]) -> dict:
    """``out``'s results.json (or a new one) with ``cases`` added or replacing theirs."""
    existing = _existing(out)
    if existing is None:
        external_gl = {"gl_renderer": "external renderer", "gl_version": "external renderer"}
        results = results_document(environment(external_gl), {}, [])
    else:
        results = existing
    added = {c["id"] for c in cases}
    results["cases"] = [c for c in results["cases"] if c.get("id") not in added] + cases
    results["scenes"][scene.name] = scene_summary(scene, frame.cache.get("status"))
    return results


# -- exports -----------------------------------------------------------------------------


#: Largest camera.json read: an export lists at most 4096 objects and 64 lights (the
#: scene bounds) of a few hundred bytes each, some 2 MB; a bigger file is not an export.
MAX_CAMERA_JSON_BYTES = 16 * 2**20


def _camera_json_bytes(path: Path) -> bytes:
    """The bytes of ``path``: a regular file of at most :data:`MAX_CAMERA_JSON_BYTES`
    (a FIFO or a device is refused from its ``stat``, never read)."""
    try:
        return read_bounded(path, MAX_CAMERA_JSON_BYTES)
    except BoundedReadError as exc:
        if exc.kind == "missing":
            message = "no such file; --export-dir names the folder `shadowproof export -o` wrote"
        elif exc.kind == "not_regular":
            message = (
                "not a regular file; --export-dir names the folder `shadowproof export -o` wrote"
            )
        elif exc.kind == "too_large":
            size = f"{exc.detail} bytes, more than" if exc.detail is not None else "more than"
            message = (
                f"{size} the {MAX_CAMERA_JSON_BYTES} bytes of any camera.json "
                "`shadowproof export` writes"
            )
        else:
            message = f"cannot read camera.json: {exc.detail}"
        raise ExternalImageError(f"{path}: {message}") from None


def read_export(export_dir) -> dict:
    """camera.json of an export folder: a bounded regular file of UTF-8 JSON, an object
    naming the scene and its content hash.

    Raises
    ------
    ExternalImageError
        Naming the file (and the key) and what is wrong.
    """
    path = Path(export_dir) / "camera.json"
    raw = _camera_json_bytes(path)
    try:
        camera = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ExternalImageError(
            f"{path}: cannot read camera.json: not UTF-8 (at byte {exc.start})"
        ) from None
    except json.JSONDecodeError as exc:
        raise ExternalImageError(f"{path}: cannot read camera.json: {exc}") from None
    except RecursionError:
        raise ExternalImageError(
            f"{path}: cannot read camera.json: nested too deeply to parse; re-export "
            "with `shadowproof export`"
        ) from None
    if not isinstance(camera, dict):
        raise ExternalImageError(f"{path}: not a JSON object; re-export with `shadowproof export`")
    for key in ("scene", "content_hash"):
        if key not in camera:
            raise ExternalImageError(
                f"{path}: {key}: missing; this export predates format "
                "version 2: re-export with `shadowproof export`"
            )
        if not isinstance(camera[key], str):
            raise ExternalImageError(
                f"{path}: {key}: not a string; re-export with `shadowproof export`"
            )
    return camera


def check_export(export_dir, camera: dict, scene) -> None:
    """Refuse a scene whose content hash is not the export's.

    Raises
    ------
    ExternalImageError
    """
    if scene.content_hash() == camera["content_hash"]:
        return
    if camera["scene"] != scene.name:  # another scene, not another version of this one
        raise ExternalImageError(
            f"{Path(export_dir) / 'camera.json'}: scene: the export is of scene "
            f"{camera['scene']!r}, not {scene.name!r}: pass --scene {camera['scene']} (or "
            f"export {scene.name!r} and render it)"
        )
    raise ExternalImageError(
        f"{Path(export_dir) / 'camera.json'}: content_hash: the export is of scene "
        f"{camera['scene']!r} with hash {camera['content_hash'][:16]}, but scene "
        f"{scene.name!r} here hashes {scene.content_hash()[:16]}: the images are of "
        "another version of the scene; re-export it and render again"
    )
