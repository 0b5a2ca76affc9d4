"""Terminal output of a run: a progress bar on a terminal, one line a case elsewhere."""

from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from shadowproof.harness.records.results import is_software_renderer
from shadowproof.harness.scoring import catalogue
from shadowproof.scenes.model import Effect
from shadowproof.scenes.spelling import value_text

#: Columns of the summary table per effect, from the catalogue: (metric, header, shown as
#: a percentage).
SUMMARY_COLUMNS = {
    effect.name: tuple(
        (name, catalogue.METRICS[name].column, catalogue.METRICS[name].percent)
        for name in effect.summary_columns
    )
    for effect in catalogue.EFFECTS.values()
}
SUMMARY_NOTES = {effect.name: effect.summary_note for effect in catalogue.EFFECTS.values()}

#: The pixel sets the summary's rates are shares of, by the symbol of its "% of" row
#: (harness/scoring/metrics.py, reflection.py, soft.py compute each rate over one of them).
RATE_SETS = {
    "S": "scored pixels",
    "L": "reference-lit pixels",
    "D": "reference-shadowed pixels",
    "D|Dr": "pixels either shadow covers",
    "M": "mirror pixels",
    "S'": "scored reflected points",
    "L'": "reference-lit reflected points",
    "D'": "reference-shadowed reflected points",
    "P": "pixel pairs of consecutive frames",
    "Pe": "of those, pairs near a reference shadow edge",
}
#: Per rate column: the symbol of the pixel set it is a share of, and the metric that
#: counts the pixels it is made of (None: results.json keeps no count of them). A
#: ``reflected_`` variant is the same share of the reflected points' sets
#: (``reflected_<count>``).
RATE_PIXELS = {
    "agreement": ("S", "agreeing"),  # scored_pixels - error_pixels
    "iou": ("D|Dr", None),
    "shadow_recall": ("D", None),
    "acne_rate": ("L", "acne_pixels"),
    "peter_panning_rate": ("D", "peter_panning_pixels"),
    "light_leak_rate": ("D", "light_leak_pixels"),
    "aliasing_rate": ("S", "aliasing_pixels"),
    "misregistration_rate": ("S", "misregistration_pixels"),
    "z_test_fail_rate": ("S", None),
    "reflected_geometry_mismatch_rate": ("M", "reflected_geometry_mismatch_pixels"),
    "flicker_rate": ("P", "flicker_pairs"),
    "shimmer_rate": ("Pe", "shimmer_pairs"),
}
#: Columns an effect's table adds when any of its cases is animated (a sequence of frames).
TEMPORAL_COLUMNS = (("flicker_rate", "flick", True), ("shimmer_rate", "shim", True))


def _rate_pixels(metric: str) -> tuple[str, str | None] | None:
    """``(pixel set, count metric)`` of a rate column (:data:`RATE_PIXELS`), or None."""
    if metric in RATE_PIXELS:
        return RATE_PIXELS[metric]
    prefix = catalogue.REFLECTED_PREFIX
    base = metric[len(prefix) :] if metric.startswith(prefix) else None
    if base in RATE_PIXELS:
        where, count = RATE_PIXELS[base]
        return f"{where}'", None if count is None else prefix + count
    return None


def _pixels_of(metrics: dict, rate: str) -> int | None:
    """How many pixels the rate ``rate`` of a case counts, where results.json says."""
    found = _rate_pixels(rate)
    if found is None or found[1] is None:
        return None
    count = found[1]
    if count.endswith("agreeing"):  # agreement: the scored pixels that are not errors
        prefix = count[: -len("agreeing")]
        scored, errors = metrics.get(prefix + "scored_pixels"), metrics.get(prefix + "error_pixels")
        return None if scored is None or errors is None else scored - errors
    value = metrics.get(count)
    return value if isinstance(value, int) else None


#: Where ``shadowproof report RUN_DIR`` writes the index, under RUN_DIR (the default of
#: ``reports.html.resolve_output``; the harness does not import the report).
REPORT_INDEX = Path("report") / "index.html"


def _cell(value, percent: bool) -> str:
    if value is None:
        return "    -  "
    return f"{100.0 * value:7.2f}" if percent else f"{value:7.4f}"


class RunProgress:
    """The ``progress`` callback of :func:`harness.run.runner.run`."""

    def __init__(self, stream):
        self.stream = stream
        self.tty = stream.isatty()
        self.bar = None

    def __call__(self, kind: str, payload) -> None:
        if kind == "dashboard":
            print(f"dask dashboard: {payload}", file=self.stream, flush=True)
        elif kind == "scenes":
            if self.tty:
                self.bar = tqdm(
                    total=payload, unit="scene", desc="reference", file=self.stream, leave=False
                )
        elif kind == "reference":
            if self.bar is not None:  # counts scenes whose tracing has started
                self.bar.set_postfix_str(payload, refresh=False)
                self.bar.update(1)
            else:
                print(f"reference {payload}", file=self.stream, flush=True)
        elif kind == "frame":  # (scene, frame number from 1, frames): an animated reference
            name, k, frames = payload
            if self.bar is not None:
                self.bar.set_postfix_str(f"{name} frame {k}/{frames}")
            else:
                print(f"reference {name} frame {k}/{frames}", file=self.stream, flush=True)
        elif kind == "plan":
            self.close()
            if self.tty:
                self.bar = tqdm(
                    total=payload, unit="case", desc="cases", file=self.stream, leave=False
                )
        elif kind == "case":
            m = payload["metrics"]
            if self.bar is not None:
                self.bar.set_postfix_str(payload["id"], refresh=False)
                self.bar.update(1)
            else:
                name, header, percent = SUMMARY_COLUMNS.get(
                    payload["effect"], SUMMARY_COLUMNS[Effect.HARD_SHADOWS]
                )[0]
                unit = " %" if percent else ""
                print(
                    f"case {payload['id']}  {header} {_cell(m.get(name), percent).strip()}"
                    f"{unit}  {_ms(payload['timing'].get('technique_gpu_ms'))} ms",
                    file=self.stream,
                    flush=True,
                )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def varying_params(cases: list[dict]) -> dict[str, list[str]]:
    """Per technique, the parameters whose values differ between its cases in this run."""
    values: dict[str, dict[str, set]] = {}
    for c in cases:
        for k, v in c["params"].items():
            values.setdefault(c["technique"], {}).setdefault(k, set()).add(repr(v))
    return {t: [k for k, seen in params.items() if len(seen) > 1] for t, params in values.items()}


def case_label(case: dict, varying: dict[str, list[str]]) -> str:
    """``id`` plus the parameters that tell this case from its siblings."""
    keys = varying.get(case["technique"], [])
    if not keys:
        return case["id"]
    return f"{case['id']} " + ",".join(f"{k}={value_text(case['params'][k])}" for k in keys)


def summary_table(cases: list[dict]) -> str:
    """Fixed-width tables, one per effect: a row a case, GPU time in ms.

    A rate is a share of one of several pixel sets (:data:`RATE_SETS`): the row under the
    header names each column's, and a case's second line counts the pixels behind each
    rate, so that rates over different sets are not read as one scale (a leak rate of 0.70
    % of the shadowed pixels may be 35 pixels, an aliasing rate of 0.54 % of the scored
    ones 1,256).
    """
    varying = varying_params(cases)
    labels = [case_label(c, varying) for c in cases]
    width = max([len(label) for label in labels] + [len("% of")])
    blocks = []
    for effect, columns in SUMMARY_COLUMNS.items():
        rows_of = [(c, label) for c, label in zip(cases, labels) if c["effect"] == effect]
        if not rows_of:
            continue
        if any("flicker_rate" in c["metrics"] for c, _ in rows_of):  # animated cases
            columns = columns + TEMPORAL_COLUMNS
        head = (
            f"{'case':{width}s} {'scored':>8s} "
            + " ".join(f"{h:>7s}" for _, h, _ in columns)
            + f" {'gpu ms':>8s}"
        )
        rows = [head]
        sets = [(_rate_pixels(k) or ("",))[0] if pct else "" for k, _, pct in columns]
        counted = any(_rate_pixels(k) and _rate_pixels(k)[1] for k, _, pct in columns if pct)
        if any(sets):
            rows.append(
                (f"{'% of':{width}s} {'':8s} " + " ".join(f"{w:>7s}" for w in sets)).rstrip()
            )
        rows.append("-" * len(head))
        for c, label in rows_of:
            m = c["metrics"]
            cells = " ".join(_cell(m.get(k), pct) for k, _, pct in columns)
            scored = m.get("scored_pixels", m.get("reflection_pixels", 0))
            rows.append(
                f"{label:{width}s} {scored:8d} {cells} "
                f"{_ms(c['timing'].get('technique_gpu_ms')):>8s}"
            )
            if counted:
                pixels = [_pixels_of(m, k) if pct else None for k, _, pct in columns]
                rows.append(
                    (
                        f"{'  pixels':{width}s} {'':8s} "
                        + " ".join("       " if n is None else f"{n:7d}" for n in pixels)
                    ).rstrip()
                )
        rows.append(f"({effect}: {SUMMARY_NOTES[effect]})")
        used = [w for w in RATE_SETS if w in sets]
        if used:
            rows.append(
                "(% of: "
                + ", ".join(f"{w} {RATE_SETS[w]}" for w in used)
                + ("; a case's second line: the pixels each rate counts" if counted else "")
                + ")"
            )
        blocks.append("\n".join(rows))
    return "\n\n".join(blocks)


def count(n: int, noun: str) -> str:
    """``1 case``, ``2 cases``: a count and its noun, singular for one."""
    return f"{n} {noun}" + ("" if n == 1 else "s")


def _ms(value) -> str:
    """A GPU time for the summary: ``-`` where none could be read."""
    return "-" if value is None else f"{value:.2f}"


def unreliable_timing_note(cases: list[dict]) -> str | None:
    """One warning line for every case whose GPU timing could not be judged, or None."""
    unreliable = [
        c["id"] for c in cases if (c.get("timing") or {}).get("gpu_timing_reliable") is False
    ]
    if not unreliable:
        return None
    shown = ", ".join(unreliable[:3]) + (
        f" and {len(unreliable) - 3} more" if len(unreliable) > 3 else ""
    )
    return (
        f"warning: the GL timer read implausibly (more than the wall clock) in "
        f"{count(len(unreliable), 'case')} ({shown}); their GPU times are left out (the wall "
        "clock is kept; see each case's timing.gpu_timing_note), and the gate and pareto "
        "do not judge them"
    )


def software_renderer_note(environment: dict) -> str | None:
    """The summary's line saying that timings come from a software rasteriser, when the
    run's ``gl_renderer`` is one (:func:`~harness.records.results.is_software_renderer`);
    None on a GPU."""
    renderer = str(environment.get("gl_renderer", ""))
    if not is_software_renderer(renderer):
        return None
    return (
        f"timings: GL ran on a software rasteriser ({renderer}) on the CPU, not on a GPU; "
        "they rank techniques on this machine only, not as a GPU would"
    )


def closing_lines(results: dict, out: Path) -> list[str]:
    """The lines ``shadowproof run`` ends with after the summary table: the
    software-rasteriser note and the unreliable-timing warning (when they apply) and where
    results.json went."""
    out = Path(out)
    lines = [note] if (note := software_renderer_note(results.get("environment", {}))) else []
    if (note := unreliable_timing_note(results["cases"])) is not None:
        lines.append(note)
    lines.append(f"wrote {out / 'results.json'} ({count(len(results['cases']), 'case')})")
    return lines


def report_line(out: Path, *, written: bool, terminal: bool = False) -> str:
    """The run's last line: where the report is when ``--report`` wrote it (a ``file://``
    address on a terminal, which opens on a click there), else the command that writes it
    and where it will be."""
    index = Path(out) / REPORT_INDEX
    if written:
        return f"report: {index.resolve().as_uri() if terminal else index}"
    return f"report: `shadowproof report {out}` writes {index} (or run with --report)"
