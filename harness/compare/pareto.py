"""Accuracy against time: Pareto fronts and the cheapest configuration meeting an error bound.

Pure functions over a ``results.json`` dict (:func:`harness.records.results.read_results`); nothing
here renders, times or prints.

Every error metric (a metric with a direction in :mod:`harness.scoring.catalogue`) is turned into
an *error* where lower is better, so that one front and one bound work for all of them:

- metrics where higher is better (``agreement``, ``iou``, ``ssim``, all at most 1) give
  ``error = 1 - value``: ``--max-error 0.001`` on ``agreement`` asks for agreement of at
  least 99.9 %;
- rates, distances and the ``geometry_mismatch`` pixel count (``*_rate``, ``*_px``,
  ``peter_panning_gap``, ``*_mae``, ``*_rmse``) are errors already: ``error = value``.

Each effect judges its cases by its own primary metric (:data:`harness.scoring.catalogue.EFFECTS`):
``agreement`` for hard shadows, ``visibility_mae`` for soft shadows,
``reflected_geometry_mismatch_rate`` for planar reflections. :func:`effect_fronts` gives the
fronts of each effect's primary metric over that effect's cases, what ``shadowproof pareto``
prints unless ``--metric`` names one metric for every case.

Cost is ``timing.technique_gpu_ms``, the median of the case's GL timer-query repetitions,
or another timing key that ``time`` names (``--time bake_ms``: a light map's one-off bake;
cases without that key are left out of the front, listed as skipped).

A front is computed per *group*: one scene, one light, one effect, across every technique
and parameter setting the run holds for it. A configuration is on the front when no other
configuration of the group has an error and a cost both at most its own with one of them
strictly lower. A case whose metric is ``null`` (an empty denominator, e.g. ``light_leak_rate``
on a scene with no shadow) has no value to compare and is left out of that metric's front.
"""

from __future__ import annotations

from dataclasses import dataclass

from shadowproof.harness.scoring import catalogue
from shadowproof.scenes.errors import UserError
from shadowproof.scenes.spelling import value_text

#: The first of the error metrics: the hard-shadow primary metric.
DEFAULT_METRIC = catalogue.EFFECTS[catalogue.HARD].primary_metric
#: The timing key fronts use as cost unless told another (``--time``).
DEFAULT_TIME = "technique_gpu_ms"


#: Slack when testing ``error <= bound``: ``1 - value`` rounds (1 - 0.99 is 0.0100000000000000009),
#: and a bound typed as a decimal must admit a value that meets it exactly. One pixel of a
#: megapixel image is 1e-6, far above it.
BOUND_SLACK = 1e-9


class ParetoError(UserError):
    """An unknown metric, or a bound that is not a number an error can meet."""


def merge_runs(runs: list[tuple[str, dict]]) -> dict:
    """One results dict of the cases of several runs, ``(where, results)`` each, in the
    order given: fronts then compare configurations run apart (a sweep split over
    folders, or machines).

    Raises
    ------
    ParetoError
        If two runs hold a case of one id, naming both (the same case run twice: which
        one to plot is not pareto's to choose).
    """
    seen: dict[str, str] = {}
    cases = []
    for where, results in runs:
        for case in results["cases"]:
            if case["id"] in seen:
                raise ParetoError(
                    f"case {case['id']!r} is in both {seen[case['id']]} and {where}; "
                    "give runs of different cases (the same case twice has no one point)"
                )
            seen[case["id"]] = where
            cases.append(case)
    return {"cases": cases}


def metric_direction(name: str) -> str | None:
    """``"higher"`` or ``"lower"`` (which is better) for an error metric, None for a count.

    The catalogue's direction (:mod:`harness.scoring.catalogue`). Counts such as ``scored_pixels``
    or ``error_pixels`` say how big a case is, not how wrong it is; they have no direction
    and no front.
    """
    return catalogue.direction(name)


def error_of(metric: str, value: float) -> float:
    """The error (lower is better) that ``value`` of ``metric`` stands for."""
    direction = metric_direction(metric)
    if direction is None:
        raise ParetoError(f"metric {metric!r} is a count, not an error metric")
    return 1.0 - value if direction == "higher" else value


def error_metrics(results: dict) -> list[str]:
    """The error metrics any case of ``results`` reports, :data:`DEFAULT_METRIC` first."""
    present = set()
    for case in results["cases"]:
        present.update(name for name in case.get("metrics", {}) if metric_direction(name))
    known = [DEFAULT_METRIC] + [m for m in catalogue.error_metrics() if m != DEFAULT_METRIC]
    return [m for m in known if m in present]


def check_metric(results: dict, metric: str) -> None:
    """Raise :class:`ParetoError` unless ``metric`` is an error metric the run reports."""
    available = error_metrics(results)
    if metric not in available:
        raise ParetoError(
            f"--metric: {metric!r} is not an error metric of this run; "
            f"valid: {', '.join(available) or '(the run has no cases)'}"
        )


def varying_params(cases: list[dict]) -> dict[str, list[str]]:
    """Per technique, the parameter names whose value differs between its cases."""
    values: dict[str, dict[str, set]] = {}
    for case in cases:
        per_key = values.setdefault(case["technique"], {})
        for key, value in case.get("params", {}).items():
            per_key.setdefault(key, set()).add(repr(value))
    return {
        tech: [k for k, seen in per_key.items() if len(seen) > 1]
        for tech, per_key in values.items()
    }


def config_label(case: dict, varying: dict[str, list[str]]) -> str:
    """A short name for a case's configuration: the technique and the parameters that vary.

    ``shadow_map resolution=512 pcf=3`` in a sweep of resolution and pcf; just
    ``shadow_volume`` when every case of that technique has the same parameters.
    """
    keys = varying.get(case["technique"], [])
    params = case.get("params", {})
    settings = " ".join(f"{k}={value_text(params[k])}" for k in keys if k in params)
    return f"{case['technique']} {settings}".strip()


@dataclass(frozen=True)
class Point:
    """One case placed in the plane of cost against error."""

    case_id: str
    label: str
    technique: str
    value: float
    """The metric as results.json has it."""
    error: float
    """The same as an error, lower is better (:func:`error_of`)."""
    gpu_ms: float
    """Median GPU time of the technique, milliseconds."""
    gpu_ms_min: float
    gpu_ms_max: float

    def dominates(self, other: "Point") -> bool:
        return (
            self.error <= other.error
            and self.gpu_ms <= other.gpu_ms
            and (self.error < other.error or self.gpu_ms < other.gpu_ms)
        )


@dataclass(frozen=True)
class Front:
    """The Pareto front of one metric in one group (scene, light, effect)."""

    scene: str
    light: int
    effect: str
    metric: str
    points: tuple[Point, ...]
    """Every case of the group with a value for the metric, in results order."""
    front: tuple[Point, ...]
    """The non-dominated points, cheapest first."""
    skipped: tuple[str, ...]
    """Case ids of the group whose metric (or timing key) is null or missing."""
    time: str = DEFAULT_TIME
    """The timing key the cost is read from."""


def pareto_front(points) -> list[Point]:
    """The points no other point dominates, cheapest first (ties: lower error first).

    Equal points (same error and same cost) are both kept: neither dominates the other.
    """
    points = list(points)
    front = [p for p in points if not any(q.dominates(p) for q in points)]
    return sorted(front, key=lambda p: (p.gpu_ms, p.error))


def cheapest_meeting(points, max_error: float) -> Point | None:
    """The cheapest point with ``error <= max_error`` (ties: the lower error), or None."""
    meeting = [p for p in points if p.error <= max_error + BOUND_SLACK]
    return min(meeting, key=lambda p: (p.gpu_ms, p.error)) if meeting else None


def _point(case: dict, metric: str, varying, time: str = DEFAULT_TIME) -> Point | None:
    value = case.get("metrics", {}).get(metric)
    if value is None or isinstance(value, list):  # a list (per cascade) has no one error
        return None
    timing = case["timing"]
    if value is None or timing.get(time) is None:
        return None
    if "gpu" in time and timing.get("gpu_timing_reliable") is False:
        return None  # its GPU time cannot be judged: left out, listed as skipped
    median = float(timing[time])
    return Point(
        case_id=case["id"],
        label=config_label(case, varying),
        technique=case["technique"],
        value=float(value),
        error=error_of(metric, float(value)),
        gpu_ms=median,
        gpu_ms_min=float(timing.get(f"{time}_min", median)),
        gpu_ms_max=float(timing.get(f"{time}_max", median)),
    )


def case_effect(case: dict) -> str:
    """The effect a results.json case scores (records older than the field: hard shadows)."""
    return case.get("effect", catalogue.HARD)


def primary_metric(effect: str) -> str:
    """The metric an effect's cases are judged by first (the catalogue's), ``agreement`` for
    an effect the catalogue does not know."""
    known = catalogue.EFFECTS.get(effect)
    return known.primary_metric if known is not None else DEFAULT_METRIC


def pareto_fronts(
    results: dict, metric: str = DEFAULT_METRIC, effect: str | None = None, time: str = DEFAULT_TIME
) -> list[Front]:
    """The front of ``metric`` against the timing key ``time`` for every (scene, light,
    effect) of a run, in results order; only the groups of ``effect`` when it is given.

    Raises
    ------
    ParetoError
        If ``metric`` is not an error metric the run reports.
    """
    check_metric(results, metric)
    cases = results["cases"]
    varying = varying_params(cases)
    groups: dict[tuple, list[dict]] = {}
    for case in cases:
        if effect is not None and case_effect(case) != effect:
            continue
        key = (case["scene"], case["light"], case_effect(case))
        groups.setdefault(key, []).append(case)
    fronts = []
    for (scene, light, effect), members in groups.items():
        points, skipped = [], []
        for case in members:
            point = _point(case, metric, varying, time)
            if point is None:
                skipped.append(case["id"])
            else:
                points.append(point)
        fronts.append(
            Front(
                scene=scene,
                light=light,
                effect=effect,
                metric=metric,
                points=tuple(points),
                front=tuple(pareto_front(points)),
                skipped=tuple(skipped),
                time=time,
            )
        )
    return fronts


def effect_fronts(results: dict, time: str = DEFAULT_TIME) -> dict[str, list[Front]]:
    """Per effect of the run (catalogue order, then any other), the fronts of its primary
    metric over its own cases: one set of fronts an effect."""
    effects = dict.fromkeys(case_effect(c) for c in results["cases"])
    ordered = [e for e in catalogue.EFFECTS if e in effects] + [
        e for e in effects if e not in catalogue.EFFECTS
    ]
    return {
        effect: pareto_fronts(results, primary_metric(effect), effect, time) for effect in ordered
    }


def check_bound(max_error) -> float:
    """``max_error`` as a float, or :class:`ParetoError` when no error could meet it."""
    try:
        bound = float(max_error)
    except (TypeError, ValueError):
        raise ParetoError(f"--max-error: {max_error!r} is not a number") from None
    if not bound >= 0.0:  # also rejects NaN
        raise ParetoError(
            f"--max-error: {max_error!r} must be a number >= 0 (errors are never negative)"
        )
    return bound


def _fmt(value: float) -> str:
    return f"{value:.4g}"


def format_fronts(fronts: list[Front], max_error: float | None = None) -> str:
    """A fixed-width table of each front, and per group the cheapest point meeting the bound."""
    if not fronts:
        return "(no cases)"
    metric = fronts[0].metric
    direction = metric_direction(metric)
    error_head = f"1-{metric}" if direction == "higher" else "error"
    rows = [
        (
            f"{f.scene}/light{f.light}",
            p.label,
            f"{p.value:.6g}",
            _fmt(p.error),
            f"{p.gpu_ms:.2f}",
            f"{p.gpu_ms_min:.2f}-{p.gpu_ms_max:.2f}",
        )
        for f in fronts
        for p in f.front
    ]
    time = fronts[0].time
    head = (
        "scene",
        "configuration",
        metric,
        error_head,
        "gpu ms" if time == DEFAULT_TIME else time,
        "min-max",
    )
    widths = [max(len(r[i]) for r in rows + [head]) for i in range(len(head))]

    def line(cells):
        left = [f"{c:{w}s}" for c, w in zip(cells[:2], widths[:2])]
        right = [f"{c:>{w}s}" for c, w in zip(cells[2:], widths[2:])]
        return " ".join(left + right)

    against = (
        "technique GPU time (median of the timed repetitions)"
        if time == DEFAULT_TIME
        else f"timing.{time}"
    )
    out = [
        f"Pareto fronts of {metric} ({direction} is better) against {against}",
        line(head),
        "-" * len(line(head)),
    ]
    previous = None
    for row in rows:
        cells = row if row[0] != previous else ("",) + row[1:]
        previous = row[0]
        out.append(line(cells))
    for f in fronts:
        if f.skipped:
            # No value of the metric, or no time (an outside renderer's case has no GPU time).
            timed = "GPU time" if time == DEFAULT_TIME else time
            out.append(
                f"({f.scene}/light{f.light}: {len(f.skipped)} "
                f"case{'' if len(f.skipped) == 1 else 's'} with no "
                f"{metric} or no reliable {timed} left out)"
            )
    if max_error is not None:
        out += _cheapest_lines(fronts, metric, direction, max_error)
    return "\n".join(out)


def _cheapest_lines(fronts: list[Front], metric: str, direction: str, max_error: float) -> list:
    """:func:`format_fronts`'s closing lines: per group, the cheapest point meeting the bound."""
    bound = (
        f"{metric} >= {_fmt(1.0 - max_error)}"
        if direction == "higher"
        else f"{metric} <= {_fmt(max_error)}"
    )
    out = ["", f"cheapest configuration with error <= {_fmt(max_error)} ({bound}):"]
    width = max(len(f"{f.scene}/light{f.light}") for f in fronts)
    for f in fronts:
        best = cheapest_meeting(f.points, max_error)
        name = f"{f.scene}/light{f.light}"
        if best is None:
            lowest = min((p.error for p in f.points), default=None)
            why = f"the lowest error is {_fmt(lowest)}" if lowest is not None else "no values"
            out.append(f"{name:{width}s}  none meets it ({why})")
        else:
            out.append(
                f"{name:{width}s}  {best.label}: {metric} {best.value:.6g}, "
                f"{best.gpu_ms:.2f} ms  [{best.case_id}]"
            )
    return out


def format_effect_fronts(by_effect: dict[str, list[Front]], max_error: float | None = None) -> str:
    """:func:`format_fronts` of each effect (:func:`effect_fronts`) under the effect's name;
    a bound applies to each effect's own error."""
    if not by_effect:
        return "(no cases)"
    return "\n\n".join(
        f"== {effect} ==\n{format_fronts(fronts, max_error)}"
        for effect, fronts in by_effect.items()
    )
