"""``bias --verify``: the real ``shadow_map`` swept over the predicted values, and the rates
the hard-shadow scorer measures on each render.

A sweep renders one light many times with nothing changed but one bias, so everything the
scorer derives from the reference, the camera pass and the map's projection is the same
for every render of it: the scored pixels and their reference classes, each pixel's
distance to the other class, the map's texel coordinates on screen and their Jacobian.
:class:`SweepScorer` computes those once and, per render, only what the curves read:
the acne, peter-panning and light-leak rates, by the scorer's own rules and functions
(:func:`~shadowproof.harness.scoring.metrics.score_hard_shadows`; misregistration
included), so they are the numbers ``score_hard`` gives, bit for bit
(``tests/test_bias.py``). A render whose errors all lie within the edge tolerance has
none of those errors, and needs no registration.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from shadowproof.harness.scoring import light_texels as light_texels_module
from shadowproof.harness.scoring import masks as scoring_masks
from shadowproof.harness.scoring import registration, scorers, texels
from shadowproof.harness.scoring.metrics import rate

#: ``shadow_map`` parameters a verification sweep of each kind sets (the others are 0).
SWEEP_ZEROES = {"depth_bias": 0.0, "slope_bias": 0.0, "normal_offset": 0.0}

#: The rates a sweep measures, as ``score_hard`` names them.
MEASURED_RATES = ("acne_rate", "peter_panning_rate", "light_leak_rate")


def verify(ctx, gpu_scene, frame, light_index: int, params: dict, record: dict, progress=None):
    """Run the real ``shadow_map`` at each predicted value and add the measured rates.

    ``progress(text)``, when given, hears of each value (``depth_bias 3/16``). Renders are
    untimed: a measured rate never depends on a timer reading. Values whose parameters
    are the same (every kind's 0) are rendered and scored once. Each kind's record gains
    ``measured`` (the rates at each value) and ``check``: where the measured acne rate
    first falls to ``max_rate`` and where the measured lost shadow rate last stays at
    it, against the predicted window, in sweep steps.
    """
    from shadowproof.raster import registry

    cls = registry.get("shadow_map")
    technique = cls()
    scorer = SweepScorer(gpu_scene.scene, frame, light_index)
    measured_at = {}
    for kind, entry in record["kinds"].items():
        measured = {name: [] for name in (*MEASURED_RATES, "lost_shadow_rate")}
        for i, value in enumerate(entry["values"]):
            if progress is not None:
                progress(f"{kind} {i + 1}/{len(entry['values'])}")
            resolved = cls.resolve_params({**params, **SWEEP_ZEROES, "pcf": 1, kind: value})
            key = repr(sorted(resolved.items()))
            if key not in measured_at:
                result = technique.render(ctx, gpu_scene, light_index, resolved, 0)
                measured_at[key] = scorer.rates(result)
            acne, pp, leak = (r or 0.0 for r in measured_at[key])
            measured["acne_rate"].append(acne)
            measured["peter_panning_rate"].append(pp)
            measured["light_leak_rate"].append(leak)
            measured["lost_shadow_rate"].append(pp + leak)
        entry["measured"] = measured
        entry["check"] = _check(entry, record["max_rate"])


@dataclass(eq=False)
class _TexelField:
    """The map's texel Jacobian on screen and its inverse filled from the nearest known
    pixel, as :func:`registration._shadow_offset` derives them from the texel coordinates
    and the scored pixels (``_texel_jacobian``, ``_known_texels``, ``_nearest_indices``,
    ``_filled_pixels_per_texel``), every pixel's computed once."""

    jacobian: np.ndarray
    known: np.ndarray
    _every_pixel: np.ndarray | None = None

    @classmethod
    def of(cls, coordinates: np.ndarray, scored: np.ndarray) -> _TexelField:
        jacobian = texels._texel_jacobian(coordinates)
        return cls(jacobian, texels._known_texels(jacobian, scored))

    def pixels_per_texel(self) -> np.ndarray:
        """(H * W, 2, 2): ``_filled_pixels_per_texel`` at every pixel, row-major. Each
        matrix is inverted on its own (LAPACK), so any subset of it is the same bits as
        ``_filled_pixels_per_texel`` at that subset."""
        if self._every_pixel is None:
            nearest = scoring_masks._nearest_indices(self.known)
            rows, cols = np.indices(self.known.shape).reshape(2, -1)
            self._every_pixel = texels._filled_pixels_per_texel(self.jacobian, nearest, rows, cols)
        return self._every_pixel

    def at(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """(N, 2, 2) at the pixels ``(rows, cols)`` (a fresh, contiguous array)."""
        return self.pixels_per_texel()[rows * self.known.shape[1] + cols]


@dataclass(eq=False)
class _Geometry:
    """What every render's counts share while the camera pass sees the same primitives
    (one ``scored`` set, rule 2 applied): the reference's classes, ``d_edge``, the
    reference's shadow boundary and the masks' per-case fields."""

    scored: np.ndarray
    lit_pixels: int
    shadow_pixels: int
    edge_distance: np.ndarray
    reference_boundary: np.ndarray
    nearest_scored: tuple
    shadow_field: np.ndarray
    texel_field: _TexelField | None = None
    boundary_pixels_per_texel: np.ndarray | None = None
    _smoothed: dict = dataclasses.field(default_factory=dict)

    def smoothed_reference(self, sigma: float):
        """The reference's shadow field smoothed on the whole image and its gradient
        (:func:`registration.smoothed_reference`), once per smoothing for every render."""
        if sigma not in self._smoothed:
            self._smoothed[sigma] = registration.smoothed_reference(self.shadow_field, sigma)
        return self._smoothed[sigma]

    @classmethod
    def of(cls, masks) -> _Geometry:
        lit, shadowed = masks.reference_lit, masks.reference_shadowed
        return cls(
            scored=masks.scored,
            lit_pixels=int(np.count_nonzero(lit)),
            shadow_pixels=int(np.count_nonzero(shadowed)),
            edge_distance=_edge_distance(lit, shadowed),
            reference_boundary=scoring_masks._region_boundary(shadowed, masks.scored),
            nearest_scored=masks.nearest_scored,
            shadow_field=masks.shadow_field,
        )


def _masks_key(masks, projection: dict) -> bytes:
    """A digest of everything :meth:`SweepScorer.rates` reads of one render."""
    digest = hashlib.blake2b(repr(projection).encode(), digest_size=32)
    for mask in (masks.scored, masks.technique_lit):
        digest.update(np.packbits(mask).tobytes())
    digest.update(np.ascontiguousarray(masks.edge_tolerance).tobytes())
    return digest.digest()


def _edge_distance(lit: np.ndarray, shadowed: np.ndarray) -> np.ndarray:
    """``d_edge`` of every ``L`` and ``D`` pixel (``inf`` where the other class is empty):
    the distances ``metrics._edge_distance`` measures at error pixels, from one distance
    transform a class (the same square roots of integer squared offsets)."""
    out = np.full(lit.shape, np.inf)
    for own, other in ((lit, shadowed), (shadowed, lit)):
        if other.any() and own.any():
            out[own] = ndimage.distance_transform_edt(~other)[own]
    return out


class SweepScorer:
    """``score_hard``'s acne, peter-panning and light-leak rates of renders of one light.

    Parameters
    ----------
    scene, frame, light_index
        As :func:`~shadowproof.harness.scoring.scorers.score_hard` takes them.
    """

    def __init__(self, scene, frame, light_index: int):
        self.scene, self.frame, self.light_index = scene, frame, light_index
        lv = frame.lights[light_index]
        self.light = lv
        occluder = np.asarray(lv.occluder_distance, dtype=np.float64)
        # NaN/inf t_occ (no occluder recorded) is not a contact: such a pixel is a leak.
        self.contact = np.isfinite(occluder) & (occluder <= scene.contact_distance)
        self._projection, self._coordinates = None, None
        self._geometry: _Geometry | None = None
        self._rates_of: dict[bytes, tuple] = {}

    def rates(self, result) -> tuple:
        """``(acne_rate, peter_panning_rate, light_leak_rate)`` of a technique's result,
        each None on an empty denominator, as ``score_hard`` gives them.

        They are a function of the masks (scored pixels, binarised visibility, edge
        tolerance) and the map's projection: a render whose masks are another's (two
        kinds of bias that both keep every pixel right, a constant bias and the slope bias
        that equals it on flat receivers) gets that render's rates.
        """
        masks = self._masks(result)
        key = _masks_key(masks, self._projection)
        if key not in self._rates_of:
            self._rates_of[key] = self._counted(masks)
        return self._rates_of[key]

    def _counted(self, masks) -> tuple:
        g = self._geometry_of(masks)
        false_shadow = masks.reference_lit & masks.technique_shadowed
        false_lit = masks.reference_shadowed & masks.technique_lit
        error = false_shadow | false_lit
        # Errors beyond the edge tolerance, less those a displacement explains.
        beyond = error & ~(g.edge_distance <= masks.edge_tolerance)
        if beyond.any():
            offset, shift = self._offset(g, masks)
            beyond &= ~registration._misregistered(masks, error, offset, shift)
        lost = false_lit & beyond
        return (
            rate(int(np.count_nonzero(false_shadow & beyond)), g.lit_pixels),
            rate(int(np.count_nonzero(lost & self.contact)), g.shadow_pixels),
            rate(int(np.count_nonzero(lost & ~self.contact)), g.shadow_pixels),
        )

    def _masks(self, result):
        """The scorer's masks of ``result``, built from the inputs ``score_hard`` builds."""
        lv, frame = self.light, self.frame
        return scoring_masks._validated_masks(
            scoring_masks.HardShadowInputs(
                reference_visibility=lv.visibility,
                technique_visibility=result.visibility,
                scored=frame.hit & lv.receives,
                geometry_match=result.primitive_id == frame.primitive_id,
                occluder_distance=lv.occluder_distance,
                edge_tolerance_px=scorers.edge_tolerance(self.scene, result, lv.visibility.shape),
                contact_distance=self.scene.contact_distance,
                light_texel_coordinates=self._texel_coordinates(result),
                texel_footprint_px=result.texel_footprint_px,
            )
        )

    def _texel_coordinates(self, result) -> np.ndarray:
        """The map's texel coordinates of every pixel (score_hard's from the result's
        ``light_projection``), computed again only for another projection."""
        record = result.diagnostics["light_projection"]
        if record != self._projection:
            self._projection = record
            self._coordinates = light_texels_module.light_texel_coordinates(
                self.scene, self.frame, self.light_index, record
            )
            self._geometry = None  # its texel field is the old map's
        return self._coordinates

    def _geometry_of(self, masks) -> _Geometry:
        g = self._geometry
        if g is None or not np.array_equal(g.scored, masks.scored):
            g = self._geometry = _Geometry.of(masks)
        else:
            # The masks' per-case fields (functools.cached_property keeps them in the
            # instance's __dict__) depend on `scored` alone: the geometry's.
            masks.__dict__.update(nearest_scored=g.nearest_scored, shadow_field=g.shadow_field)
        return g

    def _offset(self, g: _Geometry, masks):
        """:func:`registration._shadow_offset` with texel coordinates (where the
        footprint is not read), the texel field and the reference boundary's pixels per
        texel taken from ``g``."""
        settings = registration.REGISTRATION
        technique_boundary = scoring_masks._region_boundary(masks.technique_shadowed, g.scored)
        if (
            min(np.count_nonzero(g.reference_boundary), np.count_nonzero(technique_boundary))
            < settings.min_boundary_pixels
        ):
            return None, None
        if g.texel_field is None:
            g.texel_field = _TexelField.of(self._coordinates, g.scored)
        tf = g.texel_field
        if np.count_nonzero(tf.known & g.reference_boundary) < settings.min_boundary_pixels:
            return None, None
        shape = g.scored.shape
        boundaries = g.reference_boundary | technique_boundary
        near = scoring_masks._bounding_window(boundaries, int(math.floor(settings.search_px)))
        band = np.zeros(shape, bool)
        band[near] = g.scored[near] & (
            scoring_masks._distance_to_within(boundaries, near) <= settings.search_px
        )
        rows, cols = np.nonzero(band)
        k = tf.at(rows, cols)
        offset = _register(masks, rows, cols, k, band, shape, g.smoothed_reference)
        if g.boundary_pixels_per_texel is None:
            g.boundary_pixels_per_texel = tf.at(*np.nonzero(g.reference_boundary))
        du, dv = float(offset[0]), float(offset[1])
        moved = np.einsum("hwij,j->hwi", g.boundary_pixels_per_texel[None], offset)[0]
        dx, dy = (float(v) for v in np.median(moved, axis=0))

        def shift() -> np.ndarray:
            every = tf.pixels_per_texel().reshape(*shape, 2, 2)
            return np.einsum("hwij,j->hwi", every, offset)

        pairs = int(np.count_nonzero(band))
        return registration.ShadowOffset(dx, dy, du, dv, math.hypot(du, dv), pairs), shift


def _register(masks, rows, cols, k, band, shape, smoothed_reference) -> np.ndarray:
    """The whole image's registration (what :func:`registration._shadow_offset` finds on
    the band's window, or on the whole image where the offset leaves it), with the
    reference smoothed once for every render (``smoothed_reference(sigma)``) and the
    technique on the band's window: no render registers twice."""
    window = scoring_masks._bounding_window(band, registration.REGISTRATION_WINDOW_MARGIN_PX)
    technique = registration._technique_field(masks, window)
    offset = registration._register(
        None, technique, rows, cols, k, window, shape, smoothed_reference
    )
    if offset is None:  # the band outside the window's exact part: never, by its margin
        whole = (slice(0, shape[0]), slice(0, shape[1]))
        fields = registration._shadow_fields(masks, whole)
        offset = registration._register(*fields, rows, cols, k, whole, shape)
    return offset


def _check(entry: dict, max_rate: float) -> dict:
    """The sweep's own window edges against the predicted ones, in steps of the sweep."""
    values = np.asarray(entry["values"])
    step = float(values[1] - values[0]) if len(values) > 1 else 0.0
    m = entry["measured"]
    ok_acne = [v for v, r in zip(values, m["acne_rate"]) if r <= max_rate]
    window = entry["window"]
    out = {
        "step": step,
        "measured_acne_low": float(min(ok_acne)) if ok_acne else None,
        "measured_lost_high": None,
    }
    # The largest value of the first run of values that keep the shadow.
    for v, r in zip(values, m["lost_shadow_rate"]):
        if r > max_rate:
            break
        out["measured_lost_high"] = float(v)
    if window is not None:
        low, high = window
        out["acne_within_one_step"] = (
            out["measured_acne_low"] is not None
            and abs(out["measured_acne_low"] - low) <= step + 1e-12
        )
        if high is not None and high <= values[-1]:
            out["lost_within_one_step"] = (
                out["measured_lost_high"] is not None
                and abs(out["measured_lost_high"] - high) <= step + 1e-12
            )
    else:
        both = [
            v
            for v, a, lo in zip(values, m["acne_rate"], m["lost_shadow_rate"])
            if a <= max_rate and lo <= max_rate
        ]
        out["measured_window_empty"] = not both
    return out
