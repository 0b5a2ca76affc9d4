"""A stand-alone page beside an analysis document (``scale``'s and ``bias``' folders): the
report's stylesheet copied next to it, the template rendered with autoescaping, the page
written atomically."""

from __future__ import annotations

from pathlib import Path

import jinja2

from .html import STATIC_DIR, TEMPLATE_DIR


def write_page(out: Path, template: str, page_name: str, **context) -> Path:
    """Render ``template`` with ``context`` into ``out/page_name``; returns its path."""
    static = out / "static"
    static.mkdir(parents=True, exist_ok=True)
    (static / "report.css").write_bytes((STATIC_DIR / "report.css").read_bytes())
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATE_DIR),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
    )
    page = out / page_name
    tmp = page.with_suffix(page.suffix + ".tmp")
    tmp.write_text(env.get_template(template).render(**context), encoding="utf-8")
    tmp.replace(page)
    return page
