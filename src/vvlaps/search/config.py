"""Every MCTS constant as a named field; the paper's values are the defaults and the `paper` preset."""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from typing import Any, Literal

from vvlaps.errors import ConfigError
from vvlaps.search import sampler

Execute = Literal["plan", "first_chunk"]
Exploration = Literal["parent", "child"]
LeafEval = Literal["rollout", "value", "truncated"]
Expansion = Literal["one", "all"]
PruneBy = Literal["value", "prior_value"]


@dataclass(frozen=True)
class SearchConfig:
    """MCTS hyperparameters (V-VLAPS paper, appendix B, Table "MCTS hyperparameters"; docs/design.md).

    Attributes:
        num_candidates: expansions per node (10): the VLA chunk plus 9 β draws from the library.
        alpha_beta, epsilon: the β sampler (α = 10 on the L2 distance to the VLA chunk, ε = 0.1).
        alpha_psi: the ψ prior, softmax of -α·distance (α = 5).
        include_vla_chunk: the VLA's own chunk is always a candidate.
        c_puct: PUCT exploration weight (1.0 in the paper; the public VLAPS config used 1.4).
        exploration: ``parent``: c·ψ·√N(parent)/(1+N(child)) (standard PUCT, as the public VLAPS agent computes
            it); ``child``: the paper's printed U = ψ·√N(v,a)/(1+N(v,a)) (its eq. 1).
        gamma: discount per control step (0.99); a tree level is γ^chunk_steps.
        max_depth: no selection below this depth (80).
        iterations: MCTS iterations per decision (300).
        rollout_steps: max control steps of a leaf rollout with the VLA (300).
        chunk_steps: control steps simulated per expansion (4).
        terminate_on_success: stop the search at the first simulated success.
        execute: on a simulated success, execute the ``plan`` (the whole successful sequence: the simulator is an
            exact copy, so it succeeds for real; the default) or the ``first_chunk`` and replan.
        root_choice: without a success, ``sample`` a root child with probability ∝ visits, or take the ``max``.
        value_weight: λ_V of V-VLAPS (1.0); used only when a value function is given.
        rollout_q: keep the rollout mean Q in the score beside λ_V·Q_θ (the paper is ambiguous: both exist).
        leaf_eval: ``rollout`` (VLAPS); ``value`` (no rollout: the child's Q_θ is its return); ``truncated``
            (roll out at most ``rollout_horizon`` steps, then bootstrap with γ^k·Q_θ(s_k)). The last two need a
            value head.
        rollout_horizon: control steps of a ``truncated`` rollout before it bootstraps (>= 1).
        leaf_mix: λ ∈ [0, 1]: a leaf is worth (1-λ)·rollout return + λ·Q_θ(leaf) (AlphaGo's mixing; 0: off).
        cutoff: stop a rollout once Q_θ stayed below this value ∈ [0, 1] for ``cutoff_patience`` decisions
            (worth 0, or γ^k·Q_θ when ``truncated``); None: off.
        cutoff_patience: consecutive low-valued decisions before the cut-off (>= 1).
        expansion: ``one`` candidate per iteration in ψ order (the paper's), or ``all`` candidates of a node at
            its first visit, so Q_θ of every child is known before any rollout (AlphaZero-style).
        prune_top_k: with ``expansion=all`` and a value head, keep only the k children ranked highest by
            ``prune_by`` (``value``: Q_θ; ``prior_value``: ψ·Q_θ); 0: off (the paper's future work).
        reuse_tree: after executing a root child's chunk, its subtree (matched by exact state) becomes the next
            search's root, with its visit counts.
        search_budget_s: a wall cap per search beside the episode's budget (the public VLAPS code's per-search
            cap); None: a search may use all the episode's remaining budget (the paper's reading).
        virtual_loss: visits added along in-flight paths so parallel workers spread out.
        use_caches: reuse policy outputs, transitions and rollout returns keyed by an exact state hash.
        render_every_step: render both cameras after every simulated control step, as a stock robosuite env
            does (the reference-faithful mode of the benchmark; wasteful by design).
        on_budget_exhausted: ``stop`` the episode when its wall budget is spent (the paper's protocol), or
            continue with the reactive ``vla``.
    """

    num_candidates: int = sampler.NUM_CANDIDATES
    alpha_beta: float = sampler.ALPHA_BETA
    epsilon: float = sampler.EPSILON
    alpha_psi: float = sampler.ALPHA_PSI
    include_vla_chunk: bool = True
    c_puct: float = 1.0
    exploration: Exploration = "parent"
    gamma: float = 0.99
    max_depth: int = 80
    iterations: int = 300
    rollout_steps: int = 300
    chunk_steps: int = 4
    terminate_on_success: bool = True
    execute: Execute = "plan"
    root_choice: Literal["sample", "max"] = "sample"
    value_weight: float = 1.0
    rollout_q: bool = True
    leaf_eval: LeafEval = "rollout"
    rollout_horizon: int = 100
    leaf_mix: float = 0.0
    cutoff: float | None = None
    cutoff_patience: int = 3
    expansion: Expansion = "one"
    prune_top_k: int = 0
    prune_by: PruneBy = "value"
    reuse_tree: bool = False
    search_budget_s: float | None = None
    virtual_loss: float = 1.0
    use_caches: bool = True
    render_every_step: bool = False
    on_budget_exhausted: Literal["stop", "vla"] = "stop"

    def __post_init__(self) -> None:
        checks = [
            (self.num_candidates >= 1, "num_candidates must be >= 1"),
            (0.0 <= self.epsilon <= 1.0, "epsilon must be in [0, 1]"),
            (0.0 < self.gamma <= 1.0, "gamma must be in (0, 1]"),
            (self.max_depth >= 1 and self.iterations >= 1, "max_depth and iterations must be >= 1"),
            (self.chunk_steps >= 1 and self.rollout_steps >= 0, "chunk_steps >= 1, rollout_steps >= 0"),
            (self.execute in ("plan", "first_chunk"), "execute must be 'plan' or 'first_chunk'"),
            (self.exploration in ("parent", "child"), "exploration must be 'parent' or 'child'"),
            (self.root_choice in ("sample", "max"), "root_choice must be 'sample' or 'max'"),
            (self.leaf_eval in ("rollout", "value", "truncated"), "leaf_eval must be rollout, value or truncated"),
            (self.rollout_horizon >= 1, "rollout_horizon must be >= 1"),
            (0.0 <= self.leaf_mix <= 1.0, "leaf_mix must be in [0, 1]"),
            (self.cutoff is None or 0.0 <= self.cutoff <= 1.0, "cutoff must be in [0, 1] (or none)"),
            (self.cutoff_patience >= 1, "cutoff_patience must be >= 1"),
            (self.expansion in ("one", "all"), "expansion must be 'one' or 'all'"),
            (self.prune_top_k >= 0, "prune_top_k must be >= 0"),
            (self.prune_top_k == 0 or self.expansion == "all", "prune_top_k needs expansion=all"),
            (self.prune_by in ("value", "prior_value"), "prune_by must be 'value' or 'prior_value'"),
            (
                self.search_budget_s is None or (math.isfinite(self.search_budget_s) and self.search_budget_s > 0),
                "search_budget_s must be a positive number of seconds (or none)",
            ),
            (math.isfinite(self.c_puct) and self.c_puct >= 0, "c_puct must be a finite number >= 0"),
            (self.on_budget_exhausted in ("stop", "vla"), "on_budget_exhausted must be 'stop' or 'vla'"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ConfigError(f"bad search config: {msg}")

    def value_options(self) -> list[str]:
        """The options set here that read Q_θ, so need a value head."""
        return [
            name
            for name, on in (
                (f"leaf_eval={self.leaf_eval}", self.leaf_eval in ("value", "truncated")),
                ("leaf_mix", self.leaf_mix > 0),
                ("cutoff", self.cutoff is not None),
                ("prune_top_k", self.prune_top_k > 0),
            )
            if on
        ]

    def replace(self, **changes: Any) -> SearchConfig:
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ConfigError(
                f"unknown search option(s) {sorted(unknown)}",
                f"known: {', '.join(f.name for f in dataclasses.fields(self))}",
            )
        return dataclasses.replace(self, **changes)

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


PRESETS: dict[str, SearchConfig] = {
    "paper": SearchConfig(),
    # What the public VLAPS configuration file sets where it differs from the paper's table.
    "vlaps-public": SearchConfig(c_puct=1.4),
    # The public baseline's execution model: one env, images rendered at every step, nothing cached.
    "reference": SearchConfig(use_caches=False, render_every_step=True),
    # Tiny searches for tests and `make demo`.
    "debug": SearchConfig(iterations=20, rollout_steps=60, max_depth=10),
    # The value-guided options one at a time (docs/design.md, "Value-guided search"); all need a value head.
    "truncated": SearchConfig(leaf_eval="truncated", rollout_horizon=100),
    "value-ordered": SearchConfig(expansion="all"),
    "pruned": SearchConfig(expansion="all", prune_top_k=5),
    "cutoff": SearchConfig(cutoff=0.05, cutoff_patience=5),
    "reuse": SearchConfig(reuse_tree=True),
    # The best value-guided preset on seeded random-reset validation (docs/design.md, "Choosing vvlaps-plus"):
    # value-ordered expansion with the paper's full rollouts. It did not beat `paper` there (4/8 vs 6/8).
    "vvlaps-plus": SearchConfig(expansion="all"),
}


def get_preset(name: str) -> SearchConfig:
    if name not in PRESETS:
        import difflib

        close = difflib.get_close_matches(name, PRESETS, n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise ConfigError(f"unknown search preset '{name}'", f"{hint}choose one of: {', '.join(PRESETS)}")
    return PRESETS[name]


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """``["c_puct=1.4", "execute=first_chunk", "cutoff=none"]`` -> typed field values (checked here, in one line)."""
    fields = {f.name: f for f in dataclasses.fields(SearchConfig)}
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        key, raw = key.strip().replace("-", "_"), raw.strip()
        if not sep or key not in fields:
            raise ConfigError(f"bad search option '{item}'", f"write key=value with a key among: {', '.join(fields)}")
        out[key] = _parse_value(key, raw)
    return out


def _parse_value(key: str, raw: str) -> Any:
    hint = typing.get_type_hints(SearchConfig)[key]
    args = typing.get_args(hint)
    if type(None) in args:  # `X | None`: "none" turns the option off
        if raw.lower() in ("none", "off", "null"):
            return None
        hint = next(a for a in args if a is not type(None))
    if typing.get_origin(hint) is Literal:
        if raw not in typing.get_args(hint):
            raise ConfigError(f"search option {key} takes one of {', '.join(typing.get_args(hint))}, got '{raw}'")
        return raw
    if hint is bool:
        if raw.lower() not in ("true", "false", "1", "0", "yes", "no"):
            raise ConfigError(f"search option {key} takes true/false, got '{raw}'")
        return raw.lower() in ("true", "1", "yes")
    try:
        value = hint(raw)
    except ValueError:
        kind = "an integer" if hint is int else "a number"
        raise ConfigError(f"search option {key} takes {kind}, got '{raw}'") from None
    if hint is float and not math.isfinite(value):
        raise ConfigError(f"search option {key} must be finite, got '{raw}'")
    return value
