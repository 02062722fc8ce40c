"""Swing a hinged door shut (the microwave's), pushing it round its hinge with the closed gripper."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import ClassVar

import numpy as np

from vvlaps.policies.experts.basic import Phased
from vvlaps.policies.experts.geometry import azimuth, door_panel, wrist_margin
from vvlaps.policies.experts.motion import CLOSE, TOP_DOWN, yawed
from vvlaps.sim.types import Scene


class DoorPhase(StrEnum):
    """`CloseDoor`'s phases, in the order one chunk may pass through them."""

    REACH = "reach"  # fly over the push point
    BACK_OFF = "back_off"  # (a retry: the same)
    LOWER = "lower"
    PUSH = "push"  # along the swing's tangent until the joint says shut
    HOLD = "hold"  # stay against the door while it settles
    RETREAT = "retreat"  # off the door; then check it is still shut
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class DoorNow:
    """What `CloseDoor` reads from one chunk's scene."""

    scene: Scene
    point: np.ndarray  # where the hand pushes, on the door
    tangent: np.ndarray  # horizontal unit vector of the swing there, 3-d
    mat: np.ndarray
    shut: bool
    gentle: float  # speed factor near the stop


@dataclass
class CloseDoor(Phased):
    """Swing a hinged door shut (the microwave's) by pushing near its free edge with the closed gripper.

    The push point rides on the door: ``reach`` of the way out from the hinge on the panel's centre line, and a
    finger's width on the side the door has to move away from; the target leads it along the swing's tangent.
    Done when the joint passes ``goal_q`` (LIBERO's microwave is closed above -0.005 rad).
    """

    phases: ClassVar[type[StrEnum]] = DoorPhase
    joint: str = ""
    goal_q: float = -0.002
    direction: float = 1.0  # sign of dq when closing
    # fraction of the door's width from the hinge: with the hand's long side (±10.5 cm) along the panel, at 0.75 it
    # came down on the door's handle, which stands 4-5 cm off the panel 0.92 of the way out (the microwave, seen)
    reach: float = 0.45
    height: float = 0.5  # fraction of the door's height from its bottom
    # the hand's centre this far off the panel's mid-plane: the hand is 6 cm thick and the panel 2.4 cm, so at the
    # 3 cm it stood off before, it came down on the panel's top edge (seen)
    offset: float = 0.045
    max_phase_chunks: int = 30
    unless: float | None = None  # nothing to do if, at the first chunk, the joint is already past this angle
    turn: float | None = field(default=None, init=False)  # the half turn (or none) of this attempt's hand

    def _push_point(self, scene: Scene) -> tuple[np.ndarray, np.ndarray, float]:
        anchor = scene.joint_anchors[self.joint]
        axis = scene.joint_axes[self.joint]
        panel = door_panel(scene, self.joint)
        center = panel.mean(axis=0)
        radial = center[:2] - anchor[:2]
        width = 2.0 * float(np.linalg.norm(radial))
        radial /= np.linalg.norm(radial) + 1e-9
        sense = self.direction * np.sign(axis[2])  # +1: the door turns counter-clockwise seen from above
        tangent = sense * np.array([-radial[1], radial[0]])
        z = float(panel[0, 2] + self.height * (panel[1, 2] - panel[0, 2]))
        point = anchor[:2] + radial * self.reach * width - tangent * self.offset
        yaw = float(np.arctan2(tangent[1], tangent[0]))
        # The fingers are symmetric: a half turn when joint 7 would end near its limit (pushing the microwave's door
        # open, the unturned hand reached it and swung the door shut on its way off). Chosen once per attempt:
        # flipping while the door swung tangled the arm in its joint limits.
        if self.turn is None:
            az = azimuth(scene, point)
            room = {t: wrist_margin(yaw + t, az) for t in (0.0, -np.pi, np.pi)}
            self.turn = 0.0 if room[0.0] >= 0.35 else max(room, key=room.get)
        return np.array([point[0], point[1], z]), tangent, yaw + self.turn

    def __call__(self, scene: Scene, chunk_len: int) -> np.ndarray | None:
        self.tick()
        q = scene.joints[self.joint]
        point, tangent, yaw = self._push_point(scene)
        mat = yawed(TOP_DOWN, yaw)  # the fingers' broad side faces the push
        shut = (q - self.goal_q) * self.direction >= 0
        first = self.phase == DoorPhase.REACH and self.chunks_in_phase == 1 and not self.retries
        if first and self.unless is not None and (q - self.unless) * self.direction >= 0:
            self.go(DoorPhase.DONE)
            return None
        if shut and self.phase not in (DoorPhase.HOLD, DoorPhase.RETREAT, DoorPhase.DONE):
            self.go(DoorPhase.HOLD)
        # Slow down over the last ~0.3 rad: a door swung shut at full speed hits its stop and bounces back open
        # (seen: +0.012 -> -0.007 rad on the microwave, and further with each harder re-push).
        gentle = float(np.clip(abs(q - self.goal_q) / 0.3, 0.3, 1.0))
        return self.run_phases(DoorNow(scene, point, np.append(tangent, 0.0), mat, shut, gentle))

    def on_reach(self, now: DoorNow) -> np.ndarray | None:
        return self.hover_over(now.scene, now.point + np.array([0.0, 0.0, 0.1]), now.mat)

    on_back_off = on_reach

    def on_lower(self, now: DoorNow) -> np.ndarray | None:
        if abs(now.scene.eef_pos[2] - now.point[2]) < 0.012:
            self.go(DoorPhase.PUSH)
            return None
        return self.move(now.scene, now.point, CLOSE, now.mat, speed=0.7 * now.gentle)

    def on_push(self, now: DoorNow) -> np.ndarray:
        self.chunks_in_phase = min(self.chunks_in_phase, 10)
        target = now.point + now.tangent * 0.06
        return self.move(now.scene, target, CLOSE, now.mat, speed=now.gentle, fine=False)

    def on_hold(self, now: DoorNow) -> np.ndarray:
        # Stop dead against the door while it settles on its stop, so that a rebound meets the hand. A zero
        # action, not a move to the hand's position: the servo's integral offset would press on, squeezing the
        # door into its joint limit, and it springs open when the hand leaves (seen: +0.014 -> -0.018).
        if self.chunks_in_phase > 2:
            self.go(DoorPhase.RETREAT)
        return np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, CLOSE])

    def on_retreat(self, now: DoorNow) -> np.ndarray | None:
        back = now.point - now.tangent * 0.05 + np.array([0.0, 0.0, 0.06])
        if np.linalg.norm(now.scene.eef_pos - back) < 0.03:
            # check the door once the hand is off it, and push again if it sprang open
            self.go(DoorPhase.DONE) if now.shut else self.retry()
            return None
        return self.move(now.scene, back, CLOSE, now.mat, fine=False)

    def retry(self) -> None:
        super().retry()
        self.turn = None

    def idle(self, now: DoorNow) -> np.ndarray:
        return self.move(now.scene, now.scene.eef_pos, CLOSE, now.mat, fine=False)


__all__ = ["CloseDoor", "DoorPhase"]
