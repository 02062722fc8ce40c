"""VLAPS / V-VLAPS Monte Carlo Tree Search over VLA action chunks (the paper's §3.3).

One iteration: *select* by PUCT through fully expanded nodes; *expand* the highest-ψ unexpanded candidate
(restore, 4 control steps); *instantiate* the child with one policy call (its VLA chunk, candidates, ψ, and for
V-VLAPS Q_θ from the readout of that same call); *evaluate* (terminal: 1 on success, else 0; otherwise a VLA
rollout of at most 300 steps returning γ^k on success at step k); *back up* with γ^4 per level.

Iterations are coroutines (generators) that yield simulator requests and policy requests. The scheduler keeps
one iteration per simulator worker in flight (virtual loss spreads them over the tree), gathers the policy
requests of all workers into one batched call, and answers from exact-state-hash caches when it can.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Generator
from dataclasses import dataclass
from typing import Any

import numpy as np

from vvlaps.errors import ConfigError
from vvlaps.search.cache import SearchCaches
from vvlaps.search.config import SearchConfig
from vvlaps.search.library import ChunkLibrary
from vvlaps.search.pool import StepReply, StepRequest, WorkerDied
from vvlaps.search.sampler import psi_prior, sample_candidates
from vvlaps.search.stats import SearchResult, SearchStats
from vvlaps.search.tree import PENDING, UNEXPANDED, Tree, add_virtual_loss, backup, puct_scores, remove_virtual_loss
from vvlaps.sim.state import SimState
from vvlaps.sim.types import Observation


@dataclass(frozen=True)
class _Sim:
    request: StepRequest


@dataclass(frozen=True)
class _Policy:
    state: SimState
    obs: Observation


@dataclass
class _Running:
    gen: Generator
    path: list[int]
    v: int
    k: int
    waiting: Any = None
    slot: int = -1


@dataclass
class _Outcome:
    ret: float
    child: int
    solution: list[np.ndarray] | None = None


class MCTS:
    """Search from one root state; the caches may be shared across the decisions of an episode."""

    def __init__(
        self,
        policy,
        library: ChunkLibrary,
        cfg: SearchConfig,
        pool,
        value_fn=None,
        seed: int = 0,
        caches: SearchCaches | None = None,
    ) -> None:
        if library.chunk_len != policy.chunk_len:
            raise ConfigError(
                f"library chunks have {library.chunk_len} actions, the policy emits {policy.chunk_len}",
                "build the library from this policy's rollouts",
            )
        if value_fn is not None and value_fn.readout_dim != policy.readout_dim:
            raise ConfigError(
                f"the value head reads {value_fn.readout_dim}-d readouts but {policy.name} emits "
                f"{policy.readout_dim}-d ones",
                "train a value head on this policy's readouts",
            )
        if cfg.leaf_eval == "value" and value_fn is None:
            raise ConfigError("leaf_eval=value needs a value head", "pass --value HEAD or use leaf_eval=rollout")
        self.policy, self.library, self.cfg, self.pool = policy, library, cfg, pool
        self.value_fn, self.seed = value_fn, seed
        self.caches = caches if caches is not None else SearchCaches(enabled=cfg.use_caches)
        self.level_discount = cfg.gamma**cfg.chunk_steps

    # ------------------------------------------------------------------ policy and value
    def _policy_batch(self, reqs: list[_Policy], instruction: str, stats: SearchStats) -> list[tuple]:
        """(chunk, readout, value) for each request: cached by exact state, else one batched policy call."""
        out: list[tuple | None] = [None] * len(reqs)
        todo = []
        for i, r in enumerate(reqs):
            hit = self.caches.policy.get(r.state.digest())
            if hit is not None:
                out[i] = hit
                stats.policy_cache_hits += 1
            else:
                todo.append(i)
        if todo:
            t0 = time.perf_counter()
            res = self.policy.act([reqs[i].obs for i in todo], instruction)
            stats.time["policy"] += time.perf_counter() - t0
            stats.policy_calls += 1
            stats.policy_evals += len(todo)
            values = np.full(len(todo), math.nan)
            if self.value_fn is not None:
                t0 = time.perf_counter()
                values = np.asarray(self.value_fn(res.readouts), dtype=np.float64).reshape(-1)
                stats.time["value"] += time.perf_counter() - t0
                bad = ~np.isfinite(values)
                if bad.any():  # never let a NaN into the tree: the value term is dropped for that node
                    stats.value_nan += int(bad.sum())
                    values[bad] = math.nan
            for j, i in enumerate(todo):
                entry = (res.chunks[j], res.readouts[j], float(values[j]))
                self.caches.policy.put(reqs[i].state.digest(), entry)
                out[i] = entry
        return out

    def _instantiate(self, tree: Tree, v: int, chunk: np.ndarray, value: float, decision: int) -> None:
        cfg = self.cfg
        rng = np.random.default_rng([self.seed, decision, v])
        cands, idx = sample_candidates(
            self.library.flat, chunk, rng, cfg.num_candidates, cfg.alpha_beta, cfg.epsilon, cfg.include_vla_chunk
        )
        tree.instantiate(v, cands, psi_prior(cands, chunk, cfg.alpha_psi), idx, value)

    # ------------------------------------------------------------------ one iteration (a coroutine)
    def _step(self, state: SimState, chunk: np.ndarray, stats: SearchStats):
        """Yield a simulator request unless the transition is cached; returns a StepReply.

        Cached replies carry no images; a hit is used only when the successor needs no policy call or its
        policy output is cached too.
        """
        key = (state.digest(), chunk.tobytes())
        hit = self.caches.transitions.get(key)
        if hit is not None and (hit.success or hit.done or hit.state.digest() in self.caches.policy):
            stats.cached_transitions += 1
            return hit
        rep: StepReply = yield _Sim(
            StepRequest(state, chunk, self.policy.cameras, render_every_step=self.cfg.render_every_step)
        )
        stats.sim_steps += rep.steps
        stats.time["sim"] += rep.sim_s
        stats.time["render"] += rep.render_s
        self.caches.transitions.put(key, dataclasses.replace(rep, obs=None))  # images would fill the memory
        return rep

    def _policy_at(self, rep: StepReply):
        """The policy output at a reply's state: from the cache, or one policy request."""
        if rep.obs is None:
            return self.caches.policy.get(rep.state.digest())
        (entry,) = yield _Policy(rep.state, rep.obs)
        return entry

    def _rollout(self, state: SimState, chunk: np.ndarray, stats: SearchStats):
        """VLA rollout of at most `rollout_steps`: (return, actions to success or None)."""
        cfg = self.cfg
        cached = self.caches.rollouts.get(state.digest())
        if cached is not None:
            stats.cached_rollouts += 1
            return cached
        visited: list[tuple[str, int]] = [(state.digest(), 0)]
        actions: list[np.ndarray] = []
        k, s, ret, solved, ended = 0, state, 0.0, False, False
        while k < cfg.rollout_steps:
            rep = yield from self._step(s, chunk[: min(len(chunk), cfg.rollout_steps - k)], stats)
            actions.append(chunk[: rep.steps])
            k += rep.steps
            s = rep.state
            if rep.success:
                ret, solved = cfg.gamma**k, True
                break
            if rep.done:
                ended = True  # the episode's step limit: every state on the way fails too
                break
            if k >= cfg.rollout_steps:
                break
            chunk = (yield from self._policy_at(rep))[0]
            visited.append((s.digest(), k))
        self.caches.rollouts.put(state.digest(), (ret, actions if solved else None))
        if solved or ended:  # exact for the states the rollout passed through, whatever their horizon
            for j, (digest, kj) in enumerate(visited[1:], start=1):
                tail = actions[j:] if solved else None
                self.caches.rollouts.put(digest, (cfg.gamma ** (k - kj) if solved else 0.0, tail))
        return ret, actions if solved else None

    def _iteration(self, tree: Tree, v: int, k: int, decision: int, stats: SearchStats):
        cfg = self.cfg
        chunk = tree.cand[v, k]
        rep = yield from self._step(tree.states[v], chunk, stats)
        solution = None
        value, vla_chunk = math.nan, None
        if rep.success:
            ret = 1.0
            solution = [*tree.chunks_to(v), chunk[: rep.steps]]
        elif rep.done:
            ret = 0.0
        else:
            vla_chunk, _, value = yield from self._policy_at(rep)
            if cfg.leaf_eval == "value":
                ret = 0.0 if math.isnan(value) else value
            else:
                ret, tail = yield from self._rollout(rep.state, vla_chunk, stats)
                if tail is not None:
                    solution = [*tree.chunks_to(v), chunk, *tail]
        child = tree.add_node(rep.state, v, k, success=rep.success, terminal=rep.done, steps=rep.steps)
        if vla_chunk is not None:
            t0 = time.perf_counter()
            self._instantiate(tree, child, vla_chunk, value, decision)
            stats.time["tree"] += time.perf_counter() - t0
        return _Outcome(ret, child, solution)

    # ------------------------------------------------------------------ selection
    def _select(self, tree: Tree) -> tuple[str, list[int], int, int]:
        """('expand', path, v, k) | ('revisit', path, v, -1) | ('wait', [], -1, -1)."""
        cfg = self.cfg
        v, path = 0, [0]
        while True:
            if tree.terminal[v] or tree.depth[v] >= cfg.max_depth:
                return "revisit", path, v, -1
            k = tree.next_unexpanded(v)
            if k is not None:
                return "expand", path, v, k
            kids = tree.expanded_children(v)
            if len(kids) == 0:
                return "wait", [], -1, -1  # every candidate of v is being simulated right now
            vw = cfg.value_weight if self.value_fn is not None else 0.0
            scores = puct_scores(tree, v, kids, cfg.c_puct, cfg.exploration, vw, cfg.rollout_q)
            v = int(kids[int(np.argmax(scores))])
            path.append(v)

    # ------------------------------------------------------------------ the search
    def search(
        self, root_state: SimState, root_obs: Observation, instruction: str, deadline: float, decision: int = 0
    ) -> SearchResult:
        """Search until a simulated success, `iterations`, or ``deadline`` (a `time.perf_counter()` value)."""
        cfg = self.cfg
        t_start = time.perf_counter()
        stats = SearchStats()
        tree = Tree(cfg.iterations + 2, cfg.num_candidates, self.policy.chunk_len)
        root = tree.add_node(root_state)
        (entry,) = self._policy_batch([_Policy(root_state, root_obs)], instruction, stats)
        self._instantiate(tree, root, entry[0], entry[2], decision)
        running: dict[int, _Running] = {}
        policy_queue: list[int] = []
        solution, started = None, 0

        def advance(slot: int, value: Any) -> None:
            nonlocal solution
            r = running[slot]
            try:
                req = r.gen.send(value)
            except StopIteration as stop:
                out: _Outcome = stop.value
                t0 = time.perf_counter()
                remove_virtual_loss(tree, r.path, cfg.virtual_loss)
                backup(tree, [*r.path, out.child], out.ret, self.level_discount)
                stats.time["tree"] += time.perf_counter() - t0
                stats.iterations += 1
                if out.solution is not None and solution is None:
                    solution = out.solution
                    stats.solved_at_iteration = stats.iterations
                del running[slot]
                return
            r.waiting = req
            if isinstance(req, _Sim):
                self.pool.submit(slot, req.request)
            else:
                policy_queue.append(slot)

        def abandon(slot: int) -> None:
            r = running.pop(slot)
            remove_virtual_loss(tree, r.path, cfg.virtual_loss)
            if tree.children[r.v, r.k] == PENDING:
                tree.children[r.v, r.k] = UNEXPANDED
            stats.abandoned += 1

        while True:
            if solution is not None and cfg.terminate_on_success:
                break
            if time.perf_counter() >= deadline:
                stats.timed_out = True
                break
            t0 = time.perf_counter()
            for slot in range(self.pool.size):  # one iteration in flight per worker
                if slot in running or started >= cfg.iterations:
                    continue
                kind, path, v, k = self._select(tree)
                if kind == "wait":
                    break
                started += 1
                if kind == "revisit":  # a terminal or max-depth node: back up what it is worth again
                    ret = (1.0 if tree.success[v] else 0.0) if tree.terminal[v] else tree.q(v)
                    backup(tree, path, ret, self.level_discount)
                    stats.iterations += 1
                    continue
                tree.children[v, k] = PENDING
                add_virtual_loss(tree, path, cfg.virtual_loss)
                running[slot] = _Running(self._iteration(tree, v, k, decision, stats), path, v, k, slot=slot)
                stats.time["tree"] += time.perf_counter() - t0
                advance(slot, None)
                t0 = time.perf_counter()
            if not running:
                if started >= cfg.iterations:
                    break
                continue  # only revisits were possible: select again
            replies = self.pool.poll(timeout=0.0 if policy_queue else 0.05)
            for slot, rep in replies:
                if slot not in running:
                    continue  # a reply for an abandoned iteration
                if isinstance(rep, Exception):
                    if not isinstance(rep, WorkerDied):
                        raise rep
                    abandon(slot)
                    self.pool.restart(slot)
                    stats.worker_restarts += 1
                    continue
                advance(slot, rep)
            if policy_queue and not replies:
                slots, policy_queue[:] = list(policy_queue), []
                entries = self._policy_batch([running[s].waiting for s in slots], instruction, stats)
                for s, e in zip(slots, entries, strict=True):
                    advance(s, (e,))
        outstanding = {slot for slot, r in running.items() if isinstance(r.waiting, _Sim)}
        for slot in list(running):  # out of time (or solved): drop what is in flight
            abandon(slot)
        self._drain(outstanding)
        stats.nodes, stats.max_depth = tree.size, tree.max_depth()
        stats.time["wall"] = time.perf_counter() - t_start
        return SearchResult.build(tree, stats, solution, cfg, np.random.default_rng([self.seed, decision, 1 << 20]))

    def _drain(self, slots: set[int]) -> None:
        """Collect the replies still owed by ``slots`` so that the next search starts with idle workers."""
        give_up = time.perf_counter() + 60.0
        while slots and time.perf_counter() < give_up:
            for s, rep in self.pool.poll(timeout=0.05):
                slots.discard(s)
                if isinstance(rep, WorkerDied):
                    self.pool.restart(s)
