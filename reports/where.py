"""Where and why, at a glance: the top of a case page.

- **The shaded view.** The scene in grey, Lambert-shaded from the reference's normals and
  the light (the run's ``reference_shading`` artifact: ``max(N . L, 0)`` per pixel, made
  from the traced frame, no new rays), darkened where the reference's shadow is, with the
  error pixels of the case's error image laid over it in the image's own colours. Unlike
  the visibility layers it shows the geometry: the fence's slats, the awning, the room
  around a mirror.
- **The worst regions.** The error pixels of each kind form connected regions
  (8-connected, :func:`scipy.ndimage.label`); :data:`WORST_REGIONS` of them
  (:func:`worst_regions`: the largest of each kind, then the largest left) are cut
  out of the shaded view with a margin (an SVG ``viewBox`` onto its PNG, so no file of
  their own), magnified (nearest neighbour) and captioned with
  their kind, their pixel count, what went wrong, the likely cause and the knob to turn,
  from :data:`ERROR_KINDS`, the one table of those texts.

What counts as an error pixel depends on the error image (``html.ERROR_IMAGE_TYPES``):
the error classes of hard shadows (metrics.md), those of the reflected points plus the
reflected geometry mismatch for mirrors, and for soft shadows the pixels the signed error
image draws at least half saturated (``|R - V| >= 0.25`` or a failed z-test), too bright
or too dark. CPU only; every picture is written at the camera's resolution and magnified
by the browser (``image-rendering: pixelated``).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from shadowproof.harness.records.images import read_image, write_png
from shadowproof.harness.records.results import output_path
from shadowproof.harness.scoring.error_classes import ERROR_CLASS_COLOURS, ErrorClass
from shadowproof.harness.scoring.reflection import REFLECTED_GEOMETRY_MISMATCH_COLOUR

from .colour_bars import BAR_SAMPLES, MISSED_GREY, ColourBar, ColourBars

#: The shaded view's brightness: ``AMBIENT + DIRECT * cos * light``, where ``light`` is 1
#: lit and :data:`SHADOW_LIGHT` in the reference's shadow (fractions between, for
#: penumbrae). The ambient term keeps surfaces facing away from the light (and shadowed
#: ones) readable; the shadow keeps a third of the direct term so that shapes stay
#: visible inside shadows, yet no shadowed surface is brighter than a lit one at the
#: same angle.
AMBIENT = 0.2
DIRECT = 0.75
SHADOW_LIGHT = 0.35
#: How many connected error regions a case page cuts out (:func:`worst_regions`).
WORST_REGIONS = 4
#: Pixels of context around a region's bounding box in its cut-out, and the smallest
#: cut-out side (a one-pixel region still shows its surroundings).
REGION_MARGIN_PX = 6
REGION_MIN_CROP_PX = 24
#: A cut-out is magnified by a whole factor to about this many CSS pixels on its longer
#: side, at most :data:`MAX_MAGNIFICATION` times.
REGION_SHOWN_PX = 256
MAX_MAGNIFICATION = 16
#: 8-connected regions: an aliased diagonal edge is one region, not a row of specks.
CONNECTIVITY = np.ones((3, 3), bool)
#: A soft-shadow error pixel: the signed error image at least half saturated, its
#: lighter channels at most this (``signed_difference_image`` draws ``t = 0.5`` as 128).
HALF_SATURATED = 128


@dataclass(frozen=True)
class ErrorKind:
    """What a kind of error pixel means and what to do about it.

    Attributes
    ----------
    label : str
        Its name on the page.
    meaning : str
        What went wrong (for the hard-shadow classes, docs/metrics.md's words).
    causes : str
        What usually causes it.
    knob : str
        What to change, in the techniques' parameter names.
    """

    label: str
    meaning: str
    causes: str
    knob: str


#: Every kind of error pixel a case page names, by the name its legend chip has.
ERROR_KINDS: dict[str, ErrorKind] = {
    "acne": ErrorKind(
        "acne",
        "a lit surface shadows itself",
        "too little depth bias for the surface's slope: the map's depth, quantised per "
        "texel, lies in front of its own receiver (worst where the light grazes it)",
        "raise `slope_bias` or `normal_offset` (or `depth_bias`); a `depth32f` map",
    ),
    "peter_panning": ErrorKind(
        "peter-panning",
        "the shadow has come loose from a nearby occluder",
        "too much bias: `depth_bias`, `slope_bias` or `normal_offset` push the receiver "
        "past its occluder's contact; `cull=front` with thin casters",
        "lower `depth_bias` first, then `normal_offset` and `slope_bias`; `cull=none`",
    ),
    "light_leak": ErrorKind(
        "light leak",
        "light gets through a distant occluder (a missed thin or one-sided caster, clipping)",
        "a single-sided or thin caster left out of the map (`cull`), a caster outside the "
        "map's frustum or clipped by its near plane, a variance map's light bleeding",
        "`cull=none`; a map that covers every caster (`fit=scene`); for `vsm` a higher "
        "`bleed_reduction`, for `esm` a higher `exponent`",
    ),
    "aliasing": ErrorKind(
        "aliasing",
        "the shadow edge is in the wrong place by up to a texel: resolution and filtering",
        "too few shadow-map texels here: one texel covers several screen pixels",
        "raise `resolution` (`csm`: more `cascades` for a long view); a wider `pcf` "
        "trades the stairs for a soft edge",
    ),
    "misregistration": ErrorKind(
        "misregistration",
        "the whole shadow is displaced",
        "a lookup that is not the map's own: a half-texel (texel-centre) offset, a stale "
        "or mismatched light matrix, a light placed wrongly in the shadow pass",
        "look the map up with the matrix it was drawn with, at texel centres "
        "(`texel_offset=0`, `light_offset=0`)",
    ),
    "reflected_geometry_mismatch": ErrorKind(
        "reflected geometry mismatch",
        "the mirror shows another surface than the reference",
        "the mirrored scene not clipped at the mirror's plane, or a wrong mirror plane "
        "or reflection matrix",
        "`clip=true`; check the mirror's plane and the reflection matrix",
    ),
    "too_bright": ErrorKind(
        "too bright",
        "the technique lights what the reference shadows (at least 0.25 brighter, or "
        "beyond the reference's noise)",
        "penumbrae too narrow or umbrae too light: the light's size or the blocker "
        "search underestimated, light bleeding",
        "`pcss`: raise `light_size` or `blocker_samples`; `vsm`: raise `bleed_reduction`",
    ),
    "too_dark": ErrorKind(
        "too dark",
        "the technique shadows what the reference lights (at least 0.25 darker, or beyond "
        "the reference's noise)",
        "penumbrae too wide, or the surface shadowing itself: the light's size "
        "overestimated, too little bias",
        "`pcss`: lower `light_size` or `max_filter_texels`; raise `slope_bias`",
    ),
}

#: The hard-shadow error classes (not "not scored" nor the two correct ones), in order.
_CLASSES = tuple(c.name.lower() for c in ErrorClass if c >= ErrorClass.ACNE)
#: The kinds of error pixel of each error image type, in legend order.
IMAGE_KINDS: dict[str, tuple[str, ...]] = {
    "error-classes": _CLASSES,
    "reflection-classes": (*_CLASSES, "reflected_geometry_mismatch"),
    "signed-difference": ("too_bright", "too_dark"),
}
_COLOURS = {
    **ERROR_CLASS_COLOURS,
    "reflected_geometry_mismatch": REFLECTED_GEOMETRY_MISMATCH_COLOUR,
}


def kind_map(rgb: np.ndarray, image_type: str) -> np.ndarray:
    """Which kind of error each pixel of an error image is.

    Parameters
    ----------
    rgb : (H, W, 3) uint8
        The case's error image.
    image_type : str
        A key of :data:`IMAGE_KINDS`.

    Returns
    -------
    (H, W) uint8
        0 where there is no error, ``k + 1`` for ``IMAGE_KINDS[image_type][k]``.
    """
    kinds = IMAGE_KINDS[image_type]
    out = np.zeros(rgb.shape[:2], np.uint8)
    r, g, b = (rgb[..., c].astype(np.int32) for c in range(3))
    if image_type == "signed-difference":
        out[(r == 255) & (g == b) & (g <= HALF_SATURATED)] = kinds.index("too_bright") + 1
        out[(b == 255) & (r == g) & (r <= HALF_SATURATED)] = kinds.index("too_dark") + 1
        return out
    packed = (r << 16) | (g << 8) | b
    for k, name in enumerate(kinds):
        cr, cg, cb = _COLOURS[name]
        out[packed == ((cr << 16) | (cg << 8) | cb)] = k + 1
    return out


def shaded_grey(cosine, light) -> np.ndarray:
    """Brightness in [0, 1] of the shaded view: ``cosine`` (N . L, clipped at 0) and
    ``light``, the reference's visibility (1 lit, 0 shadow), same shapes."""
    direct = np.clip(cosine, 0.0, 1.0) * (
        SHADOW_LIGHT + (1.0 - SHADOW_LIGHT) * np.clip(light, 0, 1)
    )
    return AMBIENT + DIRECT * direct


def shaded_base(cosine: np.ndarray | None, visibility: np.ndarray | None) -> np.ndarray:
    """(H, W) uint8: the shaded view without errors; black where the camera ray missed.

    ``cosine`` is the run's ``reference_shading`` (None for a run without it: every surface
    as if it faced the light), ``visibility`` the reference's (None for a light whose
    shadows the scene does not simulate: everything lit). NaN in either is a miss.
    """
    given = [a for a in (cosine, visibility) if a is not None]
    missed = np.zeros(given[0].shape, bool)
    for a in given:
        missed |= ~np.isfinite(a)
    cos = np.ones(missed.shape) if cosine is None else np.nan_to_num(cosine, nan=0.0)
    vis = np.ones(missed.shape) if visibility is None else np.nan_to_num(visibility, nan=0.0)
    grey = np.rint(255.0 * shaded_grey(cos, vis)).astype(np.uint8)
    grey[missed] = MISSED_GREY
    return grey


def where_picture(base: np.ndarray, error_rgb: np.ndarray, kinds: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8: ``base`` (H, W) grey, the error pixels (``kinds > 0``) in the
    error image's colours."""
    picture = np.repeat(base[..., None], 3, axis=2)
    errors = kinds > 0
    picture[errors] = error_rgb[errors]
    return picture


@dataclass(frozen=True)
class Region:
    """One connected region of error pixels of one kind.

    Attributes
    ----------
    kind : str
        A key of :data:`ERROR_KINDS`.
    pixels : int
        Its pixel count.
    box, crop : (x0, y0, x1, y1)
        Its bounding box and its cut-out (:func:`crop_box`), in pixels, end exclusive.
    """

    kind: str
    pixels: int
    box: tuple[int, int, int, int]
    crop: tuple[int, int, int, int]


def regions(kinds: np.ndarray, names: tuple[str, ...]) -> tuple[list[Region], dict]:
    """Every connected error region, largest first (ties: kind order, then top, left),
    and per kind present its pixel and region count."""
    found, totals = [], {}
    for k, name in enumerate(names):
        mask = kinds == k + 1
        if not mask.any():
            continue
        labels, count = ndimage.label(mask, structure=CONNECTIVITY)
        sizes = np.bincount(labels.ravel(), minlength=count + 1)[1:]
        totals[name] = {"pixels": int(sizes.sum()), "regions": int(count)}
        for size, (rows, cols) in zip(sizes, ndimage.find_objects(labels)):
            box = (cols.start, rows.start, cols.stop, rows.stop)
            found.append((-int(size), k, box[1], box[0], name, box))
    found.sort()
    shape = kinds.shape
    out = [Region(name, -neg, box, crop_box(box, shape)) for neg, _, _, _, name, box in found]
    return out, totals


def worst_regions(found: list[Region], count: int = WORST_REGIONS) -> list[Region]:
    """The regions a case page cuts out, largest first: the largest region of each kind
    (the largest kinds first, while ``count`` allows), then the largest of the rest.

    Every kind of error gets its picture: on the fence under ``vsm`` 1,256 aliasing
    pixels stand beside 35 of light leak, and the four largest regions alone would all
    be aliasing. ``found`` is :func:`regions`' list, largest first."""
    firsts = {}
    for k, region in enumerate(found):
        firsts.setdefault(region.kind, k)
    picked = sorted(firsts.values())[:count]
    rest = [k for k in range(len(found)) if k not in firsts.values()]
    return [found[k] for k in sorted(picked + rest[: count - len(picked)])]


def crop_box(box: tuple[int, int, int, int], shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """The cut-out of a region's bounding ``box``: :data:`REGION_MARGIN_PX` around it, at
    least :data:`REGION_MIN_CROP_PX` a side, moved (not cut) to stay in the image of
    ``shape`` (H, W)."""
    height, width = shape
    x0, y0, x1, y1 = box
    out = []
    for lo, hi, size in ((x0, x1, width), (y0, y1, height)):
        side = min(max(hi - lo + 2 * REGION_MARGIN_PX, REGION_MIN_CROP_PX), size)
        start = int(np.clip((lo + hi - side) // 2, 0, size - side))
        out.append((start, start + side))
    (cx0, cx1), (cy0, cy1) = out
    return (cx0, cy0, cx1, cy1)


def magnification(crop: tuple[int, int, int, int]) -> int:
    """The whole factor a cut-out is shown magnified by (:data:`REGION_SHOWN_PX`)."""
    longer = max(crop[2] - crop[0], crop[3] - crop[1])
    return int(np.clip(REGION_SHOWN_PX // longer, 1, MAX_MAGNIFICATION))


def code_spans(text: str) -> list[tuple[str, bool]]:
    """``text`` in pieces, each with whether it is code (between backticks)."""
    return [(piece, k % 2 == 1) for k, piece in enumerate(text.split("`")) if piece]


def _region_view(number: int, region: Region, shape) -> dict:
    """What the page shows of one cut-out region: the shaded view's PNG shown through an
    SVG ``viewBox`` of the cut-out (no file of its own), magnified."""
    height, width = shape
    x0, y0, x1, y1 = region.crop
    zoom = magnification(region.crop)
    kind = ERROR_KINDS[region.kind]
    bx0, by0, bx1, by1 = region.box
    return {
        "number": number,
        "kind": region.kind,
        "label": kind.label,
        "pixels": region.pixels,
        "viewbox": f"{x0} {y0} {x1 - x0} {y1 - y0}",
        "shown": ((x1 - x0) * zoom, (y1 - y0) * zoom),
        "magnification": zoom,
        # The cut-out's place on the shaded view, in percent: left, top, width, height.
        "box": " ".join(
            f"{100.0 * v:.3f}"
            for v in (x0 / width, y0 / height, (x1 - x0) / width, (y1 - y0) / height)
        ),
        "where": f"x {bx0}–{bx1 - 1}, y {by0}–{by1 - 1}",
        "meaning": kind.meaning,
        "causes": code_spans(kind.causes),
        "knob": code_spans(kind.knob),
    }


def shading_bar(bars: ColourBars) -> ColourBar:
    """The shaded view's greys (:func:`shaded_grey`): lit above, in shadow below."""
    cosine = np.linspace(0.0, 1.0, BAR_SAMPLES)
    rows = [np.rint(255.0 * shaded_grey(cosine, light)).astype(np.uint8) for light in (1, 0)]
    pixels = np.repeat(np.stack(rows)[..., None], 3, axis=2)
    return bars.bar(
        "shading",
        pixels,
        ("facing away", "N · L 0.5", "facing the light"),
        "brightness of the shaded view: upper half lit, lower half in the reference's "
        "shadow; black: the camera ray missed",
    )


def _channel(images, relative: str | None) -> np.ndarray | None:
    """A single-channel artifact's pixels; None for none."""
    return None if relative is None else read_image(images.source(relative))[..., 0]


def _base(images, arts: dict, shape) -> tuple[np.ndarray, bool]:
    """The shaded view of the case's scene light (made once), and whether the run stored
    its shading (an older run did not: visibility alone)."""
    sources = (arts.get("reference_shading"), arts.get("reference_visibility"))
    key = ("shaded", sources)
    if key not in images.memo:
        cosine, visibility = (_channel(images, s) for s in sources)
        if cosine is None and visibility is None:
            base = np.full(shape, np.rint(255.0 * (AMBIENT + DIRECT)), np.uint8)
        else:
            base = shaded_base(cosine, visibility)
        images.memo[key] = base
    return images.memo[key], sources[0] is not None


def case_figures(n: int, case: dict, image_type: str, images) -> dict:
    """The shaded view and the worst regions of case number ``n``, written into ``img/``;
    what the case page shows of them (``files``: how many images were written).

    Reads the run's files and ``images.memo`` (its scene light's shaded view, made once)
    and writes only this case's images, so that cases can be drawn on a thread of their
    own while the report plots (``html._write_report``).
    """
    arts = case["artifacts"]
    rgb = read_image(images.source(arts["error_classes"]), codes8=True)
    rgb = rgb[..., :3] if rgb.shape[2] >= 3 else np.repeat(rgb[..., :1], 3, axis=2)  # grey
    names = IMAGE_KINDS[image_type]
    kinds = kind_map(rgb, image_type)
    base, shaded = _base(images, arts, kinds.shape)
    picture = rgb if base.shape != kinds.shape else where_picture(base, rgb, kinds)
    target = f"img/c{n}-where.png"
    write_png(output_path(images.out_dir, target), picture)
    found, totals = regions(kinds, names)
    shown = [
        _region_view(number, region, kinds.shape)
        for number, region in enumerate(worst_regions(found), start=1)
    ]
    return {
        "files": 1,
        "image": target,
        "size": (kinds.shape[1], kinds.shape[0]),
        "shaded": shaded,
        "kinds": [
            {"name": name, "label": ERROR_KINDS[name].label, **totals[name]}
            for name in names
            if name in totals
        ],
        "regions": shown,
        "region_count": len(found),
        "error_pixels": int(np.count_nonzero(kinds)),
    }


class BackgroundFigures:
    """Every case's :func:`case_figures`, drawn one after another on a thread of their own
    from entering the ``with`` block: the report plots its fronts meanwhile (matplotlib,
    mostly holding the GIL; these are image files and numpy, mostly not). Calling it with
    a case number waits for that case's figures (and raises what drawing them raised).
    Leaving the block cancels what has not started and waits for what has, so nothing is
    written into the report folder after it.

    Parameters
    ----------
    image_types : list of str
        Per case, in results.json order, its error image's type (:data:`IMAGE_KINDS`).
    """

    def __init__(self, cases: list[dict], image_types: list[str], images):
        self._jobs = list(zip(cases, image_types))
        self._images = images
        self._pool = None
        self._futures = []

    def __enter__(self) -> BackgroundFigures:
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="case-figures")
        self._futures = [
            self._pool.submit(case_figures, n, case, image_type, self._images)
            for n, (case, image_type) in enumerate(self._jobs)
        ]
        return self

    def __exit__(self, *exc) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __call__(self, n: int) -> dict:
        return self._futures[n].result()
