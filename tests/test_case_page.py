"""Where and why on a case page (reports/where.py, reports/colour_bars.py): the shaded view
with the error pixels over it, the worst connected error regions cut out and captioned,
and a colour bar for every continuous image.

The numbers on the page are checked against the run's own files: the regions' pixel
counts against the connected components of the case's ``error_classes.png``, labelled here
with scipy independently of the report, and the shaded view against the run's
``reference_shading.exr`` and ``reference_visibility.exr``.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from helpers import SMALL_SCENE, moving_camera_cube_toml
from scipy import ndimage

from shadowproof.harness import cli
from shadowproof.harness.records.images import read_image
from shadowproof.harness.records.results import lambert_shading
from shadowproof.harness.scoring.cascades import CASCADE_COLOURS, NO_CASCADE_COLOUR
from shadowproof.harness.scoring.error_classes import (
    ERROR_CLASS_COLOURS,
    ErrorClass,
    error_class_image,
)
from shadowproof.harness.scoring.soft import signed_difference_image
from shadowproof.harness.scoring.temporal import FLICKER_HEAT_FULL, flicker_heat_image
from shadowproof.reports import colour_bars, where
from shadowproof.scenes.model import Light

DOCS = Path(__file__).resolve().parents[1] / "docs"

#: Binary visibility here: the hard classes of a coarse, over-biased map on the contact cube.
HARD_TECHNIQUE = "shadow_map:resolution=64,depth_bias=0.6,slope_bias=0,normal_offset=0"


def _rgb(path: Path) -> np.ndarray:
    return np.rint(read_image(path)[..., :3] * 255.0).astype(np.uint8)


def _components(error_png: Path, kinds: tuple[str, ...]) -> list[tuple[int, str]]:
    """(pixels, kind) of every 8-connected region of one error colour, largest first,
    labelled straight from the error image's colours."""
    rgb = _rgb(error_png)
    out = []
    for name in kinds:
        colour = ERROR_CLASS_COLOURS[name]
        mask = (rgb == np.array(colour, np.uint8)).all(axis=-1)
        labels, count = ndimage.label(mask, structure=np.ones((3, 3)))
        out += [(int(size), name) for size in np.bincount(labels.ravel())[1:]]
    return sorted(out, key=lambda item: -item[0])


# --- the pieces, on inputs whose answer is known by construction -----------------------


def test_kind_map_finds_exactly_the_error_classes_by_their_colours():
    classes = np.array([[c.value for c in ErrorClass]], np.uint8)
    kinds = where.kind_map(error_class_image(classes), "error-classes")
    names = where.IMAGE_KINDS["error-classes"]
    expected = [
        names.index(c.name.lower()) + 1 if c.name.lower() in names else 0 for c in ErrorClass
    ]
    assert kinds[0].tolist() == expected
    assert expected[:3] == [0, 0, 0]  # not scored, correct lit, correct shadow


def test_soft_error_pixels_are_the_half_saturated_ones():
    """``R - V`` of 0.1 (faint), 0.3 (past half scale), -0.3, and 0.1 failing the z-test."""
    v = np.zeros((1, 5))
    r = np.array([[0.1, 0.3, -0.3, 0.1, 0.0]])
    z_fail = np.array([[False, False, False, True, False]])
    image = signed_difference_image(v, r, np.ones((1, 5), bool), z_fail)
    kinds = where.kind_map(image, "signed-difference")
    bright, dark = (
        where.IMAGE_KINDS["signed-difference"].index(k) + 1 for k in ("too_bright", "too_dark")
    )
    assert kinds[0].tolist() == [0, bright, dark, bright, 0]


def test_regions_are_8_connected_and_ranked_by_pixel_count():
    kinds = np.zeros((20, 30), np.uint8)
    kinds[2, 2], kinds[3, 3], kinds[4, 4] = 1, 1, 1  # a diagonal: one region of 3
    kinds[10:14, 10:15] = 1  # a block of 20
    kinds[0:2, 25:30] = 2  # another kind: 10 pixels
    kinds[15, 0] = 1  # a single pixel
    found, totals = where.regions(kinds, ("acne", "aliasing"))
    assert [(r.kind, r.pixels) for r in found] == [
        ("acne", 20),
        ("aliasing", 10),
        ("acne", 3),
        ("acne", 1),
    ]
    assert found[0].box == (10, 10, 15, 14)
    assert totals == {
        "acne": {"pixels": 24, "regions": 3},
        "aliasing": {"pixels": 10, "regions": 1},
    }


def test_every_kind_of_error_gets_a_cut_out_before_a_kind_gets_a_second():
    kinds = np.zeros((40, 60), np.uint8)
    for k in range(5):  # five aliasing regions of 12 pixels, far apart
        kinds[2 + 7 * k : 5 + 7 * k, 2:6] = 2
    kinds[30, 50:52] = 1  # light leak's only region: 2 pixels
    found, _ = where.regions(kinds, ("light_leak", "aliasing"))
    assert [r.kind for r in found[: where.WORST_REGIONS]] == ["aliasing"] * 4
    shown = where.worst_regions(found)
    assert [(r.kind, r.pixels) for r in shown] == [("aliasing", 12)] * 3 + [("light_leak", 2)]
    assert shown[:3] == found[:3]  # the largest, in order
    # More kinds than cut-outs: the kinds with the largest regions win.
    assert [r.kind for r in where.worst_regions(found, count=1)] == ["aliasing"]


def _worst(components: list[tuple[int, str]]) -> list[tuple[int, str]]:
    """The cut-outs a page shows of ``components`` (largest first), as a sorted list: the
    largest of each kind, then the largest left, :data:`where.WORST_REGIONS` in all."""
    kinds = list(dict.fromkeys(kind for _, kind in components))[: where.WORST_REGIONS]
    firsts = [next(c for c in components if c[1] == kind) for kind in kinds]
    rest = sorted((Counter(components) - Counter(firsts)).elements(), key=lambda c: -c[0])
    return sorted(firsts + rest[: where.WORST_REGIONS - len(firsts)])


def test_a_cut_out_has_its_margin_and_stays_inside_the_image():
    shape = (48, 64)
    m = where.REGION_MARGIN_PX
    crop = where.crop_box((20, 10, 50, 20), shape)  # 30 x 10 px
    assert crop == (20 - m, 10 - 7, 50 + m, 10 - 7 + where.REGION_MIN_CROP_PX)
    corner = where.crop_box((0, 0, 1, 1), shape)
    assert corner == (0, 0, where.REGION_MIN_CROP_PX, where.REGION_MIN_CROP_PX)
    assert where.crop_box((0, 0, 64, 48), shape) == (0, 0, 64, 48)
    assert where.magnification(corner) == where.REGION_SHOWN_PX // where.REGION_MIN_CROP_PX
    assert where.magnification((0, 0, 64, 48)) == 4


def test_shaded_view_darkens_the_reference_shadow_and_keeps_the_shape():
    cosine = np.array([[1.0, 0.5, 0.0, 1.0, np.nan]])
    visibility = np.array([[1.0, 1.0, 1.0, 0.0, np.nan]])
    grey = where.shaded_base(cosine, visibility)[0].tolist()
    a, d, s = where.AMBIENT, where.DIRECT, where.SHADOW_LIGHT
    expected = [round(255 * (a + d)), round(255 * (a + d / 2)), round(255 * a)]
    assert grey == [*expected, round(255 * (a + d * s)), colour_bars.MISSED_GREY]
    assert grey[2] < grey[3] < grey[1] < grey[0]  # in shadow, facing the light: still shaped


def test_lambert_shading_of_directional_and_point_lights():
    """N . L by hand: a floor (normal +z) under a sun 60° high and a lamp above a point."""
    normal = np.zeros((1, 3, 3), np.float32)
    normal[..., 2] = 1.0
    position = np.array([[[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [np.nan] * 3]])
    normal[0, 2] = np.nan
    frame = SimpleNamespace(primitive_id=np.array([[0, 0, -1]]), position=position, normal=normal)
    sun = Light("directional", direction=np.array([np.cos(np.pi / 3), 0.0, -np.sin(np.pi / 3)]))
    lamp = Light("point", position=np.array([0.0, 0.0, 3.0]))
    np.testing.assert_allclose(
        lambert_shading(frame, sun)[0, :2], [np.sin(np.pi / 3)] * 2, rtol=1e-6
    )
    np.testing.assert_allclose(
        lambert_shading(frame, lamp)[0, :2], [1.0, 3.0 / np.sqrt(18.0)], rtol=1e-6
    )
    assert np.isnan(lambert_shading(frame, lamp)[0, 2])
    below = Light("directional", direction=np.array([0.0, 0.0, 1.0]))  # lights the floor's back
    assert lambert_shading(frame, below)[0, 0] == 0.0


def test_error_kind_meanings_are_the_words_of_docs_metrics():
    """One table of what each class means: docs/metrics.md's error-class table says the same."""
    text = (DOCS / "metrics.md").read_text()
    rows = dict(re.findall(r"^\| `(\w+)` \| [^|]+ \| ([^|]+) \|$", text, re.MULTILINE))
    for name in ("acne", "peter_panning", "light_leak", "aliasing"):
        assert where.ERROR_KINDS[name].meaning == rows[name]
    for kinds in where.IMAGE_KINDS.values():
        assert set(kinds) <= set(where.ERROR_KINDS)


def test_colour_bars_are_drawn_by_their_images_own_functions(tmp_path):
    bars = colour_bars.ColourBars(tmp_path)
    flicker = bars.flicker()
    expected = flicker_heat_image(np.linspace(0.0, FLICKER_HEAT_FULL, colour_bars.BAR_SAMPLES))
    assert (_rgb(tmp_path / flicker.image)[0] == expected).all()
    assert flicker.ticks[-1] == f"≥ {FLICKER_HEAT_FULL}"
    visibility = _rgb(tmp_path / bars.visibility(reflected=False).image)[0]
    assert visibility[0].tolist() == [colour_bars.SHADOW_GREY] * 3
    assert visibility[-1].tolist() == [colour_bars.LIT_GREY] * 3
    legend = bars.cascades(3)
    assert _rgb(tmp_path / legend.image)[0].tolist() == [
        list(NO_CASCADE_COLOUR),
        *map(list, CASCADE_COLOURS[:3]),
    ]
    assert legend.swatches and legend.ticks[0] == "none" and len(legend.ticks) == 4
    assert bars.cascades(3) is legend and bars.count == 3  # each bar written once


# --- a real run's case pages ------------------------------------------------------------


def _run(*argv) -> None:
    assert cli.main([str(a) for a in argv]) == 0


@pytest.fixture(scope="module")
def hard_run(tmp_path_factory):
    """The two-light cube (a sun and a point lamp), a coarse over-biased map: aliasing,
    peter-panning and light leaks; its report."""
    root = tmp_path_factory.mktemp("case_page")
    scene = root / "small_box.toml"
    scene.write_text(SMALL_SCENE)
    out = root / "run"
    _run(
        "run",
        scene,
        "-t",
        HARD_TECHNIQUE,
        "--repetitions",
        "1",
        "--cache-dir",
        root / "cache",
        "-o",
        out,
    )
    _run("report", out)
    return {
        "run": out,
        "report": out / "report",
        "results": json.loads((out / "results.json").read_text()),
    }


def _page(report: Path, n: int) -> str:
    return (report / "cases" / f"{n}.html").read_text()


def test_case_page_leads_with_the_shaded_view_and_the_error_classes_over_it(hard_run):
    for n, case in enumerate(hard_run["results"]["cases"]):
        arts = case["artifacts"]
        assert Path(arts["reference_shading"]).name == "reference_shading.exr"
        page = _page(hard_run["report"], n)
        assert page.index('id="where"') < page.index('id="compare"')
        src = re.search(r'<img src="\.\./(img/c\d+-where\.png)" data-where', page).group(1)
        picture = _rgb(hard_run["report"] / src)
        errors = _rgb(hard_run["run"] / arts["error_classes"])
        kinds = where.kind_map(errors, "error-classes")
        assert picture.shape == errors.shape
        assert (picture[kinds > 0] == errors[kinds > 0]).all()  # errors in their colours
        cosine = read_image(hard_run["run"] / arts["reference_shading"])[..., 0]
        visibility = read_image(hard_run["run"] / arts["reference_visibility"])[..., 0]
        base = where.shaded_base(cosine, visibility)
        assert (picture[kinds == 0] == base[kinds == 0][:, None]).all()  # elsewhere grey
        # The shading shows the shape: under the sun the cube's faces and the ground
        # differ, under the lamp the ground darkens away from it as well.
        lit_greys = np.unique(base[np.isfinite(cosine) & (visibility == 1)])
        assert len(lit_greys) >= (10 if case["light_type"] == "point" else 2)


def test_worst_regions_are_the_error_images_largest_components(hard_run):
    names = where.IMAGE_KINDS["error-classes"]
    checked = 0
    for n, case in enumerate(hard_run["results"]["cases"]):
        page = _page(hard_run["report"], n)
        components = _components(hard_run["run"] / case["artifacts"]["error_classes"], names)
        shown = re.findall(r'data-region="(\w+)" data-pixels="(\d+)"', page)
        assert sorted((int(p), k) for k, p in shown) == _worst(components)
        assert [int(p) for _, p in shown] == sorted((int(p) for _, p in shown), reverse=True)
        if len(components) > len(shown):
            heading = f"{len(shown)} of {len(components):,} connected error regions: the largest"
            assert heading in page
        for number, (kind, pixels) in enumerate(shown, start=1):
            label = where.ERROR_KINDS[kind].label
            caption = re.search(rf'id="region-{number}".*?</figcaption>', page, re.DOTALL).group(0)
            assert f"{label}</b>: {int(pixels):,} px" in caption
            assert "Likely cause:" in caption and "Try:" in caption
            # The cut-out: the shaded view's own PNG through a viewBox, magnified.
            cut = re.search(
                r'<svg class="cut-out"[^>]* width="(\d+)" height="(\d+)" '
                r'viewBox="(\d+) (\d+) (\d+) (\d+)"><image href="\.\./(img/c\d+-where\.png)"',
                caption,
            )
            shown_w, shown_h, x0, y0, w, h = (int(v) for v in cut.groups()[:6])
            assert (
                hard_run["report"] / cut.group(7)
            ).is_file() and f'src="../{cut.group(7)}"' in page
            height, width = _rgb(hard_run["run"] / case["artifacts"]["error_classes"]).shape[:2]
            assert 0 <= x0 and x0 + w <= width and 0 <= y0 and y0 + h <= height
            assert min(w, h) >= min(where.REGION_MIN_CROP_PX, height)
            zoom = where.magnification((x0, y0, x0 + w, y0 + h))
            assert (shown_w, shown_h) == (w * zoom, h * zoom) and f"shown {zoom}×" in caption
        for name in {k for _, k in components}:
            pixels = sum(p for p, k in components if k == name)
            regions = sum(1 for _, k in components if k == name)
            assert f"{where.ERROR_KINDS[name].label}: {pixels:,} px in {regions:,} region" in page
        checked += len(shown)
    assert checked >= 4  # the coarse map does go wrong


def test_every_continuous_image_of_a_still_case_has_its_colour_bar(hard_run):
    page = _page(hard_run["report"], 0)
    bars = re.findall(r'data-colour-bar="([\w-]+)"', page)
    assert bars == ["shading", "visibility"]
    for name in bars:
        assert (hard_run["report"] / "img" / "bars" / f"{name}.png").is_file()


def test_an_older_run_without_shading_still_gets_its_where_picture(hard_run, tmp_path):
    """A run written before ``reference_shading`` existed: the view is the visibility's."""
    import shutil

    old = tmp_path / "old"
    shutil.copytree(hard_run["run"], old, ignore=shutil.ignore_patterns("report"))
    results = json.loads((old / "results.json").read_text())
    for case in results["cases"]:
        del case["artifacts"]["reference_shading"]
    (old / "results.json").write_text(json.dumps(results))
    _run("report", old)
    page = _page(old / "report", 0)
    assert "this run stores no shading image" in page and 'data-colour-bar="shading"' in page


@pytest.mark.slow
def test_case_page_regions_are_boxed_on_the_shaded_view_in_a_browser(hard_run):
    """The numbered boxes sit on the shaded view exactly over their cut-outs (each box
    where its cut-out's viewBox is, at the picture's shown scale), and the cut-outs show
    at their magnified size."""
    from test_report import _broken_images, _chromium, _open

    n = next(
        n
        for n, c in enumerate(hard_run["results"]["cases"])
        if "region-1" in _page(hard_run["report"], n)
    )
    with _chromium() as browser:
        page, problems = _open(browser, (hard_run["report"] / "cases" / f"{n}.html").as_uri())
        assert _broken_images(page) == []
        picture = page.locator(".where-stage img")
        stage = picture.bounding_box()
        assert stage["width"] >= 0.9 * page.locator("#where").bounding_box()["width"]
        scale = stage["width"] / int(picture.get_attribute("width"))
        boxes = page.locator("a.region-box.placed")
        cuts = page.locator("svg.cut-out")
        assert boxes.count() == cuts.count() == page.locator("figure.region").count() >= 1
        for k in range(boxes.count()):
            box, cut = boxes.nth(k).bounding_box(), cuts.nth(k)
            x0, y0, w, h = (int(v) for v in cut.get_attribute("viewBox").split())
            # The box's border lies just outside the cut-out's pixels (box-sizing: border-box).
            expected = (stage["x"] + x0 * scale, stage["y"] + y0 * scale, w * scale, h * scale)
            got = (box["x"], box["y"], box["width"], box["height"])
            assert np.allclose(got, expected, atol=3.0), (got, expected)
            shown = cut.bounding_box()
            assert round(shown["width"]) == int(cut.get_attribute("width"))
        assert problems == []


ANIMATED_SCENE = moving_camera_cube_toml("anim_bars")


@pytest.mark.slow
def test_animated_csm_page_has_the_flicker_colour_bar_and_the_cascade_legend(tmp_path):
    scene = tmp_path / "anim_bars.toml"
    scene.write_text(ANIMATED_SCENE)
    out = tmp_path / "run"
    _run("run", scene, "-t", "csm:cascades=3", "--repetitions", "1", "-o", out, "--report")
    case = json.loads((out / "results.json").read_text())["cases"][0]
    page = _page(out / "report", 0)
    bars = re.findall(r'data-colour-bar="([\w-]+)"', page)
    assert bars == ["shading", "visibility", "cascades-3", "flicker"]
    assert case["diagnostics"]["cascades"] == 3
    legend = _rgb(out / "report" / "img" / "bars" / "cascades-3.png")[0]
    assert legend.tolist() == [list(NO_CASCADE_COLOUR), *map(list, CASCADE_COLOURS[:3])]
    # The legend's colours are the cascade images' own: every colour there is in it.
    frame = _rgb(out / case["artifacts"]["frames"]["cascade_index"][0])
    assert {tuple(c) for c in frame.reshape(-1, 3)} <= {tuple(c) for c in legend}
    ticks = re.search(r'data-colour-bar="flicker".*?</div>\s*<span', page, re.DOTALL).group(0)
    assert f"≥ {FLICKER_HEAT_FULL}" in ticks
