"""A worker process that dies (a segfault in MuJoCo or GL) costs its in-flight jobs a rerun, not the whole job."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from vvlaps.errors import WorkerCrashError
from vvlaps.runtime.workers import WORKER_CRASH_RETRIES, _drain, run_parallel, spawn_pool


def _square_or_crash(job: tuple[int, str, int]) -> int:
    """``job = (value, folder, crashes)``: the worker segfaults the first ``crashes`` times it sees ``value`` 3."""
    value, folder, crashes = job
    if value == 3:
        seen = len(list(Path(folder).iterdir()))
        if seen < crashes:
            (Path(folder) / f"crash_{seen}").touch()
            os.kill(os.getpid(), signal.SIGSEGV)
    return value * value


def test_a_dead_worker_reruns_its_in_flight_jobs_and_every_job_finishes_once(tmp_path, capfd):
    jobs = [(v, str(tmp_path), 1) for v in range(8)]
    results = dict(run_parallel(_square_or_crash, jobs, workers=2))
    assert sorted(results) == jobs  # each job yielded once, the crashed one included
    assert all(r == j[0] ** 2 for j, r in results.items())
    assert len(list(tmp_path.iterdir())) == 1  # it did crash once
    err = capfd.readouterr()
    assert "Fatal Python error: Segmentation fault" in err.err  # faulthandler printed the worker's stack
    assert "running its" in err.out


def test_a_job_that_always_kills_its_worker_stops_the_run_with_one_line(tmp_path):
    jobs = [(v, str(tmp_path), 99) for v in (2, 3)]
    with pytest.raises(WorkerCrashError, match=r"died 3 times.*--workers 1"):
        dict(run_parallel(_square_or_crash, jobs, workers=2))
    assert len(list(tmp_path.iterdir())) == WORKER_CRASH_RETRIES + 1


def test_a_pool_that_broke_between_waits_leaves_the_unstarted_jobs_queued(tmp_path):
    """The worker died after the last wait, so the next submit itself raises: those jobs never ran, stay queued
    for the fresh pool, and count as no crash (the race a CI run hit: `pool.submit` raised BrokenProcessPool)."""
    from collections import deque
    from concurrent.futures.process import BrokenProcessPool

    with spawn_pool(1, 1) as pool:
        with pytest.raises(BrokenProcessPool):
            pool.submit(_square_or_crash, (3, str(tmp_path), 1)).result()
        jobs = [(v, str(tmp_path), 0) for v in (1, 2)]
        queue = deque([0, 1])
        drained = _drain(pool, _square_or_crash, jobs, queue, 2)
        with pytest.raises(StopIteration) as stop:
            next(drained)
    assert stop.value.value == [] and list(queue) == [0, 1]
