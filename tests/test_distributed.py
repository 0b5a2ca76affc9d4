"""``shadowproof run --scheduler``: a real Dask scheduler and two worker processes on the
loopback interface give the results of a local ``--jobs 1`` run, bit for bit."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import LIGHT_DIRECTIONAL, LIGHT_POINT, cube_scene_toml

from shadowproof.harness import cli
from shadowproof.harness.records.images import read_image
from shadowproof.harness.run import distributed

distributed_pkg = (
    pytest.importorskip("distributed")
    if os.environ.get("CI") != "true"
    else __import__("distributed")
)

SOFT_SCENE = """name = "dask_soft"
description = "a box under a disk light (an area-light reference to split)"
effects = ["soft_shadows"]
[camera]
position = [-2.2, -4.6, 3.0]
target = [-0.4, 0.2, 0.3]
up = [0.0, 0.0, 1.0]
resolution = [96, 72]
[[lights]]
type = "area"
shape = "disk"
position = [1.8, 0.6, 3.2]
normal = [-0.45, -0.15, -1.0]
radius = 0.6
[reference]
samples = 256
[[objects]]
name = "ground"
mesh = { primitive = "box", extents = [20.0, 20.0, 0.2] }
transform = { translate = [0.0, 0.0, -0.1] }
[[objects]]
name = "box"
mesh = { primitive = "box", extents = [0.7, 0.7, 1.2] }
transform = { translate = [0.0, 0.0, 0.6] }
"""

#: Clusters of worker processes and whole runs on them.
pytestmark = pytest.mark.slow

SWEEP = ["-t", "shadow_map:resolution=256|512,pcf=1|3", "-t", "pcss", "-t", "shadow_volume"]


@pytest.fixture(scope="module")
def cluster():
    """A scheduler and two worker processes (each with its own GL context)."""
    from distributed import Client, LocalCluster

    c = LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=50
    )
    try:
        with Client(c) as client:
            yield c, client
    finally:  # a worker slow to exit under load is no failure of these tests
        distributed.close_local_cluster(c)


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    root = tmp_path_factory.mktemp("dask")
    (root / "hard.toml").write_text(
        cube_scene_toml("dask_hard", lights=(LIGHT_DIRECTIONAL, LIGHT_POINT))
    )
    (root / "soft.toml").write_text(SOFT_SCENE)
    return root


def _run(out, suite, *extra):
    argv = [
        "run",
        str(suite / "hard.toml"),
        str(suite / "soft.toml"),
        *SWEEP,
        "--repetitions",
        "1",
        "--no-cache",
        "-o",
        str(out),
        *extra,
    ]
    assert cli.main(argv) == 0
    return json.loads((out / "results.json").read_text())


def _metrics(results):
    return [(c["id"], c["metrics"]) for c in results["cases"]]


@pytest.fixture(scope="module")
def local(suite, tmp_path_factory):
    return _run(tmp_path_factory.mktemp("local"), suite)


def test_cluster_results_are_bit_identical_and_use_both_workers(cluster, suite, local, tmp_path):
    from distributed import get_task_stream

    c, client = cluster
    with get_task_stream(client) as recorded:  # the scheduler records every task's worker
        remote = _run(tmp_path / "remote", suite, "--scheduler", c.scheduler_address)
    assert _metrics(remote) == _metrics(local)
    assert len(remote["cases"]) == len(local["cases"]) >= 10
    stream = recorded.data
    workers = {t["worker"] for t in stream}
    assert len(workers) == 2
    # the area light's reference: its bands ran on both workers
    bands = [
        t for t in stream if str(t["key"]).startswith("reference-") and "-rows-" in str(t["key"])
    ]
    soft_key = remote["cases"][-1]  # any case of the soft scene names it
    assert soft_key["scene"] == "dask_soft"
    by_frame = {}
    for t in bands:
        frame = str(t["key"]).split("-rows-")[0]
        by_frame.setdefault(frame, set()).add(t["worker"])
    assert any(len(w) == 2 for w in by_frame.values())
    # every artifact was written by the client into -o
    for case in remote["cases"]:
        for path in case["artifacts"].values():
            assert (tmp_path / "remote" / path).is_file()


def test_killing_a_worker_mid_run_gives_the_same_results(cluster, suite, local, tmp_path):
    c, client = cluster
    pids = client.run(os.getpid)
    victim = sorted(pids.items())[0][1]
    done = {}

    def run():
        done["results"] = _run(tmp_path / "killed", suite, "--scheduler", c.scheduler_address)

    thread = threading.Thread(target=run)
    thread.start()
    deadline = time.time() + 60
    while time.time() < deadline:  # kill once the cases have started
        processing = client.processing()
        if any(any("render_remote" in str(k) for k in keys) for keys in processing.values()):
            break
        time.sleep(0.05)
    assert thread.is_alive()  # the run is still going when its worker dies
    os.kill(victim, signal.SIGKILL)
    thread.join(timeout=300)
    assert not thread.is_alive()
    assert _metrics(done["results"]) == _metrics(local)
    client.wait_for_workers(2, timeout=60)  # the nanny restarted it


def test_an_animated_reference_is_traced_in_runs_of_frames_that_reuse_work(cluster, tmp_path):
    """Issue 27: on a cluster each frame of an animated scene was traced whole, in bands,
    though only the sun moves in anim_sunset. Its frames are cut into one run of
    consecutive frames a worker, each traced by one task that reuses the BVHs and primary
    hits (reference.sequence), and the run's metrics, every frame's included, equal a
    local run's."""
    import re
    from importlib import resources

    from distributed import get_task_stream

    c, client = cluster
    client.wait_for_workers(2, timeout=60)
    text = (resources.files("shadowproof.scenes") / "builtin" / "anim_sunset.toml").read_text()
    scene = tmp_path / "anim_sunset.toml"
    scene.write_text(re.sub(r"(?m)^resolution = .*$", "resolution = [96, 72]", text))

    def run(out, *extra):
        argv = ["run", str(scene), "-t", "shadow_map:resolution=256", "--repetitions", "1"]
        assert cli.main([*argv, "--no-cache", "-o", str(out), *extra]) == 0
        cases = json.loads((out / "results.json").read_text())["cases"]
        return [(k["id"], k["metrics"], k["sequence"]) for k in cases]

    local = run(tmp_path / "local")
    with get_task_stream(client) as recorded:
        remote = run(tmp_path / "remote", "--scheduler", c.scheduler_address)
    assert remote == local and len(local[0][2]["metrics"]["agreement"]) == 16
    # The case's own pictures are of its worst frame, that frame's reference included
    # (issue 26), written by the client from the cluster's frames as a local run writes them.
    (case,) = json.loads((tmp_path / "remote" / "results.json").read_text())["cases"]
    assert case["sequence"]["shown_frame"] != 0
    for key in ("reference_visibility", "reference_shading", "technique_visibility"):
        on_cluster, here = (
            read_image(tmp_path / o / case["artifacts"][key]) for o in ("remote", "local")
        )
        np.testing.assert_array_equal(on_cluster, here)
    keys = [str(t["key"]) for t in recorded.data]
    parts = [k for k in keys if k.startswith("reference-sequence-")]
    assert len(parts) == 2  # 16 frames: one run of 8 a worker
    assert not [k for k in keys if "-rows-" in k]  # no frame traced whole in bands


def test_what_the_cluster_holds_outlives_every_worker_holding_it(cluster):
    """The scene and a cached frame are held by tasks, not scattered: scattered data dies
    with the last worker holding it, and Dask's Active Memory Manager soon leaves a single
    copy of a broadcast one, so a run lost its scene when that worker was killed (CI,
    FuturesCancelledError). A held value is computed again on a worker that survives, or
    on the one the nanny starts."""

    c, client = cluster
    client.wait_for_workers(2, timeout=60)
    value = np.arange(10_000)
    held = distributed._hold(client, value, "scene", everywhere=True)
    holders = set(client.who_has([held])[held.key])
    assert len(holders) == 2  # copied to every worker, as a broadcast scatter was
    pids = client.run(os.getpid)
    for address in holders:
        os.kill(pids[address], signal.SIGKILL)
    total = client.submit(np.sum, held, pure=False).result(timeout=120)
    assert total == value.sum()
    client.wait_for_workers(2, timeout=60)  # the nannies restarted them


class _Listener:
    """A TCP server on 127.0.0.1 that accepts connections and then stays silent, or
    answers each with ``reply`` (bytes that are not Dask's protocol)."""

    def __init__(self, reply: bytes | None = None):
        import socket

        self.reply, self.conns = reply, []
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.sock.settimeout(0.2)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        import socket

        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except (socket.timeout, OSError):
                continue
            self.conns.append(conn)
            if self.reply is not None:
                try:
                    conn.sendall(self.reply)
                except OSError:
                    pass

    def close(self):
        self.stop.set()
        self.thread.join(timeout=5)
        for conn in self.conns:
            conn.close()
        self.sock.close()


@pytest.mark.parametrize(
    "reply, words",
    [
        (None, "accepted the connection but did not answer as a Dask scheduler"),
        (b"\xff" * 4096, "is not a Dask scheduler"),
    ],
    ids=["silent", "garbage"],
)
def test_an_address_that_is_no_scheduler_is_exit_3_naming_it(
    suite, tmp_path, capsys, monkeypatch, reply, words
):
    """issue 28: a listening socket that never answers (no answer in 180 s before), or
    one that answers garbage (an internal failure, exit 4, before): exit 3, one line naming
    the address, within the connect timeout."""
    monkeypatch.setattr(distributed, "CONNECT_TIMEOUT_S", 1)
    monkeypatch.setattr(distributed, "CONNECT_GRACE_S", 1)
    listener = _Listener(reply)
    try:
        code = cli.main(
            [
                "run",
                str(suite / "hard.toml"),
                "--scheduler",
                listener.address,
                "-o",
                str(tmp_path / "o"),
            ]
        )
    finally:
        listener.close()
    err = capsys.readouterr().err
    (line,) = err.strip().splitlines()
    assert code == 3 and listener.address in line and words in line, err
    assert not (tmp_path / "o" / "results.json").exists()


def test_an_unreachable_scheduler_is_exit_3_naming_it(suite, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(distributed, "CONNECT_TIMEOUT_S", 1)
    code = cli.main(
        [
            "run",
            str(suite / "hard.toml"),
            "--scheduler",
            "tcp://127.0.0.1:9",
            "-o",
            str(tmp_path / "o"),
        ]
    )
    err = capsys.readouterr().err
    assert code == 3
    assert err.count("\n") == 1 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in err
    assert not (tmp_path / "o" / "results.json").exists()


@pytest.mark.parametrize(
    "value, match",
    [
        ("local:0", "expected local:N with N from 1 to 64"),
        ("local:x", "expected local:N"),
        ("tcp://a b", "expected a scheduler address"),
    ],
)
def test_a_bad_scheduler_value_is_exit_2(suite, tmp_path, capsys, value, match):
    assert (
        cli.main(["run", str(suite / "hard.toml"), "--scheduler", value, "-o", str(tmp_path / "o")])
        == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err


def test_jobs_and_scheduler_together_are_refused(suite, tmp_path, capsys):
    assert (
        cli.main(
            [
                "run",
                str(suite / "hard.toml"),
                "--scheduler",
                "local:2",
                "--jobs",
                "2",
                "-o",
                str(tmp_path / "o"),
            ]
        )
        == 2
    )
    assert "give one or the other" in capsys.readouterr().err


def test_a_local_run_does_not_import_dask(suite, tmp_path):
    code = (
        "import sys; from shadowproof.harness import cli; "
        f"rc = cli.main(['run', {str(suite / 'hard.toml')!r}, '-t', 'shadow_map:resolution=64', "
        f"'--repetitions', '1', '--no-cache', '-o', {str(tmp_path / 'o')!r}]); "
        "print(rc, 'distributed' in sys.modules, 'dask' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()[-3:]
    assert out == ["0", "False", "False"]


@pytest.fixture(scope="module")
def no_workers():
    """A scheduler whose every worker is gone (none was ever started)."""
    from distributed import LocalCluster

    cluster = LocalCluster(n_workers=0, processes=True, dashboard_address=":0", silence_logs=50)
    try:
        yield cluster.scheduler_address
    finally:
        distributed.close_local_cluster(cluster)


def test_a_cluster_without_workers_is_exit_3_naming_what_was_lost(
    suite, tmp_path, capsys, monkeypatch, no_workers
):
    """issue 28: every worker killed (no answer in 610 s before, or an internal failure):
    after no worker for ``NO_WORKERS_TIMEOUT_S``, exit 3 and one line naming the
    scheduler and the cases left; the earlier results.json is kept."""
    monkeypatch.setattr(distributed, "NO_WORKERS_TIMEOUT_S", 2.0)
    monkeypatch.setattr(distributed, "WATCH_S", 0.5)
    out = tmp_path / "o"
    out.mkdir()
    (out / "results.json").write_text('{"earlier": true}')
    argv = ["run", str(suite / "hard.toml"), "--scheduler", no_workers, "-o", str(out)]
    start = time.monotonic()
    code = cli.main([*argv, "--replace"])
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert code == 3, err
    assert no_workers in last and "no worker connected for 2 s before any case ran" in last
    assert "Traceback" not in err and time.monotonic() - start < 60
    assert (out / "results.json").read_text() == '{"earlier": true}'


def test_a_killed_worker_that_used_up_its_retries_is_exit_3(
    suite, tmp_path, capsys, monkeypatch, no_workers
):
    from distributed import KilledWorker

    class Worker:
        address = "tcp://127.0.0.1:4242"

    def lost(*args, **kwargs):
        raise KilledWorker("render_remote-1234", Worker(), 1)

    monkeypatch.setattr(distributed, "run_on_cluster", lost)
    argv = ["run", str(suite / "hard.toml"), "--scheduler", no_workers, "-o", str(tmp_path)]
    code = cli.main(argv)
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert code == 3 and "the cluster lost the workers this run needed" in last
    assert "KilledWorker" in last and no_workers in last


def test_a_local_cluster_whose_worker_fails_to_start_is_started_again():
    """issue 28: a worker killed while the local cluster starts (``Nanny failed to
    start``, exit 4, 4 of 4 before): the cluster is started again; after
    ``LOCAL_START_TRIES`` failures, exit 3 in one line."""
    calls = []

    def flaky(fail_times):
        def start(**kwargs):
            calls.append(kwargs["n_workers"])
            if len(calls) <= fail_times:
                raise RuntimeError("Nanny failed to start.\nmore lines")
            return "cluster"

        return start

    assert distributed._start_local_cluster(flaky(2), 3) == "cluster" and calls == [3, 3, 3]
    calls.clear()
    with pytest.raises(distributed.SchedulerUnavailableError) as error:
        distributed._start_local_cluster(flaky(distributed.LOCAL_START_TRIES), 2)
    assert str(error.value) == (
        f"--scheduler local:2: the local cluster did not start in "
        f"{distributed.LOCAL_START_TRIES} tries (RuntimeError: Nanny failed to start.); "
        "check free memory and processes, or run with --jobs"
    )


def test_cases_pending_with_no_worker_left_end_the_run_and_a_live_worker_keeps_it(
    monkeypatch,
):
    """The wait for cases: while a worker is connected it waits as long as the cases take;
    once none has been for ``NO_WORKERS_TIMEOUT_S`` (every worker killed mid-run, none
    restarted), it raises ClusterLostError naming the cases left."""
    monkeypatch.setattr(distributed, "NO_WORKERS_TIMEOUT_S", 0.3)
    monkeypatch.setattr(distributed, "WATCH_S", 0.05)
    polls = []

    def wait(pending, timeout, return_when):
        polls.append(len(pending))
        if len(polls) == 20:  # a slow case finishes, with a worker connected throughout
            return {"a"}, pending - {"a"}
        time.sleep(timeout)
        raise TimeoutError

    monkeypatch.setattr(distributed_pkg, "wait", wait)

    class Client:
        workers = {"tcp://w": 1}

        def nthreads(self):
            return self.workers

    client = Client()
    done = distributed._completed(client, ["a", "b"])
    assert next(done) == "a" and len(polls) == 20  # 19 timeouts with a worker: no error
    client.workers = {}
    with pytest.raises(distributed.ClusterLostError, match=r"for 0.3 s with 1 case\(s\) left"):
        next(done)


def test_two_local_clusters_on_one_machine_both_start():
    """Dask's HTTP server binds port 8787 even without a dashboard: two `--scheduler
    local:N` runs at once (two CI jobs on one machine) clashed there ("Port 8787 is already
    in use"). Each local cluster takes a free port."""
    first = distributed.connect("local:1")
    try:
        second = distributed.connect("local:1")
        try:
            assert first[0].scheduler_info()["address"] != second[0].scheduler_info()["address"]
        finally:
            second[0].close()
            distributed.close_local_cluster(second[1])
    finally:
        first[0].close()
        distributed.close_local_cluster(first[1])


#: Run in a child process of its own session: start and close a local cluster, then print
#: the other processes of that session still alive (its workers, its resource tracker).
CHILDREN_AFTER_CLOSE = """
import os
from helpers import session_processes
from shadowproof.harness.run import distributed
client, cluster = distributed.connect("local:2")
client.close()
distributed.close_local_cluster(cluster)
print(repr([pid for pid in session_processes(os.getpid()) if pid != os.getpid()]))
"""


def test_a_closed_local_cluster_leaves_no_process_of_its_own():
    """Once ``close_local_cluster`` returns, the worker processes and the resource tracker
    the cluster started have exited. The tracker used to exit only after the run itself, on
    a busy machine visibly after it (a loaded run failed
    test_a_worker_killed_as_the_local_cluster_starts_leaves_no_process_behind on it)."""
    tests = str(Path(__file__).resolve().parent)
    out = (
        subprocess.run(
            [sys.executable, "-c", CHILDREN_AFTER_CLOSE],
            capture_output=True,
            text=True,
            timeout=300,
            check=True,
            start_new_session=True,
            env={**os.environ, "PYTHONPATH": tests},
        )
        .stdout.strip()
        .splitlines()
    )
    assert out[-1] == "[]"
