"""Run one episode under the LIBERO evaluation protocol and describe it as a JSON-ready record."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from vvlaps.eval.video import VideoRecorder
from vvlaps.policies.base import Policy, warm_up
from vvlaps.provenance import config_hash, provenance
from vvlaps.runtime.rollout import Start, rollout
from vvlaps.search.stats import SearchStats


@dataclass
class DecisionRecord:
    """One search of a planned episode and what was executed after it; JSON: one flat dict (`to_json`)."""

    decision: int
    episode_step: int  # sim.episode_steps when the search started
    search: SearchStats
    executed_steps: int
    plan_steps: int | None = None  # None (and left out of the JSON) when the search had nothing to execute
    plan_succeeded: bool | None = None

    def to_json(self) -> dict[str, Any]:
        row = {
            "decision": self.decision,
            "episode_step": self.episode_step,
            **self.search.to_json(),
            "executed_steps": self.executed_steps,
        }
        if self.plan_steps is not None:
            row |= {"plan_steps": self.plan_steps, "plan_succeeded": self.plan_succeeded}
        return row


@dataclass(frozen=True)
class SearchTotals:
    """An episode's searches added up (all zero for a reactive episode)."""

    searches: int = 0
    iterations: int = 0
    sim_steps: int = 0  # control steps simulated inside the searches
    max_depth: int = 0  # the deepest node of any search
    solved: int = 0  # searches that found a simulated success


@dataclass
class EpisodeResult:
    suite: str
    task_id: int
    init_state: int
    instruction: str
    policy: str
    success: bool
    steps: int
    max_steps: int
    decisions: int
    wall_time_s: float
    seed: int
    render: str
    condition: str = "vla"  # vla | vlaps | vvlaps
    budget_s: float | None = None
    timed_out: bool = False  # the wall budget ran out before the episode ended
    root_level_timeout: bool = False  # failed, and the budget ran out inside the first search
    reset_seed: int | None = None  # set when the episode started from a seeded random reset (init_state is -1)
    warmup_s: float = 0.0  # the policy's warm-up (compilation) before the clock started; not in wall_time_s
    decision_stats: list[DecisionRecord] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)
    config_hash: str = ""
    provenance: dict[str, Any] = field(default_factory=dict)
    actions: list[list[float]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        out = asdict(replace(self, decision_stats=[]))  # same keys, same order; the records flatten themselves
        out["decision_stats"] = [d.to_json() for d in self.decision_stats]
        return out

    def search_totals(self) -> SearchTotals:
        stats = [d.search for d in self.decision_stats]
        return SearchTotals(
            searches=len(stats),
            iterations=int(sum(s.iterations for s in stats)),
            sim_steps=int(sum(s.sim_steps for s in stats)),
            max_depth=int(max((s.max_depth for s in stats), default=0)),
            solved=sum(bool(s.solved) for s in stats),
        )

    @classmethod
    def of(
        cls,
        sim,
        policy: Policy,
        init_state: int,
        seed: int,
        t0: float,
        decisions: int,
        actions: list[list[float]],
        config: dict[str, Any] | None,
        **extra: Any,
    ) -> EpisodeResult:
        """The record of the episode ``sim`` has just finished (started at ``t0``, a perf_counter value)."""
        config = dict(config or {})
        settings = getattr(policy, "settings", None)
        if settings:  # how the policy prepared its inputs (e.g. Octo's render size, resize, JPEG, normalisation)
            config.setdefault("policy_settings", settings)
        return cls(
            suite=sim.task.suite,
            task_id=sim.task.task_id,
            init_state=init_state,
            instruction=sim.task.instruction,
            policy=policy.name,
            success=bool(sim.success),
            steps=sim.episode_steps,
            max_steps=sim.task.protocol.max_steps,
            decisions=decisions,
            wall_time_s=round(time.perf_counter() - t0, 3),
            seed=seed,
            render=sim.render_mode,
            config=config,
            config_hash=config_hash(config),
            provenance=provenance(),
            actions=actions,
            **extra,
        )


def run_episode(
    sim,
    policy: Policy,
    init_state: int,
    seed: int = 0,
    video: VideoRecorder | None = None,
    config: dict[str, Any] | None = None,
    reset_seed: int | None = None,
) -> EpisodeResult:
    """Reset to the fixed init state (wait steps included), then let ``policy`` act until success or the limit.

    ``reset_seed`` starts from a seeded random reset instead (``init_state`` must then be -1): held-out
    validation episodes that are neither training demonstrations nor the evaluation's fixed init states.
    With ``video`` each action is stepped singly so that every control step gives a frame; the physics is the
    same as stepping the chunk at once.
    """
    warmup_s = warm_up(policy, (1,))
    t0 = time.perf_counter()
    run = rollout(sim, policy, Start(init_state, reset_seed, policy_seed=seed), video=video)
    return EpisodeResult.of(
        sim,
        policy,
        init_state,
        seed,
        t0,
        run.decisions,
        run.action_list(),
        config,
        reset_seed=reset_seed,
        warmup_s=round(warmup_s, 3),
    )
