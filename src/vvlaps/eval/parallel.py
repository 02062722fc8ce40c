"""Episodes in parallel: spawned worker processes, each keeping one simulator per task it has seen."""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, TypeVar

from vvlaps.errors import ConfigError

J = TypeVar("J")
R = TypeVar("R")

_SIMS: dict[tuple, Any] = {}


def worker_simulator(suite: str, task_id: int, render: str = "exact", limits: str = "libero"):
    """This process's simulator for a task (built on first use, then reused: building costs seconds)."""
    from vvlaps.sim import make_simulator

    key = (suite, task_id, render, limits)
    if key not in _SIMS:
        for old in list(_SIMS):  # one env at a time per worker: each holds ~1-2 GB
            _SIMS.pop(old).close()
        _SIMS[key] = make_simulator(suite, task_id, render=render, limits=limits)
    return _SIMS[key]


def parse_ids(text: str, valid: int, what: str) -> list[int]:
    """``"0-9"``, ``"0,3,6,9"`` or ``"2"`` -> ids, each checked against ``range(valid)``.

    The one parser of id lists (CLI flags and grid configs): an empty list, a backward range like ``5-2`` or an id
    listed twice is a mistake, not a request for nothing (or for the same episode twice).
    """
    fix = "write e.g. 0-9 or 0,3,6,9"
    ids: list[int] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        a, dash, b = part.partition("-")
        try:
            lo = int(a)
            hi = int(b) if dash else lo
        except ValueError:
            raise ConfigError(f"bad {what} list '{text}'", fix) from None
        if hi < lo:
            raise ConfigError(f"{what} range '{part}' runs backwards", f"write {hi}-{lo}")
        ids.extend(range(lo, hi + 1))
    if not ids:
        raise ConfigError(f"empty {what} list '{text}'", fix)
    bad = [i for i in ids if not 0 <= i < valid]
    if bad:
        raise ConfigError(f"{what} {bad[0]} is out of range", f"valid {what}s are 0-{valid - 1}")
    if len(set(ids)) < len(ids):
        twice = next(i for i in ids if ids.count(i) > 1)
        raise ConfigError(f"{what} {twice} is listed twice in '{text}'", "list each id once")
    return ids


def ids_or_all(text: str | None, valid: int, what: str) -> list[int]:
    """A flag's id list, or every id when the flag is absent (an empty list is an error, not 'all')."""
    return list(range(valid)) if text is None else parse_ids(text, valid, what)


def exit_with_parent(parent: int) -> None:
    """Worker initializer: a thread that ends this worker once its parent is gone (even SIGKILLed).

    A killed parent cannot tell its pool to stop; without this its workers would finish their episode (minutes)
    as orphans, competing with the next command for the same cores.
    """
    import os
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


def _init_worker(parent: int, threads: int) -> None:
    """A pool worker: exits with its parent, and runs torch on its share of the cores.

    torch starts one OpenMP thread per core in every process; with a worker per core the threads oversubscribe
    the machine and spin against each other (measured on 2 cores, 2 workers: a compact-VLA call took 400 ms
    instead of 3 ms). Set before torch is imported, so its thread pool starts at this size.
    """
    import os

    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    os.environ.setdefault("MKL_NUM_THREADS", str(threads))
    exit_with_parent(parent)


def run_parallel(fn: Callable[[J], R], jobs: Iterable[J], workers: int = 2) -> Iterator[tuple[J, R]]:
    """Yield ``(job, fn(job))`` as jobs finish; ``workers == 1`` runs in this process (easy to debug)."""
    jobs = list(jobs)
    if workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {workers}")
    if workers == 1:
        for job in jobs:
            yield job, fn(job)
        return
    ctx = mp.get_context("spawn")  # GL contexts and robosuite globals do not survive a fork
    import os

    n = min(workers, len(jobs) or 1)
    threads = max(1, (os.cpu_count() or 1) // n)
    with ProcessPoolExecutor(n, mp_context=ctx, initializer=_init_worker, initargs=(os.getpid(), threads)) as pool:
        pending: dict[Future, J] = {}
        queue = iter(jobs)
        for job in queue:  # keep at most 2 jobs per worker in flight so results stream in order-ish
            pending[pool.submit(fn, job)] = job
            if len(pending) >= 2 * workers:
                break
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                job = pending.pop(fut)
                yield job, fut.result()
                nxt = next(queue, None)
                if nxt is not None:
                    pending[pool.submit(fn, nxt)] = nxt


def run_episodes(fn: Callable[[J], R], jobs: list[J], workers: int, progress: bool = True) -> list[tuple[J, R]]:
    """`run_parallel` over episode jobs whose results have a ``success``, with a progress line; in job order."""
    from vvlaps.progress import JobProgress

    results: dict[J, R] = {}
    with JobProgress("episodes", len(jobs), enabled=progress) as bar:
        ok = 0
        for job, res in run_parallel(fn, jobs, workers):
            results[job] = res
            ok += bool(res.success)
            bar.advance(info=f"{ok}/{len(results)} ok")
    return [(j, results[j]) for j in jobs]
