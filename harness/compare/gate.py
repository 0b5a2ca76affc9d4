"""The regression gate: a run against a baseline, metric by metric, with tolerances.

A *baseline* is another run's ``results.json`` (or its run directory), or the compact
baseline file that ``shadowproof gate ... --update-baseline`` writes from one
(:func:`harness.records.results.baseline_record`). Cases are paired by case id, or with ``match="technique"`` by
scene, light and technique regardless of parameters (the n-th such case of one run with
the n-th of the other), so that changing a technique's parameters in the same slot of a
suite is gated rather than reported as one case gone and another new.

Every tolerance lives in :class:`Tolerances` (defaults documented there and in
``docs/gating.md``); a TOML file overrides them per metric and per scene
(:func:`load_tolerances`).

Rules
-----
- A metric got **worse** when it moved in its bad direction (the catalogue's,
  :mod:`harness.scoring.catalogue`) by more than ``max(absolute, relative * |baseline|)``;
  **better** when it moved the other way by as much. A number that became ``null`` (its
  denominator is now empty) is worse; ``null`` that became a number is a note.
- A baseline case missing from the run is a failure; a case new in the run is a note.
- Timing is gated only when both runs come from the same environment (the
  :data:`ENVIRONMENT_KEYS` of ``results.json``), each with at least
  ``timing.min_repetitions`` recorded repetitions, and only when *both* hold: the median
  grew by more than ``timing.relative`` and the run's fastest repetition is slower than
  the baseline's slowest (the two ranges do not overlap). One sample never gates.

Nothing here prints: :func:`format_table` and :func:`junit_xml` render a :class:`GateReport`.
"""

from __future__ import annotations

import math
import shlex
import tomllib
import xml.etree.ElementTree as ET
from collections import defaultdict
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from shadowproof.harness.scoring import catalogue
from shadowproof.scenes.errors import UserError

#: Environment fields that must be equal for timings to be comparable: the same GL
#: implementation on the same processor. Python, Embree and the OS do not time the technique.
ENVIRONMENT_KEYS = ("gl_renderer", "cpu")

MATCH_MODES = ("id", "technique")
#: What two cases share when a ``--match`` mode pairs them.
MATCH_KEYS = {"id": "case id", "technique": "scene, light and technique"}


class GateError(UserError):
    """A tolerances or baseline file that is malformed, or a bad gate request."""


@dataclass(frozen=True)
class MetricTolerance:
    """How far one metric may move before the gate calls it worse (or better).

    The allowed change is ``max(absolute, relative * |baseline value|)``, in the metric's
    own unit (a share of pixels, pixels, scene units).
    """

    absolute: float
    relative: float
    higher_is_better: bool = False
    gate: bool = True  # False: reported, never a failure

    def threshold(self, baseline: float) -> float:
        return max(self.absolute, self.relative * abs(baseline))


def _default_tolerance(metric: catalogue.Metric) -> MetricTolerance:
    return MetricTolerance(
        metric.tolerance.absolute,
        metric.tolerance.relative,
        higher_is_better=metric.direction == catalogue.HIGHER,
    )


#: Default tolerances: the catalogue's, one per metric that has a direction (its
#: ``reflected_`` variants take their base's, see :meth:`Tolerances.for_metric`).
DEFAULT_METRIC_TOLERANCES: dict[str, MetricTolerance] = {
    m.name: _default_tolerance(m)
    for m in catalogue.METRICS.values()
    if m.tolerance is not None and m.base is None
}


@dataclass(frozen=True)
class TimingTolerance:
    """The noise-aware timing rule.

    A timing is worse only when the run's median exceeds the baseline's by more than
    ``relative`` *and* the run's minimum exceeds the baseline's maximum; better in the
    mirror case. Fewer than ``min_repetitions`` repetitions on either side: not gated.
    """

    relative: float = 0.10  # 10 %: above the run-to-run drift of a median of 5 on one machine
    min_repetitions: int = 3  # a median and a range need at least three samples
    metrics: tuple[str, ...] = ("technique_gpu_ms",)  # names in a case's ``timing``
    enabled: bool = True


@dataclass(frozen=True)
class Tolerances:
    """Every tolerance the gate uses (docs/gating.md).

    Attributes
    ----------
    metrics : dict of str to MetricTolerance
        Per metric; a metric not listed (counts such as ``scored_pixels``) is not gated.
    scenes : dict of str to dict of str to MetricTolerance
        Per scene name, per metric: replaces ``metrics[name]`` for that scene's cases.
    timing : TimingTolerance
    """

    metrics: dict = field(default_factory=lambda: dict(DEFAULT_METRIC_TOLERANCES))
    scenes: dict = field(default_factory=dict)
    timing: TimingTolerance = field(default_factory=TimingTolerance)

    def for_metric(self, scene: str, metric: str) -> MetricTolerance | None:
        """The tolerance of ``metric`` in ``scene``, or None where it is not gated."""
        for name in (metric, _unprefixed(metric)):
            if name in self.scenes.get(scene, {}):
                return self.scenes[scene][name]
            if name in self.metrics:
                return self.metrics[name]
        return None


def _unprefixed(metric: str) -> str:
    prefix = catalogue.REFLECTED_PREFIX
    return metric[len(prefix) :] if metric.startswith(prefix) else metric


# --------------------------------------------------------------------------- tolerance file

_METRIC_KEYS = {"absolute", "relative", "direction", "gate"}
_DIRECTIONS = {"lower_is_better": False, "higher_is_better": True}


def _number(file, key, value, *, minimum=0.0) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise GateError(f"{file}: {key}: {value!r} is not a number")
    if value < minimum:
        raise GateError(f"{file}: {key}: {value!r} must be >= {minimum:g}")
    return float(value)


def _metric_override(file, key: str, name: str, table, base: MetricTolerance | None):
    if not isinstance(table, dict):
        raise GateError(
            f"{file}: {key}: expected a table with absolute, relative, direction or gate"
        )
    unknown = sorted(set(table) - _METRIC_KEYS)
    if unknown:
        raise GateError(
            f"{file}: {key}.{unknown[0]}: unknown key; valid: {', '.join(sorted(_METRIC_KEYS))}"
        )
    if base is None and not {"absolute", "relative", "direction"} <= set(table):
        raise GateError(
            f"{file}: {key}: {name!r} has no default tolerance; give absolute, "
            "relative and direction (lower_is_better or higher_is_better)"
        )
    base = base or MetricTolerance(0.0, 0.0)
    changes = {}
    for k in ("absolute", "relative"):
        if k in table:
            changes[k] = _number(file, f"{key}.{k}", table[k])
    if "direction" in table:
        if table["direction"] not in _DIRECTIONS:
            raise GateError(
                f"{file}: {key}.direction: {table['direction']!r} is not one of "
                f"{', '.join(_DIRECTIONS)}"
            )
        changes["higher_is_better"] = _DIRECTIONS[table["direction"]]
    if "gate" in table:
        if not isinstance(table["gate"], bool):
            raise GateError(f"{file}: {key}.gate: {table['gate']!r} is not true or false")
        changes["gate"] = table["gate"]
    return replace(base, **changes)


def _timing_override(file, table) -> TimingTolerance:
    if not isinstance(table, dict):
        raise GateError(f"{file}: timing: expected a table")
    valid = {f.name for f in fields(TimingTolerance)}
    unknown = sorted(set(table) - valid)
    if unknown:
        raise GateError(
            f"{file}: timing.{unknown[0]}: unknown key; valid: {', '.join(sorted(valid))}"
        )
    changes = {}
    if "relative" in table:
        changes["relative"] = _number(file, "timing.relative", table["relative"])
    if "min_repetitions" in table:
        n = table["min_repetitions"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise GateError(
                f"{file}: timing.min_repetitions: {n!r} must be an integer >= 2 "
                "(one sample never gates)"
            )
        changes["min_repetitions"] = n
    if "metrics" in table:
        names = table["metrics"]
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise GateError(
                f"{file}: timing.metrics: expected a list of timing names such as "
                '["technique_gpu_ms", "technique_cpu_ms"]'
            )
        changes["metrics"] = tuple(names)
    if "enabled" in table:
        if not isinstance(table["enabled"], bool):
            raise GateError(f"{file}: timing.enabled: {table['enabled']!r} is not true or false")
        changes["enabled"] = table["enabled"]
    return replace(TimingTolerance(), **changes)


def parse_tolerances(data: dict, file="<tolerances>") -> Tolerances:
    """Overlay the tables of a parsed tolerances TOML on the defaults.

    Layout: ``[metrics.<name>]``, ``[scenes.<scene>.metrics.<name>]`` (each with any of
    ``absolute``, ``relative``, ``direction``, ``gate``) and ``[timing]``.
    """
    unknown = sorted(set(data) - {"metrics", "scenes", "timing"})
    if unknown:
        raise GateError(f"{file}: {unknown[0]}: unknown key; valid: metrics, scenes, timing")
    tol = Tolerances()
    metrics = dict(tol.metrics)
    for name, table in _table(file, "metrics", data.get("metrics", {})).items():
        metrics[name] = _metric_override(file, f"metrics.{name}", name, table, metrics.get(name))
    scenes = {}
    for scene, scene_table in _table(file, "scenes", data.get("scenes", {})).items():
        scene_table = _table(file, f"scenes.{scene}", scene_table)
        extra = sorted(set(scene_table) - {"metrics"})
        if extra:
            raise GateError(f"{file}: scenes.{scene}.{extra[0]}: unknown key; valid: metrics")
        per = {}
        for name, table in _table(
            file, f"scenes.{scene}.metrics", scene_table.get("metrics", {})
        ).items():
            base = metrics.get(name) or metrics.get(_unprefixed(name))
            per[name] = _metric_override(file, f"scenes.{scene}.metrics.{name}", name, table, base)
        scenes[scene] = per
    timing = _timing_override(file, data["timing"]) if "timing" in data else tol.timing
    return Tolerances(metrics=metrics, scenes=scenes, timing=timing)


def _table(file, key, value) -> dict:
    if not isinstance(value, dict):
        raise GateError(f"{file}: {key}: expected a table")
    return value


def load_tolerances(path) -> Tolerances:
    """Read a tolerances TOML file (docs/gating.md); errors name the file and the key."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise GateError(f"{path}: no such tolerances file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise GateError(f"{path}: cannot read tolerances: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise GateError(f"{path}: invalid TOML: {exc}") from None
    return parse_tolerances(data, path)


# --------------------------------------------------------------------------- comparison


@dataclass(frozen=True)
class MetricFinding:
    """One metric of one case pair. ``verdict``: worse, better, same, note."""

    metric: str
    baseline: float | None
    run: float | None
    threshold: float | None
    verdict: str
    detail: str = ""

    @property
    def change(self) -> float | None:
        if self.baseline is None or self.run is None:
            return None
        return self.run - self.baseline


@dataclass(frozen=True)
class TimingFinding:
    """One timing check. ``verdict``: worse, better, same, skipped (``detail`` says why)."""

    metric: str
    baseline_median: float | None
    run_median: float | None
    verdict: str
    detail: str


@dataclass
class CaseComparison:
    """One case of the baseline, the run, or both. ``status``: compared, missing, new."""

    label: str  # the run's case id, else the baseline's
    scene: str
    status: str
    baseline_id: str | None = None
    run_id: str | None = None
    metrics: list = field(default_factory=list)
    timing: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    @property
    def worse(self) -> list:
        return [f for f in self.metrics if f.verdict == "worse"]

    @property
    def failed(self) -> bool:
        return self.status == "missing" or bool(self.worse)


@dataclass
class GateReport:
    """Everything the gate found; ``regression`` decides exit code 1."""

    run_source: str
    baseline_source: str
    match: str
    cases: list
    timing_gated: bool
    timing_note: str
    notes: list = field(default_factory=list)

    @property
    def regression(self) -> bool:
        return any(c.failed or any(t.verdict == "worse" for t in c.timing) for c in self.cases)


def _pair_key(case: dict, match: str):
    return case["id"] if match == "id" else (case["scene"], case["light"], case["technique"])


def _index(cases: list, match: str) -> dict:
    """Cases by pairing key; with ``technique`` the n-th case of a key gets index n."""
    seen = defaultdict(int)
    out = {}
    for case in cases:
        key = _pair_key(case, match)
        out[(key, seen[key])] = case
        seen[key] += 1
    return out


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_finite(value) -> bool:
    return _is_number(value) and math.isfinite(value)


def compare_metric(name: str, old, new, tol: MetricTolerance) -> MetricFinding:
    """Judge one metric value against its baseline under ``tol``."""
    if old is None and new is None:
        return MetricFinding(name, None, None, None, "same")
    if new is None:
        verdict = "worse" if tol.gate else "note"
        return MetricFinding(name, old, None, None, verdict, "now null: its denominator is empty")
    if old is None:
        return MetricFinding(name, None, new, None, "note", "was null: its denominator was empty")
    threshold = tol.threshold(old)
    delta = new - old
    bad = -delta if tol.higher_is_better else delta
    if bad > threshold:
        verdict = "worse" if tol.gate else "note"
    elif -bad > threshold:
        verdict = "better"
    else:
        verdict = "same"
    return MetricFinding(name, old, new, threshold, verdict)


def compare_timing(name: str, old: dict, new: dict, tol: TimingTolerance) -> TimingFinding:
    """The noise-aware rule of :class:`TimingTolerance` for one timing name."""
    keys = (name, f"{name}_min", f"{name}_max")
    if "gpu" in name:
        for side, timing in (("baseline", old), ("run", new)):
            if timing.get("gpu_timing_reliable") is False:
                return TimingFinding(
                    name,
                    old.get(name),
                    new.get(name),
                    "skipped",
                    f"cannot judge {name}: the {side}'s GPU timing is not "
                    f"reliable ({timing.get('gpu_timing_note') or 'implausible GL timer readings'})",
                )
    if not all(_is_number(t.get(k)) for t in (old, new) for k in keys):
        return TimingFinding(
            name,
            old.get(name),
            new.get(name),
            "skipped",
            f"no median and range of {name} recorded in both runs",
        )
    reps = (old.get("repetitions"), new.get("repetitions"))
    if not all(_is_number(r) and r >= tol.min_repetitions for r in reps):
        return TimingFinding(
            name,
            old[name],
            new[name],
            "skipped",
            f"repetitions {reps[0]} and {reps[1]}: timing is gated only with "
            f">= {tol.min_repetitions} on both sides",
        )
    o_med, n_med = old[name], new[name]
    ratio = n_med / o_med if o_med > 0 else math.inf
    text = (
        f"median {o_med:.3f} -> {n_med:.3f} ms ({(ratio - 1) * 100:+.1f} %), range "
        f"[{old[name + '_min']:.3f}, {old[name + '_max']:.3f}] -> "
        f"[{new[name + '_min']:.3f}, {new[name + '_max']:.3f}] ms, "
        f"{reps[0]}/{reps[1]} repetitions"
    )
    if n_med > o_med * (1 + tol.relative) and new[name + "_min"] > old[name + "_max"]:
        verdict = "worse"
    elif n_med < o_med * (1 - tol.relative) and new[name + "_max"] < old[name + "_min"]:
        verdict = "better"
    else:
        verdict = "same"
    return TimingFinding(name, o_med, n_med, verdict, text)


def environments_match(baseline: dict, run: dict) -> tuple[bool, str]:
    a, b = baseline.get("environment") or {}, run.get("environment") or {}
    differ = [k for k in ENVIRONMENT_KEYS if not a.get(k) or a.get(k) != b.get(k)]
    if differ:
        k = differ[0]
        return False, (
            f"timing not gated: environments differ ({k} {a.get(k)!r} vs "
            f"{b.get(k)!r}); timings compare only on the same machine"
        )
    return True, "timing gated: same environment (" + ", ".join(
        f"{k} {a[k]!r}" for k in ENVIRONMENT_KEYS
    ) + ")"


def compare(
    baseline: dict,
    run: dict,
    tolerances: Tolerances | None = None,
    *,
    match: str = "id",
    baseline_source: str = "",
    run_source: str = "",
) -> GateReport:
    """Compare a run's cases with a baseline's.

    Parameters
    ----------
    baseline, run : dict
        Loaded by :func:`harness.records.results.load_run_or_baseline`.
    match : ``"id"`` or ``"technique"``
        Pair cases by case id (parameters included), or by scene, light and technique.
    """
    if match not in MATCH_MODES:
        raise GateError(f"--match: {match!r} is not one of {', '.join(MATCH_MODES)}")
    tol = tolerances or Tolerances()
    same_env, env_note = environments_match(baseline, run)
    timing_gated = same_env and tol.timing.enabled
    if not tol.timing.enabled:
        env_note = "timing not gated: disabled (--no-timing, or the tolerances file)"
    old_cases, new_cases = _index(baseline["cases"], match), _index(run["cases"], match)
    report = GateReport(run_source, baseline_source, match, [], timing_gated, env_note)
    for key, old in old_cases.items():
        new = new_cases.get(key)
        if new is None:
            report.cases.append(
                CaseComparison(old["id"], old["scene"], "missing", baseline_id=old["id"])
            )
            continue
        report.cases.append(_compare_case(old, new, tol, timing_gated))
    for key, new in new_cases.items():
        if key not in old_cases:
            report.cases.append(CaseComparison(new["id"], new["scene"], "new", run_id=new["id"]))
    hint = match_hint(baseline["cases"], run["cases"], report)
    if hint is not None:
        report.notes.append(hint)
    return report


def match_hint(baseline_cases: list, run_cases: list, report: GateReport) -> str | None:
    """When ``report``'s ``--match`` paired no case at all, the note that says which mode
    would (a sweep run at other parameters has no case id of the baseline's, yet shares
    its scenes, lights and techniques), or that none would and why; else None.

    The verdict is not changed: the baseline's cases are still missing (exit 1).
    """
    if not baseline_cases or not run_cases or any(c.status == "compared" for c in report.cases):
        return None
    for mode in MATCH_MODES:
        if mode == report.match:
            continue
        old, new = _index(baseline_cases, mode), _index(run_cases, mode)
        paired = sum(1 for key in old if key in new)
        if paired:
            command = (
                f"`shadowproof gate {shlex.quote(report.run_source)} --baseline "
                f"{shlex.quote(report.baseline_source)} --match {mode}`"
                if report.run_source and report.baseline_source
                else f"`--match {mode}`"
            )
            return (
                f"no case pairs by {MATCH_KEYS[report.match]}, but {paired} of the "
                f"baseline's {_count(len(old), 'case')} share {MATCH_KEYS[mode]} with "
                f"cases of the run (their parameters differ); to gate those, pair them "
                f"with {command}"
            )
    lights = sorted(
        {(c["scene"], c["light"]) for c in baseline_cases}
        & {(c["scene"], c["light"]) for c in run_cases}
    )
    if not lights:
        return None
    shown = ", ".join(f"{scene}/light{light}" for scene, light in lights[:3])
    return (
        f"no case pairs by any --match mode ({', '.join(MATCH_MODES)}): the runs share "
        f"{_count(len(lights), 'scene light')} ({shown}{', ...' if len(lights) > 3 else ''}) "
        "but no technique on them"
    )


def _metric_finding(name: str, old: dict, new: dict, t) -> MetricFinding:
    """One metric of a case (``new``) against its baseline case (``old``), by the tolerance
    ``t``: missing, new, per part (a list), not comparable, or :func:`compare_metric`."""
    if name not in new["metrics"]:
        return MetricFinding(
            name,
            old["metrics"][name],
            None,
            None,
            "worse" if t.gate else "note",
            "missing from the run",
        )
    if name not in old["metrics"]:
        return MetricFinding(
            name, None, new["metrics"][name], None, "note", "new metric, no baseline"
        )
    o, n = old["metrics"][name], new["metrics"][name]
    if isinstance(o, list) and isinstance(n, list) and len(o) == len(n):
        # One value a part (cascade_error_rate: per cascade): each part is judged, and
        # the case shows the worst part's finding.
        parts = [
            compare_metric(f"{name}[{k}]", a, b, t)
            for k, (a, b) in enumerate(zip(o, n))
            if (a is None or _is_finite(a)) and (b is None or _is_finite(b))
        ]
        if len(parts) == len(o):
            rank = {"worse": 0, "better": 1, "note": 2, "same": 3}
            return (
                min(parts, key=lambda f: rank[f.verdict])
                if parts
                else MetricFinding(name, None, None, None, "same")
            )
    if not (o is None or _is_finite(o)) or not (n is None or _is_finite(n)):
        # Loaded files never get here (harness.records.results checks every metric); a dict
        # built in code might: what cannot be compared fails, it never passes.
        return MetricFinding(
            name,
            None,
            None,
            None,
            "worse",
            f"not a finite number ({o!r} -> {n!r}); cannot be compared",
        )
    return compare_metric(name, o, n, t)


def _compare_case(old: dict, new: dict, tol: Tolerances, timing_gated: bool) -> CaseComparison:
    case = CaseComparison(
        new["id"], new["scene"], "compared", baseline_id=old["id"], run_id=new["id"]
    )
    if old["id"] != new["id"]:
        changed = {
            k: (old.get("params", {}).get(k), v)
            for k, v in (new.get("params") or {}).items()
            if (old.get("params") or {}).get(k) != v
        }
        case.notes.append(
            "paired with baseline case "
            + old["id"]
            + (
                "; parameters changed: "
                + ", ".join(f"{k} {a!r} -> {b!r}" for k, (a, b) in changed.items())
                if changed
                else ""
            )
        )
    for name in sorted(set(old["metrics"]) | set(new["metrics"])):
        t = tol.for_metric(new["scene"], name)
        if t is not None:
            case.metrics.append(_metric_finding(name, old, new, t))
    if timing_gated:
        for name in tol.timing.metrics:
            case.timing.append(
                compare_timing(name, old.get("timing") or {}, new.get("timing") or {}, tol.timing)
            )
    return case


# --------------------------------------------------------------------------- rendering


def _fmt(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, int) or float(value).is_integer() and abs(value) >= 1:
        return f"{value:g}" if abs(value) < 1e7 else f"{value:.4g}"
    return f"{value:.4g}"


def _fmt_change(f: MetricFinding) -> str:
    c = f.change
    return "" if c is None else f"{c:+.4g}"


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def _table_rows(report: GateReport, show_same: bool) -> list[tuple]:
    """The rows of :func:`format_table`: one per case missing or new, per metric and per
    timing check that moved (or every one, with ``show_same``)."""
    rows = []
    for c in report.cases:
        if c.status == "missing":
            rows.append(("WORSE", c.label, "(case)", "present", "missing", "", ""))
            continue
        if c.status == "new":
            rows.append(("new", c.label, "(case)", "absent", "present", "", ""))
            continue
        for f in c.metrics:
            if f.verdict == "same" and not show_same:
                continue
            mark = {"worse": "WORSE", "better": "better", "same": "", "note": "note"}[f.verdict]
            tol = "" if f.threshold is None else f"{f.threshold:.3g}"
            rows.append(
                (
                    mark,
                    c.label,
                    f.metric,
                    _fmt(f.baseline),
                    _fmt(f.run),
                    _fmt_change(f) or f.detail,
                    tol,
                )
            )
        for t in c.timing:
            if t.verdict in ("same", "skipped") and not show_same:
                continue
            mark = {"worse": "WORSE", "better": "better"}.get(t.verdict, "")
            rows.append(
                (
                    mark,
                    c.label,
                    f"timing {t.metric}",
                    _fmt(t.baseline_median),
                    _fmt(t.run_median),
                    t.detail,
                    "rule",
                )
            )
    return rows


def format_table(report: GateReport, *, show_same: bool = False) -> str:
    """A readable fixed-width table: what got worse and better, missing and new cases."""
    lines = [
        f"gate: {report.run_source or 'run'} against baseline "
        f"{report.baseline_source or 'baseline'} (cases matched by {report.match})",
        report.timing_note,
        "",
    ]
    rows = _table_rows(report, show_same)
    head = ("", "case", "metric", "baseline", "run", "change", "tolerance")
    if rows:
        widths = [max(len(r[i]) for r in rows + [head]) for i in range(len(head))]
        widths[5] = min(widths[5], 12)
        fmt = lambda r: "  ".join(  # noqa: E731
            r[i].ljust(widths[i]) if i in (0, 1, 2, 5) else r[i].rjust(widths[i])
            for i in range(len(head))
        ).rstrip()
        lines.append(fmt(head))
        lines.append("-" * len(fmt(head)))
        lines.extend(fmt(r) for r in rows)
    else:
        lines.append("no metric moved beyond its tolerance")
    for c in report.cases:
        lines.extend(f"note: {c.label}: {n}" for n in c.notes)
        lines.extend(
            f"note: {c.label}: timing {t.metric} not gated: {t.detail}"
            for t in c.timing
            if t.verdict == "skipped"
        )
    lines.extend(f"note: {n}" for n in report.notes)
    compared = [c for c in report.cases if c.status == "compared"]
    worse = sum(len(c.worse) for c in compared)
    better = sum(1 for c in compared for f in c.metrics if f.verdict == "better")
    slower = sum(1 for c in compared for t in c.timing if t.verdict == "worse")
    missing = sum(1 for c in report.cases if c.status == "missing")
    new = sum(1 for c in report.cases if c.status == "new")
    lines += [
        "",
        f"{_count(len(compared), 'case')} compared: {_count(worse, 'metric')} worse, "
        f"{better} better, {_count(slower, 'timing')} slower; "
        f"{_count(missing, 'case')} missing, {new} new",
        "result: REGRESSION" if report.regression else "result: no regression",
    ]
    return "\n".join(lines)


def junit_xml(report: GateReport) -> ET.ElementTree:
    """JUnit XML: one testcase per case and per timing check, failures naming the metric."""
    suite = ET.Element("testsuite", name="shadowproof gate")
    counts = {"tests": 0, "failures": 0, "skipped": 0}

    def testcase(name, classname):
        counts["tests"] += 1
        return ET.SubElement(suite, "testcase", name=name, classname=classname)

    for c in report.cases:
        classname = f"shadowproof.gate.{c.scene}"
        tc = testcase(c.label, classname)
        if c.status == "missing":
            counts["failures"] += 1
            ET.SubElement(
                tc,
                "failure",
                type="missing_case",
                message=f"{c.label}: case is in the baseline but missing from the run",
            ).text = f"baseline case {c.baseline_id} disappeared"
            continue
        if c.status == "new":
            counts["skipped"] += 1
            ET.SubElement(tc, "skipped", message=f"{c.label}: new case, no baseline to compare")
            continue
        worse = c.worse
        if worse:
            counts["failures"] += 1
            text = "\n".join(
                f"{c.label}: {f.metric}: baseline {_fmt(f.baseline)}, run {_fmt(f.run)}"
                + (
                    f" (change {_fmt_change(f)}, tolerance {f.threshold:.3g})"
                    if f.threshold is not None
                    else f" ({f.detail})"
                )
                for f in worse
            )
            ET.SubElement(
                tc,
                "failure",
                type="regression",
                message=f"{c.label}: worse: "
                + ", ".join(f"{f.metric} {_fmt(f.baseline)} -> {_fmt(f.run)}" for f in worse),
            ).text = text
        notes = c.notes + [
            f"{f.metric}: {_fmt(f.baseline)} -> {_fmt(f.run)} {f.verdict}"
            for f in c.metrics
            if f.verdict in ("better", "note")
        ]
        if notes:
            ET.SubElement(tc, "system-out").text = "\n".join(notes)
        for t in c.timing:
            tt = testcase(f"{c.label} [timing {t.metric}]", classname)
            if t.verdict == "worse":
                counts["failures"] += 1
                ET.SubElement(
                    tt,
                    "failure",
                    type="timing_regression",
                    message=f"{c.label}: {t.metric} slower: {t.detail}",
                ).text = t.detail
            elif t.verdict == "skipped":
                counts["skipped"] += 1
                ET.SubElement(tt, "skipped", message=t.detail)
            else:
                ET.SubElement(tt, "system-out").text = f"{t.verdict}: {t.detail}"
    if report.notes:
        ET.SubElement(suite, "system-out").text = "\n".join(report.notes)
    for k, v in counts.items():
        suite.set(k, str(v))
    suite.set("errors", "0")
    root = ET.Element(
        "testsuites",
        name="shadowproof gate",
        tests=str(counts["tests"]),
        failures=str(counts["failures"]),
    )
    root.append(suite)
    ET.indent(root)
    return ET.ElementTree(root)


def write_junit(path, report: GateReport) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    junit_xml(report).write(path, encoding="utf-8", xml_declaration=True)
