"""Small pieces the skills share: `Settle` (wait for a reset's falling objects) and `Phased` (phase bookkeeping)."""

from __future__ import annotations

from dataclasses import dataclass, field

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


@dataclass
class Phased:
    """Shared bookkeeping: a phase name, chunks spent in it, retries, and a servo with an integral term."""

    phase: str = "reach"
    chunks_in_phase: int = 0
    retries: int = 0
    max_retries: int = 3
    max_phase_chunks: int = 20
    servo: Servo = field(default_factory=Servo)
    integrator: Integrator = field(default_factory=Integrator)

    def go(self, phase: str) -> None:
        self.phase, self.chunks_in_phase = phase, 0

    def retry(self) -> None:
        self.retries += 1
        self.go("failed" if self.retries > self.max_retries else "back_off")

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
        if self.chunks_in_phase > self.max_phase_chunks and self.phase not in ("done", "failed"):
            self.retry()


__all__ = ["Phased", "Settle"]
