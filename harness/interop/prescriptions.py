"""Acne and peter-panning in an outside render, and the bias that would remove them.

When an outside render's errors away from shadow edges are mostly acne (lit surfaces
that shadow themselves) or peter-panning (a shadow come loose from its caster's contact),
``score`` says so as a finding (:class:`harness.interop.findings.Finding`). Without
knowing the renderer's map, the knob is the direction to turn the bias. With it
(``score --shadow-map resolution=N,fit=scene``), the finding carries a prescription from
the bias machinery (:mod:`harness.analysis.prescription`, the ``bias`` verb's): the
constant and the slope-scaled bias windows that keep acne and lost shadow at or under
the verb's ``max_rate`` for that map, and the bias that the picture's rate is what it
gives (the predicted rate curve inverted), so the user sees how far the renderer is from
the window.

The analysis side is handed over, never imported (the harness's sub-packages stay
apart): ``score`` builds one :class:`harness.analysis.prescription.MapBias` per light and
puts it in ``Footprint.bias``. CPU only.
"""

from __future__ import annotations

import math
from typing import Protocol

from shadowproof.harness.interop.findings import Finding

# --------------------------------------------------------------------------- thresholds

#: A class is reported when its rate (metrics.md: acne over ``|L|``, peter-panning over
#: ``|D|``) is at least this: five times the ``bias`` verb's default largest acceptable
#: rate (0.1 %), far outside any window.
MIN_BIAS_CLASS_RATE = 0.005
#: ... with at least this many pixels: fewer are a few stray texels, not a pattern.
MIN_BIAS_CLASS_PIXELS = 50
#: ... making up at least this share of the errors away from shadow edges (acne,
#: peter-panning, light leaks, misregistration). Aliasing is left out: it lies at the
#: edges at any bias, and the bias machinery leaves it out likewise.
MIN_BIAS_CLASS_SHARE = 0.5

#: The bias kinds of a prescription, as the finding's evidence names them.
KIND_NAMES = {"depth_bias": "constant_bias", "slope_bias": "slope_bias"}
#: How each kind reads in a sentence, with its unit (docs/bias.md).
KIND_WORDS = {
    "depth_bias": ("constant bias", "scene units of light-space depth"),
    "slope_bias": ("slope-scaled bias", "texel slopes"),
}


class MapBias(Protocol):
    """What a prescription needs of one light's map
    (:class:`harness.analysis.prescription.MapBias` has it)."""

    resolution: int
    cull: str
    max_rate: float
    depth_range: float | None

    def window(self, kind: str): ...  # .low, .high (None: empty), .unsatisfiable, .best

    def predicted_rate(self, kind: str, error_class: str, value: float) -> float: ...

    def equivalent(self, kind: str, error_class: str, rate: float) -> float | None: ...


def bias_findings(values: dict, map_bias: MapBias | None = None) -> list:
    """The ``acne`` and ``peter_panning`` findings the metrics support.

    Parameters
    ----------
    values : dict
        The case's hard-shadow metrics (:func:`harness.scoring.scorers.score_hard`).
    map_bias : MapBias or None
        The renderer's map, when known: the finding then prescribes the window.
    """
    found = []
    for error_class in ("acne", "peter_panning"):
        measured = _measured(values, error_class)
        if measured is not None:
            found.append(_finding(error_class, *measured, map_bias))
    return found


def _measured(values: dict, error_class: str) -> tuple[int, float, float] | None:
    """``(pixels, rate, share of the errors away from edges)`` of ``error_class`` when
    they pass the thresholds, else None. Peter-panning pixels of a shadow cut off at a
    straight border (``cut_off_pixels``, the frustum's doing) do not count towards them."""
    pixels = int(values.get(f"{error_class}_pixels") or 0)
    rate = float(values.get(f"{error_class}_rate") or 0.0)
    counted = pixels
    if error_class == "peter_panning":
        counted -= int(values.get("cut_off_pixels") or 0)
    away = int(values.get("error_pixels") or 0) - int(values.get("aliasing_pixels") or 0)
    if counted < MIN_BIAS_CLASS_PIXELS or rate < MIN_BIAS_CLASS_RATE:
        return None
    if counted < MIN_BIAS_CLASS_SHARE * away:
        return None
    return pixels, rate, pixels / max(away, 1)


def _finding(error_class: str, pixels: int, rate: float, share: float, map_bias) -> Finding:
    acne = error_class == "acne"
    evidence = {f"{error_class}_pixels": pixels, f"{error_class}_rate": rate, "error_share": share}
    if acne:
        summary = (
            f"{pixels} lit pixels ({100.0 * rate:.2f} % of the reference's lit pixels, "
            f"{100.0 * share:.0f} % of the errors away from shadow edges) are shadowed in "
            "the picture: lit surfaces shadow themselves"
        )
        causes = (
            "too little constant or slope-scaled depth bias for the map's texel size",
            "a surface the light grazes, which needs slope-scaled bias",
            "both faces of a surface drawn into the map (a double-sided material)",
        )
        direction = "raise the slope-scaled bias (or the constant bias, or the normal offset)"
    else:
        summary = (
            f"{pixels} shadowed pixels near their caster's contact ({100.0 * rate:.2f} % of "
            f"the reference's shadow, {100.0 * share:.0f} % of the errors away from shadow "
            "edges) are lit in the picture: the shadow has come loose from its caster"
        )
        causes = (
            "too much constant or slope-scaled depth bias",
            "too large a normal offset",
            "a bias tuned for a coarser map (a finer map needs less)",
        )
        direction = "lower the constant and slope-scaled bias (or the normal offset)"
    if map_bias is None:
        knob = (
            f"{direction}; pass --shadow-map resolution=N,fit=scene (the renderer's map) "
            "for the bias window that removes it"
        )
        return Finding(error_class, summary, evidence, causes, knob)
    evidence.update(_prescription_evidence(error_class, rate, map_bias))
    summary += "; " + _behaves_like(error_class, evidence, map_bias)
    return Finding(error_class, summary, evidence, causes, _prescription_knob(map_bias))


def _prescription_evidence(error_class: str, rate: float, map_bias) -> dict:
    """The map, both windows and the bias of each kind alone that gives ``rate``."""
    out = {
        "shadow_map_resolution": map_bias.resolution,
        "cull": map_bias.cull,
        "max_rate": map_bias.max_rate,
        "depth_range": map_bias.depth_range,
    }
    for kind, name in KIND_NAMES.items():
        w = map_bias.window(kind)
        out[f"{name}_window_low"] = w.low
        out[f"{name}_window_high"] = None if w.high is None or math.isinf(w.high) else w.high
        out[f"{name}_window_empty"] = w.low is None
        out[f"estimated_{name}"] = map_bias.equivalent(kind, error_class, rate)
    return out


def _behaves_like(error_class: str, evidence: dict, map_bias) -> str:
    """How far the renderer is from the window: the bias of each kind alone whose
    predicted rate is the picture's, against the constant window's edge."""
    constant, slope = evidence["estimated_constant_bias"], evidence["estimated_slope_bias"]
    on_map = f"a {map_bias.resolution} map fitted to the scene"
    if constant is None:
        if error_class == "acne":
            at_zero = map_bias.predicted_rate("depth_bias", "acne", 0.0)
            return (
                f"that is more than no bias at all gives on {on_map} "
                f"({100.0 * at_zero:.2f} %): the renderer's map is coarser or fitted "
                "otherwise, or draws faces it should not"
            )
        return (
            f"no bias gives that on {on_map}: the shadow is lost another way (a faint "
            "umbra, casters missing from the map)"
        )
    text = f"on {on_map} a constant bias of about {constant:.3g} gives as much"
    if slope is not None:
        text += f" (a slope-scaled bias of about {slope:.3g} alone)"
    w = map_bias.window("depth_bias")
    if w.low is None:
        return text + "; no constant bias alone clears both acne and lost shadow there"
    if error_class == "acne":
        return text + f"; the constant window starts at {w.low:.3g}"
    if w.high is None or math.isinf(w.high):
        return text
    return text + f"; the constant window ends at {w.high:.3g}"


def _window_text(kind: str, w, depth_range: float | None) -> str:
    """One kind's window in words, with its unit."""
    name, unit = KIND_WORDS[kind]
    if w.low is None:
        return f"no {name} alone (at best {w.unsatisfiable} pixels stay wrong, at {w.best:.3g})"
    unbounded = w.high is None or math.isinf(w.high)
    high = "unbounded" if unbounded else f"{w.high:.3g}"
    text = f"{name} in [{w.low:.3g}, {high}] {unit}"
    if kind == "depth_bias" and depth_range:
        high_units = "unbounded" if unbounded else f"{w.high / depth_range:.3g}"
        text += f" ([{w.low / depth_range:.3g}, {high_units}] in [0, 1] depth units)"
    return text


def _prescription_knob(map_bias) -> str:
    """The windows as the knob: what removes acne and peter-panning on this map."""
    windows = " or ".join(
        _window_text(kind, map_bias.window(kind), map_bias.depth_range) for kind in KIND_NAMES
    )
    faces = "every face drawn" if map_bias.cull == "none" else f"{map_bias.cull} faces culled"
    return (
        f"{windows} keeps acne and lost shadow at or under {100.0 * map_bias.max_rate:g} % "
        f"for a {map_bias.resolution} map fitted to the scene ({faces})"
    )
