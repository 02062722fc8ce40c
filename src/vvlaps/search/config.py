"""Every MCTS constant as a named field; the paper's values are the defaults and the `paper` preset."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

from vvlaps.errors import ConfigError
from vvlaps.search import sampler

Execute = Literal["plan", "first_chunk"]
Exploration = Literal["parent", "child"]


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
        leaf_eval: ``rollout`` (VLAPS) or ``value`` (no rollout: the child's Q_θ is its return; needs a value fn).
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
    leaf_eval: Literal["rollout", "value"] = "rollout"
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
            (self.leaf_eval in ("rollout", "value"), "leaf_eval must be 'rollout' or 'value'"),
            (self.on_budget_exhausted in ("stop", "vla"), "on_budget_exhausted must be 'stop' or 'vla'"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ConfigError(f"bad search config: {msg}")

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
}


def get_preset(name: str) -> SearchConfig:
    if name not in PRESETS:
        import difflib

        close = difflib.get_close_matches(name, PRESETS, n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise ConfigError(f"unknown search preset '{name}'", f"{hint}choose one of: {', '.join(PRESETS)}")
    return PRESETS[name]


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """``["c_puct=1.4", "execute=first_chunk"]`` -> typed field values."""
    fields = {f.name: f for f in dataclasses.fields(SearchConfig)}
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in fields:
            raise ConfigError(f"bad search option '{item}'", f"write key=value with a key among: {', '.join(fields)}")
        default = getattr(PRESETS["paper"], key)
        if isinstance(default, bool):
            if raw.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ConfigError(f"search option {key} takes true/false, got '{raw}'")
            out[key] = raw.lower() in ("true", "1", "yes")
        elif isinstance(default, int):
            out[key] = int(raw)
        elif isinstance(default, float):
            out[key] = float(raw)
        else:
            out[key] = raw
    return out
