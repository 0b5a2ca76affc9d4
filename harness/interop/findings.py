"""Diagnoses of an outside render: each a finding with its evidence and the knob to turn.

``shadowproof score`` scores another engine's pictures; when they are wrong for a reason
that is not the shadow technique's (a faint umbra, clipped 8-bit pixels, the wrong
transfer curve, another view, a moved camera), the error classes alone send the user the
wrong way. A :class:`Finding` says what was found, the figures that show it, what
usually causes it and what to change. Findings go into the case's
``diagnostics.findings`` in results.json, one line each into ``diagnostics.warnings``
(which ``score`` prints), and onto the report's case page.

No finding without enough evidence: every test here has a named threshold below which it
says nothing (docs/external_renderers.md lists them). CPU only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from shadowproof.harness.scoring.masks import BINARISE_THRESHOLD
from shadowproof.harness.scoring.umbra import MIN_UMBRA_PIXELS, core_regions

# --------------------------------------------------------------------------- thresholds

#: An umbra whose median visibility lies in [FAINT_LOW, FAINT_HIGH] is drawn, but faint.
#: Below FAINT_LOW it is a shadow; above FAINT_HIGH it is absent, not faint.
FAINT_LOW, FAINT_HIGH = 0.1, 0.9
#: Lit surfaces whose median visibility (core lit pixels) is in [DIMMED_LIT_LOW,
#: DIMMED_LIT_MEDIAN) are dimmed: a hard light's lit side reads 1 (PCF self-shadowing, a
#: light term the unshadowed picture lacks); below DIMMED_LIT_LOW they are dark, not dimmed.
DIMMED_LIT_MEDIAN = 0.97
DIMMED_LIT_LOW = 0.5
#: A channel at the file's largest code on more than this share of the covered pixels of
#: an 8- or 16-bit picture: the picture is clipped (saturated).
SATURATED_SHARE = 0.05
#: Another transfer curve is named when it raises agreement by at least this much.
TRANSFER_GAIN = 0.05
#: A shadowed picture whose visibility is below the binarisation threshold on more than
#: this share of the scored pixels, while the reference lights at least
#: :data:`ALL_DARK_LIT_SHARE` of them, is dark everywhere.
ALL_DARK_SHARE = 0.95
ALL_DARK_LIT_SHARE = 0.3
#: Largest shift (pixels) the picture-moved and same-view tests look for.
MAX_SHIFT_PX = 12
#: A shift is found when it removes at least this share of the mismatching edge pixels,
#: and at least :data:`MIN_SHIFT_PIXELS` of them; an edge pixel's gradient is at least
#: :data:`EDGE_SHARE` of the picture's largest.
SHIFT_GAIN = 0.5
MIN_SHIFT_PIXELS = 100
EDGE_SHARE = 0.25
#: A misregistration is reported only with at least this many shadow pixels on both
#: sides and when its pixels are at least this share of the errors.
MIN_MISREGISTRATION_SHADOW_PIXELS = 500
MIN_MISREGISTRATION_ERROR_SHARE = 0.5
#: Ratio pixels above 1 are reported beyond this many, or this share of the scored pixels.
MIN_OVERSHOOT_PIXELS, MIN_OVERSHOOT_SHARE = 16, 1e-3


@dataclass(frozen=True)
class Finding:
    """One diagnosis.

    Attributes
    ----------
    code : str
        A stable name (``faint_shadow``, ``saturated_input``, ...).
    summary : str
        One sentence: what was found.
    evidence : dict
        The figures that show it (numbers and short strings).
    causes : tuple of str
        What usually causes it.
    knob : str
        What to change.
    """

    code: str
    summary: str
    evidence: dict = field(default_factory=dict)
    causes: tuple[str, ...] = ()
    knob: str = ""

    def record(self) -> dict:
        """The finding as results.json stores it."""
        return {
            "code": self.code,
            "summary": self.summary,
            "evidence": dict(self.evidence),
            "causes": list(self.causes),
            "knob": self.knob,
        }

    def line(self) -> str:
        """The warning line ``score`` prints."""
        causes = f"; likely: {', '.join(self.causes)}" if self.causes else ""
        knob = f"; try: {self.knob}" if self.knob else ""
        return f"{self.code.replace('_', ' ')}: {self.summary}{causes}{knob}"


# --------------------------------------------------------------------------- findings


def faint_shadow(reference, visibility, scored, tolerance) -> Finding | None:
    """The umbra is drawn but not dark (an exponential or variance map's constants, or
    ambient light in the shadowed picture)."""
    umbra, _ = core_regions(reference, scored, tolerance)
    n = int(np.count_nonzero(umbra))
    if n < MIN_UMBRA_PIXELS:
        return None
    values = visibility[umbra]
    median = float(np.median(values))
    if not FAINT_LOW <= median <= FAINT_HIGH:
        return None
    p10, p90 = (float(v) for v in np.percentile(values, (10, 90)))
    return Finding(
        "faint_shadow",
        f"inside the reference's umbra the picture's visibility is {median:.2f} (median of "
        f"{n} px; 10-90 % {p10:.2f}-{p90:.2f}) where 0 is right: the shadow is drawn, "
        "but faint",
        {"umbra_visibility_median": median, "umbra_p10": p10, "umbra_p90": p90, "umbra_pixels": n},
        (
            "an exponential shadow map's constant too low",
            "variance shadow map light bleeding",
            "ambient or indirect light in the shadowed picture",
        ),
        "raise the ESM exponent (or VSM light-bleeding reduction); render --shadowed with "
        "the one light alone, no ambient",
    )


def dimmed_lit(reference, visibility, scored, tolerance) -> Finding | None:
    """Lit surfaces read below 1 (PCF self-shadowing, or a light term only the unshadowed
    picture has)."""
    _, core_lit = core_regions(reference, scored, tolerance)
    n = int(np.count_nonzero(core_lit))
    if n < MIN_UMBRA_PIXELS:
        return None
    values = visibility[core_lit]
    median = float(np.median(values))
    if not DIMMED_LIT_LOW <= median < DIMMED_LIT_MEDIAN:
        return None
    p10 = float(np.percentile(values, 10))
    return Finding(
        "dimmed_lit",
        f"lit surfaces read a visibility of {median:.3f} (median of {n} px far from any "
        f"shadow edge; 10 % below {p10:.3f}) where 1 is right",
        {"lit_visibility_median": median, "lit_p10": p10, "lit_pixels": n},
        (
            "PCF taps self-shadowing a lit surface (too little bias)",
            "the unshadowed picture lit differently (attenuation, another light)",
        ),
        "raise the slope-scaled bias or normal offset; render both pictures with the same "
        "light and settings",
    )


def saturated_input(label: str, pixels: np.ndarray, covered: np.ndarray) -> Finding | None:
    """An 8- or 16-bit picture (``pixels`` scaled to [0, 1]) with many channels at the
    largest code: clipped."""
    if not covered.any():
        return None
    at_max = np.any(pixels[..., : min(3, pixels.shape[-1])] >= 1.0, axis=-1) & covered
    share = float(np.count_nonzero(at_max)) / float(np.count_nonzero(covered))
    if share <= SATURATED_SHARE:
        return None
    return Finding(
        "saturated_input",
        f"{label}: {100.0 * share:.1f} % of the covered pixels have a channel at the "
        "file's largest value: the picture is clipped, which pushes penumbrae towards lit",
        {"image": label, "saturated_share": share},
        (
            "a light intensity too high for the exported scene's units",
            "tone mapping or exposure before the picture was saved",
        ),
        "lower the light's intensity or the exposure until no channel clips, or save a "
        "float image (EXR)",
    )


def transfer_mismatch(given: str, agreements: dict) -> Finding | None:
    """Another transfer curve scores far better than the one used.

    ``agreements``: transfer text -> balanced agreement of the picture decoded with it
    (the mean of its agreement over the reference's lit and its shadowed pixels, so that
    a small shadow counts as much as a large lit ground).
    """
    if given not in agreements or len(agreements) < 2:
        return None
    best = max(agreements, key=agreements.get)
    gain = agreements[best] - agreements[given]
    if best == given or gain < TRANSFER_GAIN:
        return None
    return Finding(
        "transfer_mismatch",
        f"decoded as {given}, the picture agrees {agreements[given]:.3f}; decoded as "
        f"{best}, {agreements[best]:.3f}: the encoding is likely {best}",
        {
            "transfer": given,
            "best_transfer": best,
            "agreement_by_transfer": {k: float(v) for k, v in agreements.items()},
        },
        ("an sRGB (gamma) framebuffer read as linear, or the reverse",),
        f"pass --transfer {best}, or write linear float images",
    )


def coverage_unknown() -> Finding:
    """The pictures say nothing about where the surface is: the wrong-scene and
    picture-moved checks could not run."""
    return Finding(
        "coverage_unknown",
        "the pictures carry no coverage (no alpha, mask or NaN): whether they show this "
        "scene from the exported camera could not be checked",
        {},
        (),
        "save the alpha channel and pass --coverage alpha (or a mask image with --coverage)",
    )


def all_dark(visibility, reference, scored) -> Finding | None:
    """The shadowed picture is dark almost everywhere the reference is lit."""
    n = int(np.count_nonzero(scored))
    if not n:
        return None
    dark = float(np.count_nonzero(scored & (visibility < BINARISE_THRESHOLD))) / n
    lit = float(np.count_nonzero(scored & (reference == 1.0))) / n
    if dark <= ALL_DARK_SHARE or lit < ALL_DARK_LIT_SHARE:
        return None
    return Finding(
        "all_dark",
        f"{100.0 * dark:.1f} % of the scored pixels are dark where the reference lights "
        f"{100.0 * lit:.1f} %: the shadowed picture shows (almost) no light",
        {"dark_share": dark, "reference_lit_share": lit, "scored_pixels": n},
        (
            "the light off, or another light index, in the shadowed render",
            "an exposure or transfer far off",
            "the shadowed and unshadowed pictures swapped",
        ),
        "check --light and that --shadowed is the picture with this light on",
    )


def _shift_by_correlation(a: np.ndarray, b: np.ndarray) -> tuple[int, int]:
    """The integer (dx, dy) within :data:`MAX_SHIFT_PX` that best moves ``b`` onto ``a``
    (circular cross-correlation by FFT of the zero-mean images)."""
    fa = np.fft.rfft2(a - a.mean())
    fb = np.fft.rfft2(b - b.mean())
    corr = np.fft.irfft2(fa * np.conj(fb), s=a.shape)
    h, w = a.shape
    r = MAX_SHIFT_PX
    rows = np.r_[0 : r + 1, h - r : h]
    cols = np.r_[0 : r + 1, w - r : w]
    window = corr[np.ix_(rows, cols)]
    i, j = np.unravel_index(int(np.argmax(window)), window.shape)
    dy, dx = int(rows[i]), int(cols[j])
    return (dx - w if dx > w // 2 else dx), (dy - h if dy > h // 2 else dy)


def _shifted(mask: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """``mask`` moved by (dx, dy) pixels (+x right, +y down), False where it comes from
    outside."""
    out = np.zeros_like(mask)
    h, w = mask.shape
    src = mask[max(0, -dy) : h - max(0, dy), max(0, -dx) : w - max(0, dx)]
    out[max(0, dy) : max(0, dy) + src.shape[0], max(0, dx) : max(0, dx) + src.shape[1]] = src
    return out


def _edges(image: np.ndarray) -> np.ndarray:
    """Gradient magnitude of an image (NaN as 0)."""
    z = np.nan_to_num(np.asarray(image, np.float64))
    return np.hypot(ndimage.sobel(z, axis=0), ndimage.sobel(z, axis=1))


def _strong_edges(image: np.ndarray) -> np.ndarray:
    """Pixels whose gradient magnitude is at least :data:`EDGE_SHARE` of the image's
    largest."""
    e = _edges(image)
    top = float(e.max())
    return e >= EDGE_SHARE * top if top > 0 else np.zeros(e.shape, bool)


def _displacement(fixed: np.ndarray, moved: np.ndarray) -> tuple[int, int, int, int] | None:
    """How far ``moved``'s edges lie from ``fixed``'s: ``(dx, dy, mismatching edge pixels
    as given, and moved back)``, or None when no shift of at most :data:`MAX_SHIFT_PX`
    removes at least :data:`SHIFT_GAIN` of them (and :data:`MIN_SHIFT_PIXELS`)."""
    a, b = _edges(fixed), _edges(moved)
    if not (a.any() and b.any()):
        return None
    back_x, back_y = _shift_by_correlation(a, b)
    if (back_x, back_y) == (0, 0):
        return None
    strong_a, strong_b = _strong_edges(fixed), _strong_edges(moved)
    before = int(np.count_nonzero(strong_a != strong_b))
    after = int(np.count_nonzero(strong_a != _shifted(strong_b, back_x, back_y)))
    if before - after < max(MIN_SHIFT_PIXELS, SHIFT_GAIN * before):
        return None
    return -back_x, -back_y, before, after


def picture_moved(reference_outline: np.ndarray, picture: np.ndarray) -> Finding | None:
    """The picture's geometry lies displaced against the reference's: the camera or the
    viewport differs, not the shadow lookup.

    Parameters
    ----------
    reference_outline : (H, W) bool
        Where the reference sees a surface lit by the light (its hit and receiving pixels):
        its edges are the silhouettes and terminators every picture of the view shows.
    picture : (H, W) float
        The unshadowed picture (linear), or the coverage of a visibility-only input.
    """
    found = _displacement(reference_outline.astype(np.float64), picture)
    if found is None:
        return None
    dx, dy, before, after = found
    return Finding(
        "picture_moved",
        f"the whole picture is displaced by ({dx:+d}, {dy:+d}) px against the reference's "
        f"geometry (moved back, its mismatching edge pixels fall from {before} to {after}): "
        "the camera or viewport differs, not the shadow lookup",
        {"dx_px": dx, "dy_px": dy, "edge_mismatch_before": before, "edge_mismatch_after": after},
        ("a viewport offset or size", "another camera (position, field of view, sub-pixel jitter)"),
        "render with camera.json's projection and a viewport of exactly the exported size",
    )


def not_the_same_view(shadowed: np.ndarray, unshadowed: np.ndarray) -> Finding | None:
    """The shadowed and unshadowed pictures are of different views: their geometry edges
    line up far better moved."""
    found = _displacement(unshadowed, shadowed)
    if found is None:
        return None
    dx, dy, before, after = found
    return Finding(
        "not_the_same_view",
        f"the shadowed picture is displaced by ({dx:+d}, {dy:+d}) px against the "
        f"unshadowed one: their edges line up only moved ({before} -> {after} mismatching "
        "edge pixels); the ratio of two views is no visibility",
        {"dx_px": dx, "dy_px": dy, "edge_mismatch_before": before, "edge_mismatch_after": after},
        ("the two pictures rendered with different cameras, jitter or viewports",),
        "render both pictures from one camera, one frame, the same viewport",
    )


def misregistration(values: dict) -> Finding | None:
    """The shadow is displaced (the metrics' fitted offset), only with enough evidence:
    shadows of at least :data:`MIN_MISREGISTRATION_SHADOW_PIXELS` on both sides, and the
    misregistered pixels at least :data:`MIN_MISREGISTRATION_ERROR_SHARE` of the errors."""
    pixels = values.get("misregistration_pixels") or 0
    errors = values.get("error_pixels") or 0
    shadows = min(
        values.get("reference_shadow_pixels") or 0, values.get("technique_shadow_pixels") or 0
    )
    if not pixels or shadows < MIN_MISREGISTRATION_SHADOW_PIXELS:
        return None
    if pixels < MIN_MISREGISTRATION_ERROR_SHARE * errors:
        return None
    texels = values.get("shadow_offset_texels")
    in_texels = f" = {texels:.2f} texels" if texels is not None else ""
    return Finding(
        "misregistration",
        f"the shadow is displaced by ({values['shadow_offset_dx_px']:+.2f}, "
        f"{values['shadow_offset_dy_px']:+.2f}) px{in_texels}; {pixels} of the {errors} "
        "error pixels are that displacement",
        {
            "dx_px": values["shadow_offset_dx_px"],
            "dy_px": values["shadow_offset_dy_px"],
            "texels": texels,
            "misregistration_pixels": pixels,
            "error_pixels": errors,
        },
        ("a half-texel or texel-centre offset in the shadow lookup",),
        "sample the map at texel centres ((i + 0.5) / N) and check the lookup's bias matrix",
    )


def shadow_missing(values: dict, faint: bool) -> Finding | None:
    """Most of the reference's shadow is missing (and not because it is faint)."""
    recall = values.get("shadow_recall")
    if faint or recall is None or recall >= 0.5:
        return None
    return Finding(
        "shadow_missing",
        f"the picture draws {100.0 * recall:.1f} % of the reference's shadow (iou "
        f"{values.get('iou') or 0.0:.3g}, at agreement {values.get('agreement') or 0.0:.4f})",
        {
            "shadow_recall": recall,
            "iou": values.get("iou"),
            "reference_shadow_pixels": values.get("reference_shadow_pixels"),
        },
        ("shadows off for this light or these casters", "casters outside the shadow map's frustum"),
        "check that the light casts shadows and every caster is inside its shadow camera",
    )


def overshoot(label: str, count: int, scored: int, peak: float, other: str) -> Finding | None:
    """Ratio pixels above 1, when there are enough of them to mean something."""
    if count < max(MIN_OVERSHOOT_PIXELS, MIN_OVERSHOOT_SHARE * max(scored, 1)):
        return None
    return Finding(
        "ratio_above_one",
        f"{label}: {count} pixels are brighter than in {other} (ratio up to {peak:.3g}), "
        "clipped to 1",
        {"pixels": count, "peak_ratio": peak},
        (
            "ambient or another light only in the shadowed picture",
            "a transfer curve that is not the file's",
        ),
        "render both pictures with the same light and no ambient, and check --transfer",
    )


#: Fewest cut-off pixels (false light ending at a straight border, touching no contact)
#: for ``frustum_cut_off``: a few dozen pixels are a bias's stair steps.
MIN_CUT_OFF_PIXELS = 500


def frustum_cut_off(values: dict) -> Finding | None:
    """False light that ends at a straight border and touches no caster's contact (the
    metrics' ``cut_off_pixels``, at least :data:`MIN_CUT_OFF_PIXELS`): the shadow map's
    frustum cuts the shadow off, which no bias fixes."""
    pixels = values.get("cut_off_pixels") or 0
    if pixels < MIN_CUT_OFF_PIXELS:
        return None
    return Finding(
        "frustum_cut_off",
        f"{pixels} false-lit pixels end at a straight border and touch no occluder "
        "contact: a shadow cut off by the shadow map's frustum, not peter-panning",
        {
            "cut_off_pixels": pixels,
            "peter_panning_rate": values.get("peter_panning_rate"),
            "light_leak_rate": values.get("light_leak_rate"),
        },
        (
            "casters outside the light's shadow camera (its bounds, near or far plane)",
            "a cascade or fitted frustum that ends before the shadow does",
        ),
        "widen the light's shadow camera to every caster (camera.json's shadow_bounds); "
        "lowering the bias will not help",
    )


#: A projection-fault region: a connected false-shadow (acne) region of at least
#: :data:`PROJECTION_MIN_PIXELS` and :data:`PROJECTION_MIN_SHARE` of the scored pixels,
#: solid (at least :data:`PROJECTION_MIN_THICKNESS_PX` from its border somewhere, and
#: :data:`PROJECTION_MIN_SOLIDITY` of its convex hull), straight-edged (its outline
#: simplifies, at :data:`PROJECTION_OUTLINE_TOLERANCE_PX`, to at most
#: :data:`PROJECTION_MAX_CORNERS` corners), mostly more than :data:`PROJECTION_FAR_PX` from
#: the reference's shadow (:data:`PROJECTION_FAR_SHARE` of its pixels), and alone: a bias's
#: acne is stripes, so at most :data:`PROJECTION_MAX_RING_ACNE` of the scored pixels within
#: :data:`PROJECTION_RING_THICKNESSES` times its thickness (and at least
#: :data:`PROJECTION_RING_PX`) around it are acne too.
PROJECTION_MIN_PIXELS = 200
PROJECTION_MIN_SHARE = 2e-3
PROJECTION_MIN_THICKNESS_PX = 4.0
PROJECTION_MIN_SOLIDITY = 0.75
PROJECTION_OUTLINE_TOLERANCE_PX = 1.5
PROJECTION_MAX_CORNERS = 8
PROJECTION_FAR_PX = 4.0
PROJECTION_FAR_SHARE = 0.5
PROJECTION_RING_PX = 6
PROJECTION_RING_THICKNESSES = 2.5
PROJECTION_MAX_RING_ACNE = 0.1


def _corners(region: np.ndarray) -> int:
    """Corners of ``region``'s outer outline simplified within
    :data:`PROJECTION_OUTLINE_TOLERANCE_PX` (Douglas-Peucker)."""
    from skimage import measure

    contours = measure.find_contours(np.pad(region, 1).astype(np.float64), 0.5)
    outline = max(contours, key=len)
    return len(measure.approximate_polygon(outline, PROJECTION_OUTLINE_TOLERANCE_PX)) - 1


def _projection_region(region, window_acne, window_scored, far) -> dict | None:
    """The figures of one acne component if it has a projection fault's shape, else None."""
    from skimage import measure

    thickness = float(ndimage.distance_transform_edt(np.pad(region, 1)).max())
    if thickness < PROJECTION_MIN_THICKNESS_PX:
        return None
    if float(np.mean(far[region])) < PROJECTION_FAR_SHARE:
        return None
    reach = max(PROJECTION_RING_PX, int(math.ceil(PROJECTION_RING_THICKNESSES * thickness)))
    ring = ndimage.binary_dilation(region, iterations=reach) & ~region
    ring &= window_scored
    if ring.any() and float(np.mean(window_acne[ring])) > PROJECTION_MAX_RING_ACNE:
        return None
    solidity = float(measure.regionprops(region.astype(np.uint8))[0].solidity)
    corners = _corners(region)
    if solidity < PROJECTION_MIN_SOLIDITY or corners > PROJECTION_MAX_CORNERS:
        return None
    return {
        "pixels": int(np.count_nonzero(region)),
        "corners": corners,
        "thickness_px": thickness,
        "solidity": solidity,
    }


def projection_fault(classes, reference, scored) -> Finding | None:
    """A large false-shadow region with straight borders, away from every shadow of the
    reference: the map was drawn with another projection than it is read with (the
    window's aspect, a stale matrix, the light placed elsewhere), not a bias's acne.

    Parameters
    ----------
    classes : (H, W) uint8
        The error classes (:class:`harness.scoring.error_classes.ErrorClass`).
    reference : (H, W) float
        The reference's visibility.
    scored : (H, W) bool
        The scored pixels.
    """
    from shadowproof.harness.scoring.error_classes import ErrorClass

    acne = classes == ErrorClass.ACNE
    floor = max(PROJECTION_MIN_PIXELS, PROJECTION_MIN_SHARE * np.count_nonzero(scored))
    if np.count_nonzero(acne) < floor:
        return None
    shadow = scored & (np.nan_to_num(reference) < BINARISE_THRESHOLD)
    far = (
        ndimage.distance_transform_edt(~shadow) > PROJECTION_FAR_PX
        if shadow.any()
        else np.ones(acne.shape, bool)
    )
    labels, _ = ndimage.label(acne, structure=np.ones((3, 3), bool))
    regions = []
    for index, window in enumerate(ndimage.find_objects(labels), start=1):
        if window is None or np.count_nonzero(labels[window] == index) < floor:
            continue
        pad = max(PROJECTION_RING_PX, max(s.stop - s.start for s in window)) + 1
        rows, cols = (slice(max(0, s.start - pad), s.stop + pad) for s in window)
        found = _projection_region(
            labels[rows, cols] == index, acne[rows, cols], scored[rows, cols], far[rows, cols]
        )
        if found is not None:
            regions.append(found)
    if not regions:
        return None
    regions.sort(key=lambda r: -r["pixels"])
    pixels = sum(r["pixels"] for r in regions)
    share = pixels / max(int(np.count_nonzero(acne)), 1)
    return Finding(
        "projection_fault",
        f"{len(regions)} solid false-shadow region(s) with straight borders ({pixels} px, "
        f"{100.0 * share:.0f} % of the acne pixels; the largest {regions[0]['pixels']} px "
        f"with {regions[0]['corners']} corners) lie away from every shadow of the "
        "reference: the map is read with another projection than it was drawn with, "
        "not acne (a bias will not remove it)",
        {"regions": len(regions), "pixels": pixels, "acne_share": share, "largest": regions[0]},
        (
            "the shadow camera built with the window's aspect ratio instead of the map's",
            "a lookup matrix that is not the one the map was drawn with (stale, or another "
            "light's)",
            "the light placed elsewhere when the map is drawn",
        ),
        "draw and look up the map with one light view-projection matrix (aspect 1 for a "
        "square map), updated in the same frame",
    )


#: Findings that explain others: when the first is found, the ones it explains are not
#: reported (a moved picture's errors are no displaced shadow; a wrong transfer curve
#: makes a shadow look faint or missing; a dark picture is no dimmed or faint one; acne and
#: peter-panning, which blame the bias, are not reported when the picture itself is wrong
#: or the shadow is faint or missing).
EXPLAINS = {
    "projection_fault": {
        "misregistration",
        "shadow_missing",
        "frustum_cut_off",
        "acne",
        "peter_panning",
    },
    "all_dark": {
        "projection_fault",
        "dimmed_lit",
        "faint_shadow",
        "shadow_missing",
        "misregistration",
        "frustum_cut_off",
        "acne",
        "peter_panning",
    },
    "transfer_mismatch": {
        "faint_shadow",
        "shadow_missing",
        "dimmed_lit",
        "acne",
        "peter_panning",
    },
    "faint_shadow": {"frustum_cut_off", "peter_panning"},
    "frustum_cut_off": {"shadow_missing"},
    "picture_moved": {
        "projection_fault",
        "misregistration",
        "shadow_missing",
        "frustum_cut_off",
        "acne",
        "peter_panning",
    },
    "not_the_same_view": {
        "projection_fault",
        "misregistration",
        "faint_shadow",
        "dimmed_lit",
        "shadow_missing",
        "acne",
        "peter_panning",
    },
    "shadow_missing": {"peter_panning"},
}


def explained(found: list) -> list:
    """``found`` (Findings and Nones) without the Nones and without the findings another
    one of them explains (:data:`EXPLAINS`)."""
    present = [f for f in found if f is not None]
    hidden = set().union(*(EXPLAINS.get(f.code, set()) for f in present))
    return [f for f in present if f.code not in hidden]
