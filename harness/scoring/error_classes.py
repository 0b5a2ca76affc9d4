"""The error classes of a hard-shadow pixel (metrics.md), their colours and the
error-class picture. CPU only."""

from __future__ import annotations

import enum

import numpy as np

from shadowproof.harness.scoring.masks import MetricsInputError


class ErrorClass(enum.IntEnum):
    """Per-pixel class of a hard-shadow result; values are those stored in the class map."""

    NOT_SCORED = 0
    CORRECT_LIT = 1
    CORRECT_SHADOW = 2
    ACNE = 3
    PETER_PANNING = 4
    LIGHT_LEAK = 5
    ALIASING = 6
    MISREGISTRATION = 7


def _hex_rgb(hex_colour: str) -> tuple[int, int, int]:
    """Turn ``"#rrggbb"`` into an ``(r, g, b)`` tuple of ints in [0, 255]."""
    digits = hex_colour.lstrip("#")
    return (int(digits[0:2], 16), int(digits[2:4], 16), int(digits[4:6], 16))


# Colours of the error-class image, exactly the spec's hex values; keys are the lower-case
# names of ErrorClass members. "Not scored" is black in the spec.
ERROR_CLASS_COLOURS: dict[str, tuple[int, int, int]] = {
    "not_scored": _hex_rgb("#000000"),
    "correct_lit": _hex_rgb("#d9d9d9"),
    "correct_shadow": _hex_rgb("#595959"),
    "acne": _hex_rgb("#e41a1c"),
    "peter_panning": _hex_rgb("#377eb8"),
    "light_leak": _hex_rgb("#ff00ff"),
    "aliasing": _hex_rgb("#ffd92f"),
    # Version 1.1 (docs/metrics.md): green, the one ColorBrewer Set1 hue the others leave.
    "misregistration": _hex_rgb("#4daf4a"),
}


# Lookup table from ErrorClass value to RGB, built once from ERROR_CLASS_COLOURS.
_CLASS_PALETTE = np.array(
    [ERROR_CLASS_COLOURS[member.name.lower()] for member in sorted(ErrorClass)],
    dtype=np.uint8,
)


def error_class_image(classes: np.ndarray) -> np.ndarray:
    """Colour a class map with the spec's error-class colours.

    Parameters
    ----------
    classes : (H, W) uint8
        :class:`ErrorClass` value per pixel, as returned by :func:`score_hard_shadows`.

    Returns
    -------
    (H, W, 3) uint8
        RGB image, row 0 top, colours from :data:`ERROR_CLASS_COLOURS`.

    Raises
    ------
    MetricsInputError
        If ``classes`` is not a 2-D integer array of :class:`ErrorClass` values.
    """
    classes = np.asarray(classes)
    if classes.ndim != 2 or not np.issubdtype(classes.dtype, np.integer):
        raise MetricsInputError(
            f"classes must be an (H, W) integer class map, got shape {classes.shape} "
            f"and dtype {classes.dtype}"
        )
    valid = (classes >= 0) & (classes < len(_CLASS_PALETTE))
    if not np.all(valid):
        bad = classes[~valid][0]
        raise MetricsInputError(
            f"classes holds {int(bad)}, which is not an ErrorClass value "
            f"(valid: 0 to {len(_CLASS_PALETTE) - 1})"
        )
    return _CLASS_PALETTE[classes]
