"""Reactive evaluation of a policy under the protocol (`vvlaps eval-policy`).

On the fixed init states (the evaluation), or on seeded random resets (validation: choose checkpoints and
training settings there, never on the evaluation episodes).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from vvlaps.runtime.journal import run_journalled, shared_settings
from vvlaps.runtime.workers import worker_policy, worker_simulator


@dataclass(frozen=True)
class PolicyJob:
    suite: str
    task_id: int
    init_state: int
    policy: str  # a registry spec, e.g. "compact:DIR"
    render: str
    seed: int = 0
    reset_seed: int | None = None  # a seeded random reset instead of the init state (init_state is then -1)


def run_policy_job(job: PolicyJob):
    from vvlaps.eval.runner import run_episode

    sim = worker_simulator(job.suite, job.task_id, job.render)
    policy = worker_policy(job.policy, sim.task)
    res = run_episode(sim, policy, job.init_state, seed=job.seed, reset_seed=job.reset_seed)
    res.actions = []  # keep results small; `vvlaps run --out` records actions
    return res


def evaluate_policy(jobs: list[PolicyJob], workers: int, progress: bool = True, journal: Path | None = None):
    """Run the jobs; returns ``[(job, result), ...]`` in job order, resumed from and recorded in ``journal``
    when one is given (`runtime/journal.py`)."""
    from vvlaps.eval.runner import EpisodeResult

    settings = shared_settings(jobs, ("suite", "policy", "render", "seed"))
    return run_journalled(run_policy_job, jobs, workers, progress, journal, settings, EpisodeResult)
