"""Episodes under VLAPS / V-VLAPS: search at every decision, execute, replan, within a wall budget."""

from __future__ import annotations

import time
from typing import Any

from vvlaps.eval.runner import EpisodeResult, execute
from vvlaps.eval.video import VideoRecorder
from vvlaps.search.cache import SearchCaches
from vvlaps.search.config import SearchConfig
from vvlaps.search.library import ChunkLibrary
from vvlaps.search.mcts import MCTS
from vvlaps.search.pool import InProcessPool, ProcessPool


def make_pool(sim, workers: int):
    """``workers == 1``: search in the episode's own simulator (it is restored after each search)."""
    return InProcessPool(sim) if workers == 1 else ProcessPool(sim.task, workers, sim.render_mode)


def run_planned_episode(
    sim,
    policy,
    library: ChunkLibrary,
    init_state: int,
    budget_s: float,
    cfg: SearchConfig,
    value_fn=None,
    workers: int = 1,
    seed: int = 0,
    video: VideoRecorder | None = None,
    config: dict[str, Any] | None = None,
    pool=None,
) -> EpisodeResult:
    """One episode: the wall budget covers every search and every executed step of the episode."""
    own_pool = pool is None
    pool = pool if pool is not None else make_pool(sim, workers)
    mcts = MCTS(policy, library, cfg, pool, value_fn=value_fn, seed=seed, caches=SearchCaches(enabled=cfg.use_caches))
    condition = "vvlaps" if value_fn is not None else "vlaps"
    sim.reset(init_state)
    # The budget is for searching and acting: building envs and GL contexts (seconds each) happens before it.
    pool.warm_up(sim.snapshot(), policy.cameras)
    sim.observe(policy.cameras)
    t0 = time.perf_counter()
    deadline = t0 + budget_s
    if video is not None:
        video.capture(sim)
    decisions: list[dict[str, Any]] = []
    executed, actions, timed_out = 0, [], False
    try:
        while not sim.done:
            if time.perf_counter() >= deadline:
                timed_out = True
                if cfg.on_budget_exhausted == "stop":
                    break
                obs = sim.observe(policy.cameras)  # continue reactively
                chunk = policy.act([obs], sim.task.instruction).chunks[0]
                steps = execute(sim, chunk, video)
                actions.extend(chunk[:steps].tolist())  # only what was executed, as for a plan
                executed += steps
                continue
            root = sim.snapshot()
            obs = sim.observe(policy.cameras)
            res = mcts.search(root, obs, sim.task.instruction, deadline, decision=len(decisions))
            sim.restore(root)  # the in-process pool searched in this very simulator
            row = {"decision": len(decisions), "episode_step": sim.episode_steps, **res.stats.to_json()}
            if len(res.actions) == 0:
                decisions.append({**row, "executed_steps": 0})
                timed_out = timed_out or res.stats.timed_out
                break
            steps = execute(sim, res.actions, video)
            actions.extend(res.actions[:steps].tolist())
            executed += steps
            decisions.append(
                {
                    **row,
                    "executed_steps": steps,
                    "plan_steps": len(res.actions),
                    "plan_succeeded": bool(res.solved and sim.success),
                }
            )
            if res.stats.timed_out:
                timed_out = True
    finally:
        if own_pool:
            pool.close()
    return EpisodeResult.of(
        sim,
        policy,
        init_state,
        seed,
        t0,
        len(decisions),
        actions,
        config,
        condition=condition,
        budget_s=budget_s,
        timed_out=timed_out,
        # The paper's main failure: the budget ran out inside the first search (it never got past the root).
        root_level_timeout=bool(not sim.success and timed_out and (not decisions or decisions[0]["timed_out"])),
        decision_stats=decisions,
    )
