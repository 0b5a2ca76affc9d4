"""Ctrl-C twice during ``run --scheduler local:N`` (issue 28): exit 130, one line, and no
traceback. Before, the terminal's SIGINT reached the Dask worker processes too; the second
one interrupted them as they shut down and each printed its traceback (63 lines in the
issue, 112 measured). The local cluster's worker processes now inherit a blocked SIGINT,
so only the run itself sees a Ctrl-C, and it stops the cluster.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import SMALL_SCENE, as_in_a_terminal, session_processes

pytest.importorskip("distributed")

#: A cluster run on the loaded CI machine takes tens of seconds; a hang takes forever.
RUN_TIMEOUT_S = 300
#: Seconds between the two Ctrl-Cs: a person's double press, inside the cluster's shutdown.
SECOND_PRESS_S = 0.5

pytestmark = pytest.mark.slow


def _session_gone(sid: int, timeout_s: float = 60.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while session_processes(sid):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.2)
    return True


def _wait_for(path, text: str, run, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while text not in path.read_text():
        assert run.poll() is None, path.read_text()
        assert time.monotonic() < deadline, f"no {text!r} within {timeout_s} s"
        time.sleep(0.1)


def test_ctrl_c_twice_during_a_cluster_run_is_one_line_and_no_traceback(tmp_path):
    scene = tmp_path / "small_box.toml"
    scene.write_text(SMALL_SCENE)
    err = tmp_path / "stderr.txt"
    argv = [sys.executable, "-m", "shadowproof.harness.cli", "run", str(scene)]
    argv += ["-t", "shadow_map", "--scheduler", "local:2", "--no-cache", "-o", str(tmp_path / "o")]
    with open(err, "w") as sink:
        run = subprocess.Popen(
            argv,
            stdout=subprocess.DEVNULL,
            stderr=sink,
            start_new_session=True,
            preexec_fn=as_in_a_terminal,
        )
    try:
        _wait_for(err, "reference small_box", run, RUN_TIMEOUT_S)  # the cluster is up
        time.sleep(1.0)
        os.killpg(run.pid, signal.SIGINT)  # as the terminal sends it: to the whole group
        time.sleep(SECOND_PRESS_S)
        os.killpg(run.pid, signal.SIGINT)
        code = run.wait(timeout=RUN_TIMEOUT_S)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
    assert _session_gone(run.pid), f"outlived the run: {session_processes(run.pid)}"
    text = err.read_text()
    assert code == 130, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    assert (
        [line for line in text.splitlines() if line.startswith("shadowproof:")]
        == [line for line in text.splitlines() if line.startswith("shadowproof: interrupted;")]
        != []
    )
    assert not (tmp_path / "o" / "results.json").exists()


def _worker_process(sid: int) -> int | None:
    """A multiprocessing child of session ``sid`` that is not the resource tracker: a
    Dask worker (or its nanny's) process as it starts."""
    for pid in session_processes(sid):
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        if pid != sid and b"spawn_main" in cmdline and b"resource_tracker" not in cmdline:
            return pid
    return None


def test_a_worker_killed_as_the_local_cluster_starts_leaves_no_process_behind(tmp_path):
    """Issue 28: a worker killed while ``local:N`` starts (before: "Nanny failed to start",
    exit 4; its processes outlived the run by 1-3 s). The first worker process is killed
    within milliseconds of appearing; the run completes (the nanny restarts the worker,
    or the cluster is started again), and not one of its processes is left when it exits."""
    scene = tmp_path / "small_box.toml"
    scene.write_text(SMALL_SCENE)
    argv = [sys.executable, "-m", "shadowproof.harness.cli", "run", str(scene)]
    argv += ["-t", "shadow_map:resolution=64", "--repetitions", "1", "--no-cache"]
    argv += ["--scheduler", "local:2", "-o", str(tmp_path / "o")]
    run = subprocess.Popen(
        argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )
    killed = None
    try:
        deadline = time.monotonic() + RUN_TIMEOUT_S
        while killed is None and run.poll() is None and time.monotonic() < deadline:
            killed = _worker_process(run.pid)
            if killed is None:
                time.sleep(0.005)
        assert killed is not None, "no worker process appeared"
        os.kill(killed, signal.SIGKILL)
        _, err = run.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
    left = session_processes(run.pid)  # at once: not one second later
    assert run.returncode == 0, err.decode()[-2000:]
    assert left == [], f"outlived the run: {left}"
    assert (tmp_path / "o" / "results.json").is_file()
