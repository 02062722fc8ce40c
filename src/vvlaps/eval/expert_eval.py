"""`vvlaps experts eval`: per-task success of a scripted expert on fixed init states or seeded random resets."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from vvlaps.runtime.journal import run_journalled, shared_settings
from vvlaps.runtime.rollout import Start, rollout
from vvlaps.runtime.workers import worker_simulator


@dataclass(frozen=True)
class ExpertJob:
    suite: str
    task_id: int
    start: int  # fixed init-state id, or the seed of a random reset
    random_reset: bool
    noise: float = 0.0
    render: str = "exact"


@dataclass(frozen=True)
class ExpertOutcome:
    success: bool
    steps: int
    retries: int
    wall_s: float


def run_expert_job(job: ExpertJob) -> ExpertOutcome:
    from vvlaps.policies.experts import ScriptedExpert

    sim = worker_simulator(job.suite, job.task_id, job.render)
    expert = ScriptedExpert(sim.task, action_noise=job.noise, seed=job.start)
    t0 = time.perf_counter()
    start = Start(-1, job.start, job.start) if job.random_reset else Start(job.start, policy_seed=job.start)
    rollout(sim, expert, start)
    # Every skill's retries: the finished and given-up ones too, not only those still active.
    return ExpertOutcome(bool(sim.success), sim.episode_steps, expert.retries, time.perf_counter() - t0)


def evaluate_expert(jobs: list[ExpertJob], workers: int, progress: bool = True, journal: Path | None = None):
    """Run the jobs; returns ``[(job, result), ...]`` in job order.

    With a ``journal`` path the episodes it holds are not run again, and each new one is added to it as it
    finishes (`runtime/journal.py`)."""
    settings = shared_settings(jobs, ("suite", "random_reset", "noise", "render"))
    return run_journalled(run_expert_job, jobs, workers, progress, journal, settings, ExpertOutcome)
