"""The bias window of the shadow map an outside renderer used, and the bias its picture
behaves like.

``shadowproof score --shadow-map resolution=N,fit=scene`` says which map the renderer
drew: the one the built-in ``shadow_map`` fits. For that map, :mod:`.bias` gives every
scored pixel's threshold (the bias at which it turns from acne to lit, or from shadow to
lost), so the predicted acne and peter-panning rates are exact, monotone functions of the
constant and of the slope-scaled bias. :class:`MapBias` holds them for one light: the
windows the ``bias`` verb prints (same thresholds, same ``max_rate``) and the inverse of
each curve, which turns a picture's measured rate into the bias that gives it
(:meth:`MapBias.equivalent`). The gaps are traced once per light (one texel ray a
pixel); every query after that is a sort or a count.

The scoring side (:mod:`harness.interop.prescriptions`) never imports this module: the
``score`` command builds a :class:`MapBias` per light and hands it over.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from shadowproof.harness.analysis import bias

#: The bias kinds a prescription names: exact for every value (the normal offset moves
#: the lookup across the map and needs a trace per value, :func:`bias.analyse`).
PRESCRIBED_KINDS = ("depth_bias", "slope_bias")

#: The error classes whose rate curves are inverted: acne over ``|L|``, peter-panning
#: over ``|D|`` (metrics.md).
ERROR_CLASSES = ("acne", "peter_panning")

#: A fitted projection equals the renderer's named one when its matrices agree to this
#: relative tolerance (both come from ``light_space.fit``; float64 round trips only).
PROJECTION_RTOL = 1e-9

#: The face cull the prescription assumes: ``shadow_map``'s default, every face drawn.
DEFAULT_CULL = "none"


@dataclass(eq=False)
class MapBias:
    """The bias windows and rate curves of one light's shadow map.

    Attributes
    ----------
    light : int
    resolution : int
        Texels per map side.
    cull : str
        Faces culled when the map is drawn (``none``, ``front``, ``back``).
    max_rate : float
        The largest acceptable acne and lost-shadow rate the windows keep to.
    depth_range : float or None
        ``far - near`` of an orthographic map, scene units (a constant bias divided by it
        is in [0, 1] depth-buffer units); None for a perspective map.
    texel_world : float
        Map texel size (orthographic) or at unit depth (perspective), scene units.
    windows : dict
        Kind (:data:`PRESCRIBED_KINDS`) -> :class:`bias.Window`.
    gaps : bias.Gaps
    """

    light: int
    resolution: int
    cull: str
    max_rate: float
    depth_range: float | None
    texel_world: float
    windows: dict
    gaps: bias.Gaps

    def window(self, kind: str) -> bias.Window:
        """The window of ``kind`` alone (the other kinds at 0), as the ``bias`` verb has it."""
        return self.windows[kind]

    def predicted_rate(self, kind: str, error_class: str, value: float) -> float:
        """The rate of ``error_class`` (``acne``, ``peter_panning``) at ``kind = value``."""
        return bias.rates(self.gaps, kind, [value])[f"{error_class}_rate"][0]

    def equivalent(self, kind: str, error_class: str, rate: float) -> float | None:
        """The value of ``kind`` alone whose predicted ``error_class`` rate is ``rate``.

        The curves are step functions of the bias (one step a pixel); the value returned
        interpolates between the thresholds of the pixels around the rate's rank. None
        when no value of at least 0 gives that rate: more acne than no bias gives, or
        for peter-panning, no more of it than no bias loses or more than any bias loses.

        Parameters
        ----------
        rate : float
            A measured rate, as metrics.md defines it (acne over ``|L|``, peter-panning
            over ``|D|``).
        """
        t = self.gaps.thresholds(kind)
        if error_class == "acne":
            return _acne_equivalent(t[self.gaps.lit], rate * self.gaps.lit_total)
        if error_class == "peter_panning":
            contact_shadow = ~self.gaps.lit & self.gaps.contact
            return _lost_equivalent(t[contact_shadow], rate * self.gaps.shadow_total)
        raise ValueError(f"error_class: {error_class!r}: expected one of {ERROR_CLASSES}")


def _acne_equivalent(lit_thresholds: np.ndarray, count: float) -> float | None:
    """The bias ``b >= 0`` with ``count`` lit thresholds above it (acne pixels at ``b``)."""
    finite = np.sort(lit_thresholds[np.isfinite(lit_thresholds)])[::-1]  # descending
    at_zero = int(np.count_nonzero(finite > 0.0))
    if count > at_zero or not len(finite):
        return None  # more acne than no bias at all gives on this map
    # ``count`` pixels lie above ``finite[count]``: the step of the curve at that rank.
    value = float(np.interp(count, np.arange(len(finite)), finite))
    return max(value, 0.0)


def _lost_equivalent(shadow_thresholds: np.ndarray, count: float) -> float | None:
    """The bias ``b >= 0`` with ``count`` shadow thresholds at or below it (lost pixels)."""
    always = int(np.count_nonzero(np.isneginf(shadow_thresholds)))  # nothing drawn there
    finite = np.sort(shadow_thresholds[np.isfinite(shadow_thresholds)])
    at_zero = always + int(np.count_nonzero(finite <= 0.0))
    if count <= at_zero or count > always + len(finite):
        return None  # no more than no bias loses, or more than any bias loses
    # ``always + j + 1`` pixels are lost from ``finite[j]`` on.
    ranks = always + np.arange(1, len(finite) + 1)
    return float(np.interp(count, ranks, finite))


def map_bias(
    scene,
    frame,
    light_index: int,
    projection: dict,
    *,
    cull: str = DEFAULT_CULL,
    max_rate: float = bias.DEFAULT_MAX_RATE,
    edge_tolerance_px: float | None = None,
) -> MapBias | None:
    """The :class:`MapBias` of the map ``projection`` describes, or None when it is not
    the map ``shadow_map`` would fit (the thresholds are for that projection only) or the
    light is no hard light.

    Parameters
    ----------
    frame : ReferenceFrame
        The scene's reference.
    projection : dict
        The renderer's map (:func:`harness.scoring.light_texels.projection_record`, as
        ``score --shadow-map`` fits it).
    edge_tolerance_px : float, optional
        ``score --edge-tolerance-px``: the scene's tolerance replaced, as the scorer does,
        so that the same pixels are left out as aliasing.
    """
    if edge_tolerance_px is not None:
        scoring = dataclasses.replace(scene.scoring, edge_tolerance_px=edge_tolerance_px)
        scene = dataclasses.replace(scene, scoring=scoring)
    resolution = int(projection["resolution"])
    try:
        space = bias.LightSpace(scene, frame, light_index, resolution=resolution, cull=cull)
    except bias.BiasAnalysisError:
        return None
    if not _same_projection(space.proj, projection):
        return None
    gaps = bias.gaps_for(scene, frame, light_index, resolution=resolution, cull=cull, space=space)
    proj = space.proj
    return MapBias(
        light=light_index,
        resolution=resolution,
        cull=cull,
        max_rate=max_rate,
        depth_range=None if proj.perspective else float(proj.far - proj.near),
        texel_world=float(proj.texel_world),
        windows={kind: bias.window(gaps, kind, max_rate) for kind in PRESCRIBED_KINDS},
        gaps=gaps,
    )


def _same_projection(fitted, record: dict) -> bool:
    """Whether a fitted ``LightProjection`` is the one ``record`` describes."""
    views = np.asarray(record["views"], np.float64)
    matrix = np.asarray(record["projection"], np.float64)
    if views.shape != np.shape(fitted.views):
        return False
    scale = max(float(np.abs(views).max()), float(np.abs(matrix).max()), 1.0)
    return bool(
        np.allclose(fitted.views, views, rtol=PROJECTION_RTOL, atol=PROJECTION_RTOL * scale)
        and np.allclose(
            fitted.projection, matrix, rtol=PROJECTION_RTOL, atol=PROJECTION_RTOL * scale
        )
    )
