"""The bias-window page: per scene light, the predicted acne and lost-shadow curves of each
bias kind (with the measured sweep overlaid after ``--verify``) and the window, rendered
only from ``bias.json``::

    <out>/bias.html
    <out>/bias/<n>.png      one figure a scene light (files named by number, never by name)

The document is checked first (:func:`~shadowproof.reports.documents.check_bias`), and
every file is written safely (:mod:`shadowproof.reports.pages`).
"""

from __future__ import annotations

from pathlib import Path

from shadowproof.harness.scoring.error_classes import ERROR_CLASS_COLOURS

from .documents import check_bias
from .pages import check_outputs, figure, plot_style, save_figure, write_page

#: One figure a scene light: the three bias kinds side by side (inches).
FIGURE_SIZE_IN = (13.0, 3.8)


def _hex(name: str) -> str:
    r, g, b = ERROR_CLASS_COLOURS[name]
    return f"#{r:02x}{g:02x}{b:02x}"


def plot_record(record: dict, out: Path, relative: str) -> Path:
    """Draw one scene light's curves into ``out/relative`` (PNG); returns the file."""
    with plot_style():
        fig = figure(FIGURE_SIZE_IN)
        axes = fig.subplots(1, len(record["kinds"]), squeeze=False)[0]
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
        return save_figure(fig, out, relative)


def window_note(entry: dict) -> str:
    """What a sampled window (normal offset's, known to one step of its sweep) means, in
    words for the page; empty for an exact window or an empty one."""
    window = entry.get("window")
    if entry.get("exact", True) or window is None or len(entry["values"]) < 2:
        return ""
    step, unit = entry["values"][1] - entry["values"][0], entry["unit"]
    if window[1] is not None and window[0] == window[1]:
        return (
            f"a single value of the sweep: the window is narrower than its step of "
            f"{step:.4g} {unit}, and lies within one step either side of it; sweep finer "
            "(--steps) to see its width"
        )
    return f"sampled every {step:.4g} {unit}: each edge is known to one step"


def write_bias_report(document: dict, out: Path, where=None) -> Path:
    """Check ``document`` (named ``where`` in errors; default ``out/bias.json``), then write
    the plots and ``bias.html`` beside it; returns the page."""
    check_bias(where or Path(out) / "bias.json", document)
    figures = [f"bias/{n}.png" for n in range(len(document["lights"]))]
    check_outputs(out, ["bias.html", "bias", *figures])
    for record, relative in zip(document["lights"], figures):
        plot_record(record, out, relative)
    return write_page(out, "bias.html.j2", "bias.html", doc=document, window_note=window_note)
