"""The accuracy-against-time plot of one front as an SVG file, written from its numbers.

The report's metric selector shows a plot per scene light and error metric (123 on the
default suite). Drawing them with matplotlib took most of a report's time (about 1 s a
plot on a busy machine, nearly all of it laying out tick labels and text); this module
writes the same picture -- each technique's median markers and min-to-max bars, the
Pareto front as a dashed staircase with its points ringed and named, axes, grid, title
and legend -- as SVG text in about a millisecond, with no matplotlib. The case pages ring
their case on the same file, at the marker positions :func:`front_svg` returns, which are
exact: they come from the same transform the markers were placed with.

Every text from a results file (scene names, configuration labels, technique names) is
escaped for XML, and the file refers to nothing outside itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from xml.sax.saxutils import escape, quoteattr

from shadowproof.harness.compare import pareto

#: The size every plot's ``<img>`` has in the templates (``width="600" height="390"``).
WIDTH_PX, HEIGHT_PX = 600, 390
#: The axes' box, in pixels from the top left: the margins of the matplotlib layout the
#: plots had (``subplots_adjust(left=0.13, right=0.97, bottom=0.12, top=0.92)``).
AXES_LEFT, AXES_RIGHT = 0.13 * WIDTH_PX, 0.97 * WIDTH_PX
AXES_TOP, AXES_BOTTOM = (1 - 0.92) * HEIGHT_PX, (1 - 0.12) * HEIGHT_PX
#: Share of the error range left free below zero and, twice, above the largest error, so
#: that markers on zero error or at the top are not cut by the frame.
ERROR_MARGIN = 0.05
#: Share of the time range added to the right of the slowest repetition.
TIME_MARGIN = 0.05
#: About this many ticks an axis (nice steps of 1, 2, 2.5 or 5 times a power of ten).
TICKS = 7
#: The most decimals a tick label is written with before it takes an exponent.
MAX_DECIMALS = 5
#: Text sizes in pixels: 8 and 7 point at the report's 96 dpi.
FONT_PX, SMALL_FONT_PX = 10.7, 9.3
#: Width of a character of the sans-serif font, as a share of its size, to size the
#: legend's box (an estimate: the file is laid out before any font is chosen).
CHAR_WIDTH = 0.6
#: Marker radius, ring radius, bar cap half-height and tick length, in pixels.
MARKER_R, RING_R, CAP_PX, TICK_PX = 3.5, 6.0, 3.0, 3.5
#: Where the error axis' label is centred, in pixels from the left (its text is turned).
Y_LABEL_X = 20
#: Where a front point's label starts, from its marker, in pixels (right and up).
LABEL_OFFSET = (6.7, -6.7)
FONT = "DejaVu Sans, Helvetica, Arial, sans-serif"
INK, GRID, FRONT_INK, NO_COLOUR = "#222222", "#d9d9d9", "#222222", "#444444"


@dataclass(frozen=True)
class Axes:
    """Data limits of the plot and the transform from data to pixels."""

    x0: float
    x1: float
    y0: float
    y1: float

    def px(self, ms: float, error: float) -> tuple[float, float]:
        """Pixels from the top left of the image of the point (``ms``, ``error``)."""
        x = AXES_LEFT + (ms - self.x0) / (self.x1 - self.x0) * (AXES_RIGHT - AXES_LEFT)
        y = AXES_BOTTOM - (error - self.y0) / (self.y1 - self.y0) * (AXES_BOTTOM - AXES_TOP)
        return x, y


def _finite(front: pareto.Front) -> list[pareto.Point]:
    return [
        p
        for p in front.points
        if all(math.isfinite(v) for v in (p.error, p.gpu_ms, p.gpu_ms_min, p.gpu_ms_max))
    ]


def plot_axes(points: list[pareto.Point]) -> Axes:
    """The limits: time from 0 past the slowest repetition, error from just below 0 to
    just above the largest (0 .. 1 when there is none)."""
    top = max((p.error for p in points), default=1.0) or 1.0
    slowest = max((max(p.gpu_ms_max, p.gpu_ms) for p in points), default=1.0)
    fastest = min((min(p.gpu_ms_min, p.gpu_ms) for p in points), default=0.0)
    right = slowest + TIME_MARGIN * (slowest - fastest)
    if not right > 0:
        right = 1.0
    return Axes(0.0, right, -ERROR_MARGIN * top, (1.0 + 2 * ERROR_MARGIN) * top)


def nice_ticks(low: float, high: float, count: int = TICKS) -> list[float]:
    """Ticks at multiples of a round step (1, 2, 2.5 or 5 times a power of ten) inside
    ``low .. high``, about ``count`` of them."""
    span = high - low
    if not span > 0:
        return [low]
    raw = span / max(count - 1, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1, 2, 2.5, 5, 10) if m * power >= raw)
    # Slack of a billionth of a step, so that a limit on a tick keeps it despite rounding.
    k, ticks = math.ceil(low / step - 1e-9), []
    while k * step <= high + 1e-9 * step:
        ticks.append(float(f"{k * step:.12g}") if k != 0 else 0.0)  # 0.6, not 0.6000000000000001
        k += 1
    return ticks


def tick_label(value: float, ticks: list[float]) -> str:
    """A tick's text, with as many decimals as the step between ticks needs (``0.0025``,
    ``12``), in exponent form when that is more than :data:`MAX_DECIMALS`."""
    step = ticks[1] - ticks[0] if len(ticks) > 1 else abs(value) or 1.0
    decimals = next(
        (d for d in range(MAX_DECIMALS + 1) if abs(round(step, d) - step) <= 1e-6 * step), None
    )
    if decimals is None or abs(value) >= 1e6:
        return f"{value:.3g}"
    return f"{value:.{decimals}f}"


def _text(x: float, y: float, text, *, size=FONT_PX, anchor="middle", extra="") -> str:
    return (
        f'<text x="{x:.1f}" y="{y:.1f}" font-size="{size}" text-anchor="{anchor}"{extra}>'
        f"{escape(str(text))}</text>"
    )


def _line(x1: float, y1: float, x2: float, y2: float, attributes: str) -> str:
    return f'<line x1="{x1:.1f}" y1="{y1:.1f}" x2="{x2:.1f}" y2="{y2:.1f}" {attributes}/>'


def _frame(axes: Axes, title: str, y_label: str) -> list[str]:
    """Grid, frame, ticks and their labels, the axes' labels and the title."""
    grid = f'stroke="{GRID}" stroke-width="0.5"'
    out = []
    x_ticks = nice_ticks(axes.x0, axes.x1)
    for t in x_ticks:
        x, _ = axes.px(t, axes.y0)
        out.append(_line(x, AXES_TOP, x, AXES_BOTTOM + TICK_PX, grid))
        out.append(_text(x, AXES_BOTTOM + TICK_PX + FONT_PX, tick_label(t, x_ticks)))
    y_ticks = nice_ticks(axes.y0, axes.y1)
    for t in y_ticks:
        _, y = axes.px(axes.x0, t)
        out.append(_line(AXES_LEFT - TICK_PX, y, AXES_RIGHT, y, grid))
        label = tick_label(t, y_ticks)
        out.append(_text(AXES_LEFT - TICK_PX - 2, y + FONT_PX / 3, label, anchor="end"))
    out.append(
        f'<rect x="{AXES_LEFT:.1f}" y="{AXES_TOP:.1f}" width="{AXES_RIGHT - AXES_LEFT:.1f}" '
        f'height="{AXES_BOTTOM - AXES_TOP:.1f}" fill="none" stroke="{INK}" stroke-width="0.8"/>'
    )
    centre_x, centre_y = (AXES_LEFT + AXES_RIGHT) / 2, (AXES_TOP + AXES_BOTTOM) / 2
    out.append(
        _text(
            centre_x,
            AXES_BOTTOM + TICK_PX + 2.6 * FONT_PX,
            "technique GPU time, ms (median; bar: min to max)",
        )
    )
    turn = f' transform="rotate(-90 {Y_LABEL_X} {centre_y:.1f})"'
    out.append(_text(Y_LABEL_X, centre_y, y_label, extra=turn))
    out.append(_text(centre_x, AXES_TOP - 8, title, size=round(FONT_PX * 1.1, 1)))
    return out


def _techniques(axes: Axes, points: list[pareto.Point], colours: dict[str, str]) -> list[str]:
    """Each technique's points: the median marker, a bar from the fastest repetition to
    the slowest, capped at both ends."""
    out = []
    for technique in dict.fromkeys(p.technique for p in points):
        colour = quoteattr(colours.get(technique, NO_COLOUR))
        out.append(f'<g fill={colour} stroke={colour} stroke-width="0.8">')
        for p in (p for p in points if p.technique == technique):
            x, y = axes.px(p.gpu_ms, p.error)
            low, _ = axes.px(min(p.gpu_ms_min, p.gpu_ms), p.error)
            high, _ = axes.px(max(p.gpu_ms_max, p.gpu_ms), p.error)
            if high - low > 0.5:
                out.append(_line(low, y, high, y, ""))
                for end in (low, high):
                    out.append(_line(end, y - CAP_PX, end, y + CAP_PX, ""))
            out.append(f'<circle cx="{x:.2f}" cy="{y:.2f}" r="{MARKER_R}" stroke="none"/>')
        out.append("</g>")
    return out


def _staircase(axes: Axes, front: list[pareto.Point]) -> list[str]:
    """The Pareto front as a dashed staircase (each point's error held until the next
    point's time), its points ringed and labelled."""
    if not front:
        return []
    corners = [axes.px(p.gpu_ms, p.error) for p in front]
    steps = "".join(f" H{x:.2f} V{y:.2f}" for x, y in corners[1:])
    out = [
        f'<path d="M{corners[0][0]:.2f} {corners[0][1]:.2f}{steps}" fill="none" '
        f'stroke="{FRONT_INK}" stroke-width="1" stroke-dasharray="4 2"/>'
    ]
    for p, (x, y) in zip(front, corners):
        out.append(
            f'<circle cx="{x:.2f}" cy="{y:.2f}" r="{RING_R}" fill="none" '
            f'stroke="{FRONT_INK}" stroke-width="1.2"/>'
        )
        width = len(p.label) * CHAR_WIDTH * SMALL_FONT_PX
        right = x + LABEL_OFFSET[0] + width <= WIDTH_PX - 2  # else it ends left of the point
        at = x + LABEL_OFFSET[0] if right else x - LABEL_OFFSET[0]
        anchor = "start" if right else "end"
        out.append(_text(at, y + LABEL_OFFSET[1], p.label, size=SMALL_FONT_PX, anchor=anchor))
    return out


def _legend(
    axes: Axes, points: list[pareto.Point], colours: dict[str, str], has_front: bool
) -> list[str]:
    """One entry a technique and one for the front, boxed in the corner of the axes that
    covers the fewest markers."""
    entries = [(t, colours.get(t, NO_COLOUR)) for t in dict.fromkeys(p.technique for p in points)]
    if has_front:
        entries.append(("Pareto front", None))
    if not entries:
        return []
    # Layout in pixels: rows of 1.4 text heights; in a row a 20 px swatch from 6 px in,
    # the name from 30 px; the box 6 px inside the axes.
    row = SMALL_FONT_PX * 1.4
    width = 34 + CHAR_WIDTH * SMALL_FONT_PX * max(len(name) for name, _ in entries)
    height = row * len(entries) + 6
    markers = [axes.px(p.gpu_ms, p.error) for p in points]
    pad = 6
    corners = [
        (AXES_RIGHT - pad - width, AXES_TOP + pad),
        (AXES_LEFT + pad, AXES_TOP + pad),
        (AXES_RIGHT - pad - width, AXES_BOTTOM - pad - height),
        (AXES_LEFT + pad, AXES_BOTTOM - pad - height),
    ]

    def covered(corner):
        left, top = corner
        return sum(
            left - RING_R <= x <= left + width + RING_R
            and top - RING_R <= y <= top + height + RING_R
            for x, y in markers
        )

    left, top = min(corners, key=covered)  # the first of the least covered: upper right first
    out = [
        f'<rect x="{left:.1f}" y="{top:.1f}" width="{width:.1f}" height="{height:.1f}" '
        'fill="white" fill-opacity="0.85" stroke="#cccccc" stroke-width="0.8" rx="2"/>'
    ]
    for k, (name, colour) in enumerate(entries):
        y = top + 3 + row * (k + 0.5)
        if colour is None:
            out.append(
                _line(left + 6, y, left + 26, y, f'stroke="{FRONT_INK}" stroke-dasharray="4 2"')
            )
        else:
            c = quoteattr(colour)
            out.append(_line(left + 6, y, left + 26, y, f'stroke={c} stroke-width="0.8"'))
            out.append(f'<circle cx="{left + 16:.1f}" cy="{y:.1f}" r="{MARKER_R}" fill={c}/>')
        out.append(
            _text(left + 30, y + SMALL_FONT_PX / 3, name, size=SMALL_FONT_PX, anchor="start")
        )
    return out


def front_svg(
    front: pareto.Front, colours: dict[str, str], y_label: str
) -> tuple[str, dict[str, tuple[float, float]]]:
    """The plot of ``front`` (error against GPU time) as an SVG document.

    Parameters
    ----------
    front : pareto.Front
        One group's points and front; points with a non-finite error or time are left out.
    colours : dict
        Per technique, its colour (``#rrggbb``); others are dark grey.
    y_label : str
        The error axis' label (``error: 1 - agreement``).

    Returns
    -------
    svg : str
        The document, :data:`WIDTH_PX` by :data:`HEIGHT_PX` pixels.
    positions : dict[str, (float, float)]
        Per case id of a drawn point, its marker's centre as percentages of the image's
        width and height from the top left (a case page rings its own case there).
    """
    points = _finite(front)
    drawn = {p.case_id for p in points}
    axes = plot_axes(points)
    title = f"{front.scene} / light {front.light}: {front.metric}"
    body = [
        *_frame(axes, title, y_label),
        *_techniques(axes, points, colours),
        *_staircase(axes, [p for p in front.front if p.case_id in drawn]),
        *_legend(axes, points, colours, bool(front.front)),
    ]
    svg = "\n".join(
        [
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH_PX}" height="{HEIGHT_PX}" '
            f'viewBox="0 0 {WIDTH_PX} {HEIGHT_PX}" font-family={quoteattr(FONT)} fill="{INK}">',
            f"<title>{escape(title)}</title>",
            '<rect width="100%" height="100%" fill="white"/>',
            *body,
            "</svg>",
            "",
        ]
    )
    positions = {}
    for p in points:
        x, y = axes.px(p.gpu_ms, p.error)
        positions[p.case_id] = (round(100.0 * x / WIDTH_PX, 2), round(100.0 * y / HEIGHT_PX, 2))
    return svg, positions
