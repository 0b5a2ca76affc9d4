"""Colour bars and legends of a case page's continuous images.

Every image a case page shows on a colour scale gets a bar beside it: the visibility
layers, the shaded view of the scene (:mod:`reports.where`), the flicker heat, and for
``csm`` the cascade index (a legend of one swatch a cascade). A bar is a tiny PNG made by
the very function that colours its image, run over the image's range, so bar and image
cannot disagree; the page stretches it with ``image-rendering: pixelated`` and writes the
ticks under it. Each bar is written once per report, whatever the number of cases. (The
soft-shadow signed error keeps its CSS gradient in the legend, ``.signed-bar``, and the
reference's standard error its matplotlib colour bar.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shadowproof.harness.records.images import write_png
from shadowproof.harness.records.results import output_path
from shadowproof.harness.scoring.cascades import CASCADE_COLOURS, cascade_index_image
from shadowproof.harness.scoring.error_classes import ERROR_CLASS_COLOURS
from shadowproof.harness.scoring.temporal import FLICKER_HEAT_FULL, flicker_heat_image

#: Grey levels of visibility 0 and 1 in the visibility PNGs: the error-class image's
#: correct-shadow and correct-lit greys, so that toggling between a visibility image and
#: the error classes changes only the wrong pixels. Missed primary rays (NaN) are black,
#: the error-class image's "not scored".
SHADOW_GREY = ERROR_CLASS_COLOURS["correct_shadow"][0]
LIT_GREY = ERROR_CLASS_COLOURS["correct_lit"][0]
MISSED_GREY = 0

#: Samples along a continuous bar: one per 8-bit level of the images it explains.
BAR_SAMPLES = 256
#: Shown size of a continuous bar, and of one swatch of a legend bar, in CSS pixels.
BAR_SHOWN_PX = (256, 14)
SWATCH_SHOWN_PX = 56


def visibility_grey(visibility: np.ndarray) -> np.ndarray:
    """Grey levels (uint8, same shape) of visibilities in [0, 1]: :data:`SHADOW_GREY` ..
    :data:`LIT_GREY`, linearly; values outside are clipped (NaN is the caller's)."""
    v = np.clip(visibility, 0.0, 1.0)
    return np.rint(SHADOW_GREY + v * (LIT_GREY - SHADOW_GREY)).astype(np.uint8)


@dataclass(frozen=True)
class ColourBar:
    """A bar as the case page shows it.

    Attributes
    ----------
    name : str
        What it explains (``data-colour-bar`` on the page).
    image : str
        The bar's PNG, relative to the report folder.
    size : (int, int)
        Its shown width and height in CSS pixels.
    ticks : tuple of str
        Labels spread evenly under the bar, first at its left end, last at its right end
        (a legend: one centred under each swatch).
    caption : str
        What the colour is.
    swatches : bool
        A legend of separate colours rather than a continuous scale.
    """

    name: str
    image: str
    size: tuple[int, int]
    ticks: tuple[str, ...]
    caption: str
    swatches: bool = False


class ColourBars:
    """The bars of one report, each PNG written into ``img/bars/`` on first use."""

    def __init__(self, out_dir):
        self.out_dir = out_dir
        self.written: dict[str, ColourBar] = {}

    def bar(self, name: str, colours: np.ndarray, ticks, caption: str, *, swatches=False):
        """The bar ``name`` of ``colours``, (N, 3) or (rows, N, 3) uint8, left to right
        (rows: top to bottom); its PNG is written once."""
        if name not in self.written:
            pixels = np.asarray(colours, np.uint8)
            if pixels.ndim == 2:
                pixels = pixels[None]
            relative = f"img/bars/{name}.png"
            path = output_path(self.out_dir, relative)
            path.parent.mkdir(parents=True, exist_ok=True)
            write_png(path, pixels)
            columns = pixels.shape[1]
            size = (SWATCH_SHOWN_PX * columns, BAR_SHOWN_PX[1]) if swatches else BAR_SHOWN_PX
            self.written[name] = ColourBar(name, relative, size, tuple(ticks), caption, swatches)
        return self.written[name]

    @property
    def count(self) -> int:
        return len(self.written)

    def visibility(self, reflected: bool) -> ColourBar:
        """The visibility layers' greys (:func:`visibility_grey`)."""
        grey = visibility_grey(np.linspace(0.0, 1.0, BAR_SAMPLES))
        what = "reflected visibility" if reflected else "visibility"
        return self.bar(
            "visibility",
            np.repeat(grey[:, None], 3, axis=1),
            ("0 (shadow)", "0.5", "1 (lit)"),
            f"{what} of the reference and technique layers; black: "
            + ("not a mirror pixel, or the mirror ray escapes" if reflected else "missed"),
        )

    def flicker(self) -> ColourBar:
        """The flicker-heat image's scale (:func:`~harness.scoring.temporal.flicker_heat_image`)."""
        counts = np.linspace(0.0, FLICKER_HEAT_FULL, BAR_SAMPLES)
        return self.bar(
            "flicker",
            flicker_heat_image(counts),
            ("0", f"{FLICKER_HEAT_FULL / 2:g}", f"≥ {FLICKER_HEAT_FULL}"),
            "consecutive frame pairs in which the pixel's classification changed while "
            "the reference's did not",
        )

    def cascades(self, count: int) -> ColourBar:
        """The cascade-index image's colours, one swatch a cascade
        (:func:`~harness.scoring.cascades.cascade_index_image`), and none."""
        shown = min(max(int(count), 1), len(CASCADE_COLOURS))
        index = np.arange(-1, shown)  # -1: the pixel read no cascade
        return self.bar(
            f"cascades-{shown}",
            cascade_index_image(index),
            ("none", *(str(k) for k in range(shown))),
            "the cascade each pixel read, 0 nearest the camera; none: it read no cascade",
            swatches=True,
        )
