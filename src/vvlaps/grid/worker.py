"""One grid episode in a worker process (local pool or Ray): run it, return a JSON-ready record.

Workers never touch the results store: the driver is its only writer, so both backends have the same semantics
and a worker dying mid-episode cannot leave anything half-written. Each process caches one simulator (building
a LIBERO env costs seconds and ~1-2 GB), one policy per spec, the library and the value heads.
"""

from __future__ import annotations

import dataclasses
import json
import socket
import time
from pathlib import Path
from typing import Any

from vvlaps.eval.parallel import exit_with_parent
from vvlaps.grid.plan import EpisodeJob, RunSpec

_SIM: dict[tuple, Any] = {}
_POLICIES: dict[str, Any] = {}
_LIBRARIES: dict[str, Any] = {}
_HEADS: dict[str, Any] = {}
_THREADS_SET = False


def init_worker(parent_pid: int, threads: int) -> None:
    """Process-pool initializer: pin torch threads, and exit when the driver dies."""
    set_threads(threads)
    exit_with_parent(parent_pid)


def set_threads(threads: int) -> None:
    global _THREADS_SET
    if not _THREADS_SET:
        import torch

        torch.set_num_threads(threads)  # the same count on every backend keeps float results identical
        _THREADS_SET = True


def _sim_key(job: EpisodeJob) -> tuple:
    return (job.suite, job.task_id, job.spec.render, job.spec.limits, job.spec.max_steps)


def _simulator(job: EpisodeJob):
    from vvlaps.sim.gl import check_backend
    from vvlaps.sim.suites import EvalProtocol, get_task

    spec = job.spec
    key = _sim_key(job)
    if key not in _SIM:
        for old in list(_SIM):  # one env at a time per worker
            _SIM.pop(old).close()
        task = get_task(job.suite, job.task_id, spec.limits)
        if spec.max_steps is not None:  # a smoke-test override of the protocol's step limit
            task = dataclasses.replace(task, protocol=EvalProtocol(max_steps=spec.max_steps))
        check_backend()
        from vvlaps.sim.libero import LiberoSimulator

        _SIM[key] = LiberoSimulator(task, render=spec.render)
    return _SIM[key]


def _policy(spec: str, task):
    from vvlaps.policies.registry import make_policy

    if spec.startswith("expert"):
        return make_policy(spec, task)  # experts are per task
    if spec not in _POLICIES:
        _POLICIES[spec] = make_policy(spec, task)
    return _POLICIES[spec]


def _library(path: str):
    from vvlaps.search.library import ChunkLibrary

    if path not in _LIBRARIES:
        _LIBRARIES[path] = ChunkLibrary.load(path)
    return _LIBRARIES[path]


def _value_head(path: str):
    from vvlaps.value import load_value_head

    if path not in _HEADS:
        _HEADS[path] = load_value_head(path)
    return _HEADS[path]


def video_path(spec: RunSpec, video_dir: str | None, key: str) -> Path | None:
    return Path(video_dir) / f"{key}.mp4" if spec.videos and video_dir else None


def run_job(job: EpisodeJob, video_dir: str | None = None, backend: str = "local", threads: int = 1) -> dict[str, Any]:
    """Run ``job`` and return its row for `ResultStore.add_episode` (everything but ``written_at``)."""
    from vvlaps.eval.runner import run_episode
    from vvlaps.eval.video import VideoRecorder

    set_threads(threads)
    started = time.time()
    fresh = _sim_key(job) not in _SIM
    sim = _simulator(job)
    policy = _policy(job.spec.policy, sim.task)
    if fresh:
        # run_planned_episode starts its budget clock before sim.reset(), and the first reset of a new simulator
        # builds the env and the first observation the GL context (seconds): without this warm-up the first
        # episode of every worker and task would lose that time from its budget (a 5 s budget: all of it).
        sim.reset(job.init_state)
        sim.observe(policy.cameras, privileged=getattr(policy, "privileged", False))
    vpath = video_path(job.spec, video_dir, job.key)
    video = VideoRecorder(vpath) if vpath is not None else None
    if job.condition == "vla":
        res = run_episode(sim, policy, job.init_state, seed=job.seed, video=video)
    else:
        from vvlaps.eval.planning import run_planned_episode
        from vvlaps.search.config import SearchConfig

        cfg = SearchConfig(**json.loads(job.spec.search))
        value_fn = _value_head(job.spec.value_head(job.suite)) if job.condition == "vvlaps" else None
        res = run_planned_episode(
            sim,
            policy,
            _library(job.spec.library),
            job.init_state,
            float(job.budget_s),
            cfg,
            value_fn=value_fn,
            workers=job.spec.search_workers,
            seed=job.seed,
            video=video,
        )
    if video is not None:
        video.save()
    return make_record(job, res.to_json(), started, time.time(), str(vpath) if vpath else None, backend)


def make_record(
    job: EpisodeJob, res: dict[str, Any], started: float, finished: float, video: str | None, backend: str
) -> dict[str, Any]:
    from vvlaps.grid.store import encode_actions

    if res["condition"] != job.condition:  # run_planned_episode names its condition from value_fn
        raise RuntimeError(f"episode ran as {res['condition']}, the job asked for {job.condition}")
    blob, digest = encode_actions(res["actions"])
    stats = res["decision_stats"]
    prov = res["provenance"]  # computed in this worker: the machine that really ran the episode
    return {
        "episode_key": job.key,
        "config_hash": job.spec.config_hash,
        **job.identity(),
        "instruction": res["instruction"],
        "policy": res["policy"],
        "success": int(bool(res["success"])),
        "steps": int(res["steps"]),
        "max_steps": int(res["max_steps"]),
        "decisions": int(res["decisions"]),
        "wall_time_s": float(res["wall_time_s"]),
        "timed_out": int(bool(res["timed_out"])),
        "root_level_timeout": int(bool(res["root_level_timeout"])),
        "render": res["render"],
        "iterations": int(sum(d.get("iterations", 0) for d in stats)),
        "max_depth": int(max((d.get("max_depth", 0) for d in stats), default=0)),
        "sim_steps": int(sum(d.get("sim_steps", 0) for d in stats)),
        "decision_stats": json.dumps(stats, default=float),
        "actions": blob,
        "actions_hash": digest,
        "video": video,
        "git_revision": prov["git_revision"],
        "packages": json.dumps(prov["packages"], sort_keys=True),
        "machine": json.dumps(prov["machine"], sort_keys=True),
        "host": socket.gethostname(),
        "backend": backend,
        "started_at": started,
        "finished_at": finished,
    }
