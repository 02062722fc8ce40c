"""`vvlaps collect`: plain VLA rollouts with readouts and Monte Carlo targets, for value heads and libraries.

Every decision step of every episode gives a row (readout h_t, decision index t, task, init state, episode,
outcome) with target G_t = γ^(T−t) if the episode succeeded (T = its last decision index) and 0 otherwise
(paper §3.1). Episodes run under the evaluation protocol from the fixed init states given (the paper: 0, 3, 6, 9).

A deterministic policy replays the same episode from the same init state, so diversity comes from seeded
Gaussian noise on the *executed* arm actions: episode k = 0 of each init state is noise-free, episodes k ≥ 1
add N(0, ``noise``²) (default 0.05, i.e. 5% of the action range) with seed (task, init state, k). Readouts are
those of the observed states, as in the paper. Shards per episode make a killed run resumable.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from vvlaps.data.config import CollectConfig
from vvlaps.errors import ConfigError
from vvlaps.io import atomic_path
from vvlaps.policies.base import warm_up
from vvlaps.policies.wrappers import NoisyPolicy
from vvlaps.progress import JobProgress
from vvlaps.runtime.rollout import Decision, Start, rollout
from vvlaps.runtime.workers import run_parallel, worker_policy, worker_simulator

FORMAT = "vvlaps-rollouts/1"


DEFAULT_NOISE = CollectConfig.noise


@dataclass(frozen=True)
class RolloutJob:
    suite: str
    task_id: int
    init_state: int
    episode: int  # k-th episode from this init state
    policy: str
    render: str
    noise: float
    parts: str


def _name(job: RolloutJob) -> str:
    return f"t{job.task_id:03d}_i{job.init_state:03d}_k{job.episode:04d}.npz"


def run_rollout(job: RolloutJob) -> bool:
    sim = worker_simulator(job.suite, job.task_id, job.render)
    policy = worker_policy(job.policy, sim.task)
    if policy.readout_dim == 0:
        raise ConfigError(f"{policy.name} has no readout", "collect with a VLA, not a scripted expert")
    actor = policy
    if job.episode > 0 and job.noise > 0:
        actor = NoisyPolicy(policy, job.noise, seed=[job.task_id, job.init_state, job.episode])
    readouts, env_steps = [], []

    def record(d: Decision) -> None:
        readouts.append(d.output.readouts[0])
        env_steps.append(d.episode_step)

    warm_up(actor)  # compile before the episode, as every runner does
    run = rollout(sim, actor, Start(job.init_state), on_decision=record)
    actions = np.concatenate(run.executed) if run.executed else np.zeros((0, 7))
    with atomic_path(Path(job.parts) / _name(job)) as tmp:
        np.savez_compressed(
            tmp,
            readouts=np.stack(readouts).astype(np.float32),
            env_steps=np.array(env_steps),
            actions=actions.astype(np.float32),
            success=np.array(sim.success),
            meta=json.dumps(
                {"policy": policy.name, "instruction": sim.task.instruction, "readout_dim": policy.readout_dim}
            ),
        )
    return bool(sim.success)


def collect_rollouts(
    suite: str,
    policy: str,
    tasks: list[int],
    init_states: list[int],
    episodes_per_state: int,
    out: str | Path,
    gamma: float = CollectConfig.gamma_per_decision,
    noise: float = CollectConfig.noise,
    render: str | None = None,
    workers: int = CollectConfig.workers,
    progress: bool = True,
    keep_parts: bool = False,
    allow_suite_mismatch: bool = False,
) -> dict[str, float]:
    """Run (or resume) the collection and merge it into ``out``; returns a summary."""
    from vvlaps.policies.registry import check_trained_for, default_render_mode, make_policy
    from vvlaps.provenance import provenance
    from vvlaps.sim.suites import get_task

    probe = make_policy(policy, get_task(suite, tasks[0]))  # fail fast on a bad spec or a readout-less policy
    if probe.readout_dim == 0:
        raise ConfigError(f"{probe.name} has no readout", "collect with a VLA, not a scripted expert")
    check_trained_for(probe, suite, tasks, allow_suite_mismatch)
    render = render or default_render_mode(probe)
    out = Path(out)
    parts = out.with_name(out.name + ".parts")
    parts.mkdir(parents=True, exist_ok=True)
    jobs = [
        RolloutJob(suite, t, i, k, policy, render, noise, str(parts))
        for t in tasks
        for i in init_states
        for k in range(episodes_per_state)
    ]
    todo = [j for j in jobs if not (parts / _name(j)).is_file()]
    with JobProgress("collect", len(jobs), completed=len(jobs) - len(todo), enabled=progress) as bar:
        ok = 0
        for job, success in run_parallel(run_rollout, todo, workers):
            ok += success
            bar.advance(
                info=f"task {job.task_id} init {job.init_state} k {job.episode}: {'success' if success else 'failure'}"
            )
    summary = merge_rollouts(
        jobs,
        parts,
        out,
        gamma,
        {
            "suite": suite,
            "policy_spec": policy,
            "policy": probe.name,
            "readout_layers": getattr(probe, "readout_layers", "last"),
            "render_mode": render,
            "noise": noise,
            "gamma": gamma,
            "init_states": init_states,
            "tasks": tasks,
            "episodes_per_state": episodes_per_state,
            "provenance": provenance(),
        },
    )
    if not keep_parts:
        shutil.rmtree(parts)
    return summary


def merge_rollouts(jobs: list[RolloutJob], parts: Path, out: Path, gamma: float, attrs: dict) -> dict[str, float]:
    rows: dict[str, list] = {
        k: [] for k in ("readouts", "G", "step", "env_step", "task", "init_state", "episode", "success", "steps_to_end")
    }
    n_ok = 0
    with atomic_path(out) as tmp, h5py.File(tmp, "w") as f:
        eps = f.create_group("episodes")
        for e, job in enumerate(jobs):
            with np.load(parts / _name(job), allow_pickle=False) as z:
                h, success, acts = z["readouts"], bool(z["success"]), z["actions"]
                meta = json.loads(str(z["meta"]))
                env_steps = z["env_steps"]
            t_last = len(h) - 1
            t = np.arange(len(h))
            g = gamma ** (t_last - t) if success else np.zeros(len(h))
            n_ok += success
            for key, val in (
                ("readouts", h),
                ("G", g),
                ("step", t),
                ("env_step", env_steps),
                ("task", np.full(len(h), job.task_id)),
                ("init_state", np.full(len(h), job.init_state)),
                ("episode", np.full(len(h), e)),
                ("success", np.full(len(h), success)),
                ("steps_to_end", t_last - t),
            ):
                rows[key].append(val)
            ep = eps.create_group(f"ep_{e}")
            ep.create_dataset("actions", data=acts)
            for k, v in (
                ("task", job.task_id),
                ("init_state", job.init_state),
                ("k", job.episode),
                ("success", success),
                ("decisions", len(h)),
            ):
                ep.attrs[k] = v
            attrs.setdefault("readout_dim", meta["readout_dim"])
        for key, vals in rows.items():
            f.create_dataset(key, data=np.concatenate(vals))
        f.attrs["format"] = FORMAT
        for k, v in attrs.items():
            f.attrs[k] = json.dumps(v) if isinstance(v, dict | list) else v
    return {"episodes": len(jobs), "successes": n_ok, "rows": int(sum(len(v) for v in rows["G"]))}
