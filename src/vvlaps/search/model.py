"""What a search iteration can ask for: a simulated transition and the policy's output at a state.

Iterations are coroutines: they ``yield`` a `SimCall` or a `PolicyCall` and receive the reply; the scheduler
(`search.scheduler`) answers simulator calls through the worker pool and gathers the policy calls of all
in-flight iterations into one batched policy call. `SearchModel` answers from the exact-state caches when it can,
so an iteration only yields what is not known yet.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Generator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vvlaps.search.cache import PolicyEntry, SearchCaches
from vvlaps.search.pool import StepReply, StepRequest
from vvlaps.search.stats import SearchStats
from vvlaps.sim.state import SimState
from vvlaps.sim.types import Observation


@dataclass(frozen=True)
class SimCall:
    """Simulate ``request`` on any worker; the reply is a `StepReply`."""

    request: StepRequest


@dataclass(frozen=True)
class PolicyCall:
    """The policy's output at each (state, observation); the reply is a tuple of `PolicyEntry`, one each."""

    items: tuple[tuple[SimState, Observation], ...]


Call = SimCall | PolicyCall
# An iteration's coroutine: yields calls, receives their replies, returns its result.
Coroutine = Generator[Call, Any, Any]


class SearchModel:
    """The policy, the value head and the simulator as the search sees them: cached by exact state digest."""

    def __init__(self, policy, value_fn, caches: SearchCaches, render_every_step: bool = False) -> None:
        self.policy, self.value_fn, self.caches = policy, value_fn, caches
        self.render_every_step = render_every_step

    def policy_batch(
        self, items: Sequence[tuple[SimState, Observation]], instruction: str, stats: SearchStats
    ) -> list[PolicyEntry]:
        """A `PolicyEntry` for each (state, obs): from the cache, else from one batched policy call."""
        out: list[PolicyEntry | None] = [None] * len(items)
        todo = []
        for i, (state, _) in enumerate(items):
            hit = self.caches.policy.get(state.digest())
            if hit is not None:
                out[i] = hit
                stats.policy_cache_hits += 1
            else:
                todo.append(i)
        if todo:
            t0 = time.perf_counter()
            res = self.policy.act([items[i][1] for i in todo], instruction)
            stats.time["policy"] += time.perf_counter() - t0
            stats.policy_calls += 1
            stats.policy_evals += len(todo)
            values = self._values(res.readouts, stats) if self.value_fn is not None else np.full(len(todo), math.nan)
            for j, i in enumerate(todo):
                entry = PolicyEntry(res.chunks[j], res.readouts[j], float(values[j]))
                self.caches.policy.put(items[i][0].digest(), entry)
                out[i] = entry
        return out  # type: ignore[return-value]

    def _values(self, readouts: np.ndarray, stats: SearchStats) -> np.ndarray:
        t0 = time.perf_counter()
        values = np.asarray(self.value_fn(readouts), dtype=np.float64).reshape(-1)
        stats.time["value"] += time.perf_counter() - t0
        bad = ~np.isfinite(values)
        if bad.any():  # never let a NaN into the tree: the value term is dropped for that node
            stats.value_nan += int(bad.sum())
            values[bad] = math.nan
        return values

    def step(self, state: SimState, chunk: np.ndarray, stats: SearchStats) -> Coroutine:
        """The transition of ``chunk`` from ``state`` (a coroutine returning a `StepReply`).

        Cached replies carry no images; a hit is used only when the successor needs no policy call or its
        policy output is cached too.
        """
        key = (state.digest(), chunk.tobytes())
        hit = self.caches.transitions.get(key)
        if hit is not None and (hit.success or hit.done or hit.state.digest() in self.caches.policy):
            stats.cached_transitions += 1
            return hit
        rep: StepReply = yield SimCall(
            StepRequest(state, chunk, self.policy.cameras, render_every_step=self.render_every_step)
        )
        stats.sim_steps += rep.steps
        stats.time["sim"] += rep.sim_s
        stats.time["render"] += rep.render_s
        # images would fill the memory; a worker's policy output goes to the policy cache (`policy_at`)
        self.caches.transitions.put(key, dataclasses.replace(rep, obs=None, policy_out=None))
        return rep

    def from_worker(self, rep: StepReply, stats: SearchStats) -> PolicyEntry:
        """The `PolicyEntry` of a reply whose worker ran the policy (``rep.policy_out``), valued here."""
        digest = rep.state.digest()
        hit = self.caches.policy.get(digest)
        if hit is not None:
            stats.policy_cache_hits += 1
            return hit
        chunk, readout = rep.policy_out  # type: ignore[misc]
        stats.policy_evals += 1
        stats.time["policy"] += rep.policy_s
        value = math.nan
        if self.value_fn is not None:
            (value,) = self._values(readout[None], stats)
        entry = PolicyEntry(chunk, readout, float(value))
        self.caches.policy.put(digest, entry)
        return entry

    def policy_at(self, rep: StepReply, stats: SearchStats) -> Coroutine:
        """The `PolicyEntry` at a reply's state: from its worker, from the cache, or one policy call."""
        if rep.policy_out is not None:
            return self.from_worker(rep, stats)
        if rep.obs is None:
            return self.caches.policy.get(rep.state.digest())
        (entry,) = yield PolicyCall(((rep.state, rep.obs),))
        return entry

    def policy_at_all(self, reps: Sequence[StepReply], stats: SearchStats) -> Coroutine:
        """`policy_at` for several replies in one policy call (None for terminal replies)."""
        out: list[PolicyEntry | None] = [
            None if (r.success or r.done) else self.caches.policy.get(r.state.digest()) for r in reps
        ]
        for i, r in enumerate(reps):
            if not (r.success or r.done) and r.policy_out is not None:
                out[i] = self.from_worker(r, stats)
        asked = [i for i, r in enumerate(reps) if not (r.success or r.done) and r.obs is not None]
        if asked:
            entries = yield PolicyCall(tuple((reps[i].state, reps[i].obs) for i in asked))
            for i, e in zip(asked, entries, strict=True):
                out[i] = e
        return out
