"""Runs a plan: reference frames first (cached), then every case through an executor.

A *case* is one scene, one light, one technique configuration, one effect. Cases run in
this process for ``--jobs 1`` (each scene's traced reference frame handed over, not read
back from the cache), else in spawned worker processes, each with its own GL context; the
Dask runner (:mod:`harness.run.distributed`) runs the same render, score and write
(:mod:`harness.run.case`, :mod:`harness.run.animation`) on a cluster.

Faults (docs/reliability.md): a case worker that dies (``kill -9``, a crash in a driver)
breaks its pool; the cases it was running are run again, each alone in a fresh process,
and a case whose worker dies twice raises :class:`WorkerDiedError` (exit code 4). Workers
ignore Ctrl-C (the run stops them), and die with the run: on Linux through the parent
death signal, elsewhere through a thread that watches the parent. The reference's tracing
threads live in this process and end with it. A ``--no-cache`` run's scratch folder is
removed by a small reaper process when the run ends in any way, ``kill -9`` included.
"""

from __future__ import annotations

import concurrent.futures.process
import contextlib
import dataclasses
import functools
import multiprocessing
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

from shadowproof import scenes
from shadowproof.harness.command import DEFAULT_REPETITIONS
from shadowproof.harness.records.results import (
    TechniqueConfig,
    output_path,
    results_document,
    scene_summary,
    write_results,
)
from shadowproof.harness.records.results import environment as results_environment
from shadowproof.harness.run import animation
from shadowproof.harness.run.case import (
    render_technique,
    score_and_write_case,
    write_references,
)
from shadowproof.harness.run.oracle import ReferenceOracle
from shadowproof.harness.run.signals import sigint_blocked
from shadowproof.harness.run.suite import Plan
from shadowproof.harness.scoring.scorers import case_effects
from shadowproof.raster import registry
from shadowproof.raster.context import describe, get_context
from shadowproof.raster.gpu_scene import GPUScene, TargetPool
from shadowproof.reference import Reference, ReferenceCache, make_pool
from shadowproof.reference.embree import require_embree
from shadowproof.scenes.errors import UserError
from shadowproof.scenes.limits import require_memory, require_scored_pixels
from shadowproof.scenes.model import Effect
from shadowproof.scenes.transform import transformed


class WorkerDiedError(RuntimeError):
    """A case's worker process died twice (exit code 4: an internal failure, not bad input)."""


@dataclass(frozen=True)
class CaseTask:
    """Everything a worker needs to run one case (picklable)."""

    scene_target: str
    allow_outside: bool
    light: int
    technique: TechniqueConfig
    out_dir: str
    cache_dir: str
    repetitions: int
    effect: str = Effect.HARD_SHADOWS
    offset: tuple = (0.0, 0.0, 0.0)
    scale: float = 1.0
    reference_samples: int | None = None  # area-light overrides (see reference.area)
    reference_stderr: float | None = None
    animated: bool = False  # an animated scene: every frame is a case's (harness.run.animation)


def load_target(target: str, allow_outside: bool, offset=(0.0, 0.0, 0.0), scale: float = 1.0):
    """Load a scene target, moved by ``offset`` and scaled by ``scale`` (see --translate)."""
    scene = scenes.resolve_scene(target, allow_outside=allow_outside)
    if tuple(offset) == (0.0, 0.0, 0.0) and scale == 1.0:
        return scene
    return transformed(scene, offset, scale)


# Per-process memo: a worker runs many cases of the same scene in a row.
_memo: dict = {}
#: Frames the reference pass of an in-process run (``--jobs 1``) hands to its cases, by
#: (scene target, cache folder): traced once, not read back from the cache.
_handed_over: dict = {}
#: Reference images an in-process run writes with each scene's first case (on the thread
#: that writes that case's own images while it is scored), by (scene target, cache folder).
_reference_writes: dict = {}
#: Render targets the scenes of this process share (camera, depth and moment maps by
#: size), released with the rest of the worker's state.
_shared_targets: list = []


def _scene_state(task: CaseTask):
    if _memo.get("target") != (task.scene_target, task.cache_dir):
        if "gpu_scene" in _memo:
            _memo["gpu_scene"].release()
        _memo.clear()
        scene = load_target(task.scene_target, task.allow_outside, task.offset, task.scale)
        frame = _handed_over.pop((task.scene_target, task.cache_dir), None)
        if frame is None:
            # Read only: the reference pass of `run` stored every frame; a frame it could
            # not store (a full disk) is traced again here, not written again by every
            # worker.
            frame = Reference(
                ReferenceCache(task.cache_dir, read_only=True),
                samples=task.reference_samples,
                target_stderr=task.reference_stderr,
            ).frame(scene)
        if not _shared_targets:
            _shared_targets.append(TargetPool(get_context()))
        _memo.update(
            target=(task.scene_target, task.cache_dir),
            scene=scene,
            frame=frame,
            gpu_scene=GPUScene(
                get_context(),
                scene,
                oracle=ReferenceOracle(scene),
                shared_targets=_shared_targets[0],
            ),
        )
    return _memo["scene"], _memo["frame"], _memo["gpu_scene"]


def release_worker_state() -> None:
    if "gpu_scene" in _memo:
        _memo["gpu_scene"].release()
    _memo.clear()
    _handed_over.clear()
    _reference_writes.clear()
    while _shared_targets:
        _shared_targets.pop().release()


def run_case(task: CaseTask) -> dict:
    """Render, score and write the artifacts of one case; return its results.json record."""
    if task.animated:
        return animation.run_case(task)
    scene, frame, gpu_scene = _scene_state(task)
    result = render_technique(gpu_scene, task.light, task.technique, task.repetitions)
    # Timed passes done: its scoring and images (and, for a scene's first case in this
    # process, the scene's reference images) may use both CPUs.
    return score_and_write_case(
        Path(task.out_dir),
        scene,
        frame,
        task.light,
        task.technique,
        task.effect,
        result,
        _reference_writes.pop((task.scene_target, task.cache_dir), None),
    )


def environment() -> dict:
    """results.json's ``environment`` of a run in this process (its GL context)."""
    return results_environment(describe(get_context()))


def plan_tasks(
    plan: Plan,
    loaded: dict,
    out_dir: Path,
    cache_dir: Path,
    allow_outside: bool,
    repetitions: int,
    offset=(0.0, 0.0, 0.0),
    scale: float = 1.0,
) -> list[CaseTask]:
    tasks = []
    for target in plan.scene_targets:
        scene = loaded[target]
        for k, light in enumerate(scene.lights):
            for effect in case_effects(scene, light):
                for config in plan.techniques[target]:
                    if effect in registry.get(config.name).effects:
                        tasks.append(
                            CaseTask(
                                target,
                                allow_outside,
                                k,
                                config,
                                str(out_dir),
                                str(cache_dir),
                                repetitions,
                                effect,
                                tuple(offset),
                                float(scale),
                                animated=scene.animation is not None,
                            )
                        )
    return tasks


# --------------------------------------------------------------------------- case workers

#: Seconds between two looks at the parent process, where no parent death signal exists.
PARENT_POLL_S = 1.0
#: Linux prctl option: the signal a process gets when its parent dies.
_PR_SET_PDEATHSIG = 1

_started_queue = None


def _die_with_parent(parent: int) -> None:
    """Make this worker end when the run's process does (SIGKILL of the run included)."""
    if sys.platform.startswith("linux"):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0:
            if os.getppid() != parent:  # the parent died before the signal was armed
                os._exit(1)
            return

    def watch():
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def _init_worker(parent: int, started) -> None:
    """Case worker start-up: ignore Ctrl-C (the run stops its workers), die with the run."""
    global _started_queue
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    _die_with_parent(parent)
    _started_queue = started


def _run_case_in_worker(index: int, task: CaseTask) -> dict:
    """:func:`run_case` in a worker, saying first which case it starts (for a death)."""
    _started_queue.put(index)
    return run_case(task)


#: A process pool's management thread raises when a worker is killed under it (spawning
#: its replacement, reading a closed pipe); the pool's futures then fail with
#: BrokenProcessPool, which the run turns into a retry or exit 4. The thread's own
#: traceback is therefore never printed.
_MANAGER_THREAD = getattr(concurrent.futures.process, "_ExecutorManagerThread", ())
_default_excepthook = threading.excepthook


def _quiet_pool_managers(args) -> None:
    if _MANAGER_THREAD and isinstance(args.thread, _MANAGER_THREAD):
        return
    _default_excepthook(args)


threading.excepthook = _quiet_pool_managers


def _stop(executor: ProcessPoolExecutor) -> None:
    """Stop a pool now: cancel what has not started and end its workers."""
    processes = list((executor._processes or {}).values())  # no public handle on them
    executor.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=5)
        if process.is_alive():
            process.kill()
            process.join(timeout=5)


def _run_batch(context, tasks, batch, workers, records, on_record) -> list[int] | None:
    """Run the cases ``batch`` (indices of ``tasks``) on a fresh pool of ``workers``.

    Fills ``records``; returns None when the pool survived, else the cases its dead worker
    may have been running (started, not finished).
    """
    started = context.SimpleQueue()
    executor = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=context,
        initializer=_init_worker,
        initargs=(os.getpid(), started),
    )
    broken = finished = False
    futures = []
    try:
        try:
            with sigint_blocked():
                for i in batch:
                    futures.append((i, executor.submit(_run_case_in_worker, i, tasks[i])))
        except BrokenProcessPool:  # a worker died while the cases were being handed out
            broken = True
        for i, future in futures if not broken else ():
            try:
                record = future.result()
            except BrokenProcessPool:
                broken = True
                break
            records[i] = record
            on_record(record)
        finished = not broken
    finally:
        if finished:
            executor.shutdown(wait=True)
        else:  # a dead worker, a failing case, Ctrl-C or SIGTERM: stop the rest now
            _stop(executor)
    if not broken:
        started.close()
        return None
    for i, future in futures:  # finished before the break, after the one waited on
        if i not in records and future.done() and future.exception() is None:
            records[i] = future.result()
            on_record(records[i])
    began = set()
    while not started.empty():
        began.add(started.get())
    started.close()
    return [i for i in batch if i in began and i not in records]


def run_in_processes(tasks: list[CaseTask], jobs: int, on_record) -> list[dict]:
    """Run ``tasks`` in ``jobs`` spawned worker processes; records in task order.

    When a worker dies, the cases it may have been running run again, each alone in a fresh
    process, then the rest on a fresh pool; a case whose worker dies twice raises.

    Raises
    ------
    WorkerDiedError
        A case's worker died again on its retry, or workers died twice before any case.
    """
    context = multiprocessing.get_context("spawn")
    records: dict[int, dict] = {}
    deaths: dict[int, int] = {}
    unexplained = 0
    while len(records) < len(tasks):
        todo = [i for i in range(len(tasks)) if i not in records]
        retried = [i for i in todo if deaths.get(i)]
        rest = [i for i in todo if not deaths.get(i)]
        batches = [([i], 1) for i in retried] + ([(rest, jobs)] if rest else [])
        for batch, workers in batches:
            suspects = _run_batch(context, tasks, batch, workers, records, on_record)
            if suspects is None:
                continue
            if not suspects:
                unexplained += 1
                if unexplained >= 2:
                    raise WorkerDiedError(
                        "a case worker process died twice before it started a case"
                    )
            for i in suspects:
                deaths[i] = deaths.get(i, 0) + 1
                if deaths[i] >= 2:
                    raise WorkerDiedError(
                        f"case {_task_label(tasks[i])}: its worker process "
                        "died, and died again when the case was retried "
                        "in a fresh process"
                    )
            break  # plan again: retried cases alone first
    return [records[i] for i in range(len(tasks))]


def _task_label(task: CaseTask) -> str:
    return f"{task.scene_target} light {task.light} {task.technique.label} ({task.effect})"


# --------------------------------------------------------------------------- scratch folder

#: The reaper: waits until the run closes its end of a pipe (which the kernel also does when
#: the run is killed) and removes the scratch folder. Its own session, so a Ctrl-C typed at
#: the terminal does not reach it.
_REAPER = (
    "import shutil, sys\nsys.stdin.buffer.read()\nshutil.rmtree(sys.argv[1], ignore_errors=True)\n"
)


@contextlib.contextmanager
def scratch_folder():
    """A temporary folder that does not outlive the run, however the run ends."""
    path = tempfile.mkdtemp(prefix="shadowproof-cache-")
    try:
        reaper = subprocess.Popen(
            [sys.executable, "-c", _REAPER, path],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
            close_fds=True,
        )
    except BaseException:
        shutil.rmtree(path, ignore_errors=True)
        raise
    try:
        yield Path(path)
    finally:
        shutil.rmtree(path, ignore_errors=True)
        reaper.stdin.close()
        try:
            reaper.wait(timeout=10)
        except subprocess.TimeoutExpired:
            reaper.kill()
            reaper.wait()


# --------------------------------------------------------------------------- the run


def load_plan(plan: Plan, allow_outside: bool, offset=(0.0, 0.0, 0.0), scale: float = 1.0) -> dict:
    """Every scene target of ``plan`` loaded (moved and scaled), before any work: a bad
    scene, or two scenes of one name, fails the run here."""
    moved = tuple(offset) != (0.0, 0.0, 0.0) or scale != 1.0
    loaded = {t: load_target(t, allow_outside, offset, scale) for t in plan.scene_targets}
    seen = {}
    for target, scene in loaded.items():
        if scene.name in seen:
            raise UserError(
                f"{target}: name: {scene.name!r} is also the name of "
                f"{seen[scene.name]}; scenes in one run need distinct names "
                "(case ids and artifact folders are named after them)"
            )
        seen[scene.name] = target
        require_memory(scene)  # whatever the individual bounds allow
        if moved and scene.animation is not None:  # its keyframes would have to move too
            raise UserError(
                f"{scene.source_path or scene.name}: animation: --translate and "
                "--scale move still scenes only; run the animated scene unmoved"
            )
    return loaded


def trace_references(
    loaded: dict,
    tasks: list,
    out_dir: Path,
    cache_root: Path,
    *,
    jobs: int,
    reference_samples=None,
    reference_stderr=None,
    progress,
) -> dict:
    """Trace (or read from the cache) every scene's reference, every frame of an animated
    one, on this process's threads; return each scene's cache status by name.

    A still scene's reference images are written before any worker starts, or (``jobs``
    1) with its first case, which is handed the traced frame; an animated scene's are
    frame 0's, written here.
    """
    cache = ReferenceCache(cache_root)
    pool = make_pool()
    try:
        reference = Reference(
            cache, pool, samples=reference_samples, target_stderr=reference_stderr
        )
        statuses = {}
        for target, scene in loaded.items():
            progress("reference", scene.name)
            shown = [t for t in tasks if t.scene_target == target]
            if scene.animation is not None:  # every frame's reference: run.animation
                statuses[scene.name], first = animation.trace_references(reference, scene, progress)
                write_references(out_dir, scene.frame(0), first, shown)
                continue
            frame = reference.frame(scene)
            require_scored_pixels(scene, frame.hit, [lv and lv.receives for lv in frame.lights])
            statuses[scene.name] = frame.cache["status"]
            write = functools.partial(write_references, out_dir, scene, frame, shown)
            if jobs <= 1:  # with the scene's first case, while it is scored
                _handed_over[(target, str(cache_root))] = frame
                _reference_writes[(target, str(cache_root))] = write
            else:  # before any worker starts
                write()
    finally:
        if pool is not None:
            pool.shutdown()
    return statuses


def run_cases(tasks: list[CaseTask], jobs: int, statuses: dict, progress) -> list[dict]:
    """Every case of ``tasks``: one at a time in this process (``jobs`` 1: each reports
    as it finishes and a failure stops the run at once), else in worker processes; the
    records in task order, each with its scene's reference cache status."""
    cases = []

    def take(record):
        record["diagnostics"]["reference_cache"] = statuses[record["scene"]]
        cases.append(record)
        progress("case", record)

    if jobs > 1:
        return run_in_processes(tasks, jobs, take)  # in task order
    for task in tasks:
        take(run_case(task))
    for key in list(_reference_writes):  # a scene none of whose cases ran here
        _reference_writes.pop(key)()
    return cases


def run(
    plan: Plan,
    out_dir: Path,
    *,
    jobs: int = 1,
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
    """Run every case of ``plan`` and write ``out_dir/results.json``.

    Parameters
    ----------
    reference_samples, reference_stderr : int, float or None
        Area-light reference overrides: cap of samples per pixel and target standard
        error (``--reference-samples``, ``--reference-stderr``; see ``reference.area``).
    progress : callable or None
        Called as ``progress(kind, payload)``: ``("scenes", n_scenes)``, ``("reference",
        scene_name)`` before each scene's reference, ``("frame", (scene_name, k,
        frames))`` after each frame of an animated one, ``("plan", n_cases)`` and
        ``("case", record)`` after each case. Library code prints nothing itself.

    Raises
    ------
    WorkerDiedError
        A case worker died twice (``jobs > 1``).
    """
    out_dir = Path(out_dir)
    progress = progress or (lambda kind, payload: None)
    loaded = load_plan(plan, allow_outside, offset, scale)
    require_embree()
    env = environment()
    with contextlib.ExitStack() as stack:
        if not use_cache:
            cache_root = stack.enter_context(scratch_folder())  # this run's frames only
        elif cache_dir:
            cache_root = Path(cache_dir)
        else:
            cache_root = ReferenceCache().directory.parent
        stack.callback(release_worker_state)
        tasks = plan_tasks(
            plan, loaded, out_dir, cache_root, allow_outside, repetitions, offset, scale
        )
        tasks = [
            dataclasses.replace(
                t, reference_samples=reference_samples, reference_stderr=reference_stderr
            )
            for t in tasks
        ]
        progress("scenes", len(loaded))
        statuses = trace_references(
            loaded,
            tasks,
            out_dir,
            cache_root,
            jobs=jobs,
            reference_samples=reference_samples,
            reference_stderr=reference_stderr,
            progress=progress,
        )
        if not use_cache:
            statuses = dict.fromkeys(statuses, "off")
        progress("plan", len(tasks))
        cases = run_cases(tasks, jobs, statuses, progress)
    return write_run(out_dir, env, loaded, statuses, cases)


def write_run(out_dir: Path, env: dict, loaded: dict, statuses: dict, cases: list) -> dict:
    """A finished run's results.json, written into ``out_dir`` (atomically, once every
    case is done), whichever runner ran it. Returns the document."""
    results = results_document(
        env, {s.name: scene_summary(s, statuses[s.name]) for s in loaded.values()}, cases
    )
    write_results(output_path(out_dir, "results.json"), results)
    return results
