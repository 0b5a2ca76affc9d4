"""The accuracy-against-time plot written as SVG from a front's numbers
(``reports/front_plot.py``)."""

from __future__ import annotations

import math
from xml.etree import ElementTree

from shadowproof.harness.compare import pareto
from shadowproof.reports import front_plot

SVG = "{http://www.w3.org/2000/svg}"
COLOURS = {"shadow_map": "#1f77b4", "shadow_volume": "#ff7f0e"}


def _point(case_id, technique, error, ms, spread=0.5, label=None):
    return pareto.Point(
        case_id=case_id,
        label=label or case_id,
        technique=technique,
        value=1.0 - error,
        error=error,
        gpu_ms=ms,
        gpu_ms_min=ms - spread,
        gpu_ms_max=ms + spread,
    )


def _front(points, scene="box"):
    return pareto.Front(
        scene=scene,
        light=0,
        effect="hard_shadows",
        metric="agreement",
        points=tuple(points),
        front=tuple(pareto.pareto_front(points)),
        skipped=(),
    )


def _circles(svg, fill=None, stroke=None):
    """(cx, cy) of the circles with this fill (inherited from their group) or stroke."""
    found = []
    for group in [svg, *svg.iter(f"{SVG}g")]:
        for c in group.findall(f"{SVG}circle"):
            own_fill = c.get("fill", group.get("fill"))
            if (fill is None or own_fill == fill) and (stroke is None or c.get("stroke") == stroke):
                found.append((float(c.get("cx")), float(c.get("cy"))))
    return found


def test_every_point_is_a_marker_where_its_position_says():
    """Three configurations, two on the front: a marker each in its technique's colour, a
    ring on each front point, and the positions a case page rings at are the markers'."""
    points = [
        _point("a", "shadow_map", 0.004, 2.0),
        _point("b", "shadow_map", 0.001, 6.0),
        _point("c", "shadow_volume", 0.003, 9.0),  # dominated by b
    ]
    text, positions = front_plot.front_svg(_front(points), COLOURS, "error: 1 - agreement")
    svg = ElementTree.fromstring(text)
    assert (svg.get("width"), svg.get("height")) == ("600", "390")
    blue, orange = _circles(svg, fill="#1f77b4"), _circles(svg, fill="#ff7f0e")
    assert len(blue) == 2 + 1 and len(orange) == 1 + 1  # the markers and a legend swatch
    rings = _circles(svg, fill="none", stroke=front_plot.FRONT_INK)
    assert len(rings) == 2
    centres = {
        case_id: (x * 6.0, y * 3.9) for case_id, (x, y) in positions.items()
    }  # % of 600 x 390
    for case_id, centre in centres.items():
        assert any(math.dist(centre, m) < 0.05 for m in blue + orange), case_id
    ringed = {i for i, centre in centres.items() if any(math.dist(centre, r) < 0.05 for r in rings)}
    assert ringed == {"a", "b"}
    # Faster is left, lower error is lower on the image.
    assert positions["a"][0] < positions["b"][0] < positions["c"][0]
    assert positions["b"][1] > positions["c"][1] > positions["a"][1]
    texts = [t.text for t in svg.iter(f"{SVG}text")]
    assert "box / light 0: agreement" in texts and "error: 1 - agreement" in texts
    assert {"a", "b", "shadow_map", "shadow_volume", "Pareto front"} <= set(texts)
    assert "c" not in texts  # only the front's points are named


def test_texts_from_a_results_file_are_escaped_and_nothing_is_referenced():
    hostile = '<script>alert(1)</script> & "q"'
    points = [_point("a", hostile, 0.01, 1.0, label=hostile), _point("b", "x", 0.0, 3.0)]
    text, _ = front_plot.front_svg(_front(points, scene=hostile), {hostile: '"><script>'}, "e")
    assert "<script>" not in text
    svg = ElementTree.fromstring(text)  # well-formed
    assert hostile in [t.text for t in svg.iter(f"{SVG}text")]
    assert f"{hostile} / light 0: agreement" == svg.find(f"{SVG}title").text
    for element in svg.iter():
        assert not any(k.endswith("href") or k == "src" for k in element.attrib), element.tag


def test_a_point_without_a_finite_time_or_error_is_left_out():
    points = [
        _point("a", "shadow_map", 0.002, 1.0),
        _point("b", "shadow_map", 0.001, float("nan")),
        _point("c", "shadow_map", math.inf, 2.0),
        _point("d", "shadow_map", 0.0, 4.0),
    ]
    text, positions = front_plot.front_svg(_front(points), COLOURS, "e")
    assert set(positions) == {"a", "d"}
    assert "nan" not in text and "inf" not in text
    assert len(_circles(ElementTree.fromstring(text), fill="#1f77b4")) == 2 + 1  # and legend


def test_ticks_are_round_and_written_with_the_decimals_their_step_needs():
    ticks = front_plot.nice_ticks(0.0, 0.0123)
    assert ticks == [0.0, 0.0025, 0.005, 0.0075, 0.01]
    assert [front_plot.tick_label(t, ticks) for t in ticks] == [
        "0.0000",
        "0.0025",
        "0.0050",
        "0.0075",
        "0.0100",
    ]
    ticks = front_plot.nice_ticks(0.0, 37.2)
    assert [front_plot.tick_label(t, ticks) for t in ticks] == ["0", "10", "20", "30"]
    ticks = front_plot.nice_ticks(-0.05, 1.1)
    assert ticks == [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    ticks = front_plot.nice_ticks(0.0, 2.4e-6)
    assert front_plot.tick_label(ticks[1], ticks) == "5e-07"
    assert front_plot.nice_ticks(3.0, 3.0) == [3.0]
