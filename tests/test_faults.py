"""Faults during a run (issue 12, items 3 and 5; issue 13's hand-over): real processes and
real signals, each bounded by a timeout.

A run is started as the console script in its own session, so that the test can find
every process it left (case workers, the resource tracker, the scratch reaper) by session
id in /proc, and can send a terminal's Ctrl-C to the whole process group.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import SMALL_SCENE, as_in_a_terminal, cube_scene_toml, session_processes

from shadowproof.harness import cli
from shadowproof.harness.records import images
from shadowproof.harness.run import runner

SCRIPT = Path(sys.executable).parent / "shadowproof"
#: Seconds a run of the fault scene may take; the test fails rather than hang past it.
RUN_TIMEOUT_S = 300
#: Seconds the processes a killed run leaves get to go (the parent death signal is at once;
#: the resource tracker and the reaper see their pipe close).
CLEANUP_TIMEOUT_S = 30
#: Enough cases for two workers to be busy when a signal comes: a sweep of eight
#: shadow-map resolutions over two lights, five repetitions each.
SWEEP = ["-t", "shadow_map:resolution=64|96|128|192|256|384|512|768", "--repetitions", "5"]

pytestmark = [
    pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads processes from /proc"),
    pytest.mark.slow,  # whole runs in child processes, killed and signalled
]


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
                cmdline = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if int(fields[1]) == pid and b"spawn_main" in cmdline and fields[0] != "Z":
                found.append(int(entry.name))
    return found


def _wait_until(predicate, timeout=RUN_TIMEOUT_S, poll=0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(poll)
    raise AssertionError("timed out waiting")


def _gone(sid: int) -> bool:
    try:
        _wait_until(lambda: not session_processes(sid), CLEANUP_TIMEOUT_S)
    except AssertionError:
        return False
    return True


@pytest.fixture
def env(tmp_path):
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    return {
        **os.environ,
        "TMPDIR": str(scratch),
        "SHADOWPROOF_CACHE": str(tmp_path / "cache"),
        "LP_NUM_THREADS": "1",
    }


@pytest.fixture
def scene(tmp_path):
    path = tmp_path / "small_box.toml"
    path.write_text(SMALL_SCENE)
    return path


def _start(env, *argv):
    return subprocess.Popen(
        [str(SCRIPT), *map(str, argv)],
        env=env,
        start_new_session=True,
        preexec_fn=as_in_a_terminal,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _finish(process) -> tuple[int, str, str]:
    out, err = process.communicate(timeout=RUN_TIMEOUT_S)
    return process.returncode, out, err


def _progress_shows_cases(process, n=1):
    """Wait until the run has begun its cases (its workers exist and are busy)."""
    return _wait_until(lambda: len(_children(process.pid)) >= 1 and n)


def _no_scratch(env) -> bool:
    return not list(Path(env["TMPDIR"]).glob("shadowproof-*"))


def test_killed_case_worker_is_retried_and_the_run_completes(tmp_path, env, scene):
    out = tmp_path / "out"
    run = _start(env, "run", scene, "-o", out, "--jobs", "2", *SWEEP)
    workers = _wait_until(lambda: _children(run.pid))
    time.sleep(1.0)  # into the cases (the first worker starts with the first case)
    workers = _children(run.pid) or workers
    os.kill(workers[0], signal.SIGKILL)
    code, _, err = _finish(run)
    assert code == 0, err
    assert "Traceback" not in err
    cases = json.loads((out / "results.json").read_text())["cases"]
    assert len(cases) == 16 and len({c["id"] for c in cases}) == 16
    assert _gone(run.pid)


def test_a_case_worker_that_dies_again_is_exit_4(tmp_path, env, scene):
    """Every worker killed as soon as it appears: the retry dies too, exit 4, one line."""
    out = tmp_path / "out"
    run = _start(env, "run", scene, "-o", out, "--jobs", "2", *SWEEP)
    killed = set()
    while run.poll() is None:
        for pid in _children(run.pid):
            if pid not in killed:
                killed.add(pid)
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        time.sleep(0.01)
    code, _, err = _finish(run)
    assert code == cli.EXIT_INTERNAL, err
    lines = err.strip().splitlines()
    assert lines[-1].startswith("shadowproof: error: internal failure (WorkerDiedError: ")
    assert "died" in lines[-1] and "Traceback" not in err
    assert len(killed) >= 2
    assert not (out / "results.json").exists()
    assert _gone(run.pid)


@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT"])
def test_signal_of_the_run_stops_every_process(tmp_path, env, scene, how):
    """SIGTERM (to the run) is handled as Ctrl-C (SIGINT to the whole process group): exit
    143 or 130, one line, no traceback from the run or any worker, no process and no
    scratch folder left, the earlier results.json intact."""
    out = tmp_path / "out"
    first = _start(
        env, "run", scene, "-o", out, "-t", "shadow_map:resolution=64", "--repetitions", "1"
    )
    assert _finish(first)[0] == 0
    before = (out / "results.json").read_text()
    run = _start(env, "run", scene, "-o", out, "--replace", "--jobs", "2", "--no-cache", *SWEEP)
    _wait_until(lambda: _children(run.pid))
    time.sleep(1.0)
    if how == "SIGTERM":
        os.kill(run.pid, signal.SIGTERM)
    else:
        os.killpg(run.pid, signal.SIGINT)
    code, _, err = _finish(run)
    assert code == (cli.EXIT_TERMINATED if how == "SIGTERM" else cli.EXIT_INTERRUPTED), err
    assert "Traceback" not in err
    assert (
        err.strip()
        .splitlines()[-1]
        .startswith("shadowproof: terminated" if how == "SIGTERM" else "shadowproof: interrupted")
    )
    assert (out / "results.json").read_text() == before
    assert _gone(run.pid)
    assert _no_scratch(env)


@pytest.mark.parametrize("moment", ["reference", "cases"])
def test_sigkill_of_the_run_leaves_no_process_and_no_scratch_folder(tmp_path, env, scene, moment):
    """``kill -9`` of the run while it traces the reference or runs its cases: its workers,
    the resource tracker and the reaper go, and the reaper removes the scratch folder."""
    out = tmp_path / "out"
    run = _start(env, "run", scene, "-o", out, "--jobs", "2", "--no-cache", *SWEEP)
    if moment == "reference":
        _wait_until(lambda: list(Path(env["TMPDIR"]).glob("shadowproof-*")))
    else:
        _wait_until(lambda: _children(run.pid))
        time.sleep(1.0)
    os.kill(run.pid, signal.SIGKILL)
    run.communicate(timeout=RUN_TIMEOUT_S)
    assert run.returncode == -signal.SIGKILL
    assert _gone(run.pid), session_processes(run.pid)
    assert _wait_until(lambda: _no_scratch(env), CLEANUP_TIMEOUT_S)


def _mapped(pid: int, library: bytes) -> bool:
    try:
        return library in Path(f"/proc/{pid}/maps").read_bytes()
    except OSError:
        return False


@pytest.mark.parametrize(
    "moment, library", [("imports", b"_multiarray_umath"), ("main", b"moderngl")]
)
def test_ctrl_c_while_the_command_starts_exits_130_without_traceback(
    tmp_path, env, scene, moment, library
):
    """Ctrl-C while the console script imports its modules (numpy is loaded by the scene
    package, before ``main`` runs) or once ``run`` loads OpenGL: exit 130, no traceback."""
    run = _start(env, "run", scene, "-o", tmp_path / "out", *SWEEP)
    _wait_until(lambda: _mapped(run.pid, library) or run.poll() is not None, poll=0.001)
    os.killpg(run.pid, signal.SIGINT)
    code, _, err = _finish(run)
    assert "Traceback" not in err
    assert code == cli.EXIT_INTERRUPTED, err
    assert not (tmp_path / "out" / "results.json").exists()


def test_unexpected_error_is_exit_4_in_one_line(capsys, tmp_path, scene, monkeypatch):
    def broken(task):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(runner, "run_case", broken)
    code = cli.main(
        [
            "run",
            str(scene),
            "-o",
            str(tmp_path / "out"),
            "-t",
            "shadow_map:resolution=64",
            "--repetitions",
            "1",
        ]
    )
    err = capsys.readouterr().err
    assert code == cli.EXIT_INTERNAL
    assert err.strip().splitlines()[1:] == [  # after the progress line "reference small_box"
        "shadowproof: error: internal failure (ZeroDivisionError: division by zero); please "
        "report it with the command line"
    ]


@pytest.mark.parametrize("error", [errno.ENOSPC, errno.EROFS, errno.EACCES])
def test_full_or_read_only_output_is_one_line_and_keeps_the_old_results(
    capsys, tmp_path, scene, monkeypatch, error
):
    out = tmp_path / "out"
    args = [
        "run",
        str(scene),
        "-o",
        str(out),
        "-t",
        "shadow_map:resolution=64",
        "--repetitions",
        "1",
    ]
    assert cli.main(args) == 0
    before = (out / "results.json").read_text()
    capsys.readouterr()
    real, calls = images.write_png, []

    def failing(path, rgb):
        calls.append(path)
        raise OSError(error, os.strerror(error), str(path))

    monkeypatch.setattr(images, "write_png", failing)
    assert cli.main([*args, "--replace"]) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1] == f"shadowproof: error: {calls[0]}: {os.strerror(error)}"
    assert "Traceback" not in err
    assert (out / "results.json").read_text() == before
    assert not list(out.rglob(".*.tmp")) and not list(out.rglob(".results-*"))
    assert not list(out.glob(".replaced-*"))  # --replace put the old run's images back
    monkeypatch.setattr(images, "write_png", real)


def test_jobs_1_hands_the_traced_frame_to_its_cases(capsys, tmp_path, scene, monkeypatch):
    """Issue 13: each scene's first case read the reference back from the cache."""
    from shadowproof.reference import cache

    loads = []
    real = cache.ReferenceCache.load

    def counted(self, key, resolution=None):
        loads.append(key)
        return real(self, key, resolution)

    monkeypatch.setattr(cache.ReferenceCache, "load", counted)
    other = tmp_path / "other.toml"
    other.write_text(cube_scene_toml("other_box", resolution=(64, 48)))
    assert (
        cli.main(
            [
                "run",
                str(scene),
                str(other),
                "-o",
                str(tmp_path / "out"),
                "-t",
                "shadow_map:resolution=64|128",
                "--repetitions",
                "1",
            ]
        )
        == 0
    )
    assert len(loads) == 2 and len(set(loads)) == 2  # one look-up per scene, by the run


#: A run that dies (SIGKILL, nothing can run after it) once an image is written whole into
#: its temporary file, just before the rename that puts it in place.
DIES_MID_IMAGE_WRITE = """
import os, signal, sys
from shadowproof.harness import cli
rename = os.replace
def replace(source, target):
    if str(target).endswith(".exr"):
        os.kill(os.getpid(), signal.SIGKILL)
    return rename(source, target)
os.replace = replace
sys.exit(cli.main(sys.argv[1:]))
"""


def test_a_run_killed_mid_image_write_leaves_a_temporary_the_next_run_removes(tmp_path, scene):
    """Issue 28: a run killed mid image write left ``.NAME-XXXX.exr`` for good. The name
    now carries its writer's process id, and the next writer of the folder (holding its
    lock) removes every temporary of a process that has ended; a live one's stays."""
    out = tmp_path / "out"
    args = ["run", str(scene), "-o", str(out), "-t", "shadow_map:resolution=64"]
    args += ["--repetitions", "1", "--jobs", "1"]
    killed = subprocess.Popen([sys.executable, "-c", DIES_MID_IMAGE_WRITE, *args])
    assert killed.wait(timeout=RUN_TIMEOUT_S) == -signal.SIGKILL
    left = [p for p in out.rglob(".*") if f"-pid{killed.pid}-" in p.name]
    assert len(left) == 1 and left[0].suffix == ".exr" and left[0].stat().st_size > 0
    live = out / f".other-pid{os.getpid()}-abcdefgh.exr"  # a live writer's
    live.write_bytes(b"")
    assert cli.main(args) == 0  # no results.json: the folder holds no run to replace
    assert not left[0].exists()
    assert live.exists()
    assert json.loads((out / "results.json").read_text())["cases"]


#: ``shadowproof report`` killed (SIGKILL) as it moves its finished folder into place: the
#: earlier report is set aside already, the new one not yet renamed onto ``report/``.
DIES_AS_THE_REPORT_MOVES_IN = """
import os, signal, sys
from shadowproof.harness import cli
rename = os.rename
def dying_rename(source, target):
    if os.path.basename(source).startswith(".report-pid"):
        os.kill(os.getpid(), signal.SIGKILL)
    return rename(source, target)
os.rename = dying_rename
sys.exit(cli.main(sys.argv[1:]))
"""


def test_a_report_killed_as_it_moves_in_leaves_folders_the_next_report_removes(tmp_path, scene):
    """A report is written into ``.report-pidN-XXXX.tmp`` and renamed into place, the
    earlier one set aside as ``.report-old-pidN-XXXX.tmp``; ``kill -9`` between the two
    renames left both for good. The next report into the folder removes those of ended
    processes (a live writer's stays) and writes a whole report."""
    out = tmp_path / "out"
    run = ["run", str(scene), "-o", str(out), "-t", "shadow_map:resolution=64"]
    assert cli.main([*run, "--repetitions", "1", "--jobs", "1"]) == 0
    assert cli.main(["report", str(out)]) == 0  # the earlier report, set aside below
    killed = subprocess.Popen(
        [sys.executable, "-c", DIES_AS_THE_REPORT_MOVES_IN, "report", str(out)]
    )
    assert killed.wait(timeout=RUN_TIMEOUT_S) == -signal.SIGKILL
    left = sorted(p.name.split("-pid")[0] for p in out.glob(f".*-pid{killed.pid}-*.tmp"))
    assert left == [".report", ".report-old"]
    assert not (out / "report").exists()  # the instant between the renames
    live = out / f".report-pid{os.getpid()}-0123456789ab.tmp"  # a live writer's
    live.mkdir()
    assert cli.main(["report", str(out)]) == 0
    assert not list(out.glob(f".*-pid{killed.pid}-*"))
    assert live.is_dir()
    assert (out / "report" / "index.html").is_file()
