"""A stand-alone page beside an analysis document (``scale``'s and ``bias``' folders): the
report's stylesheet copied next to it, the template rendered with autoescaping, its
figures drawn, every file written safely.

The folder is the user's (it holds the document), so it is not replaced as a whole, as a
run's report folder is: every file goes through
:func:`~shadowproof.harness.records.results.write_output` (or :func:`save_figure`), which
refuses a symlink at the file or at any folder on its way inside the folder and replaces
the file through a unique temporary one (removed on any error), never a fixed name.
"""

from __future__ import annotations

from pathlib import Path

import jinja2

from shadowproof.harness.records.results import output_path, write_output
from shadowproof.scenes.files import replacing

from .html import PLOT_DPI, STATIC_DIR, TEMPLATE_DIR


def render_page(template: str, **context) -> str:
    """``template`` rendered with autoescaping; a name it uses that is missing is an error."""
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATE_DIR),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
    )
    return env.get_template(template).render(**context)


def check_outputs(out: Path, relatives) -> None:
    """Refuse, before anything is drawn or written, a symlink at any of the files (or a
    folder on their way) a page writes under ``out``."""
    for relative in ("static/report.css", *relatives):
        output_path(out, relative)


def write_page(out: Path, template: str, page_name: str, **context) -> Path:
    """Render ``template`` with ``context`` into ``out/page_name``; returns its path.

    The page is rendered before anything is written, so a failing render leaves the
    folder as it was.
    """
    html = render_page(template, **context)
    write_output(out, "static/report.css", (STATIC_DIR / "report.css").read_bytes())
    return write_output(out, page_name, html)


def figure(size: tuple[float, float]):
    """A matplotlib figure of ``size`` inches that draws off-screen (no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=PLOT_DPI)
    FigureCanvasAgg(fig)
    return fig


def plot_style():
    """Texts from a document are drawn as they are: ``$`` starts no mathtext."""
    import matplotlib

    return matplotlib.rc_context({"text.parse_math": False})


def save_figure(fig, out: Path, relative: str) -> Path:
    """Save ``fig`` as PNG at ``out/relative``, safely (see the module docstring)."""
    path = output_path(out, relative)
    with replacing(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png")
    return path
