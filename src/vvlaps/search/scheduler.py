"""Runs search iterations (coroutines of `search.model` calls) over a simulator worker pool.

One iteration is in flight per worker (virtual loss, applied by the search, spreads them over the tree). A
worker's simulator call goes to that worker; the policy calls of all in-flight iterations are answered together
in one batched policy call once no simulator reply is waiting. A worker that dies loses only its iteration,
which is abandoned (its virtual loss undone) and the worker replaced. The scheduler knows nothing of trees.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

from vvlaps.search.model import Call, Coroutine, PolicyCall, SimCall
from vvlaps.search.pool import WorkerDied

REVISITED = "revisited"  # `Iterations.start`: a whole iteration ran without the simulator (nothing in flight)


class Iterations(Protocol):
    """What the scheduler drives: the search side of the loop."""

    def start(self, slot: int) -> Coroutine | str | None:
        """A new iteration for ``slot``: its coroutine, `REVISITED`, or None when none can start now."""

    def finish(self, slot: int, result: Any) -> None:
        """The iteration of ``slot`` returned ``result``."""

    def abandon(self, slot: int, why: str) -> None:
        """The iteration of ``slot`` will never finish: ``why`` is ``deadline`` (out of time), ``stopped`` (solved
        elsewhere) or ``worker_died``."""

    def answer_policy(self, items: list) -> list:
        """Policy entries for (state, observation) items, in one batched call."""

    def stop(self) -> bool:
        """Whether to stop now (e.g. a simulated success was found)."""

    def exhausted(self) -> bool:
        """Whether the iteration budget is used up (no new iteration may start)."""


@dataclass
class _InFlight:
    gen: Coroutine
    waiting: Call | None = None


@dataclass
class ScheduleReport:
    timed_out: bool = False
    worker_restarts: int = 0


class Scheduler:
    def __init__(self, pool) -> None:
        self.pool = pool

    def run(self, its: Iterations, deadline: float) -> ScheduleReport:
        """Drive ``its`` until it stops, its iterations run out, or ``deadline`` (a perf_counter value)."""
        report = ScheduleReport()
        running: dict[int, _InFlight] = {}
        policy_queue: list[int] = []

        def advance(slot: int, value: Any) -> None:
            r = running[slot]
            try:
                call = r.gen.send(value)
            except StopIteration as stop:
                del running[slot]
                its.finish(slot, stop.value)
                return
            r.waiting = call
            if isinstance(call, SimCall):
                self.pool.submit(slot, call.request)
            else:
                policy_queue.append(slot)

        while not its.stop():
            if time.perf_counter() >= deadline:
                report.timed_out = True
                break
            for slot in range(self.pool.size):  # one iteration in flight per worker
                if slot in running or its.exhausted():
                    continue
                gen = its.start(slot)
                if gen is None:
                    break
                if gen == REVISITED:
                    continue
                running[slot] = _InFlight(gen)
                advance(slot, None)
            if not running:
                if its.exhausted():
                    break
                continue  # only revisits were possible: select again
            replies = self.pool.poll(timeout=0.0 if policy_queue else 0.05)
            for slot, rep in replies:
                if slot not in running:
                    continue  # a reply for an abandoned iteration
                if isinstance(rep, Exception):
                    if not isinstance(rep, WorkerDied):
                        raise rep
                    del running[slot]
                    its.abandon(slot, "worker_died")
                    self.pool.restart(slot)
                    report.worker_restarts += 1
                    continue
                advance(slot, rep)
            if policy_queue and not replies:
                self._answer_policy(its, running, policy_queue, advance)
        outstanding = {slot for slot, r in running.items() if isinstance(r.waiting, SimCall)}
        why = "deadline" if report.timed_out else "stopped"
        for slot in list(running):  # out of time (or solved): drop what is in flight
            del running[slot]
            its.abandon(slot, why)
        self._drain(outstanding)
        return report

    @staticmethod
    def _answer_policy(its: Iterations, running: dict[int, _InFlight], queue: list[int], advance) -> None:
        """One batched policy call for every queued iteration; each gets back its own slice."""
        slots, queue[:] = list(queue), []
        calls: list[PolicyCall] = [running[s].waiting for s in slots]  # type: ignore[misc]
        entries = its.answer_policy([item for c in calls for item in c.items])
        start = 0
        for s, c in zip(slots, calls, strict=True):
            advance(s, tuple(entries[start : start + len(c.items)]))
            start += len(c.items)

    def _drain(self, slots: set[int]) -> None:
        """Collect the replies still owed by ``slots`` so that the next search starts with idle workers."""
        give_up = time.perf_counter() + 60.0
        while slots and time.perf_counter() < give_up:
            for s, rep in self.pool.poll(timeout=0.05):
                slots.discard(s)
                if isinstance(rep, WorkerDied):
                    self.pool.restart(s)
