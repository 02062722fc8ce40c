"""Turn a rotary knob (LIBERO's stove) by its ridge: grasp top-down, twist the hand, stop on the joint's value.

Like the drawer skills (`articulated.py`) it reads the fixture's joint and stops on the value LIBERO's TurnOn
predicate tests; a lost or missed grasp is retried.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import ClassVar

import numpy as np

from vvlaps.policies.experts.basic import Phased
from vvlaps.policies.experts.motion import CLOSE, OPEN, TILT, TOP_DOWN, reach_tilt, xy_dist, yawed
from vvlaps.sim.types import Scene


class KnobPhase(StrEnum):
    """`TurnKnob`'s phases, in the order one chunk may pass through them."""

    REACH = "reach"  # above the knob
    DESCEND = "descend"
    CLOSE = "close"  # close across the ridge, then check the grasp
    TURN = "turn"  # twist the hand until the joint passes the goal
    RELEASE = "release"
    RETREAT = "retreat"  # up
    BACK_OFF = "back_off"  # (a retry: the same, then reach again)
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class KnobNow:
    """What `TurnKnob` reads from one chunk's scene."""

    scene: Scene
    chunk_len: int
    grasp: np.ndarray  # the grip site's target on the ridge
    q: float
    mat: np.ndarray
    held: bool


@dataclass
class TurnKnob(Phased):
    """Grasp a rotary knob's ridge top-down and twist the hand until the knob's joint passes ``goal_q``.

    The ridge is the knob's long bar; at q = 0 it lies along the fixture's x axis (LIBERO's flat stove), so its
    direction is the fixture's x turned by q. The hand closes across it, centred on the knob's axis, so that
    twisting the hand about its own axis turns the knob without dragging it.
    """

    phases: ClassVar[type[StrEnum]] = KnobPhase
    joint: str = ""
    fixture: str = ""
    goal_q: float = 0.8
    depth: float = 0.012  # grasp this far below the ridge top
    twist: float = field(default=0.0, init=False)
    closed_chunks: int = field(default=0, init=False)
    base_yaw: float = field(default=0.0, init=False)

    def _knob(self, scene: Scene) -> tuple[np.ndarray, float, float]:
        parts = scene.joint_parts[self.joint]
        anchor = scene.joint_anchors[self.joint]
        top = float(parts[:, 1, 2].max())
        q = scene.joints[self.joint]
        w, x, y, z = scene.objects[self.fixture].quat
        fixture_yaw = float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
        ridge_yaw = fixture_yaw + q  # the ridge's direction; close across it
        return np.array([anchor[0], anchor[1], top - self.depth]), ridge_yaw, q

    def _frame(self, scene: Scene, grasp: np.ndarray) -> np.ndarray:
        # The knob sits ~0.33 m from the robot's base: lean the hand (see `reach_tilt`), and twist that leaned
        # frame about world z, the knob's axis.
        lean = reach_tilt(yawed(TOP_DOWN, self.base_yaw), scene.robot_base, grasp, *TILT)
        c, s = np.cos(self.twist), np.sin(self.twist)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ lean

    def __call__(self, scene: Scene, chunk_len: int) -> np.ndarray | None:
        self.tick()
        grasp, ridge_yaw, q = self._knob(scene)
        if self.phase == KnobPhase.REACH and q >= self.goal_q:  # already on (libero_10 starts some stoves on)
            self.go(KnobPhase.DONE)
        if self.phase in (KnobPhase.REACH, KnobPhase.DESCEND, KnobPhase.CLOSE):
            # yaw 0 closes along world y, i.e. across a ridge along x: the hand's yaw equals the ridge's
            self.base_yaw = ridge_yaw + np.pi * np.round(-ridge_yaw / np.pi)
        mat = self._frame(scene, grasp)
        return self.run_phases(KnobNow(scene, chunk_len, grasp, q, mat, self.fixture in scene.contacts))

    @staticmethod
    def _above(now: KnobNow) -> np.ndarray:
        return now.grasp + np.array([0.0, 0.0, 0.08])

    def on_reach(self, now: KnobNow) -> np.ndarray | None:
        eef, above = now.scene.eef_pos, self._above(now)
        if xy_dist(eef, above) < 0.008 and abs(eef[2] - above[2]) < 0.02:
            self.go(KnobPhase.DESCEND)
            return None
        z = max(eef[2], above[2]) if xy_dist(eef, above) > 0.04 else above[2]
        return self.move(now.scene, [above[0], above[1], z], OPEN, now.mat)

    def on_descend(self, now: KnobNow) -> np.ndarray | None:
        eef = now.scene.eef_pos
        if abs(eef[2] - now.grasp[2]) < 0.006 and xy_dist(eef, now.grasp) < 0.008:
            self.go(KnobPhase.CLOSE)
            self.closed_chunks = 0
            return None
        return self.move(now.scene, now.grasp, OPEN, now.mat, speed=0.6)

    def on_close(self, now: KnobNow) -> np.ndarray | None:
        if self.closed_chunks * now.chunk_len >= 12:
            self.go(KnobPhase.TURN) if now.held else self.retry()
            return None
        self.closed_chunks += 1
        return self.move(now.scene, now.grasp, CLOSE, now.mat)

    def on_turn(self, now: KnobNow) -> np.ndarray | None:
        if now.q >= self.goal_q:
            self.go(KnobPhase.RELEASE)
            return None
        if not now.held:
            self.twist = 0.0
            self.retry()
            return None
        self.twist = min(self.twist + 0.3, self.goal_q + 0.4)  # lead the knob by a chunk's worth
        return self.move(now.scene, now.grasp, CLOSE, self._frame(now.scene, now.grasp))

    def on_release(self, now: KnobNow) -> np.ndarray | None:
        if now.scene.gripper_closure < 0.05:
            self.go(KnobPhase.RETREAT)
            return None
        return self.move(now.scene, now.grasp, OPEN, now.mat)

    def on_retreat(self, now: KnobNow) -> np.ndarray | None:
        eef, above = now.scene.eef_pos, self._above(now)
        if eef[2] > above[2] - 0.01 and now.scene.gripper_closure < 0.05:
            self.twist = 0.0
            self.go(KnobPhase.DONE if self.phase == KnobPhase.RETREAT else KnobPhase.REACH)
            return None
        return self.move(now.scene, [eef[0], eef[1], above[2] + 0.02], OPEN, now.mat, fine=False)

    on_back_off = on_retreat  # then reach again

    def idle(self, now: KnobNow) -> np.ndarray:
        return self.move(now.scene, now.scene.eef_pos, OPEN, now.mat, fine=False)


__all__ = ["KnobPhase", "TurnKnob"]
