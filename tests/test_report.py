"""The HTML report of a real (tiny) run: escaping, a self-contained folder, and a real browser.

The browser test drives Debian's Chromium (``/usr/bin/chromium``) through Playwright; CI
installs it (``.ci/run``). Without it the test fails, saying how to install it: a report
nobody has opened in a browser is not tested.
"""

from __future__ import annotations

import json
import re
from contextlib import contextmanager
from pathlib import Path

import pytest

from shadowproof.harness import cli
from shadowproof.reports import html
from shadowproof.reports.html import simulated
from helpers import cube_scene_toml

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu",
                  "--disable-background-networking", "--disable-component-update",
                  "--disable-sync", "--no-first-run"]

HOSTILE = "<script>alert('pwned')</script> & \\\"quoted\\\" <b>bold</b>"

SCENE = cube_scene_toml("tiny_box", description=HOSTILE,
                        ground_name="ground <img src=x onerror=alert(1)>")


def _run(*argv) -> int:
    return cli.main([str(a) for a in argv])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two real runs of the tiny scene: a baseline, and a run with one more configuration."""
    root = tmp_path_factory.mktemp("report")
    scene = root / "tiny_box.toml"
    scene.write_text(SCENE)
    common = ["--repetitions", "2", "--cache-dir", root / "cache"]
    assert _run("run", scene, "-t", "shadow_map:resolution=64", "-t", "shadow_volume",
                "-o", root / "base", *common) == 0
    assert _run("run", scene, "-t", "shadow_map:resolution=64|256", "-t", "shadow_volume",
                "-o", root / "run", *common) == 0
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
    assert "Effects this scene simulates: hard_shadows." in (report / "cases" / "0.html").read_text()


def test_baseline_differences_are_shown(report):
    index = (report / "index.html").read_text()
    assert "Against the baseline" in index
    assert "Only in this run" in index and "shadow_map-" in index
    case = (report / "cases" / "0.html").read_text()
    assert "<th>baseline</th>" in case and "Baseline <kbd>4</kbd>" in case


def test_baseline_file_without_artifacts_is_accepted(runs):
    from shadowproof.harness.results import baseline_record, read_results, write_baseline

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
    return {"id": f"{scene}/light0/{technique}-{n}", "scene": scene, "light": 0,
            "effect": "hard_shadows", "technique": technique, "params": {"n": n},
            "metrics": {"agreement": agreement, "scored_pixels": 100},
            "timing": {"technique_gpu_ms": gpu_ms}}


def test_lead_metric_is_agreement_else_the_first_error_metric():
    assert html.lead_metric(["iou", "agreement"]) == "agreement"
    assert html.lead_metric(["visibility_mae", "ssim"]) == "visibility_mae"
    assert html.lead_metric([]) is None


def test_overview_rows_put_each_configuration_in_its_column():
    records = [{"label": "a", "key": ("s", 0, "h"), "n": 0},
               {"label": "b", "key": ("s", 0, "h"), "n": 1},
               {"label": "b", "key": ("t", 0, "h"), "n": 2}]
    groups = {("s", 0, "h"): {"scene": "s", "light": 0}, ("t", 0, "h"): {"scene": "t", "light": 0}}
    columns, rows = html.overview_rows(records, groups, {"t": {"description": "tee"}})
    assert columns == ["a", "b"]
    assert [[c and c["n"] for c in row["cells"]] for row in rows] == [[0, 1], [None, 2]]
    assert [row["description"] for row in rows] == ["", "tee"]


def test_baseline_view_pairs_cases_by_id_and_judges_the_change():
    run = [_case(0, "shadow_map", 0.99, 2.0), _case(1, "shadow_map", 0.98, 3.0)]
    base = {"created": "then", "cases": [_case(0, "shadow_map", 0.995, 4.0),
                                         _case(2, "shadow_volume", 1.0, 1.0)]}
    records = [{"n": 0}, {"n": 1}]
    view = html.baseline_view(records, run, base, "base.json", "agreement")
    (matched,) = view["matched"]
    assert matched["now"] == "99.000 %" and matched["then"] == "99.500 %"
    assert matched["delta"] == "-0.500 pp" and matched["judge"] == "worse"
    assert matched["ms_ratio"] == 0.5
    assert view["only_run"] == [{"n": 1}]
    assert view["only_baseline"] == ["s/light0/shadow_volume-2"]


def test_front_groups_plot_only_metrics_that_vary(tmp_path):
    results = {"cases": [_case(0, "shadow_map", 0.9, 1.0), _case(1, "shadow_volume", 1.0, 2.0),
                         _case(2, "shadow_map", 0.9, 1.0, scene="flat"),
                         _case(3, "shadow_volume", 0.9, 2.0, scene="flat")]}
    groups, plots = html.front_groups(results, ["agreement"], tmp_path, {})
    assert plots == 1
    varied, flat = groups[("s", 0, "hard_shadows")], groups[("flat", 0, "hard_shadows")]
    assert varied["by_metric"]["agreement"]["plot"] == "img/plots/g0-m0.png"
    assert (tmp_path / "img/plots/g0-m0.png").is_file()
    assert set(varied["by_metric"]["agreement"]["positions"]) == {"s/light0/shadow_map-0",
                                                                  "s/light0/shadow_volume-1"}
    assert flat["by_metric"]["agreement"]["plot"] is None
    assert flat["by_metric"]["agreement"]["constant"] == 0.9


def test_prepare_output_refuses_the_run_folder_and_a_file(tmp_path):
    with pytest.raises(html.ReportError, match="must go into its own folder"):
        html.prepare_output(tmp_path, tmp_path / "index.html")
    (tmp_path / "taken").write_text("")
    with pytest.raises(html.ReportError, match="exists and is not a folder"):
        html.prepare_output(tmp_path, tmp_path / "taken" / "index.html")
    out = html.prepare_output(tmp_path, tmp_path / "report" / "index.html")
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [html.MARKER, "cases", "img", "static"])
    assert {p.name for p in (out / "static").iterdir()} == {"report.css", "report.js"}


def test_baseline_image_only_from_a_run_with_artifacts(tmp_path):
    from shadowproof.harness.images import write_exr
    import numpy as np

    write_exr(tmp_path / "v.exr", np.array([[0.0, 1.0]], np.float32))
    case = {"artifacts": {"technique_visibility": "v.exr"}}
    assert html.baseline_image(case, tmp_path, tmp_path / "out.png")
    grey = np.rint(html.read_image(tmp_path / "out.png")[0, :, 0] * 255).astype(int)
    assert grey.tolist() == [html.SHADOW_GREY, html.LIT_GREY]
    assert not html.baseline_image({"metrics": {}}, tmp_path, tmp_path / "none.png")
    assert not (tmp_path / "none.png").exists()


@contextmanager
def _chromium():
    if not CHROMIUM.is_file():
        pytest.fail(f"{CHROMIUM} is missing: the report's browser test needs Debian's "
                    "Chromium (apt-get install -y chromium; .ci/run installs it)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail("the report's browser test needs Playwright: pip install '.[test]' "
                    "(never `playwright install`: it drives /usr/bin/chromium)")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS)
        try:
            yield browser
        finally:
            browser.close()


def _open(browser, url):
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    problems = []
    page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}")
            if m.type in ("error", "warning") else None)
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url}"))
    page.goto(url, wait_until="load")
    return page, problems


def _broken_images(page):
    return page.evaluate("Array.from(document.images)"
                         ".filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src)")


def _visible_layers(page):
    return page.evaluate("Array.from(document.querySelectorAll('[data-layer]'))"
                         ".filter(i => getComputedStyle(i).visibility === 'visible')"
                         ".map(i => i.dataset.layer)")


@pytest.mark.slow
def test_report_in_a_real_browser(report):
    with _chromium() as browser:
        page, problems = _open(browser, (report / "index.html").as_uri())
        assert page.evaluate("document.images.length") > 0
        assert _broken_images(page) == []
        # The metric switch shows one block at a time; a bound marks the cheapest row.
        visible = "Array.from(document.querySelectorAll('.metric-block')).filter(b => !b.hidden).length"
        assert page.evaluate(visible) == 1
        page.fill("#error-bound", "1")
        assert "Cheapest with error" in page.inner_text("[data-metric=m0] [data-cheapest]")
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
        assert page.evaluate("getComputedStyle(document.querySelector('[data-layer=errors]'))"
                             ".imageRendering") == "pixelated"
        assert problems == []
