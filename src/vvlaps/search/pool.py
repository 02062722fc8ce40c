"""Simulator workers for the search: one in-process simulator, or spawned processes that each own an env.

The tree lives in the parent; a worker restores a snapshot, steps a chunk and (when asked) renders the policy's
cameras. A `ProcessPool` given a policy factory (what `eval.planning.make_pool` does for the compact VLA) also
runs the policy in each worker on the observation it has just rendered, and replies with the chunk and readout
instead of the images, so that no worker waits on the parent's batched policy call (docs/design.md, "Parallel
search").
Every request carries its start state, so any worker can serve any request and a replaced worker needs nothing
but its (lazily built) env and policy.
"""

from __future__ import annotations

import contextlib
import faulthandler
import multiprocessing as mp
import time
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait

import numpy as np

from vvlaps.sim.state import SimState
from vvlaps.sim.types import CameraSpec, Observation


@dataclass(frozen=True)
class StepRequest:
    state: SimState
    chunk: np.ndarray  # float32[k, 7]
    cameras: tuple[CameraSpec, ...]
    observe: bool = True  # render the policy's view after the chunk (skipped at success or the step limit)
    render_every_step: bool = False  # the reference mode: render both cameras after every control step


@dataclass(frozen=True)
class StepReply:
    state: SimState
    steps: int
    success: bool
    done: bool
    obs: Observation | None
    sim_s: float
    render_s: float
    # The worker's policy at the reached state (chunk float32[H, 7], readout float32[D]), in place of ``obs``.
    policy_out: tuple[np.ndarray, np.ndarray] | None = None
    policy_s: float = 0.0


class WorkerDied(Exception):
    pass


def worker_policy_factory(policy):
    """A picklable callable that rebuilds ``policy`` in a worker process, or None where it cannot (then the
    parent keeps answering the policy): policies opt in with a ``worker_factory()`` method."""
    make = getattr(policy, "worker_factory", None)
    return make() if callable(make) else None


def serve(sim, req: StepRequest, policy=None, instruction: str = "", known=None) -> StepReply:
    """What a worker does for one request (also used in-process); with ``policy``, its output at the reached state
    comes back instead of the observation (from ``known``, the worker's own digest -> output cache, when the
    worker has met the state before: a search reaches many states more than once)."""
    t0 = time.perf_counter()
    sim.restore(req.state)
    render_s = 0.0
    if req.render_every_step:
        # The reference mode is a stock robosuite env: its own env.step (three forward passes per substep).
        split, sim.split_step = sim.split_step, False
        steps, res = 0, None
        try:
            for a in req.chunk:
                res = sim.step_chunk(a[None])
                steps += res.steps
                r0 = time.perf_counter()
                for cam in req.cameras:
                    sim.render(cam)
                render_s += time.perf_counter() - r0
                if res.done:
                    break
        finally:  # a worker's simulator serves other requests after this one
            sim.split_step = split
        success, done = res.success, res.done
    else:
        res = sim.step_chunk(req.chunk)
        steps, success, done = res.steps, res.success, res.done
    state = sim.snapshot()
    sim_s = time.perf_counter() - t0 - render_s
    obs, policy_out, policy_s = None, None, 0.0
    if req.observe and not done:
        r0 = time.perf_counter()
        obs = sim.observe(req.cameras)
        render_s += time.perf_counter() - r0
        if policy is not None:
            p0 = time.perf_counter()
            digest = state.digest()
            policy_out = known.get(digest) if known is not None else None
            if policy_out is None:
                out = policy.act([obs], instruction)
                policy_out = (out.chunks[0], out.readouts[0])
                if known is not None:
                    known.put(digest, policy_out)
            obs, policy_s = None, time.perf_counter() - p0
    return StepReply(state, steps, success, done, obs, sim_s, render_s, policy_out, policy_s)


class InProcessPool:
    """One simulator in this process (``--workers 1``): requests are served synchronously at submit."""

    def __init__(self, sim) -> None:
        self.sim = sim
        self.size = 1
        self.restarts = 0
        self._ready: deque[tuple[int, StepReply | Exception]] = deque()

    def submit(self, slot: int, req: StepRequest) -> None:
        self._ready.append((slot, serve(self.sim, req)))

    def poll(self, timeout: float = 0.0) -> list[tuple[int, StepReply | Exception]]:
        out = list(self._ready)
        self._ready.clear()
        return out

    def restart(self, slot: int) -> None:  # pragma: no cover - an in-process simulator cannot die alone
        raise RuntimeError("the in-process simulator cannot be restarted")

    def warm_up(self, state: SimState, cameras: tuple[CameraSpec, ...], timeout: float = 0.0) -> None:
        self.sim.observe(cameras)  # builds the GL context

    def close(self) -> None:
        pass


def _worker_main(conn: Connection, task, render: str, make_policy=None) -> None:
    from vvlaps.search.cache import LRU
    from vvlaps.sim.libero import LiberoSimulator

    faulthandler.enable()  # a worker killed by a signal (a segfault in MuJoCo or GL) prints its Python stack
    sim, policy, known = None, None, LRU(4096)  # ~3 KB an entry for a 768-d readout
    if make_policy is not None:
        import torch

        torch.set_num_threads(1)  # one core per worker: more threads would spin against the other workers
    try:
        while True:
            req = conn.recv()
            if req is None:
                break
            if sim is None:  # built lazily: a replacement worker costs nothing until it is used
                sim = LiberoSimulator(task, render=render)  # the same task, protocol included
                policy = make_policy() if make_policy is not None else None
            conn.send(serve(sim, req, policy, task.instruction, known))
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        if sim is not None:
            sim.close()


class ProcessPool:
    """``n`` spawned worker processes (spawn: GL contexts and robosuite globals do not survive a fork).

    ``make_policy``: a picklable zero-argument callable that builds, in each worker, a policy giving the same
    outputs as the search's (`worker_policy_factory`); the workers then answer the policy at every state they
    reach."""

    def __init__(self, task, n: int, render: str = "exact", make_policy=None) -> None:
        self.task, self.render, self.size, self.make_policy = task, render, n, make_policy
        self._ctx = mp.get_context("spawn")
        self._procs: list = [None] * n
        self._conns: list[Connection | None] = [None] * n
        self.restarts = 0
        self._dead: set[int] = set()
        for i in range(n):
            self._start(i)

    def _start(self, slot: int) -> None:
        parent, child = self._ctx.Pipe()
        args = (child, self.task, self.render, self.make_policy)
        p = self._ctx.Process(target=_worker_main, args=args, daemon=True)
        p.start()
        child.close()
        self._procs[slot], self._conns[slot] = p, parent

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self._procs]

    def submit(self, slot: int, req: StepRequest) -> None:
        try:
            self._conns[slot].send(req)
        except (BrokenPipeError, OSError):
            self._dead.add(slot)

    def poll(self, timeout: float = 0.0) -> list[tuple[int, StepReply | Exception]]:
        out: list[tuple[int, StepReply | Exception]] = [(s, WorkerDied(f"worker {s} died")) for s in self._dead]
        self._dead.clear()
        conns = {c: i for i, c in enumerate(self._conns) if c is not None}
        for c in wait(list(conns), timeout=timeout):
            slot = conns[c]
            try:
                out.append((slot, c.recv()))
            except (EOFError, OSError):
                out.append((slot, WorkerDied(f"worker {slot} (pid {self._procs[slot].pid}) died")))
        return out

    def restart(self, slot: int) -> None:
        old = self._procs[slot]
        if old.is_alive():
            old.kill()
        old.join(timeout=5)
        self._conns[slot].close()
        self._start(slot)
        self.restarts += 1

    def warm_up(self, state: SimState, cameras: tuple[CameraSpec, ...], timeout: float = 300.0) -> None:
        """Have every worker build its env and GL context now (a lazy start costs seconds per worker)."""
        for slot in range(self.size):
            self.submit(slot, StepRequest(state, np.zeros((1, 7), np.float32), cameras))
        pending, give_up = set(range(self.size)), time.perf_counter() + timeout
        while pending and time.perf_counter() < give_up:
            for slot, rep in self.poll(timeout=1.0):
                pending.discard(slot)
                if isinstance(rep, WorkerDied):
                    self.restart(slot)

    def close(self) -> None:
        for c in self._conns:
            with contextlib.suppress(BrokenPipeError, OSError):
                c.send(None)
        for p in self._procs:
            p.join(timeout=10)
            if p.is_alive():
                p.kill()
