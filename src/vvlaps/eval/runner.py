"""Run one episode under the LIBERO evaluation protocol and describe it as a JSON-ready record."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Any

from vvlaps.eval.video import VideoRecorder
from vvlaps.policies.base import Policy
from vvlaps.provenance import config_hash, provenance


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
    decision_stats: list[dict[str, Any]] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)
    config_hash: str = ""
    provenance: dict[str, Any] = field(default_factory=dict)
    actions: list[list[float]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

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


def execute(sim, actions, video: VideoRecorder | None = None) -> int:
    """Step ``actions`` (stopping at success or the step limit); with a video, one frame per control step."""
    if video is None:
        return sim.step_chunk(actions).steps
    n = 0
    for a in actions:
        if sim.done:
            break
        n += sim.step_chunk(a[None]).steps
        video.capture(sim)
    return n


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
    t0 = time.perf_counter()
    if reset_seed is None:
        sim.reset(init_state)
    else:
        sim.reset_random(reset_seed)
    if hasattr(policy, "reset"):
        policy.reset(seed)
    if video is not None:
        video.capture(sim)
    decisions, actions = 0, []
    while not sim.done:
        obs = sim.observe(policy.cameras, privileged=policy.privileged)
        chunk = policy.act([obs], sim.task.instruction).chunks[0]
        decisions += 1
        steps = execute(sim, chunk, video)
        actions.extend(chunk[:steps].tolist())
    return EpisodeResult.of(sim, policy, init_state, seed, t0, decisions, actions, config, reset_seed=reset_seed)
