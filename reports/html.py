"""The HTML report of a run: a self-contained folder that opens from disk with no network.

Rendered only from a run directory's files (``results.json`` and the artifacts it names),
never from live objects::

    <out>/index.html          overview (scenes by configurations, each case coloured on
                              its effect's scale), accuracy against time with the Pareto
                              fronts, baseline
    <out>/cases/<n>.html      one page a case: the comparison viewer, its effect's legend,
                              metrics, timing
    <out>/img/...             PNG images: visibility, error images, plots (soft shadows:
                              the error's histogram, the reference's standard error)
    <out>/static/...          the stylesheet and the viewer's script (plain JS)

Every text that comes from a scene file or a results file goes through Jinja2 with
autoescaping on; file names in the folder are made from case numbers, never from names.
The folder is written fresh beside its destination and moved into place when complete
(:func:`prepare_output`, :func:`publish`), so nothing is ever written through what an
earlier report folder holds, and a reader sees the old report or the new one.
"""

from __future__ import annotations

import errno
import math
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shadowproof.harness.compare import pareto
from shadowproof.harness.records.images import read_image, write_png
from shadowproof.harness.records.results import (
    artifact_path,
    load_run_or_baseline,
    output_path,
    read_results,
)
from shadowproof.harness.scoring import catalogue
from shadowproof.harness.scoring.error_classes import ERROR_CLASS_COLOURS
from shadowproof.harness.scoring.reflection import REFLECTED_GEOMETRY_MISMATCH_COLOUR
from shadowproof.harness.scoring.soft import ERROR_IMAGE_FULL_SCALE
from shadowproof.scenes.errors import UserError
from shadowproof.scenes.files import fresh_folder, remove_dead_temporary_folders
from shadowproof.scenes.model import Effect
from shadowproof.scenes.spelling import figure_text, value_text

from . import where
from .colour_bars import MISSED_GREY, ColourBars, visibility_grey
from .front_plot import front_svg

TEMPLATE_DIR = Path(__file__).with_name("templates")
STATIC_DIR = Path(__file__).with_name("static")

#: Written into every report folder; a folder holding it may be cleared and rebuilt.
MARKER = ".shadowproof-report"

#: Each case's overview colour is its effect's colour scale (``catalogue.EFFECTS``); an
#: effect the catalogue does not know is coloured like hard shadows.
FALLBACK_EFFECT = catalogue.HARD

#: The soft-shadow error image (``harness.scoring.soft.signed_difference_image``) draws every scored
#: pixel with one channel at full intensity (white, or red or blue towards a saturated
#: end); unscored surfaces are mid grey and missed pixels black. The report finds the scored
#: pixels of a run's error image by this channel.
SCORED_CHANNEL = 255
#: Bins of the signed soft-shadow error's histogram over [-full scale, +full scale].
HISTOGRAM_BINS = 51

#: Plot size in inches and resolution: 600 x 390 pixels, legible at half a page width.
PLOT_SIZE_IN = (6.25, 4.0625)
PLOT_DPI = 96


class ReportError(UserError):
    """A report that cannot be built: a bad output path, or missing artifacts."""


def _import_jinja():
    try:
        import jinja2
    except ImportError:  # pragma: no cover - a dependency of the package
        raise ReportError("the report needs Jinja2: pip install jinja2") from None
    return jinja2


@dataclass(frozen=True)
class ReportSummary:
    """What :func:`build_report` wrote."""

    index: Path
    pages: int
    images: int
    bytes: int
    seconds: float


def resolve_output(run_dir: Path, output: Path | None) -> Path:
    """The index file a report goes to: ``output`` if it ends in .html, else ``output/index.html``."""
    if output is None:
        return Path(run_dir) / "report" / "index.html"
    output = Path(output)
    return output if output.suffix.lower() in (".html", ".htm") else output / "index.html"


# --- formatting ---------------------------------------------------------------------------


def format_metric(name: str, value) -> str:
    """A metric value for a table: shares of pixels (the catalogue's ``percent``) in percent,
    distances and times with 2-4 digits."""
    if value is None:
        return "–"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    if catalogue.is_percent(name):
        return f"{100.0 * value:.3f} %"
    if isinstance(value, int):
        return f"{value:d}"
    return f"{value:.4g}"


def format_delta(name: str, delta) -> str:
    if delta is None:
        return ""
    if catalogue.is_percent(name):
        return f"{100.0 * delta:+.3f} pp"
    if isinstance(delta, int):
        return f"{delta:+d}"
    return f"{delta:+.4g}"


def effect_of(name: str | None) -> catalogue.Effect:
    """The catalogue's :class:`~harness.scoring.catalogue.Effect` of a case's ``effect``."""
    return catalogue.EFFECTS.get(name or FALLBACK_EFFECT, catalogue.EFFECTS[FALLBACK_EFFECT])


def error_bucket(error, edges: tuple[float, ...]) -> str:
    """CSS class of the overview cell for an error (lower is better) on a colour scale's
    ``edges``; ``na`` for none."""
    if error is None or not math.isfinite(error):
        return "na"
    for k, edge in enumerate(edges):
        if error <= edge:
            return f"e{k}"
    return f"e{len(edges)}"


def cell_error(metrics: dict, effect: catalogue.Effect) -> float | None:
    """The error that colours a case's cell: the largest error of its effect's colour-scale
    metrics (``1 - value`` where higher is better); None when it has none of them."""
    errors = [
        pareto.error_of(name, metrics[name])
        for name in effect.colour_scale.metrics
        if _number(metrics.get(name)) is not None
    ]
    return max(errors) if errors else None


def colour_legends(effects) -> list[dict]:
    """Per effect (catalogue order), the overview legend: what the colour is and the text of
    each colour class."""
    legends = []
    for effect in catalogue.EFFECTS.values():
        if effect.name not in effects:
            continue
        edges = effect.colour_scale.edges
        classes = [(f"e{k}", "0" if edge == 0 else f"≤ {edge:g}") for k, edge in enumerate(edges)]
        classes.append((f"e{len(edges)}", f"> {edges[-1]:g}"))
        legends.append(
            {"effect": effect.name, "label": effect.colour_scale.label, "classes": classes}
        )
    return legends


def _judge(metric: str, delta) -> str:
    """``better``, ``worse`` or ``same`` for a change of a metric (counts: ``""``)."""
    direction = catalogue.direction(metric)
    if delta is None or direction is None:
        return ""
    if delta == 0:
        return "same"
    return "better" if (delta > 0) == (direction == "higher") else "worse"


def _number(value):
    return value if isinstance(value, (int, float)) and not isinstance(value, bool) else None


# --- images -------------------------------------------------------------------------------


def visibility_png(exr: Path, png: Path, shown_where: Path | None = None) -> tuple[int, int]:
    """Write a greyscale PNG of a single-channel visibility EXR; return its (width, height).

    Visibility 0 .. 1 maps to greys by :func:`~reports.colour_bars.visibility_grey`; NaN (the
    primary ray missed) to :data:`MISSED_GREY`, and so do the pixels where the EXR
    ``shown_where`` is NaN, when it is given.
    """
    pixels = read_image(exr)[..., 0]
    missed = ~np.isfinite(pixels)
    if shown_where is not None:
        missed |= ~np.isfinite(read_image(shown_where)[..., 0])
    grey = visibility_grey(np.nan_to_num(pixels, nan=0.0))
    grey[missed] = MISSED_GREY
    write_png(png, grey)
    return grey.shape[1], grey.shape[0]


class _Images:
    """Converts and copies a run's artifacts into ``img/``, each source once."""

    def __init__(self, run_dir: Path, out_dir: Path):
        self.run_dir, self.out_dir = run_dir, out_dir
        self.done: dict[Path, tuple[str, tuple[int, int]]] = {}
        self.count = 0
        # What the case pages' figures share (reports.where: each scene light's shaded
        # view), and the colour bars, each written once.
        self.memo: dict = {}
        self.bars = ColourBars(out_dir)
        self._targets: set[str] = set()

    def _target(self, name: str) -> str:
        """``img/<name>.png``, or with a number added where another source took that name
        (an animated case's own reference images beside its scene's shared ones)."""
        target, number = f"img/{name}.png", 1
        while target in self._targets:
            number += 1
            target = f"img/{name}-{number}.png"
        self._targets.add(target)
        return target

    def source(self, relative: str) -> Path:
        # Inside the run folder, no symlink, a regular file of bounded size (or ResultsError).
        return artifact_path(self.run_dir, relative)

    def visibility(
        self, relative: str, name: str, shown_where: str | None = None
    ) -> tuple[str, tuple[int, int]]:
        source = self.source(relative)
        if source not in self.done:
            target = self._target(name)
            size = visibility_png(
                source,
                output_path(self.out_dir, target),
                self.source(shown_where) if shown_where else None,
            )
            self.done[source] = (target, size)
            self.count += 1
        return self.done[source]

    def derived(self, sources: tuple[str, ...], name: str, make) -> str:
        """``img/<name>.png`` made by ``make(source paths, target path)``, once per sources."""
        paths = tuple(self.source(relative) for relative in sources)
        if paths not in self.done:
            target = self._target(name)
            make(*paths, output_path(self.out_dir, target))
            self.done[paths] = (target, (0, 0))
            self.count += 1
        return self.done[paths][0]

    def copy(self, relative: str, name: str) -> str:
        source = self.source(relative)
        if source not in self.done:
            target = self._target(name)
            destination = output_path(self.out_dir, target)
            destination.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, destination)
            self.done[source] = (target, (0, 0))
            self.count += 1
        return self.done[source][0]


# --- plots --------------------------------------------------------------------------------


def _axis_label(metric: str) -> str:
    if catalogue.direction(metric) == catalogue.HIGHER:
        return f"error: 1 - {metric}"
    return f"error: {metric}"


#: Per-frame curves an animated case page plots, when its sequence has them.
SEQUENCE_CURVES = (
    "agreement",
    "aliasing_rate",
    "acne_rate",
    "light_leak_rate",
    "peter_panning_rate",
    "cascade_seam_error_rate",
    "misregistration_rate",
)


def plot_sequence(sequence: dict, path: Path) -> None:
    """Per-frame error rates of an animated case (1 − agreement and each class that is not
    0 throughout), one line each, against the frame number."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    per_frame = sequence.get("metrics", {})
    with matplotlib.rc_context({"text.parse_math": False, "font.size": 8}):
        fig = Figure(figsize=PLOT_SIZE_IN, dpi=PLOT_DPI)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        for name in SEQUENCE_CURVES:
            values = per_frame.get(name)
            if not isinstance(values, list) or not values:
                continue
            ys = [None if v is None else (1.0 - v if name == "agreement" else v) for v in values]
            if all(y in (None, 0.0) for y in ys):
                continue
            label = "1 − agreement" if name == "agreement" else name
            ax.plot(
                range(len(ys)),
                [np.nan if y is None else y for y in ys],
                marker=".",
                lw=1,
                label=label,
            )
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("frame")
        ax.set_ylabel("share of scored pixels")
        ax.set_title("per-frame errors")
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(path)


def plot_front(front: pareto.Front, path: Path, colours: dict[str, str]) -> dict[str, tuple]:
    """Plot error against GPU time for one group, the front drawn as a staircase, as an
    SVG file at ``path`` (:func:`reports.front_plot.front_svg`, no matplotlib: a report
    draws one a scene light and metric).

    Horizontal bars span the fastest to the slowest timed repetition; the median is the
    marker.

    Returns
    -------
    positions : dict[str, (float, float)]
        Per case id, where its marker lies in the image, as percentages of the image's
        width and height from the top left (a case page rings its own case there).
    """
    svg, positions = front_svg(front, colours, _axis_label(front.metric))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(svg, encoding="utf-8")
    return positions


def scored_by_error_image(error_png: Path) -> np.ndarray:
    """(H, W) bool: the scored pixels of a soft-shadow error image (:data:`SCORED_CHANNEL`)."""
    rgb = np.rint(read_image(error_png)[..., :3] * 255.0).astype(np.int32)
    return (rgb == SCORED_CHANNEL).any(axis=-1)


def signed_error(reference_exr: Path, technique_exr: Path, error_png: Path) -> np.ndarray:
    """(N,) float64: ``R - V`` (technique minus reference visibility) over the scored pixels."""
    v = read_image(reference_exr)[..., 0].astype(np.float64)
    r = read_image(technique_exr)[..., 0].astype(np.float64)
    scored = scored_by_error_image(error_png) & np.isfinite(v) & np.isfinite(r)
    return (r - v)[scored]


def _figure(size=PLOT_SIZE_IN):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=PLOT_DPI)
    FigureCanvasAgg(fig)
    return fig


def _plot_style():
    import matplotlib

    return matplotlib.rc_context(
        {"text.parse_math": False, "font.size": 8, "svg.hashsalt": "shadowproof"}
    )


def plot_error_histogram(
    reference_exr: Path, technique_exr: Path, error_png: Path, path: Path
) -> None:
    """Histogram of the signed soft-shadow error ``R - V`` over the scored pixels, bars in
    the error image's colours (blue too dark, red too bright), errors beyond the full scale
    in the end bins, pixel counts on a log axis."""
    from matplotlib.colors import LinearSegmentedColormap
    from matplotlib.ticker import FuncFormatter

    diff = signed_error(reference_exr, technique_exr, error_png)
    edges = np.linspace(-ERROR_IMAGE_FULL_SCALE, ERROR_IMAGE_FULL_SCALE, HISTOGRAM_BINS + 1)
    counts, _ = np.histogram(np.clip(diff, edges[0], edges[-1]), bins=edges)
    centres = 0.5 * (edges[:-1] + edges[1:])
    signed = LinearSegmentedColormap.from_list("signed", ["#0000ff", "#ffffff", "#ff0000"])
    with _plot_style():
        fig = _figure()
        ax = fig.add_subplot()
        ax.bar(
            centres,
            counts,
            width=edges[1] - edges[0],
            edgecolor="#555555",
            linewidth=0.4,
            color=signed(0.5 + centres / (2 * ERROR_IMAGE_FULL_SCALE)),
        )
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(FuncFormatter(lambda count, _: f"{count:g}"))
        ax.set_xlim(edges[0], edges[-1])
        ax.set_xlabel(
            f"technique − reference visibility (end bins: beyond ±{ERROR_IMAGE_FULL_SCALE:g})"
        )
        ax.set_ylabel("scored pixels")
        mae = float(np.abs(diff).mean()) if diff.size else float("nan")
        ax.set_title(
            f"signed visibility error over {diff.size} scored pixels: mean |R − V| {mae:.4g}"
        )
        ax.grid(True, lw=0.3, alpha=0.6)
        fig.subplots_adjust(left=0.11, right=0.97, bottom=0.12, top=0.92)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, format="png")


def plot_standard_error(stderr_exr: Path, visibility_exr: Path, path: Path) -> None:
    """The reference's standard error ``s`` per pixel with its colour bar; black where the
    camera ray missed."""
    s = read_image(stderr_exr)[..., 0].astype(np.float64)
    missed = ~np.isfinite(read_image(visibility_exr)[..., 0])
    shown = np.ma.masked_where(missed | ~np.isfinite(s), s)
    top = float(shown.max()) if shown.count() else 0.0
    with _plot_style():
        fig = _figure()
        ax = fig.add_subplot()
        ax.set_facecolor("black")
        image = ax.imshow(shown, cmap="viridis", vmin=0.0, vmax=top or 1.0, interpolation="nearest")
        ax.set_xticks([])
        ax.set_yticks([])
        fig.colorbar(image, ax=ax, label="standard error of the reference visibility")
        ax.set_title(f"reference standard error per pixel (largest {top:.3g}; black: missed)")
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, format="png")


def _varies(front: pareto.Front) -> bool:
    return len({p.error for p in front.points}) > 1


# --- the report ---------------------------------------------------------------------------


def _technique_colours(cases) -> dict[str, str]:
    palette = (
        "#1f77b4",
        "#ff7f0e",
        "#2ca02c",
        "#9467bd",
        "#8c564b",
        "#e377c2",
        "#7f7f7f",
        "#bcbd22",
        "#17becf",
    )
    techniques = dict.fromkeys(c["technique"] for c in cases)
    return {t: palette[k % len(palette)] for k, t in enumerate(techniques)}


def _what_it_is(name: str, value) -> str:
    """A metric row's kind: which way is better, else a count (a whole number) or a
    diagnostic in its unit (``shadow_offset_px``, ``z_test_critical``): neither is gated."""
    direction = catalogue.direction(name)
    if direction is not None:
        return f"{direction} is better"
    if isinstance(value, int) and not isinstance(value, bool):
        return "count"
    entry = catalogue.get(name)
    return f"diagnostic, {entry.unit}" if entry is not None else "diagnostic"


def _metric_rows(case: dict, base_case: dict | None) -> list[dict]:
    rows = []
    base_metrics = base_case.get("metrics", {}) if base_case else {}
    for name, value in case["metrics"].items():
        base = base_metrics.get(name)
        delta = None
        if _number(value) is not None and _number(base) is not None:
            delta = value - base
        rows.append(
            {
                "name": name,
                "value": format_metric(name, value),
                "direction": _what_it_is(name, value),
                "baseline": format_metric(name, base) if base_case else None,
                "delta": format_delta(name, delta),
                "judge": _judge(name, delta),
            }
        )
    return rows


def _timing_rows(case: dict, base_case: dict | None) -> list[dict]:
    base = base_case.get("timing", {}) if base_case else {}
    rows = []
    for name, value in case.get("timing", {}).items():
        shown = f"{value:.3f}" if isinstance(value, float) else str(value)
        base_value = base.get(name)
        delta = ""
        if _number(value) is not None and _number(base_value) is not None and name != "repetitions":
            delta = f"{value - base_value:+.3f}"
        rows.append(
            {
                "name": name,
                "value": shown,
                "baseline": (
                    f"{base_value:.3f}"
                    if isinstance(base_value, float)
                    else ("–" if base_value is None else str(base_value))
                )
                if base_case
                else None,
                "delta": delta,
            }
        )
    return rows


#: Ray counters summed per scene in "what was simulated" (per light, counted once).
SIMULATED_COUNTERS = (
    "primary_rays",
    "shadow_rays",
    "area_light_samples",
    "reflection_rays",
    "reflected_shadow_rays",
)


def simulated(results: dict) -> list[dict]:
    """Per scene: the effects it simulated and the rays traced for them.

    Primary and reflection rays are per frame (the largest count a case reports); shadow
    rays and area-light samples are per light (each light counted once).
    """
    rows = {}
    for name, info in results.get("scenes", {}).items():
        rows[name] = {
            "scene": name,
            "effects": info.get("effects", []),
            "cache": info.get("reference_cache"),
            "cases": 0,
            "per_light": {},
            "per_frame": {},
        }
    for case in results["cases"]:
        row = rows.setdefault(
            case["scene"],
            {
                "scene": case["scene"],
                "effects": [],
                "cache": None,
                "cases": 0,
                "per_light": {},
                "per_frame": {},
            },
        )
        row["cases"] += 1
        counters = case.get("counters", {})
        for key in SIMULATED_COUNTERS:
            value = counters.get(key) or 0
            if key in ("primary_rays", "reflection_rays"):
                row["per_frame"][key] = max(row["per_frame"].get(key, 0), value)
            else:
                slot = row["per_light"].setdefault(case["light"], {})
                slot[key] = max(slot.get(key, 0), value)
    out = []
    for row in rows.values():
        totals = dict(row["per_frame"])
        for slot in row["per_light"].values():
            for key, value in slot.items():
                totals[key] = totals.get(key, 0) + value
        out.append(
            {
                "scene": row["scene"],
                "effects": row["effects"],
                "cache": row["cache"],
                "cases": row["cases"],
                "counters": {k: totals.get(k, 0) for k in SIMULATED_COUNTERS},
            }
        )
    return out


#: A finished report moves into place by renaming its folder; another report finishing
#: into the same folder at that instant makes a rename fail, and it is tried again.
PUBLISH_ATTEMPTS = 5


def report_folder(out_dir: Path) -> Path:
    """The folder a report replaces: ``out_dir``, or where it points when it is a symlink
    (the user named it: the link stays and points at the new report)."""
    return out_dir.resolve() if out_dir.is_symlink() else out_dir


def _within(path: Path, folder: Path) -> bool:
    path, folder = path.resolve(), folder.resolve()
    return path == folder or folder in path.parents


def _refuse_links(out_dir: Path, index: Path) -> None:
    """Refuse a symlink where the report writes in ``out_dir``: the index, the marker, and
    anything under ``cases/``, ``img/`` and ``static/`` (the folder is replaced, not written
    through, but a link there says the folder is not what an earlier report left)."""
    for sub in ("cases", "img", "img/plots", "static", MARKER, index.name):
        output_path(out_dir, sub)
    for sub in ("cases", "img", "static"):
        for root, dirs, files in os.walk(out_dir / sub):
            for name in dirs + files:
                output_path(out_dir, Path(root).relative_to(out_dir) / name)


def prepare_output(run_dir: Path, index: Path, *, keep=()) -> Path:
    """Check where the report goes and lay out a fresh folder to write it into.

    The report is written into a new temporary folder beside its destination (``index``'s
    parent) and moved into place when it is complete (:func:`publish`): a reader never
    sees half a report, and a failure leaves the earlier one as it was. The destination
    is replaced as a whole, so it must be new, empty, or a folder an earlier report wrote
    (it holds the :data:`MARKER`).

    Returns the fresh folder, holding ``cases/``, ``img/plots/``, ``static/`` (the
    stylesheet and the viewer's script) and the :data:`MARKER`.

    Raises
    ------
    ReportError
        When the destination is the run directory itself, holds the run (or a folder in
        ``keep``), is not a folder, or is a folder of other files.
    OutputPathError
        A symlink in the destination where the report writes.
    """
    out_dir = index.parent
    if out_dir.resolve() == run_dir.resolve():
        raise ReportError(
            f"-o: {index}: the report must go into its own folder, not the run "
            f"directory itself; try -o {run_dir / 'report'}"
        )
    if os.path.lexists(out_dir) and not out_dir.is_dir():
        raise ReportError(f"-o: {out_dir}: exists and is not a folder")
    destination = report_folder(out_dir)
    for folder in (run_dir, *keep):
        if _within(Path(folder), destination):
            raise ReportError(
                f"-o: {out_dir}: holds {folder}; the report replaces its folder as a "
                "whole, so it must not hold the run or the baseline"
            )
    if destination.is_dir():
        _refuse_links(out_dir, index)
        if any(destination.iterdir()) and not (destination / MARKER).is_file():
            raise ReportError(
                f"-o: {out_dir}: a folder of other files (no {MARKER} of an earlier "
                "report in it); the report replaces its folder as a whole: choose a new "
                "or empty folder"
            )
    destination.parent.mkdir(parents=True, exist_ok=True)
    # An earlier report killed mid-write (kill -9) left its folder, or the earlier one set
    # aside by publish; their writers have ended, so they go now.
    remove_dead_temporary_folders(destination.parent, f".{destination.name}-")
    work = fresh_folder(destination.parent, f".{destination.name}-")
    try:
        for sub in ("cases", "img/plots", "static"):
            (work / sub).mkdir(parents=True)
        (work / MARKER).write_text("written by `shadowproof report`; safe to delete\n")
        for asset in STATIC_DIR.iterdir():
            if asset.is_file():
                shutil.copyfile(asset, work / "static" / asset.name)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return work


def publish(work: Path, destination: Path) -> None:
    """Move the finished report in ``work`` to ``destination``, replacing what is there.

    The earlier report is renamed aside, the new one renamed into place, the earlier one
    removed: ``destination`` holds a whole report at every instant but the one between
    the two renames. Should the second rename fail, the earlier report is put back.
    """
    for _ in range(PUBLISH_ATTEMPTS):
        aside = None
        if os.path.lexists(destination):
            aside = fresh_folder(destination.parent, f".{destination.name}-old-")
            try:
                os.replace(destination, aside)  # a folder onto an empty one
            except FileNotFoundError:  # another report moved it first
                aside.rmdir()
                aside = None
        try:
            os.rename(work, destination)
        except OSError as exc:
            if exc.errno in (errno.ENOTEMPTY, errno.EEXIST):
                # Another report moved into place between the renames: this one replaces
                # it on the next try (the report that finishes last stays).
                if aside is not None:
                    shutil.rmtree(aside, ignore_errors=True)
                continue
            if aside is not None:
                os.replace(aside, destination)
            raise
        if aside is not None:
            shutil.rmtree(aside, ignore_errors=True)
        return
    raise ReportError(f"{destination}: other reports kept moving into this folder; try again")


def _identity(path: Path):
    """What tells one version of a file from another: a new results.json is renamed
    into place (a new inode), an edited one changes size or time. None: no such file."""
    try:
        info = os.stat(path)
    except OSError:
        return None
    return (info.st_dev, info.st_ino, info.st_size, info.st_mtime_ns)


def template_environment():
    """The Jinja2 environment of the templates: autoescaping on, undefined names an error."""
    jinja2 = _import_jinja()
    environment = jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATE_DIR),
        autoescape=jinja2.select_autoescape(["html", "j2"], default_for_string=True, default=True),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    # Values as users write them: a parameter as typed, a recorded figure to read.
    environment.filters.update(typed=value_text, figure=figure_text)
    return environment


def lead_metric(metrics: list[str]) -> str | None:
    """The first metric of the accuracy-against-time selector after each effect's own:
    :data:`pareto.DEFAULT_METRIC` when the run reports it, else the run's first error metric
    (None: none at all). Cells and case pages lead with their effect's primary metric."""
    if pareto.DEFAULT_METRIC in metrics:
        return pareto.DEFAULT_METRIC
    return metrics[0] if metrics else None


def front_groups(
    results: dict, metrics: list[str], out_dir: Path, colours: dict[str, str], progress=None
) -> tuple[dict, int]:
    """The fronts of every error metric per (scene, light, effect), plotted where the
    metric tells configurations apart (``progress``: as :func:`build_report`'s, a step a
    metric).

    Returns
    -------
    groups : dict
        Per (scene, light, effect): its ``index`` (in first-seen order) and, per metric,
        the front, its plot (relative to ``out_dir``; None when every point has the same
        error), the marker positions and the constant value when there is no plot.
    plots : int
        The number of plots written.
    """
    progress = progress or (lambda kind, payload: None)
    progress("stage", ("plots", len(metrics)))
    groups: dict[tuple, dict] = {}
    plots = 0
    for m_index, metric in enumerate(metrics):
        progress("step", metric)
        for front in pareto.pareto_fronts(results, metric):
            key = (front.scene, front.light, front.effect)
            group = groups.setdefault(
                key,
                {
                    "scene": front.scene,
                    "light": front.light,
                    "effect": front.effect,
                    "index": len(groups),
                    "by_metric": {},
                },
            )
            entry = {
                "metric": metric,
                "front": front,
                "plot": None,
                "positions": {},
                "constant": None
                if _varies(front)
                else (front.points[0].value if front.points else None),
                "axis": _axis_label(metric),
            }
            if _varies(front):
                target = f"img/plots/g{group['index']}-m{m_index}.svg"
                entry["positions"] = plot_front(front, out_dir / target, colours)
                entry["plot"] = target
                plots += 1
            group["by_metric"][metric] = entry
    return groups, plots


def baseline_image(base_case: dict, baseline: Path, target: Path) -> bool:
    """Write the baseline run's technique visibility of a case as a PNG at ``target``.

    A baseline file (``gate --update-baseline``) keeps no artifacts, a run does; returns
    whether there was an image to write.
    """
    base_dir = Path(baseline)
    base_dir = base_dir.parent if base_dir.is_file() else base_dir
    relative = base_case.get("artifacts", {}).get("technique_visibility")
    if not relative or not (base_dir / relative).exists():
        return False
    visibility_png(artifact_path(base_dir, relative), target)
    return True


#: The error image of a case, per effect: what its pixels mean, named in the page's legend.
ERROR_IMAGE_TYPES = {
    catalogue.HARD: "error-classes",
    catalogue.SOFT: "signed-difference",
    catalogue.REFLECTIONS: "reflection-classes",
}


#: The error image's button and caption, per type.
ERROR_IMAGE_NAMES = {
    "error-classes": "Error classes",
    "signed-difference": "Signed error",
    "reflection-classes": "Reflection errors",
}


def _short(metric: str) -> str:
    """A metric's name in an overview cell: its summary-table header, else its name."""
    entry = catalogue.get(metric)
    return entry.column if entry is not None and entry.column else metric


def _soft_shadow_images(n: int, arts: dict, group_index: int, images: "_Images") -> dict:
    """A soft-shadow case's histogram of its signed error and the reference's
    standard-error image (where the run wrote one)."""
    extra = {}
    extra["histogram"] = images.derived(
        (arts["reference_visibility"], arts["technique_visibility"], arts["error_classes"]),
        f"c{n}-histogram",
        plot_error_histogram,
    )
    if "reference_stderr" in arts:  # runs before the artifact existed have none
        extra["stderr"] = images.derived(
            (arts["reference_stderr"], arts["reference_visibility"]),
            f"s{group_index}-stderr",
            plot_standard_error,
        )
    return extra


def case_view(
    n: int,
    case: dict,
    *,
    group_index: int,
    images: "_Images",
    varying: dict,
    base_case: dict | None,
    base_png: str | None,
    description: str,
    figures,
) -> dict:
    """What the templates show of case number ``n``; its images converted into ``img/``
    (``figures(n)``: its shaded view and worst regions, :func:`reports.where.case_figures`,
    asked for after its own images, whose errors come first).

    The case leads with its effect's primary metric, is coloured on its effect's scale and
    shows its effect's error image and legend; a soft-shadow case adds the histogram of its
    signed error and the reference's standard-error image.
    """
    arts = case["artifacts"]
    effect = effect_of(case.get("effect"))
    key = (case["scene"], case["light"], case.get("effect", FALLBACK_EFFECT))
    # Reflection cases compare what the mirrors show: the reflected visibility.
    shown = "reflected_visibility" if "reference_reflected_visibility" in arts else "visibility"
    prefix = f"s{group_index}-reflected" if shown != "visibility" else f"s{group_index}"
    ref_png, size = images.visibility(arts[f"reference_{shown}"], f"{prefix}-reference")
    # A technique writes a reflected visibility wherever it draws, also where the mirror ray
    # escapes (nothing to reflect): shown only where the reference's mirror ray hits, like
    # the reference's layer. A wrong reflected surface is the error image's orange.
    tech_png, _ = images.visibility(
        arts[f"technique_{shown}"],
        f"c{n}-technique",
        arts[f"reference_{shown}"] if shown != "visibility" else None,
    )
    err_png = images.copy(arts["error_classes"], f"c{n}-errors")
    extra = (
        _soft_shadow_images(n, arts, group_index, images) if effect.name == catalogue.SOFT else {}
    )
    animation = animation_view(n, case, images, base_case)
    error_image = ERROR_IMAGE_TYPES.get(effect.name, "error-classes")
    where_figures = figures(n)
    images.count += where_figures["files"]
    metrics = case["metrics"]
    primary = effect.primary_metric
    error = cell_error(metrics, effect)
    return {
        "n": n,
        "id": case["id"],
        "scene": case["scene"],
        "light": case["light"],
        "effect": key[2],
        "technique": case["technique"],
        "label": pareto.config_label(case, varying),
        "params": case.get("params", {}),
        "light_type": case.get("light_type", ""),
        "href": f"cases/{n}.html",
        "key": key,
        "primary": primary,
        "value": format_metric(primary, metrics.get(primary)),
        "second": [(m, _short(m), format_metric(m, metrics.get(m))) for m in effect.cell_metrics],
        "plot_metric": effect.plotted_metric,
        "error": error,
        "bucket": error_bucket(error, effect.colour_scale.edges),
        "error_image": error_image,
        "where": where_figures,
        "bars": case_bars(case, images.bars, reflected=shown != "visibility"),
        "layers": "reflected visibility" if shown != "visibility" else "visibility",
        # An outside renderer's case (``shadowproof score``) has no GPU time.
        "gpu_ms": case["timing"].get("technique_gpu_ms"),
        "images": {
            "reference": ref_png,
            "technique": tech_png,
            "errors": err_png,
            "baseline": base_png,
            **extra,
        },
        "size": size,
        "metric_rows": _metric_rows(case, base_case),
        "timing_rows": _timing_rows(case, base_case),
        "diagnostics": case.get("diagnostics", {}),
        "counters": case.get("counters", {}),
        "has_baseline": base_case is not None,
        "description": description,
        "animation": animation,
    }


def case_bars(case: dict, bars: ColourBars, *, reflected: bool) -> dict:
    """The colour bars of a case page's continuous images, by what they explain: the
    shaded view, the visibility layers, and for an animated case its flicker heat and
    cascade index."""
    arts = case["artifacts"]
    out = {"shading": where.shading_bar(bars), "visibility": bars.visibility(reflected)}
    if "flicker_heat" in arts:
        out["flicker"] = bars.flicker()
    frames = arts.get("frames")
    if isinstance(frames, dict) and frames.get("cascade_index"):
        count = case.get("diagnostics", {}).get("cascades")
        out["cascades"] = bars.cascades(count if isinstance(count, int) else 1)
    return out


def animation_view(n: int, case: dict, images: "_Images", base_case: dict | None) -> dict | None:
    """An animated case's frames (error classes, and cascade indices for ``csm``), its
    flicker-heat image and per-frame curves, the frame it shows and the one its baseline
    case shows (None without one); None for a still case."""
    arts = case["artifacts"]
    frames = arts.get("frames")
    if not isinstance(frames, dict) or not frames.get("error_classes"):
        return None
    errors = [
        images.copy(p, f"c{n}-frame{k:04d}-errors") for k, p in enumerate(frames["error_classes"])
    ]
    cascades = [
        images.copy(p, f"c{n}-frame{k:04d}-cascades")
        for k, p in enumerate(frames.get("cascade_index") or [])
    ]
    heat = (
        images.copy(arts["flicker_heat"], f"c{n}-flicker-heat") if "flicker_heat" in arts else None
    )
    curves = None
    sequence = case.get("sequence")
    if isinstance(sequence, dict):
        curves = f"img/c{n}-frames.png"
        plot_sequence(sequence, output_path(images.out_dir, curves))
        images.count += 1
    shown = shown_frame_of(case) or 0
    shown = shown if 0 <= shown < len(errors) else 0
    return {
        "count": len(errors),
        "shown": shown,
        "shown_reason": _shown_reason(sequence, shown),
        "baseline_shown": None if base_case is None else shown_frame_of(base_case),
        "errors": errors,
        "cascades": cascades,
        "heat": heat,
        "curves": curves,
    }


def shown_frame_of(case: dict) -> int | None:
    """The frame an animated case's own images show (0 for a run that did not say: it
    showed frame 0), None for a still case."""
    sequence = case.get("sequence")
    if not isinstance(sequence, dict):
        return None
    shown = sequence.get("shown_frame", 0)
    return shown if isinstance(shown, int) else 0


def _shown_reason(sequence, shown: int) -> str | None:
    """Why the page shows frame ``shown``: ``the frame with the most error pixels (44)``
    (or the largest ``visibility_mae``, for soft shadows); None where the sequence does
    not say (a run before it chose, which showed frame 0)."""
    because = sequence.get("shown_because") if isinstance(sequence, dict) else None
    values = sequence.get("metrics", {}).get(because) if because else None
    if not isinstance(values, list) or not 0 <= shown < len(values) or values[shown] is None:
        return None
    if because.endswith("error_pixels"):
        return f"the frame with the most error pixels ({values[shown]:,})"
    return f"the frame with the largest {because} ({format_metric(because, values[shown])})"


def overview_rows(records: list[dict], groups: dict, scenes_info: dict) -> tuple[list, list]:
    """The overview grid: rows are groups, columns configurations in first-seen order.

    Returns ``(columns, rows)``; each row's ``cells`` has a record or None per column.
    """
    columns = list(dict.fromkeys(r["label"] for r in records))
    rows = []
    for key, group in groups.items():
        cells = {r["label"]: r for r in records if r["key"] == key}
        rows.append(
            {
                "scene": group["scene"],
                "light": group["light"],
                "effect": key[2],
                "description": scenes_info.get(group["scene"], {}).get("description", ""),
                "cells": [cells.get(col) for col in columns],
            }
        )
    return columns, rows


def baseline_view(
    records: list[dict], cases: list[dict], base_results: dict, baseline, metric: str | None = None
) -> dict:
    """Matched cases with the change of ``metric`` (default: each case's primary metric) and
    of the GPU time; cases only in one."""
    base_by_id = {c["id"]: c for c in base_results["cases"]}
    matched, only_run = [], []
    for r, case in zip(records, cases):
        base_case = base_by_id.get(case["id"])
        if base_case is None:
            only_run.append(r)
            continue
        metric_of_case = metric or effect_of(case.get("effect")).primary_metric
        now = case["metrics"].get(metric_of_case)
        then = base_case["metrics"].get(metric_of_case)
        delta = now - then if _number(now) is not None and _number(then) is not None else None
        t_now = case["timing"].get("technique_gpu_ms")
        t_then = base_case.get("timing", {}).get("technique_gpu_ms")
        matched.append(
            {
                "record": r,
                "metric": metric_of_case,
                "now": format_metric(metric_of_case, now),
                "then": format_metric(metric_of_case, then),
                "delta": format_delta(metric_of_case, delta),
                "judge": _judge(metric_of_case, delta),
                "ms_now": t_now,
                "ms_then": t_then,
                "ms_ratio": (t_now / t_then) if _number(t_then) and _number(t_now) else None,
            }
        )
    ids = {c["id"] for c in cases}
    return {
        "path": str(baseline),
        "created": base_results.get("created", ""),
        "matched": matched,
        "only_run": only_run,
        "only_baseline": [c["id"] for c in base_results["cases"] if c["id"] not in ids],
        "environment": base_results.get("environment", {}),
    }


def write_case_pages(env, out_dir: Path, records: list[dict], groups: dict, common: dict) -> int:
    """One page a case, its effect's plot (``plot_metric``) ringed at the case's marker;
    returns the pages written."""
    case_template = env.get_template("case.html.j2")
    for r in records:
        entry = groups[r["key"]]["by_metric"].get(r["plot_metric"])
        plot = entry["plot"] if entry is not None else None
        ring = entry["positions"].get(r["id"]) if plot is not None else None
        html = case_template.render(
            root="../",
            case=r,
            plot=plot,
            ring=ring,
            entry=entry,
            previous=records[r["n"] - 1] if r["n"] > 0 else None,
            next=records[r["n"] + 1] if r["n"] + 1 < len(records) else None,
            **common,
        )
        (out_dir / r["href"]).write_text(html, encoding="utf-8")
    return len(records)


def build_report(run_dir, output=None, baseline=None, progress=None) -> ReportSummary:
    """Write the HTML report of the run in ``run_dir``.

    Parameters
    ----------
    run_dir : path
        A run directory (or its results.json).
    output : path or None
        The index file (``.html``) or the folder to write; default ``run_dir/report/``.
    baseline : path or None
        Another run (directory or results.json) or a baseline file (``shadowproof gate
        --update-baseline``) to compare with, case by case (same id).
    progress : callable or None
        Called as ``progress("stage", (name, steps))`` when a stage starts (``plots``: a
        step an error metric; ``cases``: a step a case, its images and figures) and
        ``progress("step", label)`` after each step (``reports.progress.StageProgress``
        shows them).

    The report is written into a fresh folder beside its destination and moved into place
    when it is complete (:func:`prepare_output`, :func:`publish`); whatever fails on the
    way, the earlier report is left as it was and the fresh folder is removed. The run's
    results.json must be the same file at the end as when it was read: else a run wrote
    the folder meanwhile, and the images read may be of another run.

    Raises
    ------
    ResultsError, ReportError, OutputPathError
        A missing or unreadable results file or artifact, an output that would overwrite
        the run itself or a folder of other files, a symlink where the report goes, or a
        results.json that changed while the report was written.
    """
    started = time.perf_counter()
    env = template_environment()
    run_path = Path(run_dir)
    results_file = run_path if run_path.is_file() else run_path / "results.json"
    version = _identity(results_file)
    results = read_results(run_path)
    run_dir = results_file.parent
    base_results = load_run_or_baseline(baseline) if baseline is not None else None
    index = resolve_output(run_dir, output)
    if output is None:
        output_path(run_dir, "report")  # the run's own report folder: a link is refused
    keep = () if baseline is None else (Path(baseline),)
    out_dir = prepare_output(run_dir, index, keep=keep)  # a fresh folder, moved in at the end
    try:
        summary = _write_report(
            env, results, run_dir, out_dir, index, baseline, base_results, progress
        )
        if _identity(results_file) != version:
            raise ReportError(
                f"{results_file}: changed while the report was written (a run or "
                "`shadowproof score` wrote this folder meanwhile), so its images may be of "
                f"another run; {index.parent} was left as it was: run `shadowproof report` "
                "again once it is done"
            )
        publish(out_dir, report_folder(index.parent))
    except BaseException:
        shutil.rmtree(out_dir, ignore_errors=True)
        raise
    return ReportSummary(index=index, seconds=time.perf_counter() - started, **summary)


def _write_report(
    env, results, run_dir, out_dir, index, baseline, base_results, progress=None
) -> dict:
    """Write every page and image of the report into ``out_dir``; what was written.

    The case pages' shaded views and worst regions (:mod:`reports.where`) are drawn on a
    second thread from the start, while the fronts are plotted.
    """
    images = _Images(run_dir, out_dir)
    cases = results["cases"]
    types = [ERROR_IMAGE_TYPES.get(effect_of(c.get("effect")).name, "error-classes") for c in cases]
    with where.BackgroundFigures(cases, types, images) as figures:
        pages = (env, results, run_dir, out_dir, index, baseline, base_results, images)
        return _write_pages(*pages, figures, progress or (lambda kind, payload: None))


def _write_pages(
    env, results, run_dir, out_dir, index, baseline, base_results, images, figures, progress
) -> dict:
    """:func:`_write_report`'s pages and images, ``figures(n)`` case ``n``'s figures."""
    cases = results["cases"]
    varying = pareto.varying_params(cases)
    colours = _technique_colours(cases)
    base_by_id = {c["id"]: c for c in base_results["cases"]} if base_results else {}
    scenes_info = results.get("scenes", {})
    metrics = pareto.error_metrics(results)
    metric = lead_metric(metrics)
    groups, plots = front_groups(results, metrics, out_dir, colours, progress)
    effects = dict.fromkeys(pareto.case_effect(c) for c in cases)

    records = []
    progress("stage", ("cases", len(cases)))
    for n, case in enumerate(cases):
        base_case = base_by_id.get(case["id"])
        base_png = None
        # An animated baseline's layer is of its own shown frame: compared only on the same.
        if (
            base_case is not None
            and shown_frame_of(base_case) == shown_frame_of(case)
            and baseline_image(base_case, baseline, out_dir / f"img/c{n}-baseline.png")
        ):
            base_png = f"img/c{n}-baseline.png"
            images.count += 1
        key = (case["scene"], case["light"], case.get("effect", Effect.HARD_SHADOWS))
        records.append(
            case_view(
                n,
                case,
                group_index=groups[key]["index"],
                images=images,
                varying=varying,
                base_case=base_case,
                base_png=base_png,
                description=scenes_info.get(case["scene"], {}).get("description", ""),
                figures=figures,
            )
        )
        progress("step", case["id"])
    columns, overview = overview_rows(records, groups, scenes_info)

    common = {
        "metric": metric,
        "results": results,
        "run_dir": str(run_dir),
        "class_colours": ERROR_CLASS_COLOURS,
        "baseline": (
            baseline_view(records, cases, base_results, baseline)
            if base_results is not None
            else None
        ),
        "legends": colour_legends(effects),
        "index_name": index.name,
        "mismatch_colour": REFLECTED_GEOMETRY_MISMATCH_COLOUR,
        "error_names": ERROR_IMAGE_NAMES,
        "full_scale": ERROR_IMAGE_FULL_SCALE,
        "scene_effects": {n: i.get("effects", []) for n, i in scenes_info.items()},
    }
    (out_dir / index.name).write_text(
        env.get_template("index.html.j2").render(
            root="",
            columns=columns,
            overview=overview,
            groups=list(groups.values()),
            own_metrics={e: effect_of(e).plotted_metric for e in effects},
            metrics=metrics,
            records=records,
            colours=colours,
            simulated=simulated(results),
            counter_names=SIMULATED_COUNTERS,
            **common,
        ),
        encoding="utf-8",
    )
    pages = 1 + write_case_pages(env, out_dir, records, groups, common)

    total = sum(p.stat().st_size for p in out_dir.rglob("*") if p.is_file())
    return {"pages": pages, "images": images.count + images.bars.count + plots, "bytes": total}
