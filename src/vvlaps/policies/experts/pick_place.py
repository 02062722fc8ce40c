"""Top-down pick → lift → carry → lower, with a grasp check after closing and a retry on a miss or a drop."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vvlaps.policies.experts.motion import CLOSE, OPEN, TOP_DOWN, Servo, xy_dist
from vvlaps.sim.types import Scene


@dataclass
class PickPlaceParams:
    """Geometry of the script; defaults solve libero_object (LIBERO_FACTS.md: lift to ~0.30 m, 1.2 cm floor)."""

    approach_clearance: float = 0.08  # pre-grasp height above the object's top
    floor_margin: float = 0.012  # lowest fingertip height above the object's bottom
    top_depth: float = 0.035  # on tall objects, grasp this far below the top
    carry_height: float = 0.30  # absolute grip-site height while carrying (clears the basket rim)
    place_clearance: float = 0.03  # release when the object's bottom is this far above the target's bottom
    align_tol: float = 0.008  # xy / z tolerance before descending or closing
    close_steps: int = 8  # control steps for the Panda command to go from open to closed
    min_finger_gap: float = 0.002  # fingers closer than this hold nothing
    max_retries: int = 4
    max_phase_chunks: int = 25  # give up on a phase that does not converge and retry


@dataclass
class PickPlace:
    """Move object ``obj`` into region ``target`` (a BDDL site or object name).

    `__call__` is given the scene once per chunk and returns one action to hold for the chunk, or None when it
    has nothing left to do (the object is placed, or the retries are used up).
    """

    obj: str
    target: str
    params: PickPlaceParams = field(default_factory=PickPlaceParams)
    servo: Servo = field(default_factory=Servo)
    phase: str = "approach"
    chunks_in_phase: int = 0
    closed_steps: int = 0
    retries: int = 0

    # -------------------------------------------------------------- geometry from the scene
    def _object_box(self, scene: Scene) -> tuple[np.ndarray, float, float]:
        lo, hi = scene.aabbs[self.obj]
        return (lo + hi) / 2.0, float(lo[2]), float(hi[2])

    def grasp_height(self, scene: Scene) -> float:
        _, bottom, top = self._object_box(scene)
        p = self.params
        return max(
            bottom + p.floor_margin, (bottom + top) / 2.0 if top - bottom < 2 * p.top_depth else top - p.top_depth
        )

    def _target_point(self, scene: Scene) -> tuple[np.ndarray, float]:
        """(xy centre, bottom z) of the place target."""
        if self.target in scene.sites:
            pos, half = scene.sites[self.target].pos, scene.site_sizes[self.target]
            return pos[:2], float(pos[2] - half[2])
        lo, hi = scene.aabbs[self.target]
        return (lo[:2] + hi[:2]) / 2.0, float(hi[2])

    def holding(self, scene: Scene) -> bool:
        gap = float(scene.gripper_qpos[0] - scene.gripper_qpos[1])
        return self.obj in scene.contacts and gap > 2 * self.params.min_finger_gap

    def _go(self, phase: str) -> None:
        self.phase, self.chunks_in_phase = phase, 0

    # -------------------------------------------------------------- the state machine
    def __call__(self, scene: Scene, chunk_len: int) -> np.ndarray | None:
        p, servo = self.params, self.servo
        center, bottom, top = self._object_box(scene)
        eef = scene.eef_pos
        self.chunks_in_phase += 1
        if self.chunks_in_phase > p.max_phase_chunks and self.phase not in ("done", "failed"):
            self._retry()
        pre_z = max(top + p.approach_clearance, 0.15)

        if self.phase == "approach":
            if xy_dist(eef, center) > 2 * p.align_tol and eef[2] < pre_z - 0.03:
                return servo.action(scene, [eef[0], eef[1], pre_z], OPEN)  # rise first: never sweep the table
            if xy_dist(eef, center) < p.align_tol and abs(eef[2] - pre_z) < 0.03:
                self._go("descend")
            else:
                return servo.action(scene, [center[0], center[1], pre_z], OPEN)
        if self.phase == "descend":
            grasp_z, off = self.grasp_height(scene), xy_dist(eef, center)
            if off < 1.5 * p.align_tol and abs(eef[2] - grasp_z) < p.align_tol:
                self._go("close")
                self.closed_steps = 0
            else:
                # Go down only while centred; otherwise correct xy above the object's top, so that a finger
                # never lands on it.
                z = grasp_z if off < 1.2 * p.align_tol else max(min(eef[2], pre_z), top + 0.02)
                return servo.action(scene, [center[0], center[1], z], OPEN, speed=0.6)
        if self.phase == "close":
            if self.closed_steps >= p.close_steps + chunk_len:  # command saturated and fingers settled
                if self.holding(scene):
                    self._go("lift")
                else:
                    self._retry()
            else:
                self.closed_steps += chunk_len
                return servo.action(scene, [eef[0], eef[1], eef[2]], CLOSE)
        if self.phase in ("lift", "carry", "lower") and not self.holding(scene):
            self._retry()  # dropped it
        goal_xy, goal_bottom = self._target_point(scene)
        if self.phase == "lift":
            if eef[2] > p.carry_height - 0.03:
                self._go("carry")
            else:
                return servo.action(scene, [eef[0], eef[1], p.carry_height], CLOSE)
        if self.phase == "carry":
            if xy_dist(center, goal_xy) < 2 * p.align_tol:
                self._go("lower")
            else:
                offset = eef[:2] - center[:2]  # move the object, not the hand, over the target
                xy = goal_xy + offset
                return servo.action(scene, [xy[0], xy[1], p.carry_height], CLOSE)
        if self.phase == "lower":
            if bottom - goal_bottom < p.place_clearance:
                self._go("release")
            else:
                offset = eef[:2] - center[:2]
                xy = goal_xy + offset
                z = eef[2] - (bottom - goal_bottom - p.place_clearance)
                return servo.action(scene, [xy[0], xy[1], z], CLOSE, speed=0.6)
        if self.phase == "release":
            if scene.gripper_closure < 0.05:
                self._go("done")
            else:
                return servo.action(scene, eef, OPEN)
        if self.phase == "retry":
            if scene.gripper_closure < 0.05 and eef[2] > pre_z - 0.03:
                self._go("approach")
                return servo.action(scene, [center[0], center[1], pre_z], OPEN)
            return servo.action(scene, [eef[0], eef[1], pre_z], OPEN)
        if self.phase == "done":
            return None
        if self.phase == "failed":
            return None
        return servo.action(scene, eef, OPEN)

    def _retry(self) -> None:
        self.retries += 1
        self._go("failed" if self.retries > self.params.max_retries else "retry")


__all__ = ["TOP_DOWN", "PickPlace", "PickPlaceParams"]
