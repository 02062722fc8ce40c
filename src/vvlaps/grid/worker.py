"""One grid episode in a worker process (local pool or Ray): run it, return a JSON-ready record.

Workers never touch the results store: the driver is its only writer, so both backends have the same semantics
and a worker dying mid-episode cannot leave anything half-written. Each process caches one simulator (building
a LIBERO env costs seconds and ~1-2 GB), one policy per spec, the library and the value heads.
"""

from __future__ import annotations

import json
import socket
import time
from typing import TYPE_CHECKING, Any

from vvlaps.grid.plan import EpisodeJob
from vvlaps.runtime.workers import (
    has_worker_simulator,
    pin_torch_threads,
    worker_library,
    worker_policy,
    worker_simulator,
    worker_value_head,
)

if TYPE_CHECKING:
    from vvlaps.eval.runner import EpisodeResult


def run_job(job: EpisodeJob, store: str | None = None, backend: str = "local", threads: int = 1) -> dict[str, Any]:
    """Run ``job`` and return its row for `ResultStore.add_episode` (everything but ``written_at``).

    ``store``: the results store's path; videos and trees go beside it (`vvlaps.store.videos_dir` / `trees_dir`).
    """
    from vvlaps.eval.runner import run_episode
    from vvlaps.eval.video import VideoRecorder
    from vvlaps.store import trees_dir, videos_dir

    pin_torch_threads(threads)
    started = time.time()
    spec = job.spec
    where = (job.suite, job.task_id, spec.render(job.suite), spec.limits, spec.max_steps)
    fresh = not has_worker_simulator(*where)
    sim = worker_simulator(*where)
    policy = worker_policy(spec.policy(job.suite), sim.task)
    if fresh:
        # A new simulator builds its env at the first reset and its GL context at the first observation
        # (seconds). run_episode's clock starts before its reset, so without this warm-up the first VLA episode
        # of every worker and task would count that time in its wall_time_s. (run_planned_episode starts its
        # budget clock only after its own reset, pool warm-up and first observation: budgets never include it.)
        sim.reset(job.init_state)
        sim.observe(policy.cameras, privileged=getattr(policy, "privileged", False))
    vpath = videos_dir(store) / f"{job.key}.mp4" if spec.videos and store else None
    trees = trees_dir(store) / job.key if spec.trees and store else None
    video = VideoRecorder(vpath) if vpath is not None else None
    if job.condition == "vla":
        res = run_episode(sim, policy, job.init_state, seed=job.seed, video=video)
    else:
        from vvlaps.conditions import VALUED
        from vvlaps.eval.planning import run_planned_episode
        from vvlaps.search.config import SearchConfig

        cfg = SearchConfig(**json.loads(spec.search_for(job.condition)))
        value_fn = worker_value_head(spec.value_head(job.suite)) if job.condition in VALUED else None
        res = run_planned_episode(
            sim,
            policy,
            worker_library(spec.library(job.suite)),
            job.init_state,
            float(job.budget_s),
            cfg,
            value_fn=value_fn,
            workers=spec.search_workers,
            seed=job.seed,
            video=video,
            condition=job.condition,
            trees=trees,
            tree_images=spec.tree_images,
        )
    if video is not None:
        video.save()
    return make_record(job, res, started, time.time(), str(vpath) if vpath else None, backend)


def make_record(
    job: EpisodeJob, episode: EpisodeResult, started: float, finished: float, video: str | None, backend: str
) -> dict[str, Any]:
    from vvlaps.store import encode_actions

    if episode.condition != job.condition:  # run_planned_episode names its condition from value_fn
        raise RuntimeError(f"episode ran as {episode.condition}, the job asked for {job.condition}")
    res = episode.to_json()
    totals = episode.search_totals()
    blob, digest = encode_actions(res["actions"])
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
        "iterations": totals.iterations,
        "max_depth": totals.max_depth,
        "sim_steps": totals.sim_steps,
        "decision_stats": json.dumps(res["decision_stats"], default=float),
        "actions": blob,
        "actions_hash": digest,
        "video": video,
        "git_revision": prov["git_revision"],
        "packages": json.dumps({**prov["packages"], **prov.get("octo_stack", {})}, sort_keys=True),
        # The policy's warm-up (compilation) before this episode's clock, beside the process's thread settings.
        "machine": json.dumps({**prov["machine"], "policy_warmup_s": res["warmup_s"]}, sort_keys=True),
        "host": socket.gethostname(),
        "backend": backend,
        "started_at": started,
        "finished_at": finished,
    }
