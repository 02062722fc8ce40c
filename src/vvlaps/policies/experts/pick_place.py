"""Top-down pick → lift → carry → lower, with a grasp check after closing and a retry on a miss or a drop.

The defaults are the libero_object script (a centred grasp at yaw 0, a fixed absolute carry height). Other suites
plug in a grasp strategy (`grasps.py`: turned boxes, bowl rims, mug walls), an obstacle-aware carry height and a
place reference that matches LIBERO's success check (the body origin).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import ClassVar

import numpy as np

from vvlaps.policies.experts.geometry import obstacle_top
from vvlaps.policies.experts.motion import CLOSE, OPEN, rotation_error, xy_dist
from vvlaps.policies.experts.pick_geometry import Grasp, PickGeometry, PickPlaceParams
from vvlaps.sim.types import Scene


class PickPhase(StrEnum):
    """`PickPlace`'s phases, in the order one chunk may pass through them."""

    APPROACH = "approach"  # above the grasp point at pre-grasp height, the hand turned to the grasp's yaw
    DESCEND = "descend"  # down to the grasp height, centred
    CLOSE = "close"  # close on the grasp point, then check the grasp
    LIFT = "lift"  # (slide out from under anything overhead, then) up to the carry height
    CARRY = "carry"  # the object, not the hand, over the target
    LOWER = "lower"  # down until the object is placed (or stalls on a surface above the goal)
    RELEASE = "release"
    RETREAT = "retreat"  # rise `params.retreat` so that the next skill starts clear
    BACK_OFF = "back_off"  # a retry: open, rise to pre-grasp height, approach again
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class PickNow:
    """What `PickPlace` reads from one chunk's scene before the phase's handler runs."""

    scene: Scene
    chunk_len: int
    eef: np.ndarray
    bottom: float  # the object's box
    top: float
    grasp_pos: np.ndarray  # where the grip site closes on the object
    pre_z: float  # pre-grasp height
    tol: float  # xy alignment needed before descending


@dataclass
class PickPlace(PickGeometry):
    """Move object ``obj`` into region ``target`` (a BDDL site or object name).

    `__call__` is given the scene once per chunk and returns one action to hold for the chunk, or None when it
    has nothing left to do (the object is placed, or the retries are used up).
    """

    phases: ClassVar[type[StrEnum]] = PickPhase
    max_retries: int = 4
    max_phase_chunks: int = 25  # give up on a phase that does not converge and retry
    # --- state within an episode
    closed_steps: int = field(default=0, init=False)
    carry_z: float | None = field(default=None, init=False)
    last_z: float | None = field(default=None, init=False)
    chosen: bool = field(default=False, init=False)
    hold: np.ndarray | None = field(default=None, init=False)
    last_eef: np.ndarray | None = field(default=None, init=False)
    eef_now: np.ndarray | None = field(default=None, init=False)
    travel_z: float | None = field(default=None, init=False)
    slide: np.ndarray | None = field(default=None, init=False)
    z_push: float = field(default=0.0, init=False)  # aim this far below the grasp height (grows while short)
    turned: float = field(default=0.0, init=False)  # how far the hand turned the held object (rad, about z)

    def _open_cmd(self, scene: Scene) -> float:
        """Gripper command on the way to a grasp: open, or to the grasp's pre-shape (`RimGrasp.preshape`: half
        open into a tight spot) and then held there (a zero command keeps the Panda's fingers where they are)."""
        want = float(getattr(self.grasp, "preshape", 0.0))
        if want <= 0.0 or scene.gripper_closure > want + 0.1:
            return OPEN
        return CLOSE if scene.gripper_closure < want - 0.1 else 0.0

    def _act(self, scene: Scene, pos, gripper: float, speed: float = 1.0) -> np.ndarray:
        if self.params.integral and self.phase not in _NO_INTEGRAL:
            pos = self.integrator.target(scene.eef_pos, pos)
        if self.params.damping and self.last_eef is not None and self.phase in _DAMPED:
            # D-term: at full speed the arm carries ~4 cm of momentum per chunk, so aim short while moving fast.
            # Only then: near the target the P-servo already closes ~all of the error in one chunk, and a
            # one-chunk-late D-term there makes it oscillate by ~1 cm.
            vel = scene.eef_pos - self.last_eef
            if np.linalg.norm(vel) > 0.02:
                pos = np.asarray(pos, dtype=np.float64) - self.params.damping * vel
        return self.servo.action(scene, pos, gripper, self._mat(scene, pos), speed=speed)

    # -------------------------------------------------------------- the phases
    def __call__(self, scene: Scene, chunk_len: int) -> np.ndarray | None:
        p = self.params
        _, bottom, top = self._object_box(scene)
        eef = scene.eef_pos
        self.last_eef, self.eef_now = self.eef_now, eef.copy()
        self.tick()
        before_grasp = self.phase in (PickPhase.APPROACH, PickPhase.BACK_OFF)
        if before_grasp and p.carry_clearance is not None and self.placed(scene):
            self.go(PickPhase.DONE)  # e.g. a dropped bowl that fell into the drawer anyway: no need to pick it again
        grasp_pos = self._aim(scene)
        pre_z = max(top + p.approach_clearance, 0.15)
        tol = getattr(self.grasp, "tol", p.align_tol)
        return self.run_phases(PickNow(scene, chunk_len, eef, bottom, top, grasp_pos, pre_z, tol))

    def _aim(self, scene: Scene) -> np.ndarray:
        """This chunk's grasp point; at the start of an attempt, also choose the grasp, its yaw, the travel height."""
        p = self.params
        new_attempt = self.phase == PickPhase.APPROACH and not self.chosen
        if new_attempt:
            if self.grasp is not None:
                self.grasp.choose(
                    scene,
                    self.obj,
                    lambda pos, yaw: self._mat(scene, pos, yaw),
                    lambda pos, yaw: self._place_clearance(scene, pos, yaw),
                )
            self.chosen = True
        grasp_pos, grasp_yaw = self.grasp_pose(scene)
        if self.phase in (PickPhase.APPROACH, PickPhase.DESCEND, PickPhase.CLOSE):
            # The fingers are symmetric: of the two yaws that close along the same line keep the one chosen at
            # the start of the attempt (a grasp yaw near ±90° would otherwise flip ends and spin the hand).
            if new_attempt:
                self.yaw = self._best_yaw(scene, grasp_pos, grasp_yaw)
                self.travel_z = None
                if p.carry_clearance is not None:  # fly over whatever lies between the hand and the object
                    tops = obstacle_top(scene, scene.eef_pos[:2], grasp_pos[:2], 0.06, exclude={self.obj})
                    self.travel_z = float(tops + p.carry_clearance + 0.015)
            self.yaw = grasp_yaw + np.pi * np.round((self.yaw - grasp_yaw) / np.pi)
        return grasp_pos

    def on_approach(self, now: PickNow) -> np.ndarray | None:
        p, scene, eef, grasp_pos, pre_z = self.params, now.scene, now.eef, now.grasp_pos, now.pre_z
        off = xy_dist(eef, grasp_pos)
        if off > 2 * now.tol and eef[2] < pre_z - 0.03:  # rise first: never sweep the table
            return self._act(scene, [eef[0], eef[1], pre_z], self._open_cmd(scene))
        if self.travel_z is not None and off > 0.04 and self.travel_z > pre_z:
            if eef[2] < self.travel_z - 0.03:
                return self._act(scene, [eef[0], eef[1], self.travel_z + 0.01], self._open_cmd(scene))
            return self._act(scene, [grasp_pos[0], grasp_pos[1], self.travel_z], self._open_cmd(scene))
        yaw_err = 0.0
        if self.grasp is not None:  # (the libero_object script never turns, and never waited for it)
            yaw_err = float(np.linalg.norm(rotation_error(scene.eef_mat, self._mat(scene, grasp_pos))))
        moving = self.last_eef is not None and float(np.linalg.norm(eef - self.last_eef)) > p.still
        shaped = self._open_cmd(scene) != CLOSE  # the fingers have reached a pre-shape, if any
        if off < now.tol and abs(eef[2] - pre_z) < 0.03 and yaw_err < p.yaw_tol and not moving and shaped:
            self.go(PickPhase.DESCEND)
            self.z_push = 0.0
            return None
        return self._act(scene, [grasp_pos[0], grasp_pos[1], pre_z], self._open_cmd(scene))

    def on_descend(self, now: PickNow) -> np.ndarray | None:
        p, eef, tol = self.params, now.eef, now.tol
        grasp_z, off = float(now.grasp_pos[2]), xy_dist(eef, now.grasp_pos)
        if off < 1.5 * tol and abs(eef[2] - grasp_z) < p.align_tol:
            self.go(PickPhase.CLOSE)
            self.closed_steps = 0
            return None
        # Go down only while centred; otherwise correct xy above the object's top, so that a finger never lands
        # on it.
        # Centred but standing still above the grasp height, touching nothing: the OSC's steady-state error (up
        # to ~1 cm in z far from the base, seen); aim lower by a growing amount.
        still = self.last_eef is not None and float(np.linalg.norm(eef - self.last_eef)) < 0.002
        if still and eef[2] - grasp_z > p.align_tol and off < 1.2 * tol and not now.scene.contacts:
            self.z_push = min(self.z_push + max(0.004, float(eef[2] - grasp_z)), 0.02)
        z = grasp_z - self.z_push if off < 1.2 * tol else max(min(eef[2], now.pre_z), now.top + 0.02)
        return self._act(now.scene, [now.grasp_pos[0], now.grasp_pos[1], z], self._open_cmd(now.scene), speed=0.6)

    def on_close(self, now: PickNow) -> np.ndarray | None:
        p, scene = self.params, now.scene
        if self.closed_steps >= p.close_steps + now.chunk_len:  # command saturated and fingers settled
            if self.holding(scene):
                self.go(PickPhase.LIFT)
                turn = self.align_turn(scene)
                self.aligned = turn is not None
                self.turned = (turn or 0.0) + self.carry_turn(scene)
                self.yaw += self.turned  # the hand turns it while lifting and carrying
                self.slide = self._slide_target(scene) if p.carry_clearance is not None else None
                self.carry_z = self._carry_height(scene)
            else:
                self.retry()
            return None
        if self.closed_steps == 0:
            self.hold = now.grasp_pos.copy()
        self.closed_steps += now.chunk_len
        # Hold the grasp point itself: re-targeting the current hand position lets it drift away (the
        # libero_object script did that, and keeps doing it).
        return self._act(scene, now.eef.copy() if self.grasp is None else self.hold, CLOSE)

    def _dropped(self, scene: Scene) -> bool:
        """Lost the object while lifting, carrying or lowering it: retry."""
        if self.holding(scene):
            return False
        self.retry()
        return True

    def _carry_z(self) -> float:
        return self.params.carry_height if self.carry_z is None else self.carry_z

    def on_lift(self, now: PickNow) -> np.ndarray | None:
        eef = now.eef
        if self._dropped(now.scene):
            return None
        if self.slide is not None:
            # Something hangs over the object (an open drawer over a bowl next to the cabinet): slide it out
            # from under first, 1 cm up.
            if xy_dist(eef, self.slide) < 0.01:
                self.slide = None
            else:
                return self._act(now.scene, self.slide, CLOSE, speed=0.6)
        if eef[2] > self._carry_z() - 0.03:
            self.go(PickPhase.CARRY)
            return None
        return self._act(now.scene, [eef[0], eef[1], self._carry_z()], CLOSE)

    def on_carry(self, now: PickNow) -> np.ndarray | None:
        if self._dropped(now.scene):
            return None
        goal_xy, _ = self._target_point(now.scene)
        ref = self._ref_xy(now.scene)
        if xy_dist(ref, goal_xy) < self.params.place_tol:
            self.go(PickPhase.LOWER)
            self.last_z = None
            return None
        xy = goal_xy + (now.eef[:2] - ref)  # move the object, not the hand, over the target
        # (a pan dragged by its handle at full speed slips out of the fingers: slide at half speed)
        speed = 1.0 if self.params.slide_lift is None else 0.5
        return self._act(now.scene, [xy[0], xy[1], self._carry_z()], CLOSE, speed=speed)

    def on_lower(self, now: PickNow) -> np.ndarray | None:
        p, scene, eef = self.params, now.scene, now.eef
        if self._dropped(scene):
            return None
        goal_xy, goal_bottom = self._target_point(scene)
        remaining = now.bottom - goal_bottom - p.place_clearance
        # Stalled: last chunk commanded a real descent but the hand barely moved, so the object already sits on
        # something above the goal's bottom (a burner plate, a rack's bars).
        stalled = p.release_on_stall and self.last_z is not None and self.last_z - eef[2] < 0.002
        self.last_z = float(eef[2])
        placed = remaining < 0 or (stalled and self.chunks_in_phase > 2)
        if placed and xy_dist(self._ref_xy(scene), goal_xy) < p.release_tol:
            self.go(PickPhase.RELEASE)
            return None
        xy = goal_xy + (eef[:2] - self._ref_xy(scene))
        z = eef[2] - max(remaining, 0.012)  # command at least ~1 cm: slow creeping looks like a stall
        return self._act(scene, [xy[0], xy[1], z], CLOSE, speed=0.6)

    def on_release(self, now: PickNow) -> np.ndarray | None:
        if now.scene.gripper_closure < 0.05:
            self.go(PickPhase.RETREAT if self.params.retreat > 0 else PickPhase.DONE)
            self.last_z = float(now.eef[2])
            # Turn the hand back as it rises: the next skill's pose may lie beyond the wrist's limit from the
            # turned one (libero_90 task 3: closing the drawer after the butter went in turned, the arm rose to
            # 1.5 m against joint 7 and stayed there).
            self.yaw -= self.turned
            self.turned = 0.0
            return None
        return self._act(now.scene, now.eef, OPEN)

    def on_retreat(self, now: PickNow) -> np.ndarray | None:
        eef = now.eef
        goal_z = (self.last_z or eef[2]) + self.params.retreat
        upright = np.linalg.norm(rotation_error(now.scene.eef_mat, self._mat(now.scene, eef))) < 0.3
        if eef[2] > goal_z - 0.01 and upright:
            self.go(PickPhase.DONE)
            return None
        return self._act(now.scene, [eef[0], eef[1], goal_z], OPEN)

    def on_back_off(self, now: PickNow) -> np.ndarray:
        eef = now.eef
        if now.scene.gripper_closure < 0.05 and eef[2] > now.pre_z - 0.03:
            self.go(PickPhase.APPROACH)  # (the action below is then an approach's: integral and damping on)
            self.chosen = False
        return self._act(now.scene, [eef[0], eef[1], now.pre_z], OPEN)

    def idle(self, now: PickNow) -> np.ndarray:
        return self._act(now.scene, now.eef, OPEN)

    def retry(self) -> None:
        self.carry_z = None
        self.aligned = False
        self.yaw -= self.turned
        self.turned = 0.0
        super().retry()


_NO_INTEGRAL = (PickPhase.CLOSE, PickPhase.RELEASE, PickPhase.RETREAT, PickPhase.BACK_OFF, PickPhase.LIFT)
_DAMPED = (PickPhase.APPROACH, PickPhase.CARRY, PickPhase.LOWER)


__all__ = ["Grasp", "PickNow", "PickPhase", "PickPlace", "PickPlaceParams"]
