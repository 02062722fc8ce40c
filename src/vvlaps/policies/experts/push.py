"""Push an object across the table with the closed gripper, along an L-shaped path that misses the others.

Used for flat things too wide to grasp (a 13.7 cm plate: the Panda opens 7.6 cm, and a pinch of its slanted
5 mm rim squeezes out). The fingertips push at a few mm above the table, behind the object's centre along the
current push direction; the hand re-positions (up, over, down) whenever it falls out of line or the path turns.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import ClassVar

import numpy as np

from vvlaps.policies.experts.basic import Phased
from vvlaps.policies.experts.geometry import wrist_half_turn
from vvlaps.policies.experts.grasps import TIP_PAST_SITE, gripper_clearance
from vvlaps.policies.experts.motion import CLOSE, TOP_DOWN, axis_rotation, xy_dist, yawed
from vvlaps.sim.types import Scene

TURNS = (0.0, np.pi / 2)  # hand yaw relative to the push: broad side of the fingers facing it, or edge-on


def disc_clearance(scene: Scene, center: np.ndarray, radius: float, exclude: set[str]) -> float:
    """Horizontal gap between a disc and the nearest other object's box (fixtures too), negative on overlap."""
    best = 1.0
    for name, (lo, hi) in scene.aabbs.items():
        if name in exclude or not np.any(hi - lo) or name not in scene.objects:
            continue
        d = np.maximum(np.maximum(lo[:2] - center[:2], center[:2] - hi[:2]), 0.0)
        best = min(best, float(np.linalg.norm(d)) - radius)
    return best


class PushPhase(StrEnum):
    """`Push`'s phases, in the order one chunk may pass through them."""

    REACH = "reach"  # over the contact point behind the object (again at each turn of the path)
    BACK_OFF = "back_off"  # (a retry: the same)
    LOWER = "lower"
    PUSH = "push"  # toward the current waypoint, steering the push line through the object's centre
    RETREAT = "retreat"  # in the region: up
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class PushNow:
    """What `Push` reads from one chunk's scene."""

    scene: Scene
    pos: np.ndarray  # the object's origin
    to_goal: np.ndarray  # xy from it to the current waypoint
    direction: np.ndarray  # ... as a unit vector
    radius: float  # the object's
    contact: np.ndarray  # xy of the fingertips, just behind the object
    z: float  # grip-site height while pushing
    mat: np.ndarray


@dataclass
class Push(Phased):
    """Push ``obj`` until its origin is inside region ``target`` (a BDDL site), e.g. (On plate_1 <region>), or
    within ``goal_tol`` of the point ``goal_fn`` gives at the first chunk (None there: nothing to push)."""

    phases: ClassVar[type[StrEnum]] = PushPhase
    obj: str = ""
    target: str = ""
    goal_fn: Callable[[Scene], np.ndarray | None] | None = None
    goal_tol: float = 0.006
    margin: float = 0.012  # aim this far inside the region's edges
    height: float = 0.002  # fingertip height above the object's bottom (a plate's rim slopes down to the table)
    lead: float = 0.012  # push target this far past the contact point (the hand presses, not touches)
    lean: float = 0.45  # rad the hand leans toward the push
    max_phase_chunks: int = 30
    waypoints: list[np.ndarray] = field(default_factory=list, init=False)  # planned at the first chunk
    goal: np.ndarray | None = field(default=None, init=False)  # goal_fn's point
    line: np.ndarray | None = field(default=None, init=False)  # ... and the unit vector to it, planned
    half_turn: bool | None = field(default=None, init=False)  # a push to a point: its yaw plus a half turn
    leg: int = field(default=0, init=False)
    turns: list[float] = field(default_factory=list, init=False)

    def _radius(self, scene: Scene) -> float:
        lo, hi = scene.aabbs[self.obj]
        return 0.5 * float(np.max(hi[:2] - lo[:2]))

    def _best_goal(self, scene: Scene, radius: float) -> np.ndarray:
        """The point inside ``target`` with most room around the object's disc, the centre preferred."""
        site, half = scene.sites[self.target].pos[:2], scene.site_sizes[self.target][:2]
        best_goal, best_room = site.copy(), -np.inf
        for fx in np.linspace(-1, 1, 5):
            for fy in np.linspace(-1, 1, 5):
                g = site + np.array([fx, fy]) * np.maximum(half - self.margin, 0.0)
                room = min(disc_clearance(scene, g, radius, {self.obj}), 0.03) - 0.01 * float(np.hypot(fx, fy))
                if room > best_room:
                    best_goal, best_room = g, room
        return best_goal

    def _plan(self, scene: Scene) -> None:
        """Goal point inside the region with most room; then the L-path (or straight line) that keeps the
        object's disc furthest from everything else."""
        start = scene.objects[self.obj].pos[:2].copy()
        radius = self._radius(scene)
        if self.goal is not None:  # a short push out of the way: straight (a dogleg alone is 8 cm)
            best_goal = self.goal
            paths = [[best_goal]]
            self.line = (best_goal - start) / (np.linalg.norm(best_goal - start) + 1e-9)
        else:
            best_goal = self._best_goal(scene, radius)
            paths = [[best_goal], [np.array([start[0], best_goal[1]]), best_goal]]
            paths.append([np.array([best_goal[0], start[1]]), best_goal])
            # doglegs: a short first push in any direction, then straight to the goal
            paths += [
                [start + 0.08 * np.array([np.cos(a), np.sin(a)]), best_goal] for a in np.linspace(0, 2 * np.pi, 8, 0)
            ]
        z = float(scene.aabbs[self.obj][0][2]) + self.height + TIP_PAST_SITE

        def path_room(path: list[np.ndarray]) -> tuple[float, list[float]]:
            pts, prev, hand, turns = [], start, 1.0, []
            for w in path:
                pts += [prev + t * (w - prev) for t in np.linspace(0, 1, 8)]
                d = (w - prev) / (np.linalg.norm(w - prev) + 1e-9)
                # room for the closed hand where each leg starts, lowered behind the object: the hand is
                # 21 cm long, so of its two yaws take the one that fits
                contact = np.append(prev - d * (radius + 0.012), z)
                rooms = [gripper_clearance(scene, contact, self._frame(d, t), {self.obj}, closed=True) for t in TURNS]
                turns.append(TURNS[int(np.argmax(rooms))])
                hand = min(hand, max(rooms))
                prev = w
            length = sum(float(np.linalg.norm(b - a)) for a, b in zip([start, *path[:-1]], path, strict=True))
            disc = min(disc_clearance(scene, p, radius, {self.obj}) for p in pts)
            return min(disc, 0.03) + 2.0 * min(hand, 0.015) - 0.005 * len(path) - 0.05 * length, turns

        scored = [(path_room(path), path) for path in paths]
        (_, self.turns), self.waypoints = max(scored, key=lambda item: item[0][0])
        self.leg = 0

    def _frame(self, direction: np.ndarray, turn: float = 0.0) -> np.ndarray:
        """The fingers' broad side faces the push, and the hand leans forward over the object: its body (~7 cm
        across, 2.4 cm above the fingertips) then clears what lies behind the contact point (the cabinet's
        handles, when the plate is pushed off it)."""
        yaw = float(np.arctan2(direction[1], direction[0])) + turn
        return axis_rotation(np.array([direction[1], -direction[0], 0.0]), -self.lean) @ yawed(TOP_DOWN, yaw)

    def _in_region(self, scene: Scene) -> bool:
        pos = scene.objects[self.obj].pos
        if self.goal is not None:  # reached or passed, along the push (further out of the way is no harm)
            return float((pos[:2] - self.goal) @ self.line) > -self.goal_tol
        site, half = scene.sites[self.target].pos, scene.site_sizes[self.target]
        return bool(np.all(np.abs(pos[:2] - site[:2]) < half[:2] - 0.004))

    def __call__(self, scene: Scene, chunk_len: int) -> np.ndarray | None:
        self.tick()
        if not self.waypoints:
            if self.goal_fn is not None:
                self.goal = self.goal_fn(scene)
                if self.goal is None:
                    self.go(PushPhase.DONE)
                    return None
            self._plan(scene)
        pos = scene.objects[self.obj].pos
        lo, _ = scene.aabbs[self.obj]
        if self._in_region(scene) and self.phase not in (PushPhase.RETREAT, PushPhase.DONE):
            self.go(PushPhase.RETREAT)
        goal = self.waypoints[min(self.leg, len(self.waypoints) - 1)]
        if xy_dist(pos, goal) < 0.012 and self.leg < len(self.waypoints) - 1:
            self.leg += 1
            self.go(PushPhase.REACH)  # the path turns: go round to the other side
            goal = self.waypoints[self.leg]
        to_goal = goal - pos[:2]
        # A push to a point keeps its planned line: past the goal, the line to it turns round and so did the hand.
        direction = to_goal / (np.linalg.norm(to_goal) + 1e-9) if self.line is None else self.line
        radius = self._radius(scene)
        contact = pos[:2] - direction * (radius + 0.012)  # fingertips just behind the object
        z = float(lo[2]) + self.height + TIP_PAST_SITE  # grip site above the fingertips
        turn = self.turns[min(self.leg, len(self.turns) - 1)]
        if self.goal is not None and self.half_turn is None:
            # the same hand a half turn about its fingers: pushing the bowl out from the wooden cabinet (+y), the
            # other yaw drove the Panda's last joint to its limit and the arm wandered off over the cabinet
            self.half_turn = wrist_half_turn(scene, contact, float(np.arctan2(direction[1], direction[0])) + turn)
        mat = self._frame(direction, turn + (np.pi if self.half_turn else 0.0))
        return self.run_phases(PushNow(scene, pos, to_goal, direction, radius, contact, z, mat))

    def on_reach(self, now: PushNow) -> np.ndarray | None:
        eef, contact = now.scene.eef_pos, now.contact
        above = np.array([contact[0], contact[1], now.z + 0.08])
        if xy_dist(eef, above) < 0.012:
            self.go(PushPhase.LOWER)
            return None
        high = max(eef[2], above[2]) if xy_dist(eef, above) > 0.04 else above[2]
        return self.move(now.scene, [above[0], above[1], high], CLOSE, now.mat)

    on_back_off = on_reach

    def on_lower(self, now: PushNow) -> np.ndarray | None:
        if abs(now.scene.eef_pos[2] - now.z) < 0.008:
            self.go(PushPhase.PUSH)
            return None
        return self.move(now.scene, [now.contact[0], now.contact[1], now.z], CLOSE, now.mat, speed=0.7)

    def on_push(self, now: PushNow) -> np.ndarray | None:
        eef, pos, direction = now.scene.eef_pos, now.pos, now.direction
        # Out of line (the object turned or slid sideways): go round again.
        behind = pos[:2] - eef[:2]
        lateral = abs(behind[0] * direction[1] - behind[1] * direction[0])
        if lateral > 0.025 or float(behind @ direction) < 0.0:
            self.retry()
            return None
        self.chunks_in_phase = min(self.chunks_in_phase, 10)
        remaining = float(np.linalg.norm(now.to_goal))
        step = min(remaining + self.lead, 0.04)
        # steer: aim the push line back through the object's centre
        correction = (pos[:2] - direction * (now.radius + 0.012)) - eef[:2]
        correction -= direction * float(correction @ direction)
        tgt = eef[:2] + direction * step + correction
        # (aim 5 mm low: the servo settles ~8 mm high, and the table stops the fingers anyway)
        return self.move(now.scene, [tgt[0], tgt[1], now.z - 0.005], CLOSE, now.mat, speed=0.6, fine=False)

    def on_retreat(self, now: PushNow) -> np.ndarray | None:
        eef = now.scene.eef_pos
        if eef[2] > now.z + 0.07:
            self.go(PushPhase.DONE)
            return None
        return self.move(now.scene, [eef[0], eef[1], now.z + 0.1], CLOSE, now.mat, fine=False)

    def idle(self, now: PushNow) -> np.ndarray:
        return self.move(now.scene, now.scene.eef_pos, CLOSE, now.mat, fine=False)


__all__ = ["Push", "PushPhase", "disc_clearance"]
