"""Issue 28: hostile output folders and analysis documents, through ``cli.main``.

Every case of tests/make_hostile_files.py is built in a fresh folder and run in-process:
the exit code, the one error line naming the file (or link) and what is wrong, the victims
outside the output unchanged, nothing written that must not be, and no temporary file
left behind. The FIFO cases run in a child process under a timeout (a reader that opened
one would block). Then the report's fresh folder (finding 8) and the unique temporary
files (finding 4), each on its own. No test here traces a reference or renders: the run
folders and documents are hand-made, and none takes more than a few seconds.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import make_hostile_files as hostile
import pytest

from shadowproof.harness import cli
from shadowproof.harness.records.results import write_output, write_results
from shadowproof.reports import html, pages
from shadowproof.scenes.files import replacing


def _in_process(capsys, argv) -> tuple[int, str, str]:
    try:
        code = cli.main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's own exits
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def _leftovers(root: Path) -> list[Path]:
    """Temporary files and folders left under ``root``: every writer's names start with a
    dot (``.NAME-pidN-XXXXXXXX.tmp``, ``.report-pidN-XXXX.tmp``,
    ``.report-old-pidN-XXXX.tmp``); the report's marker is the one dotted name that stays."""
    return [
        p
        for p in root.rglob(".*")
        if p.name != hostile.REPORT_MARKER and not p.name.endswith(".toml")
    ]


def _check(case: hostile.Case, code: int, out: str, err: str) -> None:
    assert code == case.code, (case.id, err)
    if case.code == 2:
        assert err.startswith("shadowproof: error: ") and err.count("\n") == 1, err
        assert "internal failure" not in err and "Traceback" not in err, err
        assert str(case.names) in err, (str(case.names), err)
        assert case.fragment in err, (case.fragment, err)
    else:
        assert err == "", err
        assert out.startswith("wrote "), out
    for path, data in case.victims.items():
        assert path.read_bytes() == data, f"{path} was written through a link"
    for folder, names in case.folders.items():
        assert hostile.listing(folder) == names, f"{folder} was written through a link"
        assert (folder / "kept.txt").read_bytes() == hostile.VICTIM_BYTES
    for path in case.absent:
        assert not os.path.lexists(path), f"{path} was written"
    assert _leftovers(case.root) == []


@pytest.mark.parametrize("cid", list(hostile.CASES))
def test_hostile_case(cid, capsys, tmp_path):
    """Each case: issue 28's findings 1-8 (tests/make_hostile_files.py says which)."""
    _, build = hostile.CASES[cid]
    case = build(tmp_path)
    _check(case, *_in_process(capsys, case.argv))


def test_counts_of_hostile_cases():
    """The issue's cases are all here: findings 1 (4 links, each also in an earlier
    report's folder, and the folder), 2 (3 links),
    3 (5 links and 2 path names of the issue, and more), 4, 5 (2 bounds), 6 (10 faults),
    7 (camera.json nested 10,000 deep)."""
    by_finding = {}
    for finding, _ in hostile.CASES.values():
        by_finding[finding] = by_finding.get(finding, 0) + 1
    assert by_finding == {1: 10, 2: 3, 3: 17, 4: 2, 5: 6, 6: 32, 7: 6, 8: 2}
    for issue_case in (
        "report/index.html a symlink",
        "report/cases/0.html a symlink",
        "report/static/report.css a symlink",
        "report/static/report.js a symlink",
        "export -o E: E/camera.json a symlink",
        "scaling.json: a family name absolute",
        "scaling.json: a family name parent",
        "scaling.json: static/report.css a symlink",
        "scaling.json: scaling.html.tmp a symlink",
        "scaling.json: scaling a symlink",
        "bias.json: bias a symlink",
        "bias.json: bias/0.png a symlink",
        "bias.json: 3000 records",
        "scaling.json: 2000 families",
        "camera.json: nested 10,000 deep (lists)",
    ):
        assert issue_case in hostile.CASES


_CHILD = """
import sys
from shadowproof.harness import cli
sys.exit(cli.main(sys.argv[1:]))
"""


@pytest.mark.parametrize("name", hostile.FIFOS)
def test_a_fifo_is_refused_without_blocking(name, tmp_path):
    """A FIFO at scaling.json, bias.json or camera.json: refused from its ``stat`` (a
    blocking open would wait for a writer forever), in a child process under a timeout."""
    case = hostile.fifo_case(name, tmp_path)
    child = subprocess.run(
        [sys.executable, "-c", _CHILD, *case.argv],
        capture_output=True,
        text=True,
        timeout=120,
    )
    _check(case, child.returncode, child.stdout, child.stderr)


# ------------------------------------------------ finding 8: the report's fresh folder


@pytest.fixture
def reported(tmp_path, capsys):
    """A run folder with a complete report; returns (run folder, its index's text)."""
    run_dir = hostile.run_folder(tmp_path)
    code, _, err = _in_process(capsys, ["report", run_dir])
    assert code == 0, err
    return run_dir, (run_dir / "report" / "index.html").read_text()


def _fail_while_writing(monkeypatch, make_error, seen: dict, run_dir: Path):
    """Make the case pages fail; first note what a reader of ``run_dir/report`` sees."""

    def fail(env, out_dir, *args):
        seen["index"] = (run_dir / "report" / "index.html").read_text()
        seen["work"] = out_dir
        raise make_error()

    monkeypatch.setattr(html, "write_case_pages", fail)


@pytest.mark.parametrize(
    "error, code",
    [
        (lambda: html.ReportError("no room for the pages"), 2),
        (lambda: OSError(28, "No space left on device"), 2),
        (lambda: RuntimeError("a bug"), 4),
        (KeyboardInterrupt, 130),
    ],
    ids=["user error", "full disk", "internal failure", "Ctrl-C"],
)
def test_a_failing_report_leaves_the_earlier_one_and_no_temporary_folder(
    reported, monkeypatch, capsys, error, code
):
    run_dir, before = reported
    seen = {}
    _fail_while_writing(monkeypatch, error, seen, run_dir)
    assert _in_process(capsys, ["report", run_dir])[0] == code
    assert seen["index"] == before  # a reader meanwhile saw the whole earlier report
    assert seen["work"].parent == run_dir and seen["work"].name.startswith(".report-")
    assert not seen["work"].exists()
    assert (run_dir / "report" / "index.html").read_text() == before
    assert _leftovers(run_dir) == []


def test_a_report_is_moved_into_place_whole(reported, monkeypatch, capsys):
    """While the new report is written, the old one is what a reader finds; after, the new
    one, with nothing of the old left."""
    run_dir, before = reported
    (run_dir / "report" / "cases" / "99.html").write_text("a page of an earlier run")
    seen = {}
    write_case_pages = html.write_case_pages

    def look(env, out_dir, *args):
        seen["index"] = (run_dir / "report" / "index.html").read_text()
        return write_case_pages(env, out_dir, *args)

    monkeypatch.setattr(html, "write_case_pages", look)
    code, out, err = _in_process(capsys, ["report", run_dir])
    assert code == 0, err
    assert seen["index"] == before
    assert not (run_dir / "report" / "cases" / "99.html").exists()
    assert (run_dir / "report" / "cases" / "0.html").is_file()
    assert (run_dir / "report" / hostile.REPORT_MARKER).is_file()
    assert _leftovers(run_dir) == []


def test_results_rewritten_during_the_report_is_refused(reported, monkeypatch, capsys):
    """A run finishing into the folder while the report reads it: its images may be of
    the other run, so the report is not moved into place (exit 2, the old one kept)."""
    run_dir, before = reported
    write_case_pages = html.write_case_pages

    def run_finishes(env, out_dir, *args):
        results = json.loads((run_dir / "results.json").read_text())
        results["created"] = "2026-02-02T00:00:00Z"
        write_results(run_dir / "results.json", results)  # as a run does: a new file
        return write_case_pages(env, out_dir, *args)

    monkeypatch.setattr(html, "write_case_pages", run_finishes)
    code, _, err = _in_process(capsys, ["report", run_dir])
    assert code == 2 and err.count("\n") == 1
    assert f"{run_dir / 'results.json'}: changed while the report was written" in err
    assert (run_dir / "report" / "index.html").read_text() == before
    assert _leftovers(run_dir) == []


def test_a_symlinked_output_the_user_named_stays_a_link(tmp_path, capsys):
    """``-o LINK`` to an earlier report: the report replaces the folder LINK points at,
    and LINK stays."""
    run_dir = hostile.run_folder(tmp_path)
    target = hostile.earlier_report(tmp_path / "elsewhere")
    named = tmp_path / "named"
    named.symlink_to(target)
    code, _, err = _in_process(capsys, ["report", run_dir, "-o", named])
    assert code == 0, err
    assert named.is_symlink() and (target / "cases" / "0.html").is_file()
    assert "the earlier report" not in (target / "index.html").read_text()
    assert _leftovers(tmp_path) == []


def test_publish_lets_the_last_of_two_reports_win(tmp_path):
    """Two reports finishing into one folder: each moves in whole; the later stays."""
    destination = tmp_path / "report"
    works = []
    for n in range(2):
        work = tmp_path / f".report-{n}.tmp"
        (work / "cases").mkdir(parents=True)
        (work / "index.html").write_text(f"report {n}")
        works.append(work)
    html.publish(works[0], destination)
    html.publish(works[1], destination)
    assert (destination / "index.html").read_text() == "report 1"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


# ------------------------------------------------ finding 4: unique temporary files


def test_two_writers_of_one_file_never_share_a_temporary(tmp_path):
    """The page writer's temporary was ``NAME.tmp`` for every writer; now each has its
    own, and the one that finishes last is what stays."""
    page = tmp_path / "scaling.html"
    with replacing(page) as first, replacing(page) as second:
        assert first != second and first.parent == second.parent == tmp_path
        first.write_text("first")
        second.write_text("second")
    assert page.read_text() == "first"  # the outer block ends last
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scaling.html"]


@pytest.mark.parametrize("error", [OSError(28, "No space left on device"), KeyboardInterrupt()])
def test_a_failing_write_leaves_no_temporary_and_the_old_file(tmp_path, error):
    page = tmp_path / "scaling.html"
    page.write_text("old")
    with pytest.raises(type(error)), replacing(page) as tmp:
        tmp.write_text("half a pa")
        raise error
    assert page.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scaling.html"]


def test_write_output_replaces_the_file_not_what_a_link_names(tmp_path):
    """The last step is a rename, which replaces a symlink instead of following it; the
    symlink is refused before that anyway."""
    target = hostile.victim(tmp_path)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "page.html").symlink_to(target)
    with pytest.raises(Exception, match="a symlink inside the output folder"):
        write_output(tmp_path / "out", "page.html", "text")
    assert target.read_bytes() == hostile.VICTIM_BYTES


def test_a_figure_failing_half_way_leaves_no_temporary(tmp_path, monkeypatch, capsys):
    """A figure that fails as it is saved (a full disk): exit 2 naming the disk's error,
    the earlier figure kept, no temporary file left."""
    folder = hostile.analysis_folder(tmp_path, "scaling.json", hostile.scaling_document())
    assert _in_process(capsys, ["report", folder])[0] == 0
    before = (folder / "scaling" / "sphere.png").read_bytes()

    def full_disk(fig, path, **kwargs):
        Path(path).write_bytes(b"\x89PNG half")
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr("matplotlib.figure.Figure.savefig", full_disk)
    code, _, err = _in_process(capsys, ["report", folder])
    assert code == 2 and "No space left on device" in err and err.count("\n") == 1
    assert (folder / "scaling" / "sphere.png").read_bytes() == before
    assert _leftovers(tmp_path) == []


def test_a_page_that_fails_to_render_writes_nothing(tmp_path, monkeypatch, capsys):
    folder = hostile.analysis_folder(tmp_path, "bias.json", hostile.bias_document())

    def broken(template, **context):
        raise RuntimeError("a template bug")

    monkeypatch.setattr(pages, "render_page", broken)
    assert _in_process(capsys, ["report", folder])[0] == 4
    assert not (folder / "bias.html").exists() and not (folder / "static").exists()
    assert _leftovers(tmp_path) == []
