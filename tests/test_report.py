"""The HTML report of a real (tiny) run: escaping, a self-contained folder, and a real browser.

The browser test drives Debian's Chromium (``/usr/bin/chromium``) through Playwright; CI
installs it (``.ci/run``). Without it the test fails, saying how to install it: a report
nobody has opened in a browser is not tested.
"""

from __future__ import annotations

import io
import json
import re
from collections import Counter
from contextlib import contextmanager, redirect_stdout
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from helpers import cube_scene_toml, moving_camera_cube_toml

from shadowproof.harness import cli
from shadowproof.harness.cli import progress
from shadowproof.harness.records.images import write_exr
from shadowproof.harness.scoring import catalogue
from shadowproof.harness.scoring.soft import signed_difference_image
from shadowproof.reports import colour_bars, html
from shadowproof.reports.html import simulated
from shadowproof.scenes import BUILTIN_DIR

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]

HOSTILE = "<script>alert('pwned')</script> & \\\"quoted\\\" <b>bold</b>"

SCENE = cube_scene_toml(
    "tiny_box", description=HOSTILE, ground_name="ground <img src=x onerror=alert(1)>"
)


def _run(*argv) -> int:
    return cli.main([str(a) for a in argv])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two real runs of the tiny scene: a baseline, and a run with one more configuration."""
    root = tmp_path_factory.mktemp("report")
    scene = root / "tiny_box.toml"
    scene.write_text(SCENE)
    common = ["--repetitions", "2", "--cache-dir", root / "cache"]
    assert (
        _run(
            "run",
            scene,
            "-t",
            "shadow_map:resolution=64",
            "-t",
            "shadow_volume",
            "-o",
            root / "base",
            *common,
        )
        == 0
    )
    assert (
        _run(
            "run",
            scene,
            "-t",
            "shadow_map:resolution=64|256",
            "-t",
            "shadow_volume",
            "-o",
            root / "run",
            *common,
        )
        == 0
    )
    return root


@pytest.fixture(scope="module")
def report(runs):
    """The report of the second run against the first: RUN/report/index.html."""
    assert _run("report", runs / "run", "--baseline", runs / "base") == 0
    return runs / "run" / "report"


def _pages(folder: Path) -> list[Path]:
    return sorted(folder.rglob("*.html"))


def test_report_command_writes_a_folder_and_says_where(runs, capsys):
    out = runs / "elsewhere" / "my_report.html"
    assert _run("report", runs / "base", "-o", out) == 0
    stdout = capsys.readouterr().out
    assert f"wrote {out}" in stdout and " s" in stdout
    assert out.is_file() and (out.parent / "cases" / "0.html").is_file()
    assert (out.parent / "static" / "report.js").is_file()
    assert 'href="../my_report.html"' in (out.parent / "cases" / "0.html").read_text()


def test_report_says_its_stages_and_steps_to_its_progress_callback(runs, capsys):
    """Issue 26 item 9: the report's progress, a step a metric's plots and a step a case;
    the ``report`` verb shows it on a terminal only (its stderr here is no terminal)."""
    results = json.loads((runs / "base" / "results.json").read_text())
    seen = []
    html.build_report(runs / "base", runs / "progress", progress=lambda *event: seen.append(event))
    metrics = html.pareto.error_metrics(results)
    cases = seen.index(("stage", ("cases", 2)))
    assert seen[:cases] == [("stage", ("plots", len(metrics)))] + [("step", m) for m in metrics]
    assert seen[cases + 1 :] == [("step", c["id"]) for c in results["cases"]]
    assert _run("report", runs / "base", "-o", runs / "progress") == 0
    assert capsys.readouterr().err == ""


def test_scene_text_is_escaped(report):
    pages = _pages(report)
    assert len(pages) == 1 + 3  # index and one page a case
    for page in pages:
        html = page.read_text()
        assert "<script>alert" not in html and "<b>bold</b>" not in html, page
    index = (report / "index.html").read_text()
    assert "&lt;script&gt;alert(&#39;pwned&#39;)&lt;/script&gt; &amp;" in index
    assert "&lt;script&gt;" in (report / "cases" / "0.html").read_text()


def test_folder_is_self_contained(report):
    for path in report.rglob("*"):
        if path.suffix in (".html", ".css", ".js"):
            text = path.read_text()
            assert not re.search(r"https?://", text), path
            assert "//" not in re.findall(r'(?:src|href)="([^"]*)"', text), path
    # Every local reference resolves to a file inside the folder.
    for page in _pages(report):
        for ref in re.findall(r'(?:src|href)="([^"#]+)"', page.read_text()):
            target = (page.parent / ref).resolve()
            assert target.is_file(), (page, ref)
            assert report.resolve() in target.parents, (page, ref)


def test_the_report_lists_what_was_simulated(report, runs):
    """Issue 5: the report says which effects each scene simulated and what it traced."""
    results = json.loads((runs / "run" / "results.json").read_text())
    (row,) = simulated(results)
    assert row["effects"] == ["hard_shadows"] and row["cases"] == 3
    assert row["counters"]["primary_rays"] == 96 * 72
    assert row["counters"]["reflection_rays"] == 0 and row["counters"]["area_light_samples"] == 0
    index = (report / "index.html").read_text()
    assert "What was simulated" in index and "<td>hard_shadows</td>" in index
    assert (
        "Effects this scene simulates: hard_shadows." in (report / "cases" / "0.html").read_text()
    )


def test_baseline_differences_are_shown(report):
    index = (report / "index.html").read_text()
    assert "Against the baseline" in index
    assert "Only in this run" in index and "shadow_map-" in index
    case = (report / "cases" / "0.html").read_text()
    assert "<th>baseline</th>" in case and "Baseline <kbd>4</kbd>" in case


def test_baseline_file_without_artifacts_is_accepted(runs):
    from shadowproof.harness.records.results import baseline_record, read_results, write_baseline

    baseline = runs / "baseline.json"
    write_baseline(baseline, baseline_record(read_results(runs / "base"), "base"))
    out = runs / "against_file"
    assert _run("report", runs / "run", "-o", out, "--baseline", baseline) == 0
    index = (out / "index.html").read_text()
    assert "Against the baseline" in index and "baseline.json" in index
    assert "Baseline <kbd>4</kbd>" not in (out / "cases" / "0.html").read_text()


def test_bad_input_is_one_line_and_exit_2(runs, capsys, tmp_path):
    assert _run("report", tmp_path / "nothing") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such results file" in err[0]
    assert _run("report", runs / "base", "-o", runs / "base" / "index.html") == 2
    assert "its own folder" in capsys.readouterr().err


# ------------------------------------------------ the report's parts, each on its own data


def _case(n, technique, agreement, gpu_ms, scene="s"):
    return {
        "id": f"{scene}/light0/{technique}-{n}",
        "scene": scene,
        "light": 0,
        "effect": "hard_shadows",
        "technique": technique,
        "params": {"n": n},
        "metrics": {"agreement": agreement, "scored_pixels": 100},
        "timing": {"technique_gpu_ms": gpu_ms},
    }


def test_lead_metric_is_agreement_else_the_first_error_metric():
    assert html.lead_metric(["iou", "agreement"]) == "agreement"
    assert html.lead_metric(["visibility_mae", "ssim"]) == "visibility_mae"
    assert html.lead_metric([]) is None


def test_overview_rows_put_each_configuration_in_its_column():
    records = [
        {"label": "a", "key": ("s", 0, "h"), "n": 0},
        {"label": "b", "key": ("s", 0, "h"), "n": 1},
        {"label": "b", "key": ("t", 0, "h"), "n": 2},
    ]
    groups = {("s", 0, "h"): {"scene": "s", "light": 0}, ("t", 0, "h"): {"scene": "t", "light": 0}}
    columns, rows = html.overview_rows(records, groups, {"t": {"description": "tee"}})
    assert columns == ["a", "b"]
    assert [[c and c["n"] for c in row["cells"]] for row in rows] == [[0, 1], [None, 2]]
    assert [row["description"] for row in rows] == ["", "tee"]


def test_baseline_view_pairs_cases_by_id_and_judges_the_change():
    run = [_case(0, "shadow_map", 0.99, 2.0), _case(1, "shadow_map", 0.98, 3.0)]
    base = {
        "created": "then",
        "cases": [_case(0, "shadow_map", 0.995, 4.0), _case(2, "shadow_volume", 1.0, 1.0)],
    }
    records = [{"n": 0}, {"n": 1}]
    view = html.baseline_view(records, run, base, "base.json", "agreement")
    (matched,) = view["matched"]
    assert matched["now"] == "99.000 %" and matched["then"] == "99.500 %"
    assert matched["delta"] == "-0.500 pp" and matched["judge"] == "worse"
    assert matched["ms_ratio"] == 0.5
    assert view["only_run"] == [{"n": 1}]
    assert view["only_baseline"] == ["s/light0/shadow_volume-2"]


def test_front_groups_plot_only_metrics_that_vary(tmp_path):
    results = {
        "cases": [
            _case(0, "shadow_map", 0.9, 1.0),
            _case(1, "shadow_volume", 1.0, 2.0),
            _case(2, "shadow_map", 0.9, 1.0, scene="flat"),
            _case(3, "shadow_volume", 0.9, 2.0, scene="flat"),
        ]
    }
    seen = []
    groups, plots = html.front_groups(
        results, ["agreement"], tmp_path, {}, lambda kind, payload: seen.append((kind, payload))
    )
    assert plots == 1
    assert seen == [("stage", ("plots", 1)), ("step", "agreement")]
    varied, flat = groups[("s", 0, "hard_shadows")], groups[("flat", 0, "hard_shadows")]
    assert varied["by_metric"]["agreement"]["plot"] == "img/plots/g0-m0.svg"
    # The plot is an SVG document with a marker a configuration (tests/test_front_plot.py
    # checks what it draws); the flat scene's is not written.
    svg = ElementTree.parse(tmp_path / "img/plots/g0-m0.svg").getroot()
    assert svg.tag == "{http://www.w3.org/2000/svg}svg" and svg.get("width") == "600"
    assert sorted(tmp_path.joinpath("img/plots").iterdir()) == [tmp_path / "img/plots/g0-m0.svg"]
    assert set(varied["by_metric"]["agreement"]["positions"]) == {
        "s/light0/shadow_map-0",
        "s/light0/shadow_volume-1",
    }
    assert flat["by_metric"]["agreement"]["plot"] is None
    assert flat["by_metric"]["agreement"]["constant"] == 0.9


def test_prepare_output_refuses_the_run_folder_and_a_file(tmp_path):
    with pytest.raises(html.ReportError, match="must go into its own folder"):
        html.prepare_output(tmp_path, tmp_path / "index.html")
    (tmp_path / "taken").write_text("")
    with pytest.raises(html.ReportError, match="exists and is not a folder"):
        html.prepare_output(tmp_path, tmp_path / "taken" / "index.html")
    out = html.prepare_output(tmp_path, tmp_path / "report" / "index.html")
    assert sorted(p.name for p in out.iterdir()) == sorted([html.MARKER, "cases", "img", "static"])
    assert {p.name for p in (out / "static").iterdir()} == {"report.css", "report.js"}


def test_baseline_image_only_from_a_run_with_artifacts(tmp_path):
    import numpy as np

    from shadowproof.harness.records.images import write_exr

    write_exr(tmp_path / "v.exr", np.array([[0.0, 1.0]], np.float32))
    case = {"artifacts": {"technique_visibility": "v.exr"}}
    assert html.baseline_image(case, tmp_path, tmp_path / "out.png")
    grey = np.rint(html.read_image(tmp_path / "out.png")[0, :, 0] * 255).astype(int)
    assert grey.tolist() == [colour_bars.SHADOW_GREY, colour_bars.LIT_GREY]
    assert not html.baseline_image({"metrics": {}}, tmp_path, tmp_path / "none.png")
    assert not (tmp_path / "none.png").exists()


@contextmanager
def _chromium():
    if not CHROMIUM.is_file():
        pytest.fail(
            f"{CHROMIUM} is missing: the report's browser test needs Debian's "
            "Chromium (apt-get install -y chromium; .ci/run installs it)"
        )
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail(
            "the report's browser test needs Playwright: pip install '.[test]' "
            "(never `playwright install`: it drives /usr/bin/chromium)"
        )
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS)
        try:
            yield browser
        finally:
            browser.close()


def _open(browser, url):
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    problems = []
    page.on(
        "console",
        lambda m: (
            problems.append(f"console {m.type}: {m.text}")
            if m.type in ("error", "warning")
            else None
        ),
    )
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url}"))
    page.goto(url, wait_until="load")
    return page, problems


def _broken_images(page):
    return page.evaluate(
        "Array.from(document.images)"
        ".filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src)"
    )


def _visible_layers(page):
    return page.evaluate(
        "Array.from(document.querySelectorAll('[data-layer]'))"
        ".filter(i => getComputedStyle(i).visibility === 'visible')"
        ".map(i => i.dataset.layer)"
    )


@pytest.mark.slow
def test_report_in_a_real_browser(report):
    with _chromium() as browser:
        page, problems = _open(browser, (report / "index.html").as_uri())
        assert page.evaluate("document.images.length") > 0
        assert _broken_images(page) == []
        # The accuracy-against-time plots are SVG files (reports/front_plot.py) that load
        # at their full size.
        plots = (
            "Array.from(document.querySelectorAll('figure.plot img'))"
            ".map(i => [i.src, i.naturalWidth])"
        )
        drawn = page.evaluate(plots)
        assert drawn and all(src.endswith(".svg") and w == 600 for src, w in drawn), drawn
        # The metric switch shows one block at a time; a bound marks the cheapest row.
        visible = (
            "Array.from(document.querySelectorAll('.metric-block')).filter(b => !b.hidden).length"
        )
        assert page.evaluate(visible) == 1
        page.fill("#error-bound", "1")
        assert "Cheapest with error" in page.inner_text("[data-metric=own] [data-cheapest]")
        page.click("table.overview td.cell a")
        page.wait_for_load_state("load")
        assert "/cases/" in page.url
        assert problems == []

        page, problems = _open(browser, (report / "cases" / "1.html").as_uri())
        assert _broken_images(page) == []
        assert _visible_layers(page) == ["reference"]
        page.click("[data-show=technique]")
        assert _visible_layers(page) == ["technique"]
        page.keyboard.press("3")
        assert _visible_layers(page) == ["errors"]
        # The slider: the technique over the reference, clipped at the slider.
        page.click("[data-show=split]")
        assert _visible_layers(page) == ["reference", "technique"]
        clip = "getComputedStyle(document.querySelector('[data-layer=technique]')).clipPath"
        before = page.evaluate(clip)
        page.focus("[data-slider]")
        for _ in range(10):
            page.keyboard.press("ArrowLeft")
        after = page.evaluate(clip)
        assert before != after and "inset" in after
        stage = page.locator("[data-stage]").bounding_box()
        page.mouse.click(stage["x"] + 0.8 * stage["width"], stage["y"] + stage["height"] / 2)
        assert page.evaluate(clip) != after
        # Zoom to pixels.
        width = "document.querySelector('[data-layer=reference]').getBoundingClientRect().width"
        assert page.evaluate(width) == pytest.approx(96)
        page.focus("[data-zoom]")
        page.keyboard.press("ArrowRight")
        assert page.evaluate(width) == pytest.approx(192)
        assert (
            page.evaluate(
                "getComputedStyle(document.querySelector('[data-layer=errors]')).imageRendering"
            )
            == "pixelated"
        )
        assert problems == []


@pytest.mark.slow
def test_the_zoom_viewer_keeps_its_layers_registered(report):
    """issue 26 item 5: at every zoom and window size each layer covers exactly the base
    layer's box (before, the stage was as wide as the viewport, so at 4x in a 1400 px window
    the reference was 2560 px wide and the other layers 1350 px); the caption follows the
    layer shown."""
    boxes = (
        "Array.from(document.querySelectorAll('[data-layer]')).map(i => {"
        " const r = i.getBoundingClientRect();"
        " return [i.dataset.layer, r.left, r.top, r.width, r.height]; })"
    )
    caption = (
        "Array.from(document.querySelectorAll('[data-caption]'))"
        ".filter(p => !p.hidden).map(p => p.dataset.caption)"
    )
    with _chromium() as browser:
        for width in (1400, 1024):
            page = browser.new_page(viewport={"width": width, "height": 900})
            page.goto((report / "cases" / "1.html").as_uri(), wait_until="load")
            for zoom in (1, 8, 16):  # 96 px wide: 16x overflows both windows
                page.evaluate(
                    "z => { const e = document.querySelector('[data-zoom]'); e.value = z;"
                    " e.dispatchEvent(new Event('input')); }",
                    str(zoom),
                )
                layers = page.evaluate(boxes)
                base = [b for b in layers if b[0] == "reference"][0][1:]
                assert base[2] == pytest.approx(96 * zoom) and base[3] == pytest.approx(72 * zoom)
                for name, *box in layers:
                    assert box == pytest.approx(base), (width, zoom, name)
            assert page.evaluate(caption) == ["visibility"]
            page.keyboard.press("3")
            assert page.evaluate(caption) == ["errors"]
            page.close()


# --- every effect speaks (issue 17) ---------------------------------------------------------

#: Small copies of a built-in soft-shadow scene and mirror scene (same geometry and lights).
EFFECT_SCENES = {"soft_contact": (64, 48), "mirror_floor": (80, 60)}


def _small_builtin(name: str, size, folder: Path) -> Path:
    text = (BUILTIN_DIR / f"{name}.toml").read_text()
    text, replaced = re.subn(
        r"resolution = \[\d+, \d+\]", f"resolution = [{size[0]}, {size[1]}]", text
    )
    assert replaced == 1
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def effects(tmp_path_factory):
    """A real run of a soft-shadow and a mirror scene with every technique for their effects,
    its report written by ``run --report``; and what the run printed."""
    root = tmp_path_factory.mktemp("effects")
    scenes = [_small_builtin(name, size, root) for name, size in EFFECT_SCENES.items()]
    printed = io.StringIO()
    with redirect_stdout(printed):
        assert (
            _run(
                "run",
                *scenes,
                "--repetitions",
                "2",
                "--reference-samples",
                "256",
                "--cache-dir",
                root / "cache",
                "-o",
                root / "run",
                "--report",
            )
            == 0
        )
    results = json.loads((root / "run" / "results.json").read_text())
    return {
        "run": root / "run",
        "report": root / "run" / "report",
        "results": results,
        "printed": printed.getvalue(),
    }


def _case_number(results, effect, technique=None) -> int:
    return next(
        n
        for n, c in enumerate(results["cases"])
        if c["effect"] == effect and technique in (None, c["technique"])
    )


def test_run_with_report_says_where_the_report_is(effects):
    lines = effects["printed"].strip().splitlines()
    index = effects["run"] / "report" / "index.html"
    assert index.is_file()
    assert lines[-1] == f"report: {index}"  # not a terminal: the path, not a file:// address
    assert lines[-2].startswith(f"wrote {index} (") and "pages" in lines[-2]
    assert lines[-3] == f"wrote {effects['run'] / 'results.json'} (7 cases)"
    assert lines[-4].startswith("timings: GL ran on a software rasteriser (llvmpipe")


def test_run_lines_name_the_report_command_and_the_software_rasteriser(tmp_path):
    out = tmp_path / "run"
    assert progress.report_line(out, written=False) == (
        f"report: `shadowproof report {out}` writes {out / 'report' / 'index.html'} "
        "(or run with --report)"
    )
    assert progress.report_line(out, written=True, terminal=True) == (
        f"report: {(out / 'report' / 'index.html').resolve().as_uri()}"
    )
    # The harness names the report's default index without importing the report.
    assert html.resolve_output(out, None) == out / progress.REPORT_INDEX
    gpu = {"environment": {"gl_renderer": "NVIDIA H100 80GB HBM3/PCIe/SSE2"}, "cases": [{}]}
    assert progress.closing_lines(gpu, out) == [f"wrote {out / 'results.json'} (1 case)"]
    cpu = {"environment": {"gl_renderer": "llvmpipe (LLVM 15.0.6, 256 bits)"}, "cases": []}
    (note, wrote) = progress.closing_lines(cpu, out)
    assert "software rasteriser (llvmpipe (LLVM 15.0.6, 256 bits))" in note
    assert wrote == f"wrote {out / 'results.json'} (0 cases)"


def test_overview_colours_every_case_on_its_effects_scale(effects):
    page = (effects["report"] / "index.html").read_text()
    cells = re.findall(r'<td class="cell (\w+)" data-effect="(\w+)"', page)
    per_effect = Counter(c["effect"] for c in effects["results"]["cases"])
    assert per_effect == {"soft_shadows": 3, "hard_shadows": 3, "planar_reflections": 1}
    assert Counter(effect for bucket, effect in cells if bucket != "na") == per_effect
    # One legend per effect of the run, each with its scale's classes.
    legends = re.findall(r'data-legend-effect="(\w+)"', page)
    assert legends == ["hard_shadows", "soft_shadows", "planar_reflections"]
    assert "≤ 0.0025" in page and "soft_shadows: visibility_mae" in page
    # A soft cell leads with visibility_mae, then penumbra_mae and SSIM.
    soft = effects["results"]["cases"][_case_number(effects["results"], "soft_shadows")]
    assert f"p-mae {soft['metrics']['penumbra_mae']:.4g} &middot; ssim" in page


def test_colour_scales_judge_by_the_effects_own_errors():
    soft = catalogue.EFFECTS["soft_shadows"]
    assert html.cell_error({"visibility_mae": 0.036, "agreement": 0.5}, soft) == 0.036
    assert html.error_bucket(0.036, soft.colour_scale.edges) == "e5"  # <= 0.04
    assert html.error_bucket(0.18, soft.colour_scale.edges) == "e6"
    reflections = catalogue.EFFECTS["planar_reflections"]
    # The worse of a wrong reflected surface and a wrong shadow in the mirror colours it.
    error = html.cell_error(
        {"reflected_geometry_mismatch_rate": 1e-5, "reflected_agreement": 0.995}, reflections
    )
    assert error == pytest.approx(0.005)
    assert html.error_bucket(error, reflections.colour_scale.edges) == "e5"
    assert (
        html.cell_error(
            {"reflected_geometry_mismatch_rate": 0.0, "reflected_agreement": None}, reflections
        )
        == 0.0
    )
    assert html.cell_error({}, reflections) is None
    assert html.error_bucket(None, reflections.colour_scale.edges) == "na"


def test_scored_pixels_and_signed_error_read_back_from_the_error_image(tmp_path):
    """The histogram's pixels are those the soft error image draws as scored, by construction."""
    v = np.array([[0.0, 0.5, 1.0, np.nan], [0.2, 0.2, 0.9, 0.4]], np.float32)
    r = np.array([[0.0, 0.9, 0.5, 0.0], [0.2, 0.0, 0.9, 0.6]], np.float32)
    scored = np.array([[True, True, True, False], [True, True, True, False]])
    image = signed_difference_image(v, r, scored, np.zeros_like(scored))
    html.write_png(tmp_path / "errors.png", image)
    write_exr(tmp_path / "v.exr", v)
    write_exr(tmp_path / "r.exr", r)
    np.testing.assert_array_equal(
        html.scored_by_error_image(tmp_path / "errors.png"), scored & np.isfinite(v)
    )
    diff = html.signed_error(tmp_path / "v.exr", tmp_path / "r.exr", tmp_path / "errors.png")
    np.testing.assert_allclose(sorted(diff), sorted([0.0, 0.4, -0.5, 0.0, -0.2, 0.0]), atol=1e-6)


def _page(effects, n) -> str:
    return (effects["report"] / "cases" / f"{n}.html").read_text()


def test_soft_case_page_has_its_legend_histogram_stderr_and_penumbra_plot(effects):
    results = effects["results"]
    n = _case_number(results, "soft_shadows", "pcss")
    assert "reference_stderr" in results["cases"][n]["artifacts"]
    page = _page(effects, n)
    assert 'data-legend="signed-difference"' in page and 'data-legend="error-classes"' not in page
    assert page.count('data-image-type="signed-difference"') == 2  # the viewer and side by side
    plots = re.findall(r'data-plot="(\w+)"', page)
    assert plots == ["histogram", "stderr", "accuracy"]
    assert "penumbra_mae against GPU time" in page
    assert "acne" not in page.split('id="metrics"')[0]  # no hard-shadow legend above


def test_reflection_case_page_shows_the_reflected_layers_and_their_legend(effects):
    n = _case_number(effects["results"], "planar_reflections")
    page = _page(effects, n)
    assert 'data-legend="reflection-classes"' in page and "reflected geometry mismatch" in page
    assert 'alt="reference reflected visibility"' in page
    assert 'data-image-type="reflection-classes"' in page
    # One configuration draws reflections here: the page says why there is no plot.
    assert "This is the only configuration of mirror_floor / light 0" in page
    hard = _page(effects, _case_number(effects["results"], "hard_shadows"))
    assert 'data-legend="error-classes"' in hard and "reflected geometry mismatch" not in hard


@pytest.mark.slow
def test_soft_and_reflection_pages_in_a_real_browser(effects):
    results = effects["results"]
    expected = {
        "soft_shadows": ("signed-difference", 3),
        "planar_reflections": ("reflection-classes", 0),
        "hard_shadows": ("error-classes", None),
    }
    with _chromium() as browser:
        page, problems = _open(browser, (effects["report"] / "index.html").as_uri())
        assert _broken_images(page) == []
        coloured = page.evaluate(
            "Array.from(document.querySelectorAll('td.cell[data-effect]'))"
            ".filter(c => !c.classList.contains('na')).length"
        )
        assert coloured == len(results["cases"])
        assert problems == []
        for effect, (image_type, plots) in expected.items():
            n = _case_number(results, effect)
            page, problems = _open(browser, (effects["report"] / "cases" / f"{n}.html").as_uri())
            assert page.evaluate("document.images.length") >= 4
            assert _broken_images(page) == []
            legends = page.evaluate(
                "Array.from(document.querySelectorAll('[data-legend]')).map(e => e.dataset.legend)"
            )
            types = page.evaluate(
                "Array.from(new Set(Array.from(document.querySelectorAll("
                "'[data-image-type]')).map(e => e.dataset.imageType)))"
            )
            assert legends == [image_type] and types == [image_type]
            if plots is not None:
                assert page.evaluate("document.querySelectorAll('img[data-plot]').length") == plots
            page.keyboard.press("3")
            assert _visible_layers(page) == ["errors"]
            assert problems == []


ANIMATED_SCENE = moving_camera_cube_toml("anim_report")


@pytest.mark.slow
def test_animated_case_page_has_a_frame_slider_heat_and_curves(tmp_path):
    """An animated csm case: every frame's error classes and cascade index, the flicker
    heat and the per-frame curves; the slider shows another frame, no console error."""
    scene = tmp_path / "anim_report.toml"
    scene.write_text(ANIMATED_SCENE)
    out = tmp_path / "run"
    assert (
        cli.main(["run", str(scene), "-t", "csm", "--repetitions", "1", "-o", str(out), "--report"])
        == 0
    )
    page_path = out / "report" / "cases" / "0.html"
    html = page_path.read_text()
    assert html.count("-errors.png") >= 1 and "data-frame-slider" in html
    img = out / "report" / "img"
    assert len(list(img.glob("c0-frame*-errors.png"))) == 3
    assert len(list(img.glob("c0-frame*-cascades.png"))) == 3
    assert (img / "c0-flicker-heat.png").is_file() and (img / "c0-frames.png").is_file()
    with _chromium() as browser:
        page, problems = _open(browser, page_path.as_uri())
        assert _broken_images(page) == []
        page.locator("[data-frame-slider]").fill("2")
        assert (
            page.locator("img[data-frame=errors]")
            .get_attribute("src")
            .endswith("c0-frame0002-errors.png")
        )
        assert (
            page.locator("img[data-frame=cascades]")
            .get_attribute("src")
            .endswith("c0-frame0002-cascades.png")
        )
        assert page.locator("[data-frame-label]").text_content() == "frame 2 of 3"
        assert problems == []
