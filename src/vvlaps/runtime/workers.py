"""Worker processes: spawned pools, one simulator (and one policy per spec) cached per process, thread limits.

`eval/` (experts eval, eval-policy), `data/` (collect, demos) and `grid/` all run their episodes through this
layer. A process keeps the simulator of the last task it ran (building a LIBERO env costs seconds and ~1-2 GB,
so consecutive episodes of a task reuse it) and every policy, library and value head it has loaded.
"""

from __future__ import annotations

import dataclasses
import faulthandler
import multiprocessing as mp
import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import TYPE_CHECKING, Any, TypeVar

from vvlaps.errors import ConfigError, WorkerCrashError

if TYPE_CHECKING:
    from vvlaps.runtime.journal import EpisodeJournal

J = TypeVar("J")
R = TypeVar("R")

_SIMS: dict[tuple, Any] = {}
_POLICIES: dict[str, Any] = {}
_LIBRARIES: dict[str, Any] = {}
_HEADS: dict[str, Any] = {}
_TORCH_PINNED = False


def _sim_key(suite: str, task_id: int, render: str, limits: str, max_steps: int | None) -> tuple:
    return (suite, task_id, render, limits, max_steps)


def has_worker_simulator(
    suite: str, task_id: int, render: str = "exact", limits: str = "libero", max_steps: int | None = None
) -> bool:
    """Whether this process has already built that simulator (its next reset is not the env's first)."""
    return _sim_key(suite, task_id, render, limits, max_steps) in _SIMS


def worker_simulator(
    suite: str, task_id: int, render: str = "exact", limits: str = "libero", max_steps: int | None = None
):
    """This process's simulator for a task (built on first use, then reused).

    ``max_steps`` overrides the protocol's step limit (grid smoke tests only).
    """
    from vvlaps.sim.gl import check_backend
    from vvlaps.sim.suites import EvalProtocol, get_task

    key = _sim_key(suite, task_id, render, limits, max_steps)
    if key not in _SIMS:
        for old in list(_SIMS):  # one env at a time per worker: each holds ~1-2 GB
            _SIMS.pop(old).close()
        task = get_task(suite, task_id, limits)
        if max_steps is not None:
            task = dataclasses.replace(task, protocol=EvalProtocol(max_steps=max_steps))
        check_backend()  # importing mujoco itself fails on an unknown MUJOCO_GL
        from vvlaps.sim.libero import LiberoSimulator

        _SIMS[key] = LiberoSimulator(task, render=render)
    return _SIMS[key]


def worker_policy(spec: str, task):
    """This process's policy for ``spec`` (loaded once: a checkpoint load costs a second or more)."""
    from vvlaps.policies.registry import make_policy

    if spec.startswith("expert"):
        return make_policy(spec, task)  # experts are per task
    if spec not in _POLICIES:
        _POLICIES[spec] = make_policy(spec, task)
    return _POLICIES[spec]


def worker_library(path: str):
    from vvlaps.search.library import ChunkLibrary

    if path not in _LIBRARIES:
        _LIBRARIES[path] = ChunkLibrary.load(path)
    return _LIBRARIES[path]


def worker_value_head(path: str):
    from vvlaps.value import load_value_head

    if path not in _HEADS:
        _HEADS[path] = load_value_head(path)
    return _HEADS[path]


def pin_torch_threads(threads: int) -> None:
    """Set torch's thread count once per process (the same count on every backend keeps float results equal)."""
    global _TORCH_PINNED
    if not _TORCH_PINNED:
        import torch

        torch.set_num_threads(threads)
        _TORCH_PINNED = True


def driver_threads(workers: int) -> int:
    """Torch threads for a process whose search drives ``workers`` simulator processes: the cores they leave,
    at least one. On 2 cores with 2 workers the parent's default 2 OpenMP threads spin against the workers:
    79 simulated steps/s against 98 with one thread (benchmarks/search_throughput.py's "ours x2")."""
    return max(1, (os.cpu_count() or 1) - workers)


def exit_with_parent(parent: int) -> None:
    """A thread that ends this worker once its parent is gone (even SIGKILLed).

    A killed parent cannot tell its pool to stop; without this its workers would finish their episode (minutes)
    as orphans, competing with the next command for the same cores.
    """
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


def init_worker(parent: int, threads: int, pin_torch: bool = False) -> None:
    """Pool initializer: exit with the parent, and run torch on ``threads`` threads.

    torch starts one OpenMP thread per core in every process; with a worker per core the threads oversubscribe
    the machine and spin against each other (measured on 2 cores, 2 workers: a compact-VLA call took 400 ms
    instead of 3 ms). ``pin_torch=False`` sets ``OMP_NUM_THREADS``/``MKL_NUM_THREADS`` unless the user set them
    (before torch is imported, so its pool starts at this size); ``pin_torch=True`` (the grid's ``--threads``)
    calls ``torch.set_num_threads`` whatever the environment says.
    """
    faulthandler.enable()  # a worker killed by a signal (a segfault in MuJoCo or GL) prints its Python stack
    if pin_torch:
        pin_torch_threads(threads)
    else:
        os.environ.setdefault("OMP_NUM_THREADS", str(threads))
        os.environ.setdefault("MKL_NUM_THREADS", str(threads))
    exit_with_parent(parent)


def spawn_pool(workers: int, threads: int, pin_torch: bool = False) -> ProcessPoolExecutor:
    """``workers`` spawned processes (GL contexts and robosuite globals do not survive a fork)."""
    return ProcessPoolExecutor(
        workers,
        mp_context=mp.get_context("spawn"),
        initializer=init_worker,
        initargs=(os.getpid(), threads, pin_torch),
    )


def threads_per_worker(workers: int) -> int:
    """The cores shared out: ``cpu_count // workers`` threads each (at least one)."""
    return max(1, (os.cpu_count() or 1) // workers)


# How often one job may take its worker process down (a segfault, the OOM killer) before the run stops. Two
# libc heap-corruption segfaults in MuJoCo/EGL workers were seen in a few thousand episodes (a demo worker, a
# validation worker); each broke the pool and ended the job, although the rerun gave the same results.
WORKER_CRASH_RETRIES = 2


def run_parallel(fn: Callable[[J], R], jobs: Iterable[J], workers: int = 2) -> Iterator[tuple[J, R]]:
    """Yield ``(job, fn(job))`` as jobs finish; ``workers == 1`` runs in this process (easy to debug).

    A worker that dies takes the pool's in-flight jobs with it: a fresh pool runs them again (jobs are seeded,
    so a rerun gives the same result), up to `WORKER_CRASH_RETRIES` times for any one job."""
    jobs = list(jobs)
    if workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {workers}")
    if workers == 1:
        for job in jobs:
            yield job, fn(job)
        return
    n = min(workers, len(jobs) or 1)
    queue: deque[int] = deque(range(len(jobs)))
    crashes = [0] * len(jobs)
    while queue:
        with spawn_pool(n, threads_per_worker(n)) as pool:
            lost = yield from _drain(pool, fn, jobs, queue, 2 * n)
        for i in lost:
            crashes[i] += 1
            if crashes[i] > WORKER_CRASH_RETRIES:
                raise WorkerCrashError(
                    f"a worker process died {crashes[i]} times running job {jobs[i]!r}",
                    "run it with --workers 1 to see where it crashes",
                )
        if lost:
            print(f"[workers] a worker process died; running its {len(lost)} in-flight job(s) again", flush=True)
        queue.extendleft(reversed(lost))


def _drain(pool: ProcessPoolExecutor, fn: Callable[[J], R], jobs: list[J], queue: deque[int], in_flight: int):
    """Run the queued jobs (indices into ``jobs``) on ``pool``, at most ``in_flight`` at once so results stream in
    order-ish, yielding ``(job, result)``; return the indices a dead worker took down (the pool is then broken, and
    the jobs it never started stay queued)."""
    pending: dict[Future, int] = {}
    lost: list[int] = []
    broken = False
    while pending or (queue and not broken):
        while queue and len(pending) < in_flight and not broken:
            i = queue.popleft()
            try:
                pending[pool.submit(fn, jobs[i])] = i
            except BrokenProcessPool:  # a worker died since the last wait (seen in CI): this job never started
                queue.appendleft(i)
                broken = True
        if not pending:
            break
        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        for fut in done:
            i = pending.pop(fut)
            if isinstance(fut.exception(), BrokenProcessPool):
                lost.append(i)
                broken = True
            else:
                yield jobs[i], fut.result()
    return sorted(lost)


def run_episodes(
    fn: Callable[[J], R], jobs: list[J], workers: int, progress: bool = True, journal: EpisodeJournal | None = None
) -> list[tuple[J, R]]:
    """`run_parallel` over episode jobs whose results have a ``success``, with a progress line; in job order.

    With a ``journal`` the jobs it has recorded are not run again, and each one that finishes is recorded."""
    from vvlaps.progress import JobProgress

    results: dict[J, R] = {}
    if journal is not None:
        results = {j: r for j in jobs if (r := journal.outcome(j)) is not None}
    todo = [j for j in jobs if j not in results]
    with JobProgress("episodes", len(todo), enabled=progress) as bar:
        ok = sum(bool(r.success) for r in results.values())
        for job, res in run_parallel(fn, todo, workers):
            results[job] = res
            if journal is not None:
                journal.record(job, res)
            ok += bool(res.success)
            bar.advance(info=f"{ok}/{len(results)} ok")
    return [(j, results[j]) for j in jobs]
