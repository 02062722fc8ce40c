"""The one episode loop: a policy observes, acts, and its chunk is stepped, until the episode ends.

Every command that lets a policy act in a simulator goes through `rollout`: `vvlaps run` and the grid (reactive
and planned episodes), `eval-policy`, `experts eval`, `collect` and `demos generate`. What differs between them
is a hook: ``on_decision`` (what was observed, the policy's output and what was executed: readouts, decision
rows), ``on_step`` (an observation before every control step: demonstrations), ``video`` (a frame after every
control step), ``deadline`` (a wall-clock stop: the planners' budget). Action noise is a policy wrapper
(`vvlaps.policies.wrappers.NoisyPolicy`), not a loop option.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from vvlaps.policies.base import Policy, PolicyOutput
from vvlaps.sim.types import CameraSpec, Observation


class FrameSink(Protocol):
    """Where video frames go (`vvlaps.eval.video.VideoRecorder`)."""

    def capture(self, sim) -> None: ...


@dataclass(frozen=True)
class Start:
    """How an episode starts: a fixed init state (wait steps included), or a seeded random reset.

    ``policy_seed`` goes to ``policy.reset`` (policies that have one, e.g. a noisy expert or Octo's sampler),
    so that an episode does not depend on what the policy did before.
    """

    init_state: int = 0
    reset_seed: int | None = None  # a seeded random reset instead of the init state (init_state is then -1)
    policy_seed: int = 0


@dataclass(frozen=True)
class Decision:
    """One policy call and what came of it: ``executed`` is the prefix of the chunk that was stepped."""

    index: int
    episode_step: int  # sim.episode_steps when the policy was asked
    obs: Observation
    output: PolicyOutput
    executed: np.ndarray


Stop = Literal["done", "deadline", "no_actions"]


@dataclass
class Rollout:
    """What `rollout` did: decisions taken, the actions executed per decision, and why it stopped."""

    decisions: int = 0
    executed: list[np.ndarray] = field(default_factory=list)
    stopped: Stop = "done"

    @property
    def steps(self) -> int:
        return sum(len(a) for a in self.executed)

    def action_list(self) -> list[list[float]]:
        """The executed actions as JSON-ready lists, in order."""
        return [a for chunk in self.executed for a in chunk.tolist()]


def start_episode(sim, policy, start: Start) -> None:
    if start.reset_seed is None:
        sim.reset(start.init_state)
    else:
        sim.reset_random(start.reset_seed)
    reset = getattr(policy, "reset", None)
    if reset is not None:
        reset(start.policy_seed)


def rollout(
    sim,
    policy: Policy,
    start: Start | None = None,
    *,
    cameras: Sequence[CameraSpec] | None = None,
    privileged: bool | None = None,
    on_decision: Callable[[Decision], None] | None = None,
    on_step: Callable[[Observation, np.ndarray], None] | None = None,
    video: FrameSink | None = None,
    deadline: float | None = None,
) -> Rollout:
    """Let ``policy`` act in ``sim`` until success or the step limit.

    Args:
        start: reset the simulator and the policy first (a first video frame is taken then); ``None`` continues
            from the simulator's current state (e.g. reactively, after a planner's budget ran out).
        cameras, privileged: what to observe (default: what the policy looks through).
        on_decision: called after each decision's actions were stepped (also for an empty chunk, which stops).
        on_step: called before every control step with the observation there (the decision's own for the first
            action of a chunk); chunks are then stepped one action at a time, as with a video.
        video: a frame after every control step.
        deadline: stop before the next decision once ``time.perf_counter()`` reaches it.
    """
    cameras = tuple(policy.cameras if cameras is None else cameras)
    privileged = policy.privileged if privileged is None else privileged
    if start is not None:
        start_episode(sim, policy, start)
        if video is not None:
            video.capture(sim)
    run = Rollout()
    while not sim.done:
        if deadline is not None and time.perf_counter() >= deadline:
            run.stopped = "deadline"
            break
        episode_step = sim.episode_steps
        obs = sim.observe(cameras, privileged=privileged)
        out = policy.act([obs], sim.task.instruction)
        chunk = out.chunks[0]
        steps = _execute(sim, chunk, obs, video, on_step, cameras, privileged)
        run.decisions += 1
        run.executed.append(chunk[:steps])
        if on_decision is not None:
            on_decision(Decision(run.decisions - 1, episode_step, obs, out, chunk[:steps]))
        if len(chunk) == 0:
            run.stopped = "no_actions"
            break
    return run


def _execute(sim, chunk: np.ndarray, obs: Observation, video, on_step, cameras, privileged) -> int:
    """Step ``chunk`` (stopping at success or the step limit); returns the number of actions stepped.

    Without per-step hooks the chunk goes to the simulator at once; with them, one action at a time (the physics
    is the same either way: tests/test_rollout.py).
    """
    if video is None and on_step is None:
        return sim.step_chunk(chunk).steps if len(chunk) else 0
    n = 0
    for a in chunk:
        if sim.done:
            break
        if on_step is not None:
            on_step(obs if n == 0 else sim.observe(cameras, privileged=privileged), a)
        n += sim.step_chunk(a[None]).steps
        if video is not None:
            video.capture(sim)
    return n
