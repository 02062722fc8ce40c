"""Top-down pick → lift → carry → lower, with a grasp check after closing and a retry on a miss or a drop.

The defaults are the libero_object script (a centred grasp at yaw 0, a fixed absolute carry height). Other suites
plug in a grasp strategy (`grasps.py`: turned boxes, bowl rims, mug walls), an obstacle-aware carry height and a
place reference that matches LIBERO's success check (the body origin).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vvlaps.policies.experts.geometry import eef_yaw, obstacle_top, site_half_extents, slide_out
from vvlaps.policies.experts.motion import (
    CLOSE,
    OPEN,
    TOP_DOWN,
    Integrator,
    Servo,
    reach_tilt,
    rotation_error,
    xy_dist,
    yawed,
)
from vvlaps.sim.types import Scene


@dataclass
class PickPlaceParams:
    """Geometry of the script; defaults solve libero_object (docs/libero.md: lift to ~0.30 m, 1.2 cm floor)."""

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
    # --- used by the other suites; the defaults keep the libero_object behaviour -----------------------------
    carry_clearance: float | None = None  # if set, carry with the object's bottom this far above every obstacle
    max_lift: float = 0.42  # ... but never lift the grip site more than this above where it grasped
    place_ref: str = "aabb"  # "aabb": box centre over the target; "origin": body origin (what On/In check)
    retreat: float = 0.0  # after releasing, rise this far before the skill ends (the next skill starts clear)
    yaw_tol: float = 0.12  # rad of gripper yaw error allowed before descending
    release_on_stall: bool = False  # release when lowering stops (the object sits on a surface above the goal)
    place_offset: tuple[float, float] = (0.0, 0.0)  # xy added to the place target (e.g. the back of a region)
    integral: bool = False  # add an integral term to the servo (see `Integrator`)
    damping: float = 0.0  # subtract this times the last chunk's hand displacement from the servo target
    wrist: bool = False  # choose among equivalent grasp yaws for joint-7 margin (see `_best_yaw`)
    tilt: tuple[float, float, float, float] | None = None  # (near m, far m, gain rad/m, limit rad): `reach_tilt`
    still: float = np.inf  # descend only once the hand moved less than this over the last chunk (no overshoot)
    place_tol: float = 0.016  # xy error of the carried object before lowering
    release_tol: float = np.inf  # ... and before releasing (LIBERO's On allows 3 cm; a hanging bowl swings)


class Grasp(Protocol):
    """Where to close the fingers on an object; chosen once per attempt, then tracked as the object moves."""

    def choose(self, scene: Scene, obj: str, orient, place=None) -> None:
        """Pick the grasp for this attempt; ``orient(pos, yaw)`` is the hand orientation the skill will use and
        ``place(pos, yaw)`` the room the hand would have when releasing the object held that way."""
        ...

    def pose(self, scene: Scene, obj: str) -> tuple[np.ndarray, float]:
        """(grip-site position, gripper yaw) for closing on the object."""
        ...

    def holds(self, scene: Scene, obj: str, gap: float) -> bool: ...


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
    grasp: Grasp | None = None  # None: the libero_object grasp (box centre, yaw 0, height rule below)
    target_fn: Callable[[Scene], tuple[np.ndarray, float]] | None = None  # overrides the (xy, bottom z) target
    relation: str = "on"  # the BDDL predicate this skill makes true ("in" or "on")
    phase: str = "approach"
    chunks_in_phase: int = 0
    closed_steps: int = 0
    retries: int = 0
    yaw: float = 0.0
    carry_z: float | None = None
    last_z: float | None = None
    chosen: bool = False
    integrator: Integrator = field(default_factory=Integrator)
    hold: np.ndarray | None = None
    last_eef: np.ndarray | None = None
    travel_z: float | None = None
    slide: np.ndarray | None = None
    z_push: float = 0.0  # how far below the grasp height the descent aims (grows while it stands short)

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

    def grasp_pose(self, scene: Scene) -> tuple[np.ndarray, float]:
        if self.grasp is None:
            center, _, _ = self._object_box(scene)
            return np.array([center[0], center[1], self.grasp_height(scene)]), 0.0
        return self.grasp.pose(scene, self.obj)

    def _ref_xy(self, scene: Scene) -> np.ndarray:
        """The point of the object that is brought over the target."""
        if self.params.place_ref == "origin":
            return scene.objects[self.obj].pos[:2]
        return self._object_box(scene)[0][:2]

    def _target_point(self, scene: Scene) -> tuple[np.ndarray, float]:
        """(xy centre, bottom z) of the place target."""
        off = np.asarray(self.params.place_offset)
        if self.target_fn is not None:
            return self.target_fn(scene)
        if self.target in scene.sites:
            pos, half = scene.sites[self.target].pos, scene.site_sizes[self.target]
            if self.params.place_ref == "origin":  # the box LIBERO tests: |R| @ size (a drawer's site is turned)
                half = site_half_extents(scene, self.target)
            return pos[:2] + off, float(pos[2] - half[2])
        lo, hi = scene.aabbs[self.target]
        xy = scene.objects[self.target].pos[:2] if self.params.place_ref == "origin" else (lo[:2] + hi[:2]) / 2.0
        return xy + off, float(hi[2])

    def placed(self, scene: Scene) -> bool:
        """The goal relation already holds, by the geometry LIBERO's In/On predicates test: origin inside a
        region box (its floor 1 cm lower), or on an object (touching it, above it, within 3 cm in xy)."""
        pos = scene.objects[self.obj].pos
        if self.target in scene.sites:
            center = scene.sites[self.target].pos
            if self.relation == "in":
                half = site_half_extents(scene, self.target)
                lo, hi = center - half - np.array([0.0, 0.0, 0.01]), center + half
                return bool(np.all(pos > lo) and np.all(pos < hi))
            return False  # (On a site also needs contact with its fixture: leave it to the lowering)
        if self.target in scene.objects:
            other = scene.objects[self.target].pos
            touching = (min(self.obj, self.target), max(self.obj, self.target)) in scene.touching
            return bool(touching and pos[2] >= other[2] and xy_dist(pos, other) < 0.03)
        return False

    def holding(self, scene: Scene) -> bool:
        gap = float(scene.gripper_qpos[0] - scene.gripper_qpos[1])
        if self.grasp is not None:
            return self.grasp.holds(scene, self.obj, gap)
        return self.obj in scene.contacts and gap > 2 * self.params.min_finger_gap

    def _carry_height(self, scene: Scene) -> float:
        p = self.params
        if p.carry_clearance is None:
            return p.carry_height
        lo, hi = scene.aabbs[self.obj]
        below = scene.eef_pos[2] - lo[2]  # the held object hangs this far below the grip site
        goal_xy, _ = self._target_point(scene)
        radius = 0.5 * float(np.max(hi[:2] - lo[:2]))
        tops = obstacle_top(scene, self._ref_xy(scene), goal_xy, radius, exclude={self.obj})
        z = max(tops, float(lo[2])) + p.carry_clearance + below
        return float(min(z, scene.eef_pos[2] + p.max_lift))

    def _best_yaw(self, scene: Scene, grasp_pos: np.ndarray, grasp_yaw: float) -> float:
        """Of the equivalent yaws ``grasp_yaw + k·pi``, the one nearest the hand's; or, with `params.wrist`, the
        one that keeps the Panda's last joint furthest from its ±2.9 rad limits at the grasp and at the place
        (measured for a top-down hand: q7 ≈ 0.8 - (yaw - azimuth of the hand around the base), within 0.05)."""
        here = eef_yaw(scene.eef_mat)
        options = [grasp_yaw + k * np.pi for k in range(-2, 3)]
        if not self.params.wrist:
            return min(options, key=lambda y: abs(y - here))
        goal_xy, _ = self._target_point(scene)
        base = scene.robot_base[:2]
        azimuths = [float(np.arctan2(*(np.asarray(p)[:2] - base)[::-1])) for p in (grasp_pos, goal_xy)]

        def margin(yaw: float) -> float:
            return min(2.9 - abs(0.8 - (yaw - az)) for az in azimuths)

        # the nearest yaw that keeps 0.35 rad of margin (a far one makes the hand turn half a turn, through the
        # joint's limit when the turn goes the short way round); failing that, the one with most margin
        safe = [y for y in options if margin(y) > 0.35]
        if safe:
            return min(safe, key=lambda y: abs(y - here))
        return max(options, key=margin)

    def _slide_target(self, scene: Scene) -> np.ndarray | None:
        """Where to move the hand, at grasp height + 2 cm, so that nothing is above the object; None if clear."""
        return slide_out(scene, self.obj)

    def _place_clearance(self, scene: Scene, grasp_point: np.ndarray, yaw: float) -> float:
        """How much room the open hand would have when releasing, if it held the object at ``grasp_point``."""
        from vvlaps.policies.experts.grasps import gripper_clearance

        goal_xy, goal_bottom = self._target_point(scene)
        lo, _ = scene.aabbs[self.obj]
        ref = np.append(self._ref_xy(scene), lo[2])
        pos = np.append(goal_xy, goal_bottom + self.params.place_clearance) + (grasp_point - ref)
        return gripper_clearance(scene, pos, self._mat(scene, pos, yaw), exclude={self.obj}, rise=0.0, steps=1)

    def _open_cmd(self, scene: Scene) -> float:
        """Gripper command on the way to a grasp: open, or to the grasp's pre-shape (`RimGrasp.preshape`: half
        open into a tight spot) and then held there (a zero command keeps the Panda's fingers where they are)."""
        want = float(getattr(self.grasp, "preshape", 0.0))
        if want <= 0.0 or scene.gripper_closure > want + 0.1:
            return OPEN
        return CLOSE if scene.gripper_closure < want - 0.1 else 0.0

    def _go(self, phase: str) -> None:
        self.phase, self.chunks_in_phase = phase, 0

    def _act(self, scene: Scene, pos, gripper: float, speed: float = 1.0) -> np.ndarray:
        if self.params.integral and self.phase not in ("close", "release", "retreat", "retry", "lift"):
            pos = self.integrator.target(scene.eef_pos, pos)
        if self.params.damping and self.last_eef is not None and self.phase in ("approach", "carry", "lower"):
            # D-term: at full speed the arm carries ~4 cm of momentum per chunk, so aim short while moving fast.
            # Only then: near the target the P-servo already closes ~all of the error in one chunk, and a
            # one-chunk-late D-term there makes it oscillate by ~1 cm.
            vel = scene.eef_pos - self.last_eef
            if np.linalg.norm(vel) > 0.02:
                pos = np.asarray(pos, dtype=np.float64) - self.params.damping * vel
        return self.servo.action(scene, pos, gripper, self._mat(scene, pos), speed=speed)

    def _mat(self, scene: Scene, pos, yaw: float | None = None) -> np.ndarray:
        mat = yawed(TOP_DOWN, self.yaw if yaw is None else yaw)
        if self.params.tilt is None:
            return mat
        return reach_tilt(mat, scene.robot_base, pos, *self.params.tilt)

    # -------------------------------------------------------------- the state machine
    def __call__(self, scene: Scene, chunk_len: int) -> np.ndarray | None:
        p = self.params
        _, bottom, top = self._object_box(scene)
        eef = scene.eef_pos
        self.last_eef, self.eef_now = getattr(self, "eef_now", None), eef.copy()
        self.chunks_in_phase += 1
        if self.chunks_in_phase > p.max_phase_chunks and self.phase not in ("done", "failed"):
            self._retry()
        if self.phase in ("approach", "retry") and p.carry_clearance is not None and self.placed(scene):
            self._go("done")  # e.g. a dropped bowl that fell into the drawer anyway: no need to pick it again
        new_attempt = self.phase == "approach" and not self.chosen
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
        if self.phase in ("approach", "descend", "close"):
            # The fingers are symmetric: of the two yaws that close along the same line keep the one chosen at
            # the start of the attempt (a grasp yaw near ±90° would otherwise flip ends and spin the hand).
            if new_attempt:
                self.yaw = self._best_yaw(scene, grasp_pos, grasp_yaw)
                self.travel_z = None
                if p.carry_clearance is not None:  # fly over whatever lies between the hand and the object
                    tops = obstacle_top(scene, eef[:2], grasp_pos[:2], 0.06, exclude={self.obj})
                    self.travel_z = float(tops + p.carry_clearance + 0.015)
            self.yaw = grasp_yaw + np.pi * np.round((self.yaw - grasp_yaw) / np.pi)
        pre_z = max(top + p.approach_clearance, 0.15)
        tol = getattr(self.grasp, "tol", p.align_tol)

        if self.phase == "approach":
            off = xy_dist(eef, grasp_pos)
            if off > 2 * tol and eef[2] < pre_z - 0.03:
                return self._act(
                    scene, [eef[0], eef[1], pre_z], self._open_cmd(scene)
                )  # rise first: never sweep the table
            if self.travel_z is not None and off > 0.04 and self.travel_z > pre_z:
                if eef[2] < self.travel_z - 0.03:
                    return self._act(scene, [eef[0], eef[1], self.travel_z + 0.01], self._open_cmd(scene))
                return self._act(scene, [grasp_pos[0], grasp_pos[1], self.travel_z], self._open_cmd(scene))
            yaw_err = 0.0
            if self.grasp is not None:  # (the libero_object script never turns, and never waited for it)
                yaw_err = float(np.linalg.norm(rotation_error(scene.eef_mat, self._mat(scene, grasp_pos))))
            moving = self.last_eef is not None and float(np.linalg.norm(eef - self.last_eef)) > p.still
            shaped = self._open_cmd(scene) != CLOSE  # the fingers have reached a pre-shape, if any
            if off < tol and abs(eef[2] - pre_z) < 0.03 and yaw_err < p.yaw_tol and not moving and shaped:
                self._go("descend")
                self.z_push = 0.0
            else:
                return self._act(scene, [grasp_pos[0], grasp_pos[1], pre_z], self._open_cmd(scene))
        if self.phase == "descend":
            grasp_z, off = float(grasp_pos[2]), xy_dist(eef, grasp_pos)
            if off < 1.5 * tol and abs(eef[2] - grasp_z) < p.align_tol:
                self._go("close")
                self.closed_steps = 0
            else:
                # Go down only while centred; otherwise correct xy above the object's top, so that a finger
                # never lands on it.
                # Centred but standing still above the grasp height, touching nothing: the OSC's steady-state
                # error (up to ~1 cm in z far from the base, seen); aim lower by a growing amount.
                still = self.last_eef is not None and float(np.linalg.norm(eef - self.last_eef)) < 0.002
                if still and eef[2] - grasp_z > p.align_tol and off < 1.2 * tol and not scene.contacts:
                    self.z_push = min(self.z_push + max(0.004, float(eef[2] - grasp_z)), 0.02)
                z = grasp_z - self.z_push if off < 1.2 * tol else max(min(eef[2], pre_z), top + 0.02)
                return self._act(scene, [grasp_pos[0], grasp_pos[1], z], self._open_cmd(scene), speed=0.6)
        if self.phase == "close":
            if self.closed_steps >= p.close_steps + chunk_len:  # command saturated and fingers settled
                if self.holding(scene):
                    self._go("lift")
                    self.slide = self._slide_target(scene) if p.carry_clearance is not None else None
                    self.carry_z = self._carry_height(scene)
                else:
                    self._retry()
            else:
                if self.closed_steps == 0:
                    self.hold = grasp_pos.copy()
                self.closed_steps += chunk_len
                # Hold the grasp point itself: re-targeting the current hand position lets it drift away (the
                # libero_object script did that, and keeps doing it).
                return self._act(scene, eef.copy() if self.grasp is None else self.hold, CLOSE)
        if self.phase in ("lift", "carry", "lower") and not self.holding(scene):
            self._retry()  # dropped it
        goal_xy, goal_bottom = self._target_point(scene)
        carry_z = p.carry_height if self.carry_z is None else self.carry_z
        if self.phase == "lift" and self.slide is not None:
            # Something hangs over the object (an open drawer over a bowl next to the cabinet): slide it out
            # from under first, 1 cm up.
            if xy_dist(eef, self.slide) < 0.01:
                self.slide = None
            else:
                return self._act(scene, self.slide, CLOSE, speed=0.6)
        if self.phase == "lift":
            if eef[2] > carry_z - 0.03:
                self._go("carry")
            else:
                return self._act(scene, [eef[0], eef[1], carry_z], CLOSE)
        if self.phase == "carry":
            ref = self._ref_xy(scene)
            if xy_dist(ref, goal_xy) < p.place_tol:
                self._go("lower")
                self.last_z = None
            else:
                xy = goal_xy + (eef[:2] - ref)  # move the object, not the hand, over the target
                return self._act(scene, [xy[0], xy[1], carry_z], CLOSE)
        if self.phase == "lower":
            remaining = bottom - goal_bottom - p.place_clearance
            # Stalled: last chunk commanded a real descent but the hand barely moved, so the object already sits
            # on something above the goal's bottom (a burner plate, a rack's bars).
            stalled = p.release_on_stall and self.last_z is not None and self.last_z - eef[2] < 0.002
            self.last_z = float(eef[2])
            placed = remaining < 0 or (stalled and self.chunks_in_phase > 2)
            if placed and xy_dist(self._ref_xy(scene), goal_xy) < p.release_tol:
                self._go("release")
            else:
                xy = goal_xy + (eef[:2] - self._ref_xy(scene))
                z = eef[2] - max(remaining, 0.012)  # command at least ~1 cm: slow creeping looks like a stall
                return self._act(scene, [xy[0], xy[1], z], CLOSE, speed=0.6)
        if self.phase == "release":
            if scene.gripper_closure < 0.05:
                self._go("retreat" if p.retreat > 0 else "done")
                self.last_z = float(eef[2])
            else:
                return self._act(scene, eef, OPEN)
        if self.phase == "retreat":
            goal_z = (self.last_z or eef[2]) + p.retreat
            if eef[2] > goal_z - 0.01:
                self._go("done")
            else:
                return self._act(scene, [eef[0], eef[1], goal_z], OPEN)
        if self.phase == "retry":
            if scene.gripper_closure < 0.05 and eef[2] > pre_z - 0.03:
                self._go("approach")
                self.chosen = False
                return self._act(scene, [eef[0], eef[1], pre_z], OPEN)
            return self._act(scene, [eef[0], eef[1], pre_z], OPEN)
        if self.phase == "done":
            return None
        if self.phase == "failed":
            return None
        return self._act(scene, eef, OPEN)

    def _retry(self) -> None:
        self.retries += 1
        self.carry_z = None
        self._go("failed" if self.retries > self.params.max_retries else "retry")


__all__ = ["TOP_DOWN", "Grasp", "PickPlace", "PickPlaceParams", "eef_yaw", "obstacle_top", "site_half_extents"]
