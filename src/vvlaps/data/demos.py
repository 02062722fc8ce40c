"""`vvlaps demos generate`: scripted-expert demonstrations from seeded random resets, resumable.

Each episode is recorded by a worker into its own shard (``<out>.parts/t<task>_s<seed>.npz``, or a ``.fail``
marker), written atomically; a killed run loses at most the episodes in flight, and rerunning the same command
skips every shard already there. When every task has its successes, the shards are merged into one
LIBERO-layout hdf5 file (also atomically) and removed. Only successful episodes are kept; the fixed init states
are never used.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vvlaps.data.hdf5 import OBS_KEYS, Demo, write_demos
from vvlaps.errors import ConfigError
from vvlaps.io import atomic_path
from vvlaps.progress import JobProgress
from vvlaps.runtime.rollout import Start, rollout
from vvlaps.runtime.workers import run_parallel, worker_simulator
from vvlaps.sim.types import AGENTVIEW, WRIST, CameraSpec

SEEDS_PER_TASK = 100_000  # seed of attempt k on task t: base * 10^7 + t * 10^5 + k


def attempt_seed(base: int, task_id: int, k: int) -> int:
    return base * 10_000_000 + task_id * SEEDS_PER_TASK + k


@dataclass(frozen=True)
class DemoJob:
    suite: str
    task_id: int
    seed: int
    parts: str
    render: str = "fast"
    image_size: int = 128
    noise: float = 0.0
    labels: str = "executed"  # or "clean": the action recorded is the expert's without the noise (DART)


# What a demonstration's `actions` hold: the actions executed (LIBERO's convention), or with ``--noise`` the expert's
# noise-free action from each state the noisy ones led to. That is DART (Laskey et al., 2017, "DART: Noise Injection
# for Robust Imitation Learning"): the states a policy drifts into, each labelled with the way back.
ACTION_LABELS = ("executed", "clean")


def shard_name(task_id: int, seed: int) -> str:
    return f"t{task_id:03d}_s{seed:012d}"


def record_demo(job: DemoJob) -> bool:
    """Run the expert from a seeded random reset, observing every step; write the shard. Returns success."""
    from vvlaps.policies.experts import ScriptedExpert

    sim = worker_simulator(job.suite, job.task_id, job.render)
    cams = (CameraSpec(AGENTVIEW, job.image_size, job.image_size), CameraSpec(WRIST, job.image_size, job.image_size))
    expert = ScriptedExpert(sim.task, action_noise=job.noise, seed=job.seed)
    rec: dict[str, list] = {k: [] for k in (*OBS_KEYS, "actions", "states")}
    step = 0  # within the episode: which row of the chunk is being executed

    def record(obs, action: np.ndarray) -> None:  # before each control step: what the expert saw, what it did
        nonlocal step
        if job.labels == "clean":
            action = expert.clean_chunk[step % expert.chunk_len]
        step += 1
        rec["agentview_rgb"].append(obs.images[AGENTVIEW][::-1, ::-1])  # stored as the env renders (OpenGL)
        rec["eye_in_hand_rgb"].append(obs.images[WRIST][::-1, ::-1])
        rec["ee_states"].append(np.concatenate([obs.ee_pos, obs.ee_axis_angle]))
        rec["gripper_states"].append(obs.gripper_qpos)
        rec["joint_states"].append(obs.joint_pos)
        rec["states"].append(sim.env.sim.get_state().flatten())
        rec["actions"].append(action.astype(np.float64))

    rollout(sim, expert, Start(-1, job.seed, policy_seed=job.seed), cameras=cams, on_step=record)
    n = len(rec["actions"])
    parts = Path(job.parts)
    name = shard_name(job.task_id, job.seed)
    if not sim.success:
        with atomic_path(parts / f"{name}.fail") as tmp:
            tmp.write_text(json.dumps({"steps": n}))
        return False
    rewards = np.zeros(n, np.uint8)
    rewards[-1] = 1
    meta = {"suite": job.suite, "task_id": job.task_id, "seed": job.seed, "instruction": sim.task.instruction}
    with atomic_path(parts / f"{name}.npz") as tmp:
        np.savez_compressed(
            tmp,
            meta=json.dumps(meta),
            rewards=rewards,
            dones=rewards.copy(),
            **{k: np.stack(v) for k, v in rec.items()},
        )
    return True


def load_shard(path: Path) -> Demo:
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        return Demo(
            suite=meta["suite"],
            task_id=meta["task_id"],
            instruction=meta["instruction"],
            seed=meta["seed"],
            actions=z["actions"],
            obs={k: z[k] for k in OBS_KEYS},
            states=z["states"],
            rewards=z["rewards"],
            dones=z["dones"],
        )


def _scan(parts: Path) -> dict[int, tuple[set[int], set[int]]]:
    """task -> (seeds that succeeded, seeds that failed), from the shards on disk."""
    out: dict[int, tuple[set[int], set[int]]] = {}
    for p in parts.glob("t*_s*.*"):
        if p.suffix not in (".npz", ".fail"):
            continue
        t, s = p.stem.split("_")
        ok, bad = out.setdefault(int(t[1:]), (set(), set()))
        (ok if p.suffix == ".npz" else bad).add(int(s[1:]))
    return out


def _same_settings(parts: Path, settings: dict) -> None:
    """Shards resume only a run with the same recording settings (``parts/settings.json``): a resumed run with
    another --noise or --labels would have merged the two kinds of demonstrations into one file."""
    path = parts / "settings.json"
    if path.is_file():
        before = json.loads(path.read_text())
        if before != settings:
            changed = ", ".join(f"{k} {before.get(k)} -> {v}" for k, v in settings.items() if before.get(k) != v)
            raise ConfigError(
                f"{parts} holds episodes recorded with other settings ({changed})",
                "choose another --out, or delete that folder",
            )
    else:
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(settings))


def generate_demos(
    suite: str,
    tasks: list[int],
    per_task: int,
    out: str | Path,
    render: str = "fast",
    seed: int = 0,
    workers: int = 2,
    image_size: int = 128,
    noise: float = 0.0,
    labels: str = "executed",
    max_attempts_factor: int = 3,
    progress: bool = True,
    keep_parts: bool = False,
) -> dict[int, int]:
    """Record ``per_task`` successful demos per task into ``out``; returns successes per task.

    ``labels``: one of `ACTION_LABELS`; ``"clean"`` needs ``noise`` > 0.
    """
    from vvlaps.policies.experts import check_experts
    from vvlaps.provenance import provenance
    from vvlaps.sim.suites import get_task

    out = Path(out)
    if per_task < 1:
        raise ConfigError(f"--per-task must be at least 1, got {per_task}")
    if labels not in ACTION_LABELS:
        raise ConfigError(f"unknown action labels '{labels}'", f"choose one of: {', '.join(ACTION_LABELS)}")
    if labels == "clean" and noise <= 0:
        raise ConfigError("--labels clean records the noise-free actions of a noisy expert", "give it a --noise > 0")
    specs = {t: get_task(suite, t) for t in tasks}
    check_experts(specs.values())
    parts = out.with_name(out.name + ".parts")
    parts.mkdir(parents=True, exist_ok=True)
    _same_settings(parts, {"render": render, "image_size": image_size, "noise": noise, "labels": labels})
    max_attempts = max_attempts_factor * per_task
    done = _scan(parts)
    have = {t: min(len(done.get(t, (set(), set()))[0]), per_task) for t in tasks}
    with JobProgress("demos", per_task * len(tasks), completed=sum(have.values()), enabled=progress) as bar:
        while True:
            done = _scan(parts)
            jobs = []
            for t in tasks:
                ok, bad = done.get(t, (set(), set()))
                need = per_task - len(ok)
                tried = ok | bad
                k = 0
                while need > 0 and len(tried) < max_attempts:
                    s = attempt_seed(seed, t, k)
                    if s not in tried:
                        jobs.append(DemoJob(suite, t, s, str(parts), render, image_size, noise, labels))
                        tried.add(s)
                        need -= 1
                    k += 1
            if not jobs:
                break
            for job, ok in run_parallel(record_demo, jobs, workers):
                if ok and have[job.task_id] < per_task:
                    have[job.task_id] += 1
                    bar.advance()
                bar.note(f"task {job.task_id} seed {job.seed}: {'ok' if ok else 'failed'}")
    done = _scan(parts)
    chosen = {t: sorted(done.get(t, (set(), set()))[0])[:per_task] for t in tasks}
    demos = (load_shard(parts / f"{shard_name(t, s)}.npz") for t in tasks for s in chosen[t])  # streamed
    attrs = {
        "env_name": "vvlaps-libero",
        "suite": suite,
        "render_mode": render,
        "image_size": image_size,
        "expert_noise": noise,
        "action_labels": labels,
        "seed": seed,
        "source": "vvlaps demos generate",
        "env_args": {
            "type": 1,
            "env_name": "libero",
            "env_kwargs": {"camera_heights": image_size, "camera_widths": image_size, "control_freq": 20},
        },
        "tasks": {t: specs[t].instruction for t in tasks},
        "provenance": provenance(),
    }
    if len(tasks) == 1:
        attrs["problem_info"] = {"language_instruction": specs[tasks[0]].instruction}
        attrs["bddl_file_name"] = specs[tasks[0]].bddl_file
    write_demos(out, demos, attrs)
    if not keep_parts:
        shutil.rmtree(parts)
    return {t: len(v) for t, v in chosen.items()}
