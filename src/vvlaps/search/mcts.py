"""VLAPS / V-VLAPS Monte Carlo Tree Search over VLA action chunks (the paper's §3.3).

One iteration (``expansion=one``, the paper's): *select* by the score through fully expanded nodes; *expand*
the highest-ψ unexpanded candidate (restore, 4 control steps); *instantiate* the child with one policy call (its
VLA chunk, candidates, ψ, and for V-VLAPS Q_θ from the readout of that same call); *evaluate* the leaf
(terminal: 1 on success, else 0; otherwise `search.leaf`: a VLA rollout returning γ^k on success at step k);
*back up* with γ^4 per level.

``expansion=all`` decouples expansion from evaluation (AlphaZero-style): the first visit of a node simulates
all its candidates at once (4 steps each and one batched policy call, about a tenth of one rollout), so Q_θ of
every child is known before any rollout; selection then descends and picks the child to evaluate by the full
score from the first iteration on, and ``prune_top_k`` can drop the children the value head ranks lowest.

Iterations are coroutines over `search.model` calls; `search.scheduler` runs them over the worker pool.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from vvlaps.errors import ConfigError
from vvlaps.search.cache import PolicyEntry, SearchCaches
from vvlaps.search.config import SearchConfig
from vvlaps.search.leaf import make_leaf
from vvlaps.search.library import ChunkLibrary
from vvlaps.search.model import SearchModel
from vvlaps.search.sampler import psi_prior, sample_candidates
from vvlaps.search.scheduler import REVISITED, Scheduler
from vvlaps.search.score import make_score
from vvlaps.search.stats import SearchResult, SearchStats
from vvlaps.search.tree import PENDING, UNEXPANDED, Tree, add_virtual_loss, backup, remove_virtual_loss
from vvlaps.sim.state import SimState
from vvlaps.sim.types import Observation

_EMPTY = np.zeros(0, np.float32)


@dataclass(frozen=True)
class Selection:
    """Where an iteration goes. ``expand``: candidate k of v; ``expand_all``: every candidate of v;
    ``evaluate``: v, an expanded child not evaluated yet; ``revisit``: v is terminal or at max depth;
    ``wait``: everything selectable is in flight."""

    kind: Literal["expand", "expand_all", "evaluate", "revisit", "wait"]
    path: list[int] = field(default_factory=list)  # root ... v
    v: int = -1
    k: int = -1


@dataclass(frozen=True)
class Outcome:
    """An iteration's result: ``ret`` backed up from ``leaf`` (a child of the path's end, or its end)."""

    ret: float
    leaf: int
    solution: list[np.ndarray] | None = None


def check_fit(policy, library: ChunkLibrary | None = None, value_fn=None, cfg: SearchConfig | None = None) -> None:
    """The library's chunks and the value head's input must fit the policy (and value-guided options need a head);
    the CLI and the grid check this before they build an env, MCTS again when it is built."""
    if library is not None and library.chunk_len != policy.chunk_len:
        raise ConfigError(
            f"library chunks have {library.chunk_len} actions, the policy emits {policy.chunk_len}",
            "build the library from this policy's rollouts",
        )
    trained_on = (getattr(value_fn, "meta", None) or {}).get("readout_layers", "last")
    emits = getattr(policy, "readout_layers", "last")
    if value_fn is not None and trained_on != emits:
        raise ConfigError(
            f"the value head was trained on readout={trained_on} features but {policy.name} emits readout={emits}",
            f"pass the policy with ,readout={trained_on}, or a value head trained on these readouts",
        )
    if value_fn is not None and value_fn.readout_dim != policy.readout_dim:
        raise ConfigError(
            f"the value head reads {value_fn.readout_dim}-d readouts but {policy.name} emits "
            f"{policy.readout_dim}-d ones",
            "train a value head on this policy's readouts",
        )
    needs = cfg.value_options() if cfg is not None else []
    if needs and value_fn is None:
        raise ConfigError(f"{', '.join(needs)} need(s) a value head", "pass --value HEAD or use --planner vvlaps")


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
        check_fit(policy, library, value_fn, cfg)
        self.policy, self.library, self.cfg, self.pool = policy, library, cfg, pool
        self.value_fn, self.seed = value_fn, seed
        self.caches = caches if caches is not None else SearchCaches(enabled=cfg.use_caches)
        self.model = SearchModel(policy, value_fn, self.caches, cfg.render_every_step)
        self.score = make_score(cfg, with_value=value_fn is not None)
        self.leaf = make_leaf(cfg)
        self.level_discount = cfg.gamma**cfg.chunk_steps

    def _instantiate(self, tree: Tree, v: int, entry: PolicyEntry, decision: int) -> None:
        cfg = self.cfg
        rng = np.random.default_rng([self.seed, decision, v])
        cands, idx = sample_candidates(
            self.library.flat, entry.chunk, rng, cfg.num_candidates, cfg.alpha_beta, cfg.epsilon, cfg.include_vla_chunk
        )
        tree.instantiate(v, cands, psi_prior(cands, entry.chunk, cfg.alpha_psi), idx, entry.value, entry.chunk)

    # ------------------------------------------------------------------ one iteration (coroutines)
    def _expand(self, tree: Tree, sel: Selection, decision: int, stats: SearchStats):
        """Candidate k of v: simulate it, instantiate the child, evaluate the child."""
        v, k = sel.v, sel.k
        chunk = tree.cand[v, k]
        rep = yield from self.model.step(tree.states[v], chunk, stats)
        entry = None
        if rep.success:
            ret, solution = 1.0, [*tree.chunks_to(v), chunk[: rep.steps]]
        elif rep.done:
            ret, solution = 0.0, None
        else:
            entry = yield from self.model.policy_at(rep, stats)
            leaf = yield from self.leaf(self.model, rep.state, entry, stats)
            ret, solution = leaf.ret, (None if leaf.actions is None else [*tree.chunks_to(v), chunk, *leaf.actions])
        child = tree.add_node(rep.state, v, k, success=rep.success, terminal=rep.done, steps=rep.steps)
        if entry is not None:
            self._timed_instantiate(tree, child, entry, decision, stats)
        return Outcome(ret, child, solution)

    def _expand_all(self, tree: Tree, sel: Selection, decision: int, stats: SearchStats, claim: set[int]):
        """Every candidate of v at once (one batched policy call), then evaluate the best child by the score."""
        v = sel.v
        n = int(tree.n_cand[v])
        reps = []
        for k in range(n):
            reps.append((yield from self.model.step(tree.states[v], tree.cand[v, k], stats)))
        entries = yield from self.model.policy_at_all(reps, stats)
        kids = []
        for k, (rep, entry) in enumerate(zip(reps, entries, strict=True)):
            child = tree.add_node(rep.state, v, k, success=rep.success, terminal=rep.done, steps=rep.steps)
            if entry is not None:
                self._timed_instantiate(tree, child, entry, decision, stats)
            kids.append(child)
        wins = [c for c in kids if tree.success[c]]
        if wins:
            best = max(wins, key=lambda c: tree.prior[c])
            return Outcome(1.0, best, plan_to(tree, best))
        kids = np.asarray(kids)
        self._prune(tree, kids, stats)
        c = self._best(tree, v, kids[~tree.pruned[kids]])
        claim.add(c)  # no other iteration may evaluate c while this one does
        return (yield from self._evaluate(tree, c, stats))

    def _evaluate(self, tree: Tree, c: int, stats: SearchStats):
        """The leaf evaluation of an expanded child (its policy output is in the tree)."""
        if tree.terminal[c]:
            return Outcome(1.0 if tree.success[c] else 0.0, c, plan_to(tree, c) if tree.success[c] else None)
        entry = PolicyEntry(tree.vla_chunk[c], _EMPTY, float(tree.value_est[c]))
        leaf = yield from self.leaf(self.model, tree.states[c], entry, stats)
        return Outcome(leaf.ret, c, None if leaf.actions is None else [*tree.chunks_to(c), *leaf.actions])

    def _timed_instantiate(self, tree: Tree, v: int, entry: PolicyEntry, decision: int, stats: SearchStats) -> None:
        t0 = time.perf_counter()
        self._instantiate(tree, v, entry, decision)
        stats.time["tree"] += time.perf_counter() - t0

    def _prune(self, tree: Tree, kids: np.ndarray, stats: SearchStats) -> None:
        """Keep the ``prune_top_k`` children the value head ranks highest (by Q_θ, or by ψ·Q_θ)."""
        top = self.cfg.prune_top_k
        if top <= 0 or len(kids) <= top:
            return
        key = tree.value_est[kids] * (tree.prior[kids] if self.cfg.prune_by == "prior_value" else 1.0)
        key = np.where(np.isfinite(key) & ~tree.terminal[kids], key, -np.inf)
        order = np.argsort(-key, kind="stable")
        tree.pruned[kids[order[top:]]] = True
        stats.pruned += len(kids) - top

    # ------------------------------------------------------------------ selection
    def _best(self, tree: Tree, v: int, kids: np.ndarray) -> int:
        return int(kids[int(np.argmax(self.score(tree, v, kids)))])

    def _select(self, tree: Tree, busy: set[int]) -> Selection:
        """Descend by the score to the first node that needs work (``busy``: children being evaluated)."""
        cfg, all_at_once = self.cfg, self.cfg.expansion == "all"
        v, path = 0, [0]
        while True:
            if tree.terminal[v] or tree.depth[v] >= cfg.max_depth:
                return Selection("revisit", path, v)
            if all_at_once:
                if np.all(tree.children[v, : tree.n_cand[v]] == UNEXPANDED):
                    return Selection("expand_all", path, v)
            else:
                k = tree.next_unexpanded(v)
                if k is not None:
                    return Selection("expand", path, v, k)
            kids = tree.expanded_children(v)
            kids = kids[~tree.pruned[kids]]
            kids = np.asarray([c for c in kids if c not in busy], dtype=kids.dtype)
            if len(kids) == 0:
                return Selection("wait")  # every candidate of v is being simulated right now
            v = self._best(tree, v, kids)
            path.append(v)
            if not tree.evaluated[v]:
                return Selection("evaluate", path, v)

    # ------------------------------------------------------------------ the search
    def search(
        self,
        root_state: SimState,
        root_obs: Observation,
        instruction: str,
        deadline: float,
        decision: int = 0,
        reuse: Tree | None = None,
    ) -> SearchResult:
        """Search until a simulated success, `iterations`, or ``deadline`` (a `time.perf_counter()` value).

        ``reuse``: a tree whose root is ``root_state`` (e.g. the executed child's subtree of the last search,
        `tree.reroot`); its nodes and statistics are kept and the search goes on from them.
        """
        cfg = self.cfg
        t_start, cpu_start = time.perf_counter(), time.process_time()
        stats = SearchStats()
        per_iteration = cfg.num_candidates if cfg.expansion == "all" else 1
        capacity = (cfg.iterations + 1) * per_iteration + 2
        tree = Tree(capacity, cfg.num_candidates, self.policy.chunk_len) if reuse is None else reuse
        if reuse is None:
            tree.add_node(root_state)
        else:
            stats.reused_nodes = tree.size
            tree.grow(tree.size + capacity)
            tree.created[0] = t_start  # the root is this search's: its reused nodes date from before it (< 0)
        if tree.n_cand[0] == 0:
            (entry,) = self.model.policy_batch([(root_state, root_obs)], instruction, stats)
            self._instantiate(tree, 0, entry, decision)
        run = _Run(self, tree, stats, decision, instruction)
        report = Scheduler(self.pool).run(run, deadline)
        stats.timed_out, stats.worker_restarts = report.timed_out, report.worker_restarts
        stats.nodes, stats.max_depth = tree.size, tree.max_depth()
        stats.time["wall"] = time.perf_counter() - t_start
        stats.time["cpu"] = time.process_time() - cpu_start  # this process only (not its pool's workers)
        rng = np.random.default_rng([self.seed, decision, 1 << 20])
        return SearchResult.build(tree, stats, run.solution, cfg, rng)


@dataclass
class _Flight:
    sel: Selection
    claimed: set[int] = field(default_factory=set)  # nodes this iteration evaluates (kept out of selection)


class _Run:
    """One search's mutable state, driven by the scheduler (`search.scheduler.Iterations`)."""

    def __init__(self, mcts: MCTS, tree: Tree, stats: SearchStats, decision: int, instruction: str) -> None:
        self.m, self.tree, self.stats, self.decision, self.instruction = mcts, tree, stats, decision, instruction
        self.cfg = mcts.cfg
        self.solution: list[np.ndarray] | None = None
        self.started = 0
        self.flights: dict[int, _Flight] = {}

    def stop(self) -> bool:
        return self.solution is not None and self.cfg.terminate_on_success

    def exhausted(self) -> bool:
        return self.started >= self.cfg.iterations

    @property
    def busy(self) -> set[int]:
        """Nodes whose leaf evaluation is in flight."""
        return set().union(*(f.claimed for f in self.flights.values()))

    def start(self, slot: int):
        tree, stats, m = self.tree, self.stats, self.m
        t0 = time.perf_counter()
        sel = m._select(tree, self.busy)
        if sel.kind == "wait":
            return None
        self.started += 1
        if sel.kind == "revisit":  # a terminal or max-depth node: back up what it is worth again
            v = sel.v
            ret = (1.0 if tree.success[v] else 0.0) if tree.terminal[v] else tree.q(v)
            backup(tree, sel.path, ret, m.level_discount)
            stats.iterations += 1
            return REVISITED
        flight = _Flight(sel)
        if sel.kind == "expand":
            tree.children[sel.v, sel.k] = PENDING
            gen = m._expand(tree, sel, self.decision, stats)
        elif sel.kind == "expand_all":
            tree.children[sel.v, : tree.n_cand[sel.v]] = PENDING
            gen = m._expand_all(tree, sel, self.decision, stats, flight.claimed)
        else:
            flight.claimed.add(sel.v)
            gen = m._evaluate(tree, sel.v, stats)
        add_virtual_loss(tree, sel.path, self.cfg.virtual_loss)
        self.flights[slot] = flight
        stats.time["tree"] += time.perf_counter() - t0
        return gen

    def finish(self, slot: int, out: Outcome) -> None:
        t0 = time.perf_counter()
        flight = self.flights.pop(slot)
        tree = self.tree
        remove_virtual_loss(tree, flight.sel.path, self.cfg.virtual_loss)
        path = flight.sel.path if flight.sel.kind == "evaluate" else [*flight.sel.path, out.leaf]
        backup(tree, path, out.ret, self.m.level_discount)
        tree.evaluated[out.leaf] = True
        self.stats.time["tree"] += time.perf_counter() - t0
        self.stats.iterations += 1
        if out.solution is not None and self.solution is None:
            self.solution = out.solution
            self.stats.solved_at_iteration = self.stats.iterations

    def abandon(self, slot: int, why: str) -> None:
        flight = self.flights.pop(slot)
        tree, sel = self.tree, flight.sel
        k = sel.k if sel.kind == "expand" else -1
        self.stats.in_flight.append({"path": list(sel.path), "kind": sel.kind, "candidate": k, "why": why})
        remove_virtual_loss(tree, sel.path, self.cfg.virtual_loss)
        if sel.kind == "expand" and tree.children[sel.v, sel.k] == PENDING:
            tree.children[sel.v, sel.k] = UNEXPANDED
        elif sel.kind == "expand_all":  # only this iteration expands v: nothing else of its row is pending
            row = tree.children[sel.v, : tree.n_cand[sel.v]]
            row[row == PENDING] = UNEXPANDED
        self.stats.abandoned += 1

    def answer_policy(self, items: list) -> list:
        return self.m.model.policy_batch(items, self.instruction, self.stats)


def plan_to(tree: Tree, v: int) -> list[np.ndarray]:
    """The chunks from the root to v, the last one cut where its simulation stopped (at a success)."""
    chunks = tree.chunks_to(v)
    chunks[-1] = chunks[-1][: tree.steps[v] - tree.steps[tree.parent[v]]]
    return chunks
