"""The bias-window page: per scene light, the predicted acne and lost-shadow curves of each
bias kind (with the measured sweep overlaid after ``--verify``) and the window, rendered
only from ``bias.json``::

    <out>/bias.html
    <out>/bias/<n>.png      one figure a scene light (files named by number, never by name)
"""

from __future__ import annotations

from pathlib import Path

from shadowproof.harness.scoring.error_classes import ERROR_CLASS_COLOURS

from .html import PLOT_DPI
from .pages import write_page

#: One figure a scene light: the three bias kinds side by side (inches).
FIGURE_SIZE_IN = (13.0, 3.8)


def _hex(name: str) -> str:
    r, g, b = ERROR_CLASS_COLOURS[name]
    return f"#{r:02x}{g:02x}{b:02x}"


def plot_record(record: dict, path: Path) -> None:
    """Draw one scene light's curves into ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(record["kinds"]), figsize=FIGURE_SIZE_IN, dpi=PLOT_DPI)
    try:
        for ax, (kind, entry) in zip(axes, record["kinds"].items()):
            x, pred = entry["values"], entry["predicted"]
            ax.plot(x, pred["acne_rate"], color=_hex("acne"), label="acne (predicted)")
            ax.plot(
                x,
                pred["peter_panning_rate"],
                color=_hex("peter_panning"),
                label="peter-panning (predicted)",
            )
            ax.plot(
                x, pred["light_leak_rate"], color=_hex("light_leak"), label="light leak (predicted)"
            )
            measured = entry.get("measured")
            if measured:
                ax.plot(
                    x,
                    measured["acne_rate"],
                    "o",
                    color=_hex("acne"),
                    mfc="none",
                    label="acne (measured)",
                )
                ax.plot(
                    x,
                    measured["peter_panning_rate"],
                    "s",
                    color=_hex("peter_panning"),
                    mfc="none",
                    label="peter-panning (measured)",
                )
                ax.plot(
                    x,
                    measured["light_leak_rate"],
                    "^",
                    color=_hex("light_leak"),
                    mfc="none",
                    label="light leak (measured)",
                )
            ax.axhline(record["max_rate"], color="grey", lw=0.8, ls=":")
            if entry["window"] is not None:
                low, high = entry["window"]
                ax.axvspan(
                    low,
                    high if high is not None else x[-1],
                    color="#4daf4a",
                    alpha=0.15,
                    label="window",
                )
            ax.set_xlabel(f"{kind} ({entry['unit']})")
            ax.set_ylabel("rate")
            ax.set_yscale("symlog", linthresh=1e-4)
            ax.set_ylim(0.0, 1.0)
            ax.set_title(kind)
            ax.grid(True, alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle(
            f"{record['scene']} light {record['light']}: map {record['resolution']}, "
            f"cull {record['cull']}"
        )
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)


def write_bias_report(document: dict, out: Path) -> Path:
    """Write the plots and ``bias.html`` beside ``bias.json``; returns the page."""
    images = out / "bias"
    images.mkdir(parents=True, exist_ok=True)
    for n, record in enumerate(document["lights"]):
        plot_record(record, images / f"{n}.png")
    return write_page(out, "bias.html.j2", "bias.html", doc=document)
