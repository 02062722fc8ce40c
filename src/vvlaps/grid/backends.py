"""Where episodes run: a local process pool (default) or Ray tasks. Both only *return* records.

A backend's ``run(jobs)`` yields events: ``("started", job, None)`` when a job begins running,
``("done", job, record)``, ``("failed", job, error_text)`` (retries spent), ``("retry", job, error_text)`` (it
goes back to the queue) and ``("tick", None, None)`` about once a second while nothing happens. The driver
writes the store, so a backend can be killed at any moment and the store only misses the episodes in flight.

At most ``workers`` jobs are in flight at once (no queue of submitted-but-waiting jobs), so "running" in the
progress view is the truth and a crash loses at most ``workers`` episodes.
"""

from __future__ import annotations

import os
import traceback
from collections import deque
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from vvlaps.errors import ConfigError
from vvlaps.grid.plan import EpisodeJob
from vvlaps.grid.worker import run_job
from vvlaps.runtime.workers import spawn_pool

Event = tuple[str, EpisodeJob, Any]
RAY_INSTALL = "install it with: pip install 'vvlaps[ray]'"


def _error_text(exc: BaseException) -> str:
    # concurrent.futures chains the worker's traceback as __cause__; keep both (the remote one is the useful one).
    return "".join(traceback.format_exception(exc)).strip()


class LocalBackend:
    """Spawned worker processes (GL contexts and robosuite globals do not survive a fork), one env each."""

    name = "local"

    def __init__(self, workers: int, retries: int = 2, threads: int = 1, store: str | None = None) -> None:
        self.workers, self.retries, self.threads, self.store = workers, retries, threads, store

    def _pool(self) -> ProcessPoolExecutor:
        return spawn_pool(self.workers, self.threads, pin_torch=True)

    def run(self, jobs: list[EpisodeJob]) -> Iterator[Event]:
        queue: deque[tuple[EpisodeJob, int]] = deque((j, 0) for j in jobs)
        pool = self._pool()
        pending: dict[Future, tuple[EpisodeJob, int]] = {}
        try:
            while queue or pending:
                while queue and len(pending) < self.workers:
                    job, tries = queue.popleft()
                    fut = pool.submit(run_job, job, self.store, self.name, self.threads)
                    pending[fut] = (job, tries)
                    yield ("started", job, None)
                done, _ = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
                if not done:
                    yield ("tick", None, None)  # lets the driver refresh its view and heartbeat
                    continue
                broken = False
                for fut in done:
                    job, tries = pending.pop(fut)
                    exc = fut.exception()
                    if exc is None:
                        yield ("done", job, fut.result())
                        continue
                    broken |= isinstance(exc, BrokenProcessPool)
                    if tries < self.retries:
                        queue.appendleft((job, tries + 1))
                        yield ("retry", job, _error_text(exc))
                    else:
                        yield ("failed", job, _error_text(exc))
                if broken:  # a worker died (OOM, segfault): every in-flight future is lost with the pool
                    for fut, (job, tries) in pending.items():
                        queue.appendleft((job, tries))
                        fut.cancel()
                        yield ("retry", job, "the worker pool broke (a worker process died)")
                    pending.clear()
                    pool.shutdown(wait=False, cancel_futures=True)
                    pool = self._pool()
        finally:
            if pending:
                # Interrupted: concurrent.futures' exit hook would wait for the running episodes (up to a whole
                # budget each). Python 3.11 has no public way to stop busy workers, hence the private mapping.
                for proc in list(getattr(pool, "_processes", {}).values()):
                    proc.terminate()
            pool.shutdown(wait=not pending, cancel_futures=True)


class RayBackend:
    """One Ray task per episode (``max_retries`` covers lost workers and raised exceptions).

    ``address=None`` starts a private local Ray instance with ``workers`` CPUs; otherwise it joins the cluster at
    ``address`` (``auto`` for the one this machine belongs to) and keeps up to ``workers`` episodes in flight.
    Every node needs vvlaps installed (same revision: rows record it) and, for videos and trees, a shared filesystem.
    """

    name = "ray"

    def __init__(
        self,
        workers: int,
        retries: int = 2,
        threads: int = 1,
        store: str | None = None,
        address: str | None = None,
        cpus_per_episode: float = 1.0,
    ) -> None:
        self.workers, self.retries, self.threads, self.store = workers, retries, threads, store
        self.address, self.cpus = address, cpus_per_episode

    @staticmethod
    def import_ray():
        try:
            import ray
        except ImportError:
            raise ConfigError("--backend ray needs Ray, which is not installed", RAY_INSTALL) from None
        return ray

    def run(self, jobs: list[EpisodeJob]) -> Iterator[Event]:
        ray = self.import_ray()
        started_here = not ray.is_initialized()
        if started_here:
            env = {k: os.environ[k] for k in ("MUJOCO_GL", "PYOPENGL_PLATFORM") if k in os.environ}
            kwargs: dict[str, Any] = {
                "include_dashboard": False,
                "log_to_driver": False,  # episodes log a lot; errors come back as exceptions anyway
                "runtime_env": {"env_vars": env} if env else None,
            }
            if self.address:
                ray.init(address=self.address, **kwargs)
            else:  # "local": a private instance even when this machine runs (or ran) a cluster
                ray.init(address="local", num_cpus=self.workers, **kwargs)
        task = ray.remote(num_cpus=self.cpus, max_retries=self.retries, retry_exceptions=True)(run_job)
        queue = deque(jobs)
        pending: dict[Any, EpisodeJob] = {}
        try:
            while queue or pending:
                while queue and len(pending) < self.workers:
                    job = queue.popleft()
                    pending[task.remote(job, self.store, self.name, self.threads)] = job
                    yield ("started", job, None)
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
                if not ready:
                    yield ("tick", None, None)
                    continue
                for ref in ready:
                    job = pending.pop(ref)
                    try:
                        yield ("done", job, ray.get(ref))
                    except Exception as exc:  # RayTaskError wraps the worker's traceback
                        yield ("failed", job, _error_text(exc))
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
            if started_here:
                ray.shutdown()


def make_backend(
    name: str, workers: int, retries: int, threads: int, store: str | None, address: str | None = None
) -> LocalBackend | RayBackend:
    if name == "local":
        if address:
            raise ConfigError("--address is for --backend ray")
        return LocalBackend(workers, retries, threads, store)
    if name == "ray":
        RayBackend.import_ray()  # fail before anything else starts
        return RayBackend(workers, retries, threads, store, address)
    raise ConfigError(f"unknown backend '{name}'", "choose local or ray")
