"""A mug slid into a box through its side opening (LIBERO's microwave), held level by its handle.

From above it cannot go in. The microwave's opening is 14.4 cm high for a 10.3 cm mug, and a top-down hand's body
starts 2.4 cm over the rim it holds, so wherever it holds the rim the hand meets the microwave's top (libero_10
task 9: 0/50). In LIBERO's layout the mug stands in front of the opening with its handle pointing out of it. Held
by that handle with the hand level, fingers pointing in, the hand stays outside while the mug goes in: the hand's
21 cm long side would not pass the 20.8 cm opening anyway.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import ClassVar

import numpy as np

from vvlaps.policies.experts.basic import Phased
from vvlaps.policies.experts.handle_geometry import (
    Handle,
    box_opening,
    door_normal,
    down_mat,
    level_mat,
    mug_handle,
    mug_points,
    room,
    roomiest,
)
from vvlaps.policies.experts.motion import CLOSE, OPEN, TOP_DOWN, axis_rotation_of, rotation_error
from vvlaps.sim.types import Scene


class SlidePhase(StrEnum):
    """`SlideIn`'s phases, in the order one chunk may pass through them."""

    OVER = "over"  # top-down, high over the handle (turning level on the way swept the fingers into the door)
    LEVEL = "level"  # there, the hand turned level with its fingers pointing into the box
    DESCEND = "descend"  # straight down, the open fingers either side of the handle's outer bar
    CLOSE = "close"
    LIFT = "lift"  # the mug's bottom over the opening's sill
    SLIDE = "slide"  # in, by a waypoint that keeps the hand and the mug off the open door and the walls
    LOWER = "lower"  # onto the box's floor
    RELEASE = "release"
    WITHDRAW = "withdraw"  # back out the way the fingers point
    UPRIGHT = "upright"  # up, the hand top-down again for the next skill
    BACK_OFF = "back_off"  # a retry: open, back out, up
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class SlideNow:
    """What `SlideIn` reads from one chunk's scene before the phase's handler runs."""

    scene: Scene
    eef: np.ndarray
    handle: Handle
    mat: np.ndarray  # the level hand
    bottom: float  # the mug's lowest point


@dataclass
class SlideIn(Phased):
    """Put mug ``obj`` into region ``region`` of box ``fixture``, whose opening a hinged door (joint ``door``) shuts.

    The mug goes in handle out: it ends with the handle's tip ``margin`` inside the region's front face, so that the
    door can shut, at the lateral position where the hand and the mug have the most room.
    """

    phases: ClassVar[type[StrEnum]] = SlidePhase
    obj: str = ""
    region: str = ""
    door: str = ""
    fixture: str = ""
    max_turn: float = 0.5  # rad: a handle pointing further than this from straight out of the opening is not tried
    margin: float = 0.004
    over: float = 0.1  # turn level this far over the grip point: the level hand's body hangs 3 cm below its grip site
    turn_step: float = 0.25  # rad of the turn to level commanded per chunk
    sill: float = 0.015  # carry the mug's bottom this far over the box's floor
    max_phase_chunks: int = 25
    # --- state within an episode
    closed_chunks: int = field(default=0, init=False)
    path: list[np.ndarray] = field(default_factory=list, init=False)  # grip-site waypoints, the last one inside
    last_z: float | None = field(default=None, init=False)
    floor: float = field(default=0.0, init=False)  # z of the box's floor, read when the way in is planned
    withdraw_to: np.ndarray | None = field(default=None, init=False)
    flip: bool | None = field(default=None, init=False)  # which level frame, chosen at the start of an attempt
    held: np.ndarray | None = field(default=None, init=False)  # the hand's frame from the grasp on

    def __call__(self, scene: Scene, chunk_len: int) -> np.ndarray | None:
        self.tick()
        handle = mug_handle(scene, self.obj)
        lo, _ = scene.aabbs[self.obj]
        if self.flip is None:
            # the level frame whose top-down twin is nearer the hand's frame: the other one first turned the hand a
            # half turn about the vertical, and joint 7 ran into its limit on the way to level (seed 1)
            turns = [np.linalg.norm(rotation_error(scene.eef_mat, down_mat(level_mat(-handle.out, f)))) for f in (0, 1)]
            self.flip = bool(np.argmin(turns))
        # Held, the hand keeps the frame it grasped in: following the handle, it turned with the mug as the mug
        # turned in the fingers, and the mug met the microwave's side wall (seed 1)
        mat = self.held if self.held is not None and self.phase in _FROZEN else level_mat(-handle.out, self.flip)
        return self.run_phases(SlideNow(scene, scene.eef_pos.copy(), handle, mat, float(lo[2])))

    def _plan(self, now: SlideNow) -> list[np.ndarray]:
        """Grip-site waypoints from the lifted grasp into the box: the lateral position at the end, and at a waypoint
        15 cm short of it, each chosen for room (the open door stands beside the way in)."""
        scene, handle = now.scene, now.handle
        op = box_opening(scene, self.fixture, self.door, self.region)
        self.floor = op.floor
        origin = scene.objects[self.obj].pos
        depth = op.front + handle.tip + self.margin  # the origin's final place along the way in
        start = now.eef + np.array([0.0, 0.0, op.floor + self.sill - now.bottom])
        mug = mug_points(scene, self.obj) - (handle.grip - origin)

        def grip_at(along: float, lateral: float) -> np.ndarray:
            o = along * op.inward + lateral * op.side + (handle.grip - origin)
            return np.array([o[0], o[1], start[2]])

        end = grip_at(depth, roomiest(lambda s: room(scene, self.obj, [grip_at(depth, s)], now.mat, mug), op.middle))

        def legs(s: float) -> list[np.ndarray]:
            mid = grip_at(depth - 0.15, s)
            return [start + t * (mid - start) for t in np.linspace(0.2, 1.0, 4)] + [
                mid + t * (end - mid) for t in np.linspace(0.25, 1.0, 3)
            ]

        mid = roomiest(lambda s: room(scene, self.obj, legs(s), now.mat, mug), op.middle)
        return [start, grip_at(depth - 0.15, mid), end]

    # ------------------------------------------------------------------ the phases
    def on_over(self, now: SlideNow) -> np.ndarray | None:
        inward = door_normal(now.scene, self.door, self.fixture, self.region)
        if float(-now.handle.out @ inward) < np.cos(self.max_turn):
            self.go(SlidePhase.FAILED)  # (turning the mug first is not built: in LIBERO its handle points out)
            return None
        _, hi = now.scene.aabbs[self.obj]
        above = np.array([now.handle.grip[0], now.handle.grip[1], max(now.eef[2], hi[2] + 0.1)])
        if np.linalg.norm(now.eef[:2] - above[:2]) < 0.02:
            self.go(SlidePhase.LEVEL)
            return None
        return self.move(now.scene, above, OPEN, down_mat(now.mat), fine=False)

    def on_level(self, now: SlideNow) -> np.ndarray | None:
        above = now.handle.grip + np.array([0.0, 0.0, self.over])
        err = float(np.linalg.norm(rotation_error(now.scene.eef_mat, now.mat)))
        if np.linalg.norm(now.eef - above) < 0.015 and err < 0.1:
            self.go(SlidePhase.DESCEND)
            return None
        # a little at a time: commanded the whole quarter turn at once, the OSC let the hand drift up to 70 cm
        # away on the way (libero_10 task 9, seed 1)
        step = err if err < 1e-6 else min(err, self.turn_step) / err
        mat = axis_rotation_of(rotation_error(now.scene.eef_mat, now.mat) * step) @ now.scene.eef_mat
        return self.move(now.scene, above, OPEN, mat)

    def on_descend(self, now: SlideNow) -> np.ndarray | None:
        if np.linalg.norm(now.eef - now.handle.grip) < 0.006:
            self.go(SlidePhase.CLOSE)
            self.closed_chunks = 0
            return None
        return self.move(now.scene, now.handle.grip, OPEN, now.mat, speed=0.6)

    def on_close(self, now: SlideNow) -> np.ndarray | None:
        if self.closed_chunks >= 3:
            gap = float(now.scene.gripper_qpos[0] - now.scene.gripper_qpos[1])
            if self.obj in now.scene.contacts and gap > 0.004:
                self.held = now.mat
                self.path = self._plan(now)
                self.go(SlidePhase.LIFT)
            else:
                self.retry()
            return None
        self.closed_chunks += 1
        return self.move(now.scene, now.handle.grip, CLOSE, now.mat)

    def _held(self, now: SlideNow) -> bool:
        if self.obj in now.scene.contacts:
            return True
        self.retry()
        return False

    def _follow(self, now: SlideNow, speed: float) -> np.ndarray | None:
        """Servo to the first waypoint; drop it once reached; None when none are left."""
        while self.path and np.linalg.norm(now.eef - self.path[0]) < 0.012:
            self.path.pop(0)
        if not self.path:
            return None
        return self.move(now.scene, self.path[0], CLOSE, now.mat, speed=speed)

    def on_lift(self, now: SlideNow) -> np.ndarray | None:
        if not self._held(now):
            return None
        if len(self.path) < 3:
            self.go(SlidePhase.SLIDE)
            return None
        return self._follow(now, 0.6)

    def on_slide(self, now: SlideNow) -> np.ndarray | None:
        if not self._held(now):
            return None
        action = self._follow(now, 0.5)
        if action is None:
            self.go(SlidePhase.LOWER)
            self.last_z = None
        return action

    def on_lower(self, now: SlideNow) -> np.ndarray | None:
        floor = self.floor
        stalled = self.last_z is not None and self.last_z - now.eef[2] < 0.002 and self.chunks_in_phase > 2
        self.last_z = float(now.eef[2])
        if now.bottom - floor < 0.004 or stalled:
            self.go(SlidePhase.RELEASE)
            return None
        target = now.eef - np.array([0.0, 0.0, max(now.bottom - floor, 0.012)])
        return self.move(now.scene, target, CLOSE, now.mat, speed=0.5, fine=False)

    def on_release(self, now: SlideNow) -> np.ndarray | None:
        if now.scene.gripper_closure < 0.05:
            self.go(SlidePhase.WITHDRAW)
            self.withdraw_to = now.eef + now.handle.out * 0.14
            return None
        return self.move(now.scene, now.eef, OPEN, now.mat, fine=False)

    def on_withdraw(self, now: SlideNow) -> np.ndarray | None:
        if self.withdraw_to is None or np.linalg.norm(now.eef - self.withdraw_to) < 0.015:
            self.go(SlidePhase.UPRIGHT)
            return None
        return self.move(now.scene, self.withdraw_to, OPEN, now.mat, speed=0.6, fine=False)

    def on_upright(self, now: SlideNow) -> np.ndarray | None:
        up = self.withdraw_to + np.array([0.0, 0.0, 0.12]) if self.withdraw_to is not None else now.eef
        err = float(np.linalg.norm(rotation_error(now.scene.eef_mat, TOP_DOWN)))
        if now.eef[2] > up[2] - 0.02 and err < 0.2:
            self.go(SlidePhase.DONE)
            return None
        return self.move(now.scene, up, OPEN, TOP_DOWN, fine=False)

    def retry(self) -> None:
        super().retry()
        self.withdraw_to = None  # (set at the next chunk, from where the hand is then)
        self.flip = None
        self.held = None

    def on_back_off(self, now: SlideNow) -> np.ndarray | None:
        if self.withdraw_to is None:
            self.withdraw_to = now.eef + now.handle.out * 0.05 + np.array([0.0, 0.0, 0.06])
        if now.scene.gripper_closure < 0.05 and np.linalg.norm(now.eef - self.withdraw_to) < 0.02:
            self.go(SlidePhase.OVER)
        return self.move(now.scene, self.withdraw_to, OPEN, now.mat, fine=False)

    def idle(self, now: SlideNow) -> np.ndarray:
        return self.move(now.scene, now.eef, CLOSE if self.phase in _HOLDING else OPEN, now.mat, fine=False)


_HOLDING = (SlidePhase.CLOSE, SlidePhase.LIFT, SlidePhase.SLIDE, SlidePhase.LOWER)  # the fingers closed
_FROZEN = (*_HOLDING, SlidePhase.RELEASE, SlidePhase.WITHDRAW)  # the hand's frame held from the grasp

__all__ = ["SlideIn", "SlidePhase"]
