"""Runs a plan on a Dask cluster: reference bands and cases are tasks, the client writes.

``shadowproof run --scheduler ADDRESS`` (or ``$SHADOWPROOF_SCHEDULER``) sends the work to an
existing Dask scheduler; ``--scheduler local:N`` starts a ``LocalCluster`` of N worker
processes. The task graph, per scene:

- the scene is one task that holds it (:func:`_hold`), copied to every worker;
- each band of image rows of the reference frame is one task (an area-light reference's
  expensive bands spread over the cluster); a merge task stacks them. A frame the client's
  cache already holds is not traced: a task holds it instead;
- an animated scene's frames (no area light, no mirror) are one task per run of
  consecutive frames, one run a worker, each frame reusing what it shares with the one
  before it (:func:`trace_sequence_part`);
- each case is one task that depends on its scene's frame only, so it starts as soon as
  that frame is merged (no barrier between tracing and rendering);
- a worker process makes its headless GL context once and its GPU scene once per scene
  (:func:`_worker_gpu_scene`); it builds each scene's Embree BVHs once (the bands of one
  scene on one worker share them).

Nothing on a worker touches a disk: frames and rendered images travel to the client, which
stores frames in its reference cache and writes every artifact and results.json into
``-o``, atomically, as a local run does. The scene itself travels with the tasks, so a
scene file need not exist on the workers. Results are bit-identical to ``--jobs 1``: the
same code scores the same pixels, and a frame traced in bands is bit-identical to one
traced whole. A worker that dies has its tasks rerun elsewhere by the scheduler, and
whatever it held computed again: nothing is scattered, because scattered data dies with the
last worker holding it (Dask's Active Memory Manager keeps a single copy of a broadcast
object once few tasks wait on it) and every task waiting on it is cancelled.

Only this module imports ``distributed`` (the optional extra ``shadowproof[dask]``).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import threading
import time
import uuid
import warnings
from dataclasses import dataclass
from multiprocessing import resource_tracker
from pathlib import Path

import numpy as np

from shadowproof.harness.command import DEFAULT_REPETITIONS
from shadowproof.harness.run.signals import sigint_blocked
from shadowproof.scenes.errors import UserError

#: Environment variable naming the scheduler when ``--scheduler`` is not given.
SCHEDULER_ENV = "SHADOWPROOF_SCHEDULER"
#: Seconds to wait for a scheduler before calling it unreachable.
CONNECT_TIMEOUT_S = 10
#: Seconds beyond that for Dask's own timeout to fire first (its message is the better one).
CONNECT_GRACE_S = 5
#: Bands of rows a reference frame is cut into, per worker: more than one, so that cheap
#: bands (sky) do not leave a worker idle while another traces the expensive ones.
BANDS_PER_WORKER = 4
#: Task retries after an exception (a worker that dies is handled by the scheduler itself,
#: which reruns its tasks elsewhere).
TASK_RETRIES = 1
#: Most worker processes ``local:N`` starts.
MAX_LOCAL_WORKERS = 64
#: Tries to start a ``local:N`` cluster: a worker process killed while it starts (a busy
#: or memory-short machine) makes Dask's Nanny fail; a fresh cluster usually starts.
LOCAL_START_TRIES = 3
#: Seconds a run waits with no worker connected before it calls the cluster lost (a
#: nanny restarts a killed worker in seconds; a cluster whose every worker is gone would
#: otherwise wait for ever).
NO_WORKERS_TIMEOUT_S = 60.0
#: Seconds between two looks at the cluster while cases are pending.
WATCH_S = 2.0
#: Seconds a ``local:N`` worker process may still take to exit once its cluster is closed
#: (Dask's nanny gives up after 5 s on a busy machine) before the run kills it.
WORKER_EXIT_S = 10.0

INSTALL_HINT = "install it with `pip install 'shadowproof[dask]'`"


class SchedulerUnavailableError(RuntimeError):
    """The scheduler cannot be reached, or Dask is not installed (exit 3)."""


class ClusterLostError(SchedulerUnavailableError):
    """The cluster lost the workers a run needed before it finished (exit 3)."""


class SchedulerAddressError(UserError):
    """A ``--scheduler`` value that is not an address or ``local:N`` (exit 2)."""


def parse_scheduler(text: str) -> tuple[str, int | str]:
    """``"local:N"`` -> ``("local", N)``; anything else is an address -> ``("address", text)``."""
    text = text.strip()
    if text.startswith("local:") or text == "local":
        count = text.partition(":")[2] or "2"
        if not count.isdigit() or not 1 <= int(count) <= MAX_LOCAL_WORKERS:
            raise SchedulerAddressError(
                f"--scheduler: {text!r}: expected local:N with N from 1 to {MAX_LOCAL_WORKERS}"
            )
        return "local", int(count)
    if not text or any(c.isspace() for c in text):
        raise SchedulerAddressError(
            f"--scheduler: {text!r}: expected a scheduler address (tcp://HOST:PORT) or local:N"
        )
    return "address", text


def connect(scheduler: str):
    """A Dask client for ``scheduler`` (and the local cluster it started, or None).

    Raises
    ------
    SchedulerUnavailableError
        Dask is not installed, or nothing answers at the address.
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise SchedulerUnavailableError(
            f"--scheduler needs Dask's distributed ({exc}); {INSTALL_HINT}"
        ) from None
    kind, value = parse_scheduler(scheduler)
    if kind == "local":
        # One thread a worker: a GL context belongs to one thread, and Embree's threads
        # come from the band tasks themselves. SIGINT blocked while the cluster starts:
        # its event-loop thread inherits the mask, and so does every worker process that
        # thread spawns (now, or to replace one that died), so a Ctrl-C typed at the
        # terminal reaches this process alone, which stops the cluster (a worker
        # interrupted by a second Ctrl-C as it shut down printed its traceback: issue 28).
        # The resource tracker is started first: starting it unblocks SIGINT in the
        # thread that does (multiprocessing.resource_tracker), which would be that one.
        processes = LocalProcesses.before_start()
        resource_tracker.ensure_running()
        with sigint_blocked():
            try:
                cluster = _start_local_cluster(LocalCluster, value)
            except SchedulerUnavailableError:
                processes.reap()
                raise
        _LOCAL_PROCESSES[id(cluster)] = processes
        return Client(cluster), cluster
    return _client_within(Client, value, CONNECT_TIMEOUT_S), None


def _start_local_cluster(cluster_class, workers: int):
    """A ``local:N`` cluster of ``cluster_class``, started again (up to
    :data:`LOCAL_START_TRIES` times) when a worker fails to start.

    Raises
    ------
    SchedulerUnavailableError
        No try started every worker.
    """
    for attempt in range(1, LOCAL_START_TRIES + 1):
        try:
            return cluster_class(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                # A free port, never Dask's default 8787: its HTTP server (health,
                # metrics) binds one even without a dashboard, and a second run on this
                # machine would find 8787 taken.
                dashboard_address=":0",
                silence_logs=50,
            )
        except Exception as exc:  # noqa: BLE001 -- Dask raises RuntimeError, TimeoutError, ...
            if attempt == LOCAL_START_TRIES:
                raise SchedulerUnavailableError(
                    f"--scheduler local:{workers}: the local cluster did not start in "
                    f"{LOCAL_START_TRIES} tries ({type(exc).__name__}: {_first_line(exc)}); "
                    "check free memory and processes, or run with --jobs"
                ) from None
    raise AssertionError("unreachable")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else "no message"


def _lost_cluster_errors() -> tuple[type[BaseException], ...]:
    """What a run raises when the workers that held its tasks (or their inputs) are gone:
    every retry used up (``KilledWorker``), cancelled with lost dependencies, or no worker
    for :data:`NO_WORKERS_TIMEOUT_S`."""
    import concurrent.futures

    from distributed import KilledWorker

    return (ClusterLostError, KilledWorker, concurrent.futures.CancelledError)


def _require_a_worker(client) -> None:
    """Wait up to :data:`NO_WORKERS_TIMEOUT_S` for a worker (the scene is copied to
    every worker at once, which fails when there is none).

    Raises
    ------
    ClusterLostError
    """
    try:
        client.wait_for_workers(1, timeout=NO_WORKERS_TIMEOUT_S)
    except TimeoutError:
        raise ClusterLostError(
            f"no worker connected for {NO_WORKERS_TIMEOUT_S:g} s before any case ran"
        ) from None


def _completed(client, futures):
    """Yield ``futures`` as they complete, like ``distributed.as_completed``, but raise
    :class:`ClusterLostError` when no worker has been connected for
    :data:`NO_WORKERS_TIMEOUT_S` while some are pending."""
    from distributed import wait

    pending, idle_since = set(futures), None
    while pending:
        try:
            done, pending = wait(pending, timeout=WATCH_S, return_when="FIRST_COMPLETED")
        except TimeoutError:
            if client.nthreads():
                idle_since = None
            elif idle_since is None:
                idle_since = time.monotonic()
            elif time.monotonic() - idle_since > NO_WORKERS_TIMEOUT_S:
                raise ClusterLostError(
                    f"no worker connected for {NO_WORKERS_TIMEOUT_S:g} s with "
                    f"{len(pending)} case(s) left"
                ) from None
            continue
        idle_since = None
        yield from done


def _client_within(client_class, address: str, seconds: float):
    """A client of the scheduler at ``address``, or :class:`SchedulerUnavailableError`
    when it does not answer within ``seconds`` (a listening socket that never speaks makes
    Dask's own connect wait forever) or answers as no Dask scheduler would.

    The connection is made on a daemon thread, so that a silent address cannot hold the
    run: after ``seconds`` the run says which address did not answer.
    """
    import concurrent.futures

    result: concurrent.futures.Future = concurrent.futures.Future()

    def connect_now():
        try:
            result.set_result(client_class(address, timeout=seconds))
        except BaseException as exc:  # handed to the caller
            result.set_exception(exc)

    threading.Thread(target=connect_now, name="dask-connect", daemon=True).start()
    try:
        return result.result(timeout=seconds + CONNECT_GRACE_S)
    except concurrent.futures.TimeoutError:
        raise SchedulerUnavailableError(
            f"--scheduler: the address {address} accepted the connection but did not answer "
            f"as a Dask scheduler within {seconds + CONNECT_GRACE_S:g} s; check the "
            "address and port (a Dask scheduler listens on 8786 by default)"
        ) from None
    except (OSError, TimeoutError) as exc:
        raise SchedulerUnavailableError(
            f"--scheduler: cannot reach the Dask scheduler at {address} "
            f"({type(exc).__name__}: {exc})"
        ) from None
    except Exception as exc:  # a server that answers, but not the Dask protocol
        raise SchedulerUnavailableError(
            f"--scheduler: {address} is not a Dask scheduler (it answered, but "
            f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'no message'})"
        ) from None


def _has_bokeh() -> bool:
    import importlib.util

    return importlib.util.find_spec("bokeh") is not None


# --- what runs on a worker --------------------------------------------------------------

_worker_state: dict = {}


def _worker_casters(scene):
    """The scene's soup, ray casters and triangle table, made once per scene in this
    worker process (a worker traces several bands of a frame)."""
    from shadowproof.reference.parallel import casters_for
    from shadowproof.reference.rays import triangle_table

    key = ("casters", scene.content_hash())
    if key not in _worker_state:
        _worker_state.pop(next((k for k in _worker_state if k[0] == "casters"), None), None)
        soup, everything, shadow = casters_for(scene)
        _worker_state[key] = soup, everything, shadow, triangle_table(soup)
    return _worker_state[key]


def trace_band(scene, rows: tuple[int, int], soft):
    """One band of rows of ``scene``'s reference frame."""
    from shadowproof.reference.frame import trace_frame

    soup, everything, shadow, table = _worker_casters(scene)
    return trace_frame(scene, everything, shadow, soup, rows, soft, table=table)


def merge_frame(bands: list):
    from shadowproof.reference.frame import merge_bands

    return merge_bands(bands)


def trace_sequence_part(scene, frames: list[int], soft) -> list:
    """Frames ``frames`` (in order) of the animated ``scene``, traced one after another by
    one :class:`~shadowproof.reference.sequence.SequenceTracer`: each reuses the BVHs,
    primary hits and unchanged lights of the one before it, as a local run's do, and is
    bit-identical to tracing it alone."""
    from shadowproof.reference.sequence import SequenceTracer

    tracer, traced = SequenceTracer(), []
    stills = [scene.frame(k) for k in frames]
    for j, still in enumerate(stills):
        start = time.perf_counter()
        frame = tracer.trace(still, None, 1, soft, stills[j + 1] if j + 1 < len(stills) else None)
        frame.reference_ms = (time.perf_counter() - start) * 1e3
        traced.append(frame)
    return traced


def _part_frame(frames: list, j: int):
    return frames[j]


def _worker_gpu_scene(scene):
    """This worker's GL context (made once) and the GPU scene of ``scene`` (once a scene)."""
    from shadowproof.harness.run.oracle import ReferenceOracle
    from shadowproof.raster.context import get_context
    from shadowproof.raster.gpu_scene import GPUScene

    if "ctx" not in _worker_state:
        _worker_state["ctx"] = get_context()
    key = ("gpu_scene", scene.content_hash())
    if key not in _worker_state:
        for old in [k for k in _worker_state if k[0] == "gpu_scene"]:
            _worker_state.pop(old).release()
        _worker_state[key] = GPUScene(_worker_state["ctx"], scene, ReferenceOracle(scene))
    return _worker_state[key]


def render_remote(scene, frame, light: int, config, effect: str, repetitions: int):
    """A still case's render and score on a worker; the client writes it
    (:func:`harness.run.case.write_case`)."""
    from shadowproof.harness.run.case import render_case

    return render_case(scene, frame, _worker_gpu_scene(scene), light, config, effect, repetitions)


def render_sequence_remote(scene, frames: list, light: int, config, effect: str, repetitions: int):
    """An animated case's every frame rendered and scored on a worker, by the function a
    local run calls (:func:`harness.run.animation.render_sequence`); the client writes it
    (:func:`harness.run.animation.write_sequence`)."""
    from shadowproof.harness.run.animation import render_sequence
    from shadowproof.raster.context import get_context

    if "ctx" not in _worker_state:
        _worker_state["ctx"] = get_context()
    return render_sequence(
        _worker_state["ctx"],
        scene,
        frames.__getitem__,
        light,
        config=config,
        effect=effect,
        repetitions=repetitions,
    )


def worker_environment() -> dict:
    """The GL renderer and machine of a worker (results.json's ``environment``)."""
    from shadowproof.harness.records.results import environment
    from shadowproof.raster.context import describe

    if "ctx" not in _worker_state:
        from shadowproof.raster.context import get_context

        _worker_state["ctx"] = get_context()
    return environment(describe(_worker_state["ctx"]))


# --- the client -------------------------------------------------------------------------


def _frames_of(scene) -> list:
    """The still scenes whose references a case of ``scene`` reads: an animated scene's
    every frame (``scene.frame(k)``), else the scene itself."""
    if scene.animation is None:
        return [scene]
    return [scene.frame(k) for k in range(scene.frame_count)]


def _held(value):
    """``value`` itself: see :func:`_hold`."""
    return value


def _hold(client, value, name: str, everywhere: bool = False):
    """A future of ``value`` that the cluster can compute again: a task whose spec carries
    the value, so that the scheduler reruns it elsewhere when the worker holding its result
    dies (``client.scatter`` data is lost with that worker, and the tasks waiting on it are
    cancelled). ``everywhere`` copies it to every worker now, as a broadcast would."""
    with warnings.catch_warnings():
        # A scene with large meshes is a large task; it is sent once, as a scatter was.
        warnings.filterwarnings("ignore", message="Sending large graph")
        future = client.submit(_held, value, key=f"{name}-{uuid.uuid4().hex}", pure=False)
    if everywhere:
        client.replicate([future])
    return future


def _bands(height: int, workers: int) -> list[tuple[int, int]]:
    edges = np.linspace(0, height, max(1, workers) * BANDS_PER_WORKER + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


class _References:
    """Every scene's reference frames as cluster futures: a frame the client's cache holds
    is held by a task (:func:`_hold`); any other of a still scene is traced in bands of rows
    and merged. An animated scene has one frame a keyframe step (:func:`_frames_of`): the
    frames the cache lacks are cut into one run of consecutive frames a worker, each run
    traced by one task that reuses what a frame shares with the one before it
    (:func:`trace_sequence_part`); a sequence with area lights or mirrors, whose frames
    share only their geometry, is traced frame by frame in bands instead."""

    def __init__(self, client, loaded: dict, cache, soft_overrides: tuple, progress):
        from shadowproof.harness.run.animation import sequence_status
        from shadowproof.reference.area import soft_settings
        from shadowproof.reference.cache import cache_key
        from shadowproof.reference.frame import traced_effects

        workers = max(1, len(client.scheduler_info().get("workers", {})))
        self.cache, self.loaded = cache, loaded
        self.scenes, self.frames, self.keys, self.statuses = {}, {}, {}, {}
        for target, scene in loaded.items():
            # On every worker: a frame's bands are spread by load, not drawn to one worker
            # by where the scene's data lies (fast bands finish before work stealing
            # moves them).
            self.scenes[target] = _hold(client, scene, "scene", everywhere=True)
            progress("reference", scene.name)
            self.frames[target], self.keys[target], statuses = [], [], set()
            _, area, mirrors = traced_effects(scene)
            in_parts = scene.animation is not None and not (area or mirrors)
            missing = []  # (frame index, cache key) of the frames a sequence part traces
            for still in _frames_of(scene):
                soft = soft_settings(still.reference, *soft_overrides)
                key = cache_key(still, soft)
                self.keys[target].append(key)
                cached, status = (
                    (None, "off")
                    if cache is None
                    else cache.load(key, (still.camera.width, still.camera.height))
                )
                statuses.add(status)
                if cached is not None:
                    cached.cache = {"status": status, "key": key}
                    self.frames[target].append(_hold(client, cached, f"cached-{key[:16]}"))
                    continue
                if in_parts:
                    missing.append((len(self.frames[target]), key))
                    self.frames[target].append(None)  # the part's frame, below
                    continue
                on_cluster = (
                    self.scenes[target]
                    if still is scene
                    else _hold(client, still, f"frame-scene-{key[:16]}")
                )
                bands = [
                    client.submit(
                        trace_band,
                        on_cluster,
                        rows,
                        soft,
                        key=f"reference-{key[:16]}-rows-{rows[0]}-{rows[1]}",
                        retries=TASK_RETRIES,
                    )
                    for rows in _bands(still.camera.height, workers)
                ]
                self.frames[target].append(
                    client.submit(
                        merge_frame, bands, key=f"reference-{key[:16]}", retries=TASK_RETRIES
                    )
                )
            if missing:
                soft = soft_settings(scene.reference, *soft_overrides)
                self._submit_parts(client, target, soft, missing, workers)
            self.statuses[scene.name] = sequence_status(statuses)
        self._first = {}

    def _submit_parts(self, client, target: str, soft, missing: list, workers: int) -> None:
        """The frames ``missing`` of an animated scene, cut into at most ``workers`` runs of
        consecutive frames, one task a run; each frame a future of its own."""
        runs = np.array_split(np.arange(len(missing)), min(workers, len(missing)))
        for run in runs:
            indices = [missing[j][0] for j in run]
            part = client.submit(
                trace_sequence_part,
                self.scenes[target],
                indices,
                soft,
                key=f"reference-sequence-{uuid.uuid4().hex}",
                retries=TASK_RETRIES,
            )
            for j, index in enumerate(indices):
                self.frames[target][index] = client.submit(
                    _part_frame, part, j, key=f"reference-{missing[run[0] + j][1][:16]}"
                )

    def futures(self) -> list:
        return [f for futures in self.frames.values() for f in futures]

    def first_frame(self, target: str, out_dir: Path, tasks: list):
        """The client's copy of a scene's frame 0, once every frame of the scene is stored
        in the cache and checked, and the scene's reference images are written."""
        from shadowproof.harness.run.case import write_references
        from shadowproof.scenes.limits import require_scored_pixels

        if target not in self._first:
            scene = self.loaded[target]
            for k, (still, future) in enumerate(zip(_frames_of(scene), self.frames[target])):
                frame = future.result()
                if not getattr(frame, "cache", None):
                    key = self.keys[target][k]
                    frame.cache = {"status": self.statuses[scene.name], "key": key}
                    if self.cache is not None:
                        self.cache.store(key, frame)
                require_scored_pixels(still, frame.hit, [lv and lv.receives for lv in frame.lights])
                if k == 0:
                    write_references(
                        out_dir, still, frame, [t for t in tasks if t.scene_target == target]
                    )
                    self._first[target] = frame
        return self._first[target]


def _submit_case(client, references: _References, task):
    """One case's render and score as a task that depends on its scene's frames only."""
    scene = references.scenes[task.scene_target]
    frames = references.frames[task.scene_target]
    if task.animated:
        return client.submit(
            render_sequence_remote,
            scene,
            frames,
            task.light,
            task.technique,
            task.effect,
            task.repetitions,
            pure=False,
            retries=TASK_RETRIES,
        )
    return client.submit(
        render_remote,
        scene,
        frames[0],
        task.light,
        task.technique,
        task.effect,
        task.repetitions,
        pure=False,
        retries=TASK_RETRIES,
    )


def run_on_cluster(
    client,
    loaded: dict,
    tasks: list,
    out_dir: Path,
    cache,
    *,
    reference_samples=None,
    reference_stderr=None,
    progress=None,
):
    """Trace every scene's reference and run every case on ``client``'s cluster.

    Each case is rendered and scored on a worker by the code a local run calls, and
    written here by the same writer (:func:`harness.run.case.write_case`, or
    :func:`harness.run.animation.write_sequence` for an animated scene's case).

    Parameters
    ----------
    loaded : dict
        Scene target -> loaded Scene (the client's).
    tasks : list of CaseTask
        The cases, in the order results.json lists them.
    cache : ReferenceCache or None
        The client's cache: frames it holds are not traced; traced frames are stored in it.

    Returns
    -------
    environment : dict
    statuses : dict
        Scene name -> reference cache status (``hit``, ``miss``, ``partial``, ``corrupt``,
        ``off``).
    cases : list of dict
        The records, in ``tasks`` order.
    """
    from shadowproof.harness.run.animation import write_sequence
    from shadowproof.harness.run.case import write_case

    progress = progress or (lambda kind, payload: None)
    if client.dashboard_link and _has_bokeh():
        progress("dashboard", client.dashboard_link)
    _require_a_worker(client)
    env_future = client.submit(worker_environment, pure=False)
    progress("scenes", len(loaded))
    references = _References(client, loaded, cache, (reference_samples, reference_stderr), progress)
    case_futures = {_submit_case(client, references, task): i for i, task in enumerate(tasks)}
    progress("plan", len(tasks))
    records: list = [None] * len(tasks)
    try:
        for future in _completed(client, list(case_futures)):
            index = case_futures[future]
            task = tasks[index]
            rendered = future.result()
            scene = loaded[task.scene_target]
            frame = references.first_frame(task.scene_target, out_dir, tasks)
            written = dict(config=task.technique, effect=task.effect, rendered=rendered)
            if task.animated:  # the frame it shows comes with it (write_sequence)
                record = write_sequence(out_dir, scene, task.light, **written)
            else:
                record = write_case(out_dir, scene, frame, task.light, **written)
            record["diagnostics"]["reference_cache"] = references.statuses[scene.name]
            records[index] = record
            progress("case", record)
        for target in loaded:  # scenes without cases still have their frames stored
            references.first_frame(target, out_dir, tasks)
    except BaseException:
        client.cancel(list(case_futures) + references.futures())
        raise
    return env_future.result(), references.statuses, records


def run(
    plan,
    out_dir: Path,
    *,
    scheduler: str,
    cache_dir: Path | None = None,
    use_cache: bool = True,
    allow_outside: bool = False,
    repetitions: int = DEFAULT_REPETITIONS,
    offset=(0.0, 0.0, 0.0),
    scale: float = 1.0,
    progress=None,
    reference_samples: int | None = None,
    reference_stderr: float | None = None,
) -> dict:
    """:func:`harness.run.runner.run` on a Dask cluster: same arguments (``jobs`` aside), same
    results.json."""
    from shadowproof.harness.run import runner
    from shadowproof.reference import ReferenceCache

    out_dir = Path(out_dir)
    loaded = runner.load_plan(plan, allow_outside, offset, scale)
    cache = None
    if use_cache:
        cache = ReferenceCache(Path(cache_dir)) if cache_dir else ReferenceCache()
    # Workers never read a cache: the cache folder in each task is never opened there.
    tasks = runner.plan_tasks(
        plan, loaded, out_dir, Path(os.devnull), allow_outside, repetitions, offset, scale
    )
    client, cluster = connect(scheduler)
    try:
        env, statuses, cases = run_on_cluster(
            client,
            loaded,
            tasks,
            out_dir,
            cache,
            reference_samples=reference_samples,
            reference_stderr=reference_stderr,
            progress=progress,
        )
    except _lost_cluster_errors() as exc:
        detail = (
            str(exc)
            if isinstance(exc, ClusterLostError)
            else (f"{type(exc).__name__}: {_first_line(exc)}")
        )
        raise ClusterLostError(
            f"--scheduler {scheduler}: the cluster lost the workers this run needed before "
            f"it finished ({detail}); nothing was written (an earlier results.json is "
            "kept): restart the workers and run again"
        ) from None
    finally:
        client.close()
        if cluster is not None:
            close_local_cluster(cluster)
    return runner.write_run(out_dir, env, loaded, statuses, cases)


def close_local_cluster(cluster) -> None:
    """Close a ``local:N`` cluster; one that :func:`connect` started is closed only once
    every process it started has exited (:meth:`LocalProcesses.reap`).

    A worker process slow to exit on a busy machine (Dask's nanny terminates it, waits 5 s,
    then raises TimeoutError) is not an error of the run, whose results are complete.
    """
    with contextlib.suppress(TimeoutError):
        cluster.close()
    processes = _LOCAL_PROCESSES.pop(id(cluster), None)
    if processes is not None:
        processes.reap()


#: The processes each local cluster that :func:`connect` started added, by ``id(cluster)``.
_LOCAL_PROCESSES: dict[int, LocalProcesses] = {}


@dataclass
class LocalProcesses:
    """What starting a ``local:N`` cluster adds to this process: its worker processes (the
    children that were not there before) and multiprocessing's resource tracker, when
    none was running.

    Both outlived the run unless waited for: a worker slow to exit, by 1-3 s; the tracker
    exits once the last end of its pipe is closed, which was this process's own exit, and
    on a busy machine it was still exiting when the run's parent looked (a loaded run of
    ``test_a_worker_killed_as_the_local_cluster_starts_leaves_no_process_behind``).
    """

    children_before: set
    tracker_running: bool

    @classmethod
    def before_start(cls) -> LocalProcesses:
        tracker = resource_tracker._resource_tracker
        # ``_fd`` is set when this process has a tracker, its own or one a parent passed.
        return cls(
            set(multiprocessing.active_children()), getattr(tracker, "_fd", None) is not None
        )

    def reap(self) -> None:
        """Wait for the cluster's worker processes to exit, killing any still alive after
        :data:`WORKER_EXIT_S`; then stop the resource tracker if the cluster started it
        (CPython's ``_stop`` closes this process's end of its pipe and waits for it)."""
        deadline = time.monotonic() + WORKER_EXIT_S
        for child in set(multiprocessing.active_children()) - self.children_before:
            # Dask's watcher thread may reap the child first: short joins, so that a child
            # it reaped a moment ago is never taken for a live one and killed.
            while child.is_alive() and time.monotonic() < deadline:
                child.join(0.1)
            if child.is_alive():
                child.kill()
                child.join()
        tracker = resource_tracker._resource_tracker
        if not self.tracker_running and getattr(tracker, "_pid", None) is not None:
            tracker._stop()
