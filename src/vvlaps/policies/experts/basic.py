"""Small pieces the skills share: `Settle` (wait for a reset's falling objects) and `Phased` (phase bookkeeping)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import ClassVar

import numpy as np

from vvlaps.policies.experts.motion import CLOSE, OPEN, Integrator, Servo, xy_dist
from vvlaps.sim.types import Scene


@dataclass
class Settle:
    """Hold still with the gripper open until nothing moves.

    LIBERO's random resets can drop objects onto what they rest on (before `LiberoSimulator` put fixtures back
    home on a soft reset, from up to ~35 cm: the site sampler counted the fixture position twice), and 10 wait
    steps need not let them land: a plan made at the first chunk would aim at a falling bowl. Objects count as
    settled when none moved more than ``tol`` over the last chunk.
    """

    tol: float = 0.001
    max_chunks: int = 12
    phase: str = "settle"
    chunks: int = 0
    last: dict[str, np.ndarray] = field(default_factory=dict)

    def __call__(self, scene: Scene, chunk_len: int) -> np.ndarray | None:
        now = {n: p.pos.copy() for n, p in scene.objects.items()}
        moved = max((float(np.linalg.norm(now[n] - self.last[n])) for n in now if n in self.last), default=np.inf)
        self.last, self.chunks = now, self.chunks + 1
        if moved < self.tol or self.chunks > self.max_chunks:
            self.phase = "done"
            return None
        return np.array([0, 0, 0, 0, 0, 0, OPEN], dtype=np.float64)


TERMINAL = ("done", "failed")  # every skill's last two phases: nothing left to do / retries used up


@dataclass
class Phased:
    """Shared bookkeeping of a skill: a phase from the skill's own `phases` enum, the chunks spent in it,
    retries, and a servo with an integral term; `run_phases` dispatches to one handler per phase.

    A subclass sets ``phases`` to a `StrEnum` of its phases in the order one chunk may run through them: it
    starts in the first, `retry` goes to ``back_off``, and the last two are ``done`` and ``failed``. Each other
    phase has a handler ``on_<phase>(now)``, where ``now`` is what the skill computed from this chunk's scene,
    and the skill has an `idle(now)` action.
    """

    phases: ClassVar[type[StrEnum]]
    phase: str = ""  # "": the first of `phases`
    chunks_in_phase: int = field(default=0, init=False)
    retries: int = field(default=0, init=False)
    max_retries: int = 3
    max_phase_chunks: int = 20
    servo: Servo = field(default_factory=Servo)
    integrator: Integrator = field(default_factory=Integrator)

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        phases = cls.__dict__.get("phases")
        if phases is not None:  # (an abstract intermediate class may leave it to its subclasses)
            names = [str(m) for m in phases]
            missing = [n for n in names if n not in TERMINAL and not hasattr(cls, f"on_{n}")]
            if names[-2:] != list(TERMINAL) or "back_off" not in names or missing:
                raise TypeError(
                    f"{cls.__name__}.phases must include back_off, end with done, failed, and have a handler "
                    f"on_<phase> for each other phase (missing: {missing})"
                )

    def __post_init__(self) -> None:
        self.phase = self.phases(self.phase) if self.phase else next(iter(self.phases))

    def go(self, phase: str) -> None:
        self.phase, self.chunks_in_phase = self.phases(phase), 0

    def retry(self) -> None:
        self.retries += 1
        self.go("failed" if self.retries > self.max_retries else "back_off")

    def run_phases(self, now) -> np.ndarray | None:
        """The action of the current phase's handler, or None once the skill is done (or failed).

        A handler that moves on to a later phase (in the enum's order) returns None, and that phase's handler
        runs on the same scene: a step already satisfied costs no chunk. One that moves back (a retry
        restarting the approach) or stays ends the chunk with `idle`.
        """
        order = list(self.phases)
        while self.phase not in TERMINAL:
            before = order.index(self.phase)
            action = getattr(self, f"on_{self.phase}")(now)
            if action is not None or self.phase in TERMINAL:
                return action
            if order.index(self.phase) <= before:
                return self.idle(now)
        return None

    def idle(self, now) -> np.ndarray:
        """The action of a chunk whose handlers moved back: hold the hand where it is."""
        raise NotImplementedError

    def move(self, scene: Scene, pos, gripper: float, mat: np.ndarray, speed: float = 1.0, fine: bool = True):
        target = self.integrator.target(scene.eef_pos, pos, integrate=fine)
        return self.servo.action(scene, target, gripper, mat, speed=speed)

    def hover_over(self, scene: Scene, above: np.ndarray, mat: np.ndarray) -> np.ndarray | None:
        """Fly (closed hand, never below the current height until near) to ``above``; there: phase ``lower``."""
        eef = scene.eef_pos
        if xy_dist(eef, above) < 0.015:
            self.go("lower")
            return None
        z = max(eef[2], above[2]) if xy_dist(eef, above) > 0.05 else above[2]
        return self.move(scene, [above[0], above[1], z], CLOSE, mat, fine=False)

    def tick(self) -> None:
        self.chunks_in_phase += 1
        if self.chunks_in_phase > self.max_phase_chunks and self.phase not in TERMINAL:
            self.retry()


__all__ = ["TERMINAL", "Phased", "Settle"]
