"""The scaling page: log-log plots of cost against size, the exponent table and the
usual claims about shadow cost with their verdicts, rendered only from ``scaling.json``::

    <out>/scaling.html
    <out>/scaling/<family>.png      time (left) and work counters (right) against size

A family's name names its figure, so the document is checked first
(:func:`~shadowproof.reports.documents.check_scaling`: a plain file name, unique).
"""

from __future__ import annotations

from pathlib import Path

from .documents import check_scaling
from .pages import check_outputs, figure, plot_style, save_figure, write_page

#: One figure a family: time on the left, work counters on the right (inches).
FIGURE_SIZE_IN = (11.0, 4.2)

#: Costs drawn as time, and as work, in that order.
TIME_COSTS = ("gpu_ms", "cpu_ms")
WORK_COSTS = ("rays", "rays_per_pixel", "volume_quads", "stencil_fill", "shadow_pass_fill")


def _time_cost(label: str) -> str:
    """The reference is timed on the CPU; a technique by its GPU timer query."""
    return "cpu_ms" if label == "reference" else "gpu_ms"


def _medians(points: list, cost: str) -> tuple[list, list]:
    """Sizes and median costs of the points that have samples of ``cost`` (a size whose
    every GPU reading was implausible has none)."""
    import numpy as np

    pairs = [
        (p["x"], float(np.median(p["samples"][cost]))) for p in points if p["samples"].get(cost)
    ]
    return [x for x, _ in pairs], [y for _, y in pairs]


def plot_family(family: dict, out: Path, relative: str) -> Path:
    """Draw one family's log-log plots into ``out/relative`` (PNG); returns the file."""
    with plot_style():
        fig = figure(FIGURE_SIZE_IN)
        left, right = fig.subplots(1, 2)
        for label, points in family["measured"].items():
            cost = _time_cost(label)
            xs, ys = _medians(points, cost)
            if xs:
                left.loglog(xs, ys, marker="o", label=f"{label} ({cost})")
            for work in WORK_COSTS:
                xs, values = _medians(points, work)
                if values and all(v > 0 for v in values) and len(set(values)) > 1:
                    right.loglog(xs, values, marker="s", label=f"{label}: {work}")
        left.set_xlabel(family["variable"])
        left.set_ylabel("time (ms, median)")
        left.set_title(f"{family['name']}: time")
        right.set_xlabel(family["variable"])
        right.set_ylabel("work units")
        right.set_title(f"{family['name']}: work")
        for ax in (left, right):
            ax.grid(True, which="both", alpha=0.3)
            if ax.lines:
                ax.legend(fontsize=7, loc="best")
        fig.tight_layout()
        return save_figure(fig, out, relative)


def write_scaling_report(document: dict, out: Path, where=None) -> Path:
    """Check ``document`` (named ``where`` in errors; default ``out/scaling.json``), then
    write the plots and ``scaling.html`` beside it; returns the page."""
    check_scaling(where or Path(out) / "scaling.json", document)
    figures = [f"scaling/{family['name']}.png" for family in document["families"]]
    check_outputs(out, ["scaling.html", "scaling", *figures])
    for family, relative in zip(document["families"], figures):
        plot_family(family, out, relative)
    return write_page(out, "scaling.html.j2", "scaling.html", doc=document)
