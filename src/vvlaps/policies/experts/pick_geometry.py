"""What `PickPlace` reads from the scene: its settings, the grasp and place points, LIBERO's In/On test, the
carry height, and the grasp yaw that keeps the wrist clear. The phases that use them are in `pick_place.py`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vvlaps.policies.experts.basic import Phased
from vvlaps.policies.experts.geometry import (
    azimuth,
    eef_yaw,
    obstacle_top,
    quat_mat,
    site_half_extents,
    slide_out,
    wrist_margin,
)
from vvlaps.policies.experts.grasps import closing_yaw, gripper_clearance, wrap_yaw
from vvlaps.policies.experts.motion import TOP_DOWN, reach_tilt, xy_dist, yawed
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
    # --- used by the other suites; the defaults keep the libero_object behaviour -----------------------------
    carry_clearance: float | None = None  # if set, carry with the object's bottom this far above every obstacle
    slide_lift: float | None = None  # if set, carry only this far above the grasp height, under a board overhead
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
    align: bool = False  # turn an elongated object's long side along an "in" region's long side (`align_turn`)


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
class PickGeometry(Phased):
    """The settings of a pick-and-place of ``obj`` into ``target`` and the geometry it reads from the scene."""

    obj: str = field(kw_only=True)
    target: str = field(kw_only=True)
    params: PickPlaceParams = field(default_factory=PickPlaceParams)
    grasp: Grasp | None = None  # None: the libero_object grasp (box centre, yaw 0, height rule below)
    target_fn: Callable[[Scene], tuple[np.ndarray, float]] | None = None  # overrides the (xy, bottom z) target
    relation: str = "on"  # the BDDL predicate this skill makes true ("in" or "on")
    # A horizontal direction for the hand's long side (its closing axis) while it carries the object there:
    # into a drawer, along the cabinet's front edge (`carry_turn`).
    closing_along: Callable[[Scene], np.ndarray] | None = None
    yaw: float = field(default=0.0, init=False)  # the hand's yaw in this attempt
    aligned: bool = field(default=False, init=False)  # the held object was turned to fit its slot (`align_turn`)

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
        """The point of the object that is brought over the target: its body origin (what In/On test), or its box
        centre; an object turned into a slot (`align_turn`) goes by the centre of its own box, which fits the slot
        (the book's origin sits 1.2 cm off its middle: placed by it, the book met the slot's end wall)."""
        if self.aligned:
            lo, hi = scene.local_aabbs[self.obj]
            pose = scene.objects[self.obj]
            return (pose.pos + quat_mat(pose.quat) @ ((lo + hi) / 2.0))[:2]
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
        # (A pan dragged under a shelf's board: lifted by its handle, even by 1 cm, it tips and its rim catches the
        # board; 0 keeps it flat on the table.)
        if p.slide_lift is not None:
            return float(scene.eef_pos[2] + p.slide_lift)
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
        azimuths = [azimuth(scene, p) for p in (grasp_pos, goal_xy)]

        def margin(yaw: float) -> float:
            return min(wrist_margin(yaw, az) for az in azimuths)

        # the nearest yaw that keeps 0.35 rad of margin (a far one makes the hand turn half a turn, through the
        # joint's limit when the turn goes the short way round); failing that, the one with most margin
        safe = [y for y in options if margin(y) > 0.35]
        if safe:
            return min(safe, key=lambda y: abs(y - here))
        return max(options, key=margin)

    def carry_turn(self, scene: Scene) -> float:
        """How far (rad, within ±90°) to turn the hand about z after the grasp so that it closes along
        `closing_along`: a box grasped across its short side closes along the way a drawer opens, and the hand's
        21 cm long side then meets the cabinet's top over the drawer (libero_90 task 3: the butter stopped 2 cm
        above the drawer's floor for good). 0 without `closing_along`."""
        if self.closing_along is None:
            return 0.0
        return wrap_yaw(closing_yaw(self.closing_along(scene)) - self.yaw)

    def align_turn(self, scene: Scene) -> float | None:
        """How far (rad, within ±90°) to turn the held object about z so that its long side lies along the long side
        of the "in" target's region, when it would not fit across it: libero_90 task 73's book stands 45° turned
        on the desk, 11 × 2.9 cm, and the caddy's front slot is 5.7 cm deep (the book stalled on the slot's walls).
        None for round or squat objects, other relations, or with `params.align` off."""
        if not self.params.align or self.relation != "in" or self.target not in scene.sites:
            return None
        lo, hi = scene.local_aabbs[self.obj]
        size = (hi - lo)[:2]
        long_axis = int(np.argmax(size))
        half = site_half_extents(scene, self.target)[:2]
        slot = float(half.min()) < 0.03 and float(half.max()) > 2 * float(half.min())  # (a caddy's, not a basket)
        if not slot or size[long_axis] < 1.5 * size[1 - long_axis] or size[long_axis] < 2 * float(half.min()):
            return None
        world = quat_mat(scene.objects[self.obj].quat)[:, long_axis]
        obj_yaw = float(np.arctan2(world[1], world[0]))
        region_yaw = 0.0 if half[0] >= half[1] else np.pi / 2
        return wrap_yaw(region_yaw - obj_yaw)  # the object is symmetric under a half turn, like the hand

    def _slide_target(self, scene: Scene) -> np.ndarray | None:
        """Where to move the hand, at grasp height + 2 cm, so that nothing is above the object; None if clear."""
        return slide_out(scene, self.obj)

    def _place_clearance(self, scene: Scene, grasp_point: np.ndarray, yaw: float) -> float:
        """How much room the open hand would have when releasing, if it held the object at ``grasp_point``."""
        goal_xy, goal_bottom = self._target_point(scene)
        lo, _ = scene.aabbs[self.obj]
        ref = np.append(self._ref_xy(scene), lo[2])
        pos = np.append(goal_xy, goal_bottom + self.params.place_clearance) + (grasp_point - ref)
        return gripper_clearance(scene, pos, self._mat(scene, pos, yaw), exclude={self.obj}, rise=0.0, steps=1)

    def _mat(self, scene: Scene, pos, yaw: float | None = None) -> np.ndarray:
        mat = yawed(TOP_DOWN, self.yaw if yaw is None else yaw)
        if self.params.tilt is None or self.aligned:  # a lean would tip the object across its slot
            return mat
        return reach_tilt(mat, scene.robot_base, pos, *self.params.tilt)


__all__ = ["Grasp", "PickGeometry", "PickPlaceParams"]
