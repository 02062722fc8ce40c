"""Scripted experts behind the `Policy` protocol: they act from privileged state and have no readout."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence

import numpy as np

from vvlaps.errors import ConfigError
from vvlaps.policies.base import PolicyOutput
from vvlaps.policies.experts.motion import OPEN
from vvlaps.policies.experts.pick_place import PickPlace
from vvlaps.policies.wrappers import perturb
from vvlaps.sim.suites import TaskSpec
from vvlaps.sim.types import CameraSpec, Observation, Scene
from vvlaps.sim.variants import base_suite

Skill = Callable[[Scene, int], "np.ndarray | None"]


def plan_object(task: TaskSpec) -> list[Skill]:
    """libero_object: one `(In <object> basket_1_contain_region)` goal -> one pick-and-place."""
    return [PickPlace(obj=p[1], target=p[2]) for p in task.problem.goal if p[0] == "in"]


def _suite_planners() -> dict[str, Callable[[TaskSpec], list[Skill]]]:
    from vvlaps.policies.experts import suites

    # libero_90 has libero_10's scenes and predicates (one to three per task): libero_10's planner, unchanged.
    return {
        "libero_spatial": suites.plan_spatial,
        "libero_goal": suites.plan_goal,
        "libero_10": suites.plan_10,
        "libero_90": suites.plan_10,
    }


PLANNERS: dict[str, Callable[[TaskSpec], list[Skill]]] = {"libero_object": plan_object, **_suite_planners()}


class ScriptedExpert:
    """A privileged-state script for one task; emits 4-action chunks and an empty readout.

    Stateful within an episode (which skill, which phase): call `reset()` at the start of each episode.

    Args:
        task: the task whose BDDL goal the script achieves.
        action_noise: std of Gaussian noise added to each arm action (demonstration diversity); 0 = none.
        seed: seeds the noise.
    """

    chunk_len = 4
    readout_dim = 0
    cameras: tuple[CameraSpec, ...] = ()
    privileged = True

    def __init__(self, task: TaskSpec, action_noise: float = 0.0, seed: int = 0) -> None:
        # A variant keeps its base suite's goals; the skills read the privileged scene, so swapped or added
        # objects are found where they are.
        self.family = base_suite(task.suite) or task.suite
        if self.family not in PLANNERS:
            raise ConfigError(
                f"no scripted expert for {task.suite} yet", f"experts exist for: {', '.join(sorted(PLANNERS))}"
            )
        self.task = task
        self.action_noise = action_noise
        self.seed = seed
        self.name = "expert" if action_noise == 0 else f"expert(noise={action_noise})"
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        try:
            self.skills = PLANNERS[self.family](self.task)
        except ValueError as exc:  # a goal predicate no skill achieves (two of libero_90's tasks)
            raise ConfigError(f"no scripted expert for {self.task.key}: {exc}", "choose another task") from None
        self.finished: list[Skill] = []  # skills done (or given up), kept for their retry counts
        self.clean_chunk: np.ndarray | None = None  # the last chunk without its action noise
        self.rng = np.random.default_rng(self.seed if seed is None else seed)

    @property
    def retries(self) -> int:
        """Retries of every skill this episode, finished ones included."""
        return sum(getattr(s, "retries", 0) for s in self.finished + self.skills)

    @property
    def phase(self) -> str:
        for s in self.skills:
            if getattr(s, "phase", "done") not in ("done", "failed"):
                return f"{type(s).__name__}:{s.phase}"
        return "done"

    def warmup(self, batch_sizes: Sequence[int] = (1,)) -> float:
        """A script compiles nothing."""
        return 0.0

    def act(self, observations: Sequence[Observation], instruction: str = "") -> PolicyOutput:
        if len(observations) != 1:
            raise ConfigError("a scripted expert acts in one episode at a time", "call act() with one observation")
        scene = observations[0].scene
        if scene is None:
            raise ConfigError("the scripted expert needs privileged state", "observe with privileged=True")
        action = None
        while self.skills and action is None:
            action = self.skills[0](scene, self.chunk_len)
            if action is None:
                self.finished.append(self.skills.pop(0))
        if action is None:
            action = np.array([0, 0, 0, 0, 0, 0, OPEN])
        chunk = np.repeat(action[None], self.chunk_len, axis=0)
        clean = chunk.copy()
        clean[:, :6] = np.clip(clean[:, :6], -1.0, 1.0)
        self.clean_chunk = clean.astype(np.float32)  # what it does without the noise (DART labels, `data.demos`)
        if self.action_noise > 0:
            perturb(chunk, self.action_noise, self.rng)  # (on the unclipped action, as always)
        else:
            chunk = clean
        return PolicyOutput(chunks=chunk[None].astype(np.float32), readouts=np.zeros((1, 0), np.float32))


def check_experts(tasks: Iterable[TaskSpec]) -> None:
    """One line, before any episode, for a suite or a task that no expert covers (libero_goal_task's task 7,
    turn off the stove): checking the first task only let a run die there after the other tasks' episodes."""
    for task in tasks:
        ScriptedExpert(task)
