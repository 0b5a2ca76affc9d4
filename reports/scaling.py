"""The scaling page: log-log plots of cost against size, the exponent table and the
lecture's claims with their verdicts, rendered only from ``scaling.json``::

    <out>/scaling.html
    <out>/scaling/<family>.png      time (left) and work counters (right) against size
"""

from __future__ import annotations

from pathlib import Path

from .html import PLOT_DPI
from .pages import write_page

#: One figure a family: time on the left, work counters on the right (inches).
FIGURE_SIZE_IN = (11.0, 4.2)

#: Costs drawn as time, and as work, in that order.
TIME_COSTS = ("gpu_ms", "cpu_ms")
WORK_COSTS = ("rays", "rays_per_pixel", "volume_quads", "stencil_fill", "shadow_pass_fill")


def _time_cost(label: str) -> str:
    """The reference is timed on the CPU; a technique by its GPU timer query."""
    return "cpu_ms" if label == "reference" else "gpu_ms"


def plot_family(family: dict, path: Path) -> None:
    """Draw one family's log-log plots into ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (left, right) = plt.subplots(1, 2, figsize=FIGURE_SIZE_IN, dpi=PLOT_DPI)
    try:
        for label, points in family["measured"].items():
            xs = [p["x"] for p in points]
            cost = _time_cost(label)
            ys = [float(np.median(p["samples"][cost])) for p in points]
            left.loglog(xs, ys, marker="o", label=f"{label} ({cost})")
            for work in WORK_COSTS:
                values = [float(np.median(p["samples"].get(work, [0]))) for p in points]
                if all(v > 0 for v in values) and len(set(values)) > 1:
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
        fig.savefig(path)
    finally:
        plt.close(fig)


def write_scaling_report(document: dict, out: Path) -> Path:
    """Write the plots and ``scaling.html`` beside ``scaling.json``; returns the page."""
    images = out / "scaling"
    images.mkdir(parents=True, exist_ok=True)
    for family in document["families"]:
        plot_family(family, images / f"{family['name']}.png")
    return write_page(out, "scaling.html.j2", "scaling.html", doc=document)
