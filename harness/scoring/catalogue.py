"""What every metric is: the one catalogue the gate, pareto, the summary table, the report
and ``docs/metrics.md`` read.

A metric a scorer returns (:mod:`harness.scoring.scorers`) has exactly one :class:`Metric` here:
its effects, which way is better, its unit, whether it reads as a percentage, the gate's
default tolerance and a one-line meaning. Adding a metric touches two files: the scorer
that computes it and this catalogue (``tests/test_catalogue.py`` fails until both agree,
and until ``docs/metrics.md``'s generated table is rewritten with
``python docs/make_metrics_table.py``).

The planar-reflection variants of the hard-shadow metrics (``reflected_`` + name) are
derived from their hard-shadow entries (:data:`REFLECTED_PREFIX`); their ``base`` names
that entry, and a tolerance override of the base applies to them too (docs/gating.md).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

from shadowproof.scenes.effects import Effect

HARD, SOFT, REFLECTIONS = Effect.HARD_SHADOWS, Effect.SOFT_SHADOWS, Effect.PLANAR_REFLECTIONS

#: Directions: which way a metric is better. ``None`` is a count or a diagnostic: it says
#: how big a case is or how exact the reference is, never how wrong the technique is, so
#: it is neither gated nor given a Pareto front.
LOWER, HIGHER = "lower", "higher"

#: Prefix of the planar-reflection variants of the hard-shadow metrics (metrics.md).
REFLECTED_PREFIX = "reflected_"


@dataclass(frozen=True)
class DefaultTolerance:
    """The gate's default allowance for a metric: ``max(absolute, relative * |baseline|)``,
    in the metric's unit. Metrics are deterministic on one GL implementation, so these
    absorb the rasterisation differences between drivers (a few pixels on a shadow edge)
    while still catching a real regression, which moves a rate by whole percent."""

    absolute: float
    relative: float


@dataclass(frozen=True)
class Metric:
    """One number of a case's ``metrics``.

    Attributes
    ----------
    name : str
        The key in results.json (fixed by the metrics contract, docs/metrics.md, where it names it).
    effects : tuple of str
        The effects whose scorer returns it.
    direction : ``"lower"``, ``"higher"`` or None
        Which way is better; None for a count or diagnostic (not gated, no front).
    unit : str
        What the value counts or measures.
    percent : bool
        A share of pixels, shown as a percentage in the summary table and the report.
    tolerance : DefaultTolerance or None
        The gate's default; None: not gated unless a tolerances file says so.
    meaning : str
        One line, as docs/metrics.md's table shows it.
    column : str or None
        Its header in ``shadowproof run``'s summary table, when it is a column there.
    base : str or None
        For a ``reflected_`` variant, the hard-shadow metric it is derived from.
    """

    name: str
    effects: tuple[str, ...]
    direction: str | None
    unit: str
    percent: bool
    tolerance: DefaultTolerance | None
    meaning: str
    column: str | None = None
    base: str | None = None


@dataclass(frozen=True)
class ColourScale:
    """How the report's overview colours a case of one effect.

    The colour is the largest *error* of ``metrics`` (lower is better: ``1 - value`` where
    higher is better, as :mod:`harness.compare.pareto` counts it), put into classes by ``edges``:
    class ``e0`` holds errors up to ``edges[0]``, ``e{k}`` up to ``edges[k]``, and
    ``e{len(edges)}`` everything above the last edge.

    Attributes
    ----------
    metrics : tuple of str
        The metrics whose worst error colours the cell.
    edges : tuple of float
        Upper edges of the colour classes, increasing, in the error's unit.
    label : str
        What the legend says the colour is.
    """

    metrics: tuple[str, ...]
    edges: tuple[float, ...]
    label: str


@dataclass(frozen=True)
class Effect:
    """What the catalogue says about one effect's cases as a whole.

    Attributes
    ----------
    primary_metric : str
        The one number that says how well a case did (the report leads with it; the
        default of ``shadowproof pareto``).
    summary_columns : tuple of str
        The metrics of the summary table, in order.
    summary_note : str
        The line under the effect's summary table.
    colour_scale : ColourScale or None
        How the report's overview colours the effect's cases.
    cell_metrics : tuple of str
        Shown in the second line of an overview cell, under the primary metric.
    plot_metric : str or None
        The metric of a case page's accuracy-against-time plot (None: the primary).
    """

    name: str
    primary_metric: str
    summary_columns: tuple[str, ...]
    summary_note: str
    colour_scale: ColourScale | None = None
    cell_metrics: tuple[str, ...] = ()
    plot_metric: str | None = None

    @property
    def plotted_metric(self) -> str:
        return self.plot_metric or self.primary_metric


# Rates are shares of pixels: 0.001 is one pixel in a thousand.
_RATE = DefaultTolerance(1e-3, 0.05)
_SHARE, _PIXELS, _SCENE_UNITS, _VISIBILITY = (
    "share of pixels",
    "pixels",
    "scene units",
    "visibility",
)
_HS = (HARD,)
_BOTH = (HARD, SOFT)


def _counted(name, effects, meaning, unit=_PIXELS) -> Metric:
    return Metric(name, effects, None, unit, False, None, meaning)


_HARD_SHADOW_METRICS = (
    _counted(
        "scored_pixels",
        _BOTH,
        "`|S|`: pixels scored (primary hit, same primitive, receiving the light)",
    ),
    # Pixel counts: a handful of silhouette pixels differ between drivers.
    Metric(
        "geometry_mismatch",
        _BOTH,
        LOWER,
        _PIXELS,
        False,
        DefaultTolerance(8.0, 0.05),
        "pixels the reference would score where the raster sees another primitive "
        "(rule 2), left out of everything else",
    ),
    Metric(
        "false_shadow_rate",
        _HS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "share of `L` (reference lit) the technique shadows",
    ),
    Metric(
        "false_lit_rate",
        _HS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "share of `D` (reference shadowed) the technique lights",
    ),
    Metric(
        "acne_rate",
        _HS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "share of `L` that is acne: false shadow away from any edge",
        column="acne",
    ),
    Metric(
        "peter_panning_rate",
        _HS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "share of `D` that is peter-panning: false light away from edges, occluder "
        "within the contact distance",
        column="p-pan",
    ),
    Metric(
        "light_leak_rate",
        _HS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "share of `D` that is light leak: false light away from edges, distant occluder",
        column="leak",
    ),
    Metric(
        "aliasing_rate",
        _HS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "share of `S` wrong within the edge tolerance `w` of a reference edge",
        column="alias",
    ),
    # Scene units: 1 % of a unit-sized scene; override per scene at other scales.
    Metric(
        "peter_panning_gap",
        _HS,
        LOWER,
        _SCENE_UNITS,
        False,
        DefaultTolerance(0.01, 0.10),
        "95th percentile of `t_occ` over peter-panning pixels: how far the shadow "
        "detached (0 if none)",
    ),
    # Pixels: a quarter pixel on averages, a pixel on the maximum (one stray pixel moves it).
    Metric(
        "boundary_mean_px",
        _HS,
        LOWER,
        _PIXELS,
        False,
        DefaultTolerance(0.25, 0.10),
        "mean symmetric distance between the reference's and the technique's shadow boundaries",
    ),
    Metric(
        "boundary_p95_px",
        _HS,
        LOWER,
        _PIXELS,
        False,
        DefaultTolerance(0.5, 0.10),
        "95th percentile of the same distances",
    ),
    Metric(
        "boundary_hausdorff_px",
        _HS,
        LOWER,
        _PIXELS,
        False,
        DefaultTolerance(1.0, 0.10),
        "their maximum: the Hausdorff distance of the two boundaries",
    ),
    # Overlaps near 1: an absolute share.
    Metric(
        "iou",
        _HS,
        HIGHER,
        _SHARE,
        True,
        DefaultTolerance(2e-3, 0.0),
        "`|D ∩ Dr| / |D ∪ Dr|`: overlap of the two shadow regions",
        column="iou",
    ),
    Metric(
        "agreement",
        _HS,
        HIGHER,
        _SHARE,
        True,
        DefaultTolerance(1e-3, 0.0),
        "share of `S` where binarised technique and reference agree",
        column="agree",
    ),
    _counted("error_pixels", _HS, "pixels of `S` where binarised technique and reference differ"),
    _counted("reference_lit_pixels", _HS, "`|L|`"),
    _counted("reference_shadow_pixels", _HS, "`|D|`"),
    _counted("technique_shadow_pixels", _HS, "`|Dr|`"),
    _counted("acne_pixels", _HS, "acne pixels (behind `acne_rate`)"),
    _counted("peter_panning_pixels", _HS, "peter-panning pixels (behind `peter_panning_rate`)"),
    _counted("light_leak_pixels", _HS, "light-leak pixels (behind `light_leak_rate`)"),
    _counted("aliasing_pixels", _HS, "aliasing pixels (behind `aliasing_rate`)"),
    # Version 1.1: the headline beside agreement, and misregistration.
    Metric(
        "shadow_recall",
        _HS,
        HIGHER,
        _SHARE,
        True,
        DefaultTolerance(2e-3, 0.0),
        "`|D ∩ Dr| / |D|`: share of the reference's shadow the technique draws "
        "(a missing or cut-off shadow is a low recall at a high agreement)",
        column="recall",
    ),
    Metric(
        "misregistration_rate",
        _HS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "share of `S` wrong only because the whole shadow is displaced: the errors "
        "moving the reference's shadow by the fitted offset removes",
        column="misreg",
    ),
    _counted(
        "misregistration_pixels", _HS, "misregistration pixels (behind `misregistration_rate`)"
    ),
    _counted(
        "shadow_offset_px",
        _HS,
        "length of the fitted displacement of the technique's "
        "shadow against the reference's, whether or not it is misregistration",
    ),
    _counted("shadow_offset_dx_px", _HS, "its x component (+ right)"),
    _counted("shadow_offset_dy_px", _HS, "its y component (+ down the image)"),
    _counted(
        "shadow_offset_texels",
        _HS,
        "its length in shadow-map texels (null: no texel size known)",
        "texels",
    ),
    _counted(
        "shadow_offset_du_texels",
        _HS,
        "along the map's u axis (null: no light projection known)",
        "texels",
    ),
    _counted("shadow_offset_dv_texels", _HS, "along the map's v axis", "texels"),
    _counted(
        "cut_off_pixels",
        _HS,
        "peter-panning and light-leak pixels in lost regions "
        "that end at a straight border and touch no occluder contact: a shadow cut off "
        "by the map's frustum (a diagnosis; their class is kept)",
    ),
)

#: The umbra's visibility, from :func:`harness.scoring.scorers.score_hard` (the camera's
#: own view, so with no ``reflected_`` variant).
_UMBRA_METRICS = (
    Metric(
        "umbra_visibility_median",
        _HS,
        LOWER,
        _VISIBILITY,
        False,
        DefaultTolerance(0.02, 0.0),
        "median technique visibility over the reference's umbra (shadowed pixels beyond "
        "the edge tolerance plus 2 px from any lit one; null under 200 of them): 0 is "
        "right; a faint shadow (an exponential map's constant, ambient light) reads well "
        "above it while its binarised classes call it lit",
    ),
)

#: Coverage of the primary view (version 1.1), from :func:`harness.scoring.scorers.score_hard`: of
#: the camera's own view only, so with no ``reflected_`` variant.
_COVERAGE_METRICS = (
    # Pixel counts, as geometry_mismatch: a handful of outline pixels differ between drivers.
    Metric(
        "coverage_mismatch",
        _HS,
        LOWER,
        _PIXELS,
        False,
        DefaultTolerance(8.0, 0.05),
        "pixels where one of reference and technique sees a surface and the other none "
        "(both ways; none of them scored)",
    ),
    _counted("coverage_missing_pixels", _HS, "surface in the reference, none in the technique"),
    _counted("coverage_extra_pixels", _HS, "surface in the technique, sky in the reference"),
)

# Cascades and temporal stability (metrics.md 1.1): cases of csm and of animated scenes.
_CASCADE_AND_TEMPORAL_METRICS = (
    Metric(
        "cascade_seam_error_rate",
        _HS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "error rate over scored pixels within 2 px of a change of cascade index (csm)",
    ),
    _counted("cascade_seam_pixels", _HS, "scored pixels within 2 px of a cascade seam"),
    Metric(
        "cascade_error_rate",
        _HS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "a list, one per cascade: the error rate of the scored pixels it covers (the gate "
        "judges each cascade)",
    ),
    Metric(
        "flicker_rate",
        _HS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "animated: share of paired pixels of consecutive frames whose technique "
        "classification changes while the reference's does not",
        column="flick",
    ),
    Metric(
        "shimmer_rate",
        _HS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "animated: the same over pairs within `w` of a reference shadow boundary in "
        "either frame (crawling edges)",
        column="shim",
    ),
    Metric(
        "temporal_miss_rate",
        _HS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "animated: share of pairs where the reference changes and the technique does not",
    ),
    _counted("temporal_pairs", _HS, "animated: pixel pairs of consecutive frames scored in both"),
    _counted("boundary_pairs", _HS, "animated: pairs within `w` of a reference boundary"),
    _counted("flicker_pairs", _HS, "animated: pairs that flicker (behind `flicker_rate`)"),
    _counted("shimmer_pairs", _HS, "animated: boundary pairs that flicker"),
    _counted("temporal_miss_pairs", _HS, "animated: pairs behind `temporal_miss_rate`"),
    Metric(
        "near_aliasing_rate",
        _HS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "animated: `aliasing_rate` over the near half of the view (scored pixels at or "
        "below the frame's median view depth), mean over the frames",
    ),
    Metric(
        "near_boundary_mean_px",
        _HS,
        LOWER,
        _PIXELS,
        False,
        DefaultTolerance(0.25, 0.10),
        "animated: `boundary_mean_px` over the near half of the view, mean over the frames",
    ),
)

#: Hard-shadow metrics of techniques that sample a texture atlas (``lightmap``): returned
#: only when the result carries ``chart_id``; no ``reflected_`` variant.
_ATLAS_METRICS = (
    Metric(
        "uv_seam_error_rate",
        _HS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "share of the scored pixels within 2 px of a UV seam or chart border (4-neighbours "
        "on different charts) that are errors; atlas techniques only",
    ),
    _counted(
        "uv_seam_pixels",
        _HS,
        "scored pixels within 2 px of a UV seam or chart border (behind `uv_seam_error_rate`)",
    ),
)

_SS = (SOFT,)
_SOFT_SHADOW_METRICS = (
    _counted("penumbra_pixels", _SS, "pixels of `S` with `0 < V < 1`"),
    # Visibility in [0, 1].
    Metric(
        "visibility_mae",
        _SS,
        LOWER,
        _VISIBILITY,
        False,
        DefaultTolerance(1e-3, 0.05),
        "mean `|R - V|` over `S`",
        column="v-mae",
    ),
    Metric(
        "visibility_rmse",
        _SS,
        LOWER,
        _VISIBILITY,
        False,
        DefaultTolerance(1e-3, 0.05),
        "root mean square of `R - V` over `S`",
    ),
    Metric(
        "penumbra_mae",
        _SS,
        LOWER,
        _VISIBILITY,
        False,
        DefaultTolerance(2e-3, 0.05),
        "mean `|R - V|` over the penumbra pixels",
        column="p-mae",
    ),
    Metric(
        "z_test_fail_rate",
        _SS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "share of `S` whose `|R - V|` the reference's own noise does not explain "
        "(Šidák-corrected z-test)",
        column="z-fail",
    ),
    _counted("z_test_critical", _SS, "the z-test's critical value for this image", "z"),
    Metric(
        "ssim",
        _SS,
        HIGHER,
        "index",
        False,
        DefaultTolerance(5e-3, 0.0),
        "structural similarity of the two visibility images over `S`",
        column="ssim",
    ),
    Metric(
        "reference_max_stderr",
        _SS,
        None,
        _VISIBILITY,
        False,
        None,
        "largest standard error of the reference over `S`: how exact the truth is",
        column="ref-se",
    ),
    _counted(
        "reference_mean_samples", _SS, "mean light samples per reference pixel over `S`", "samples"
    ),
)

_RS = (REFLECTIONS,)
_REFLECTION_METRICS = (
    _counted("reflection_pixels", _RS, "pixels whose primary hit is a mirror"),
    _counted(
        "reflected_geometry_mismatch_pixels",
        _RS,
        "mirror pixels showing another reflected surface than the reference",
    ),
    Metric(
        "reflected_geometry_mismatch_rate",
        _RS,
        LOWER,
        _SHARE,
        True,
        _RATE,
        "share of the mirror pixels showing another reflected surface than the reference",
        column="r-miss",
    ),
)

#: Summary-table headers of the ``reflected_`` variants that are columns there.
_REFLECTED_COLUMNS = {"agreement": "r-agree", "acne_rate": "r-acne", "light_leak_rate": "r-leak"}


def _reflected(metric: Metric) -> Metric:
    return replace(
        metric,
        name=REFLECTED_PREFIX + metric.name,
        effects=_RS,
        meaning=f"{metric.meaning}; on the reflected surface points",
        column=_REFLECTED_COLUMNS.get(metric.name),
        base=metric.name,
    )


#: Every metric, by name, in the order of docs/metrics.md.
METRICS: dict[str, Metric] = {
    m.name: m
    for m in (
        *_HARD_SHADOW_METRICS,
        *_UMBRA_METRICS,
        *_COVERAGE_METRICS,
        *_CASCADE_AND_TEMPORAL_METRICS,
        *_ATLAS_METRICS,
        *_SOFT_SHADOW_METRICS,
        *_REFLECTION_METRICS,
        *(_reflected(m) for m in _HARD_SHADOW_METRICS),
    )
}

#: Colour classes of a share of pixels gone wrong: the default suite's cases spread over
#: 1e-4 .. 1e-2, so half-decade steps tell them apart; class e0 is exactly 0 (every
#: pixel right).
_SHARE_EDGES = (0.0, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2)
#: Colour classes of a mean visibility error: 1/4, 1/2, 1, 2 and 4 times the reference's
#: default target standard error (0.01, ``reference.area.DEFAULT_TARGET_STDERR``), so that
#: the greens are errors the truth's own noise is of the size of; e0 is exactly 0.
_VISIBILITY_EDGES = (0.0, 0.0025, 0.005, 0.01, 0.02, 0.04)

#: The effects, in the order of the summary tables.
EFFECTS: dict[str, Effect] = {
    e.name: e
    for e in (
        Effect(
            HARD,
            "agreement",
            (
                "agreement",
                "iou",
                "shadow_recall",
                "acne_rate",
                "peter_panning_rate",
                "light_leak_rate",
                "aliasing_rate",
                "misregistration_rate",
            ),
            "rates in %; agree = share of scored pixels where technique and reference agree; "
            "iou, recall: overlap with and share drawn of the reference's shadow",
            ColourScale(("agreement",), _SHARE_EDGES, "1 − agreement"),
        ),
        Effect(
            SOFT,
            "visibility_mae",
            ("visibility_mae", "penumbra_mae", "ssim", "z_test_fail_rate", "reference_max_stderr"),
            "v-mae, p-mae: visibility error over scored and penumbra pixels; z-fail in %: "
            "pixels beyond the reference's own noise",
            ColourScale(("visibility_mae",), _VISIBILITY_EDGES, "visibility_mae"),
            cell_metrics=("penumbra_mae", "ssim"),
            plot_metric="penumbra_mae",
        ),
        Effect(
            REFLECTIONS,
            "reflected_geometry_mismatch_rate",
            (
                "reflected_geometry_mismatch_rate",
                "reflected_agreement",
                "reflected_acne_rate",
                "reflected_light_leak_rate",
            ),
            "in %, over the pixels whose primary hit is a mirror",
            # A reflection is right when it shows the right surface and the right shadow on it.
            ColourScale(
                ("reflected_geometry_mismatch_rate", "reflected_agreement"),
                _SHARE_EDGES,
                "the larger of reflected_geometry_mismatch_rate and 1 − reflected_agreement",
            ),
            cell_metrics=("reflected_agreement",),
        ),
    )
}


def get(name: str) -> Metric | None:
    """The catalogue entry of ``name``, or None for a name the catalogue does not know."""
    return METRICS.get(name)


def direction(name: str) -> str | None:
    """``"lower"`` or ``"higher"`` (which is better), None for a count or an unknown name."""
    metric = METRICS.get(name)
    return metric.direction if metric is not None else None


def is_percent(name: str) -> bool:
    """Whether ``name`` is a share of pixels, shown as a percentage."""
    metric = METRICS.get(name)
    return metric is not None and metric.percent


def error_metrics() -> list[str]:
    """Names with a direction, in catalogue order: the metrics that can be gated and fronted."""
    return [m.name for m in METRICS.values() if m.direction is not None]


# --------------------------------------------------------------------------- docs/metrics.md

#: The markers around the generated table in docs/metrics.md.
DOCS_BEGIN = (
    "<!-- metrics catalogue: generated by `python docs/make_metrics_table.py`; do not edit -->"
)
DOCS_END = "<!-- end of catalogue -->"


def _tolerance_text(metric: Metric) -> str:
    t = metric.tolerance
    if t is None:
        return "not gated"
    relative = f", {t.relative:g} relative" if t.relative else ""
    return f"{t.absolute:g}{relative}"


def docs_table() -> str:
    """The Markdown table of every metric, as docs/metrics.md holds it between the markers."""
    rows = [
        "| name | effect | better | unit | gate tolerance | meaning |",
        "|---|---|---|---|---|---|",
    ]
    for m in METRICS.values():
        better = {LOWER: "lower", HIGHER: "higher"}.get(m.direction, "count")
        unit = f"{m.unit} (shown in %)" if m.percent else m.unit
        meaning = m.meaning.replace("|", r"\|")  # a bare | would end the table cell
        rows.append(
            f"| `{m.name}` | {', '.join(m.effects)} | {better} | {unit} | "
            f"{_tolerance_text(m)} | {meaning} |"
        )
    rows.append("")
    rows.append(
        "Primary metric per effect (what a case is judged by first): "
        + "; ".join(f"{e.name}: `{e.primary_metric}`" for e in EFFECTS.values())
        + "."
    )
    return "\n".join(rows)


def docs_with_table(text: str) -> str:
    """``text`` (docs/metrics.md) with the generated table between the markers replaced."""
    pattern = re.compile(re.escape(DOCS_BEGIN) + ".*?" + re.escape(DOCS_END), re.S)
    if not pattern.search(text):
        raise ValueError(f"no generated-table markers ({DOCS_BEGIN} ... {DOCS_END})")
    return pattern.sub(lambda _: f"{DOCS_BEGIN}\n{docs_table()}\n{DOCS_END}", text)
