"""Episodes under VLAPS / V-VLAPS: search at every decision, execute, replan, within a wall budget."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vvlaps.eval.runner import DecisionRecord, EpisodeResult
from vvlaps.eval.video import VideoRecorder
from vvlaps.policies.base import PolicyOutput, warm_up
from vvlaps.runtime.rollout import Decision, rollout
from vvlaps.runtime.workers import driver_threads, pin_torch_threads
from vvlaps.search.cache import SearchCaches
from vvlaps.search.config import SearchConfig
from vvlaps.search.library import ChunkLibrary
from vvlaps.search.mcts import MCTS
from vvlaps.search.pool import InProcessPool, ProcessPool, worker_policy_factory
from vvlaps.search.stats import SearchResult
from vvlaps.search.tree import Tree, reroot
from vvlaps.sim.state import SimState
from vvlaps.sim.types import Observation


def make_pool(sim, workers: int, policy=None):
    """``workers == 1``: search in the episode's own simulator (it is restored after each search). With worker
    processes, each worker also answers the policy at the states it reaches where the policy can be rebuilt in
    a worker (`worker_policy_factory`: the compact VLA), which leaves this process almost idle for the workers
    (1 s of CPU in a 30 s two-worker search, against 7 s when it answers the policy); Octo and the experts keep
    the parent-side call, on the cores the workers leave (`driver_threads`). Measured: docs/design.md,
    "Parallel search"."""
    if workers == 1:
        return InProcessPool(sim)
    pin_torch_threads(driver_threads(workers))
    factory = worker_policy_factory(policy) if policy is not None else None
    return ProcessPool(sim.task, workers, sim.render_mode, make_policy=factory)


class SearchAgent:
    """The episode loop's policy under a planner: each decision is one MCTS search from the observed state.

    It acts with the search's chunk (the whole successful plan, or the chosen root child's chunk; empty when the
    search expanded nothing) and keeps one `DecisionRecord` per search. With ``reuse_tree`` the executed child's
    subtree (matched by the exact digest of the state the execution reached) seeds the next search; with
    ``search_budget_s`` each search also stops at its own cap.
    """

    privileged = False  # the search observes as the VLA does

    def __init__(self, sim, policy, mcts: MCTS, deadline: float, keep_searches: bool = False) -> None:
        self.sim, self.mcts, self.deadline = sim, mcts, deadline
        self.name, self.cameras, self.chunk_len, self.readout_dim = policy.name, policy.cameras, policy.chunk_len, 0
        self.records: list[DecisionRecord] = []
        # With ``keep_searches`` every SearchResult (tree included) is kept for `write_trees` after the episode,
        # so recording trees costs the budget nothing (a tree is ~1 MB of arrays; an episode has tens).
        self.searches: list[SearchResult] | None = [] if keep_searches else None
        self.budget_cut: list[int] = []  # decisions whose search the episode's own deadline cut
        self._last: SearchResult
        self._reuse: Tree | None = None

    def act(self, observations: Sequence[Observation], instruction: str) -> PolicyOutput:
        (obs,) = observations
        root = obs.state  # the snapshot taken as it was observed (observing changes no state)
        cap = self.mcts.cfg.search_budget_s
        deadline = self.deadline if cap is None else min(self.deadline, time.perf_counter() + cap)
        reuse, self._reuse = self._reuse, None
        res = self.mcts.search(root, obs, instruction, deadline, decision=len(self.records), reuse=reuse)
        self.sim.restore(root)  # the in-process pool searched in this very simulator
        if res.stats.timed_out and deadline >= self.deadline:
            self.budget_cut.append(len(self.records))
        elif len(res.actions) == 0:  # its own cap ran out before anything was expanded: follow the VLA's chunk
            res.actions = res.tree.vla_chunk[0].copy()
        self._last = res
        if self.searches is not None:
            self.searches.append(res)
        return PolicyOutput(chunks=res.actions[None], readouts=np.zeros((1, 0), np.float32))

    def record(self, d: Decision) -> None:
        """`rollout`'s on_decision hook: the search's statistics and what its chunk did."""
        res = self._last  # the search that chose d's chunk: act() has just run
        rec = DecisionRecord(len(self.records), d.episode_step, res.stats, len(d.executed))
        if len(res.actions):
            rec.plan_steps, rec.plan_succeeded = len(res.actions), bool(res.solved and self.sim.success)
        self.records.append(rec)
        if self.mcts.cfg.reuse_tree and len(d.executed) and not self.sim.done:
            self._reuse = executed_subtree(res.tree, self.sim.snapshot())

    @property
    def timed_out(self) -> bool:
        """The episode's budget ran out inside a search."""
        return bool(self.budget_cut)

    def write_trees(self, out_dir: str | Path, images: int = 0) -> list[Path]:
        """One ``decision_NNN.json.gz`` per search (`vvlaps.search.record`, `vvlaps view`) in ``out_dir``; with
        ``images``, agentview thumbnails and chunk end-effector paths of each tree's first ``images`` nodes (the
        root's thumbnail is the index page's frame of the decision). Restores the simulator: call it when the
        episode is over."""
        from vvlaps.search.record import build_record, write_tree
        from vvlaps.viewer.ee_path import chunk_ee_paths
        from vvlaps.viewer.thumbnails import node_thumbnails

        out = Path(out_dir)
        out.mkdir(exist_ok=True)
        valued, paths = self.mcts.value_fn is not None, []
        for i, res in enumerate(self.searches or []):
            rec = build_record(res, i, self.mcts.cfg, with_value=valued)
            if images:
                rec["thumbnails"] = node_thumbnails(self.sim, res.tree, images)
                rec["ee_paths"] = chunk_ee_paths(self.sim, res.tree, images)
            paths.append(write_tree(out / f"decision_{i:03d}.json.gz", rec))
        return paths


def executed_subtree(tree: Tree, reached: SimState) -> Tree | None:
    """The subtree of the root child whose state is exactly the state the executed chunk reached (or None)."""
    digest = reached.digest()
    for c in tree.expanded_children(0):
        if tree.states[c].digest() == digest and tree.n_cand[c] > 0:
            return reroot(tree, int(c))
    return None


def policy_batch_sizes(cfg: SearchConfig, workers: int) -> tuple[int, ...]:
    """Every batch size a search can send the policy: one policy call gathers the requests of all in-flight
    iterations (one per worker), each asking for one state, or for all of a node's candidates with
    ``expansion=all`` (`search.scheduler`)."""
    per_iteration = cfg.num_candidates if cfg.expansion == "all" else 1
    return tuple(range(1, max(1, workers) * per_iteration + 1))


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
    condition: str | None = None,
    reset_seed: int | None = None,
    trees: str | Path | None = None,
    tree_images: int = 0,
    searched: Callable[[SearchAgent], None] | None = None,
) -> EpisodeResult:
    """One episode: the wall budget covers every search and every executed step of the episode.

    The budget clock starts after the reset, the pool's warm-up and a first observation (building envs and GL
    contexts costs seconds). When the budget runs out, or a search has nothing to execute (it expanded nothing
    before the deadline), the episode stops (``on_budget_exhausted=stop``) or the VLA acts reactively to the end
    (``vla``). ``reset_seed`` starts from a seeded random reset instead of ``init_state`` (then -1): validation.
    ``trees``: a directory for one tree record per decision, written after the episode (outside the budget), with
    agentview thumbnails and chunk end-effector paths of each tree's first ``tree_images`` nodes. ``searched``
    is called with the episode's `SearchAgent` after the episode (every search kept, its caches in
    ``agent.mcts.caches``), before the trees are written: `vvlaps refine-value` reads its rows there.
    """
    own_pool = pool is None
    pool = pool if pool is not None else make_pool(sim, workers, policy)
    mcts = MCTS(policy, library, cfg, pool, value_fn=value_fn, seed=seed, caches=SearchCaches(enabled=cfg.use_caches))
    condition = condition or ("vvlaps" if value_fn is not None else "vlaps")
    if reset_seed is None:
        sim.reset(init_state)
    else:
        sim.reset_random(reset_seed)
    if hasattr(policy, "reset"):
        policy.reset(seed)  # a stochastic policy's episode must not depend on what it did before
    pool.warm_up(sim.snapshot(), policy.cameras)
    sim.observe(policy.cameras)
    warmup_s = warm_up(policy, policy_batch_sizes(cfg, getattr(pool, "size", workers)))
    t0 = time.perf_counter()
    keep = trees is not None or searched is not None
    agent = SearchAgent(sim, policy, mcts, deadline=t0 + budget_s, keep_searches=keep)
    if video is not None:
        video.capture(sim)
    try:
        planned = rollout(sim, agent, on_decision=agent.record, video=video, deadline=agent.deadline)
        actions = planned.action_list()  # only what was executed, not the rest of a plan
        if planned.stopped != "done" and cfg.on_budget_exhausted == "vla":
            actions += rollout(sim, policy, video=video).action_list()  # reactively from here to the end
    finally:
        if own_pool:
            pool.close()
    timed_out = planned.stopped == "deadline" or agent.timed_out
    decisions = agent.records
    if searched is not None:
        final = sim.snapshot()
        searched(agent)
        sim.restore(final)
    if trees is not None:
        final = sim.snapshot()
        agent.write_trees(trees, tree_images)
        sim.restore(final)  # the thumbnails restored other states; the episode's end state is what callers read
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
        root_level_timeout=bool(not sim.success and timed_out and (not decisions or 0 in agent.budget_cut)),
        decision_stats=decisions,
        reset_seed=reset_seed,
        warmup_s=round(warmup_s, 3),
    )
