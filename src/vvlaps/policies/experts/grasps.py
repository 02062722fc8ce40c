"""Grasp strategies for `PickPlace`: where the fingers close on an object, and how to tell that they hold it.

All grasps are top-down (the grip-site frame `TOP_DOWN` turned by a yaw about world z). The Panda opens to ~7.6 cm
between the pads; a pad reaches ~1 cm below the grip site and a finger's box reaches ~7 cm out from the grip
site's centre line along the closing direction (measured), which is why a grasp checks the space around it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vvlaps.policies.experts.geometry import local_boxes, points_clearance, quat_mat
from vvlaps.policies.experts.motion import TOP_DOWN, yawed
from vvlaps.sim.types import Scene

Orient = Callable[[np.ndarray, float], np.ndarray]  # (grip position, yaw) -> grip-site orientation
Room = Callable[[np.ndarray, float], float]  # (grip position, yaw) -> clearance of the hand at the place

MAX_OPENING = 0.074  # widest object the pads can close across, with a little play
# The Panda's finger, measured on robosuite's collision mesh: how far the fingertips reach past the grip site, and
# the finger's half thickness across the hand (a level hand's vertical).
TIP_PAST_SITE = 0.013
FINGER_HALF_DEPTH = 0.0136
# A bowl whose axis leans more than this (rad) is held at its rim's highest point. libero_spatial task 5's bowl rests
# 12.1° tilted on the ramekin: held on its tilt axis, where the wall stays vertical, it slipped out on the lift,
# 2-3 times until the step limit, in 16 of seeded resets 0-49 and 9 of 50-99; at the high side 0 and 1 (at the
# low side 7 of 0-49). libero_spatial's other bowls lean at most 1.3° (seeded resets 0-4, measured).
TILTED = 0.1


def wrap_yaw(yaw: float) -> float:
    """The gripper is symmetric under a half turn: map a yaw into [-pi/2, pi/2)."""
    return float((yaw + np.pi / 2) % np.pi - np.pi / 2)


def closing_yaw(direction: np.ndarray) -> float:
    """Gripper yaw whose fingers close along the horizontal ``direction`` (yaw 0 closes along world y)."""
    return wrap_yaw(float(np.arctan2(direction[1], direction[0])) - np.pi / 2)


def _gripper_points(closed: bool = False, half: bool = False) -> np.ndarray:
    """Sample points of the Panda gripper in its own frame (x: closing direction, y: across, z: up from the
    grip site), from its collision geoms (measured): the hand spans ±0.105 m along the closing direction and
    0.024-0.126 m above the grip site; the open fingers 0.032-0.068 m out and -0.013-0.049 m up, the closed
    ones meet on the centre line. ``half``: the fingers half closed (`HALF_OPEN`), 2 cm further in."""
    hand = [(a, b, c) for a in np.linspace(-0.1, 0.1, 9) for b in (-0.03, 0.0, 0.03) for c in (0.03, 0.08, 0.125)]
    out = (0.01,) if closed else (0.016, 0.044) if half else (0.036, 0.064)
    fingers = [(s * a, b, c) for s in (-1, 1) for a in out for b in (-0.01, 0.01) for c in (-0.01, 0.02, 0.045)]
    return np.array(hand + fingers, dtype=np.float64)


GRIPPER_POINTS = _gripper_points()
CLOSED_POINTS = _gripper_points(closed=True)
HALF_POINTS = _gripper_points(half=True)
# Gripper closure (`Scene.gripper_closure`) that leaves the pads ~4 cm apart: the Panda's command moves 0.5 a chunk,
# so one closing chunk from open reaches it exactly, and a zero command holds it.
HALF_OPEN = 0.5


def gripper_clearance(
    scene: Scene,
    pos: np.ndarray,
    mat: np.ndarray,
    exclude: set[str],
    rise: float = 0.08,
    steps: int = 3,
    closed: bool = False,
    half: bool = False,
) -> float:
    """Smallest distance from the open gripper (grip-site frame ``mat``: x closes, z points out of the
    fingertips), at the grasp pose and on the way down to it from ``rise`` above, to any colliding geom of
    anything not excluded (0 when it cuts one); ``closed``/``half``: the fingers closed or half open. Per-geom
    oriented boxes: a cabinet's overall box would hide its
    open drawer, and a turned cabinet's thin walls have fat axis-aligned boxes."""
    g = CLOSED_POINTS if closed else HALF_POINTS if half else GRIPPER_POINTS
    pts = g[:, :1] * mat[:, 0] + g[:, 1:2] * mat[:, 1] - g[:, 2:3] * mat[:, 2]
    pts = np.concatenate([pts + np.asarray(pos) + [0.0, 0.0, dz] for dz in np.linspace(0.0, rise, steps)])
    return points_clearance(scene, pts, exclude)


def top_down(pos: np.ndarray, yaw: float) -> np.ndarray:
    """The default orientation callback: `TOP_DOWN` turned by ``yaw``."""
    return yawed(TOP_DOWN, yaw)


@dataclass
class BoxGrasp:
    """Close across the narrower horizontal side of the object's own (oriented) box, at its centre.

    Heights follow the libero_object rule: flat things at half height (not below ``floor_margin`` above the
    bottom), tall things ``top_depth`` below the top. ``along`` forces the closing axis ("x"/"y" of the object
    frame) for objects whose narrow side is not the one to hold.
    """

    floor_margin: float = 0.012
    top_depth: float = 0.035
    min_gap: float = 0.004
    along: str | None = None
    shift: tuple[float, float] = (0.0, 0.0)  # grasp point offset in the object frame (e.g. off a handle)

    def choose(self, scene: Scene, obj: str, orient: Orient = top_down, place: Room | None = None) -> None:
        pass

    def _axes(self, scene: Scene, obj: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        mat = quat_mat(scene.objects[obj].quat)
        lo, hi = scene.local_aabbs[obj]
        return mat, lo, hi

    def pose(self, scene: Scene, obj: str) -> tuple[np.ndarray, float]:
        mat, lo, hi = self._axes(scene, obj)
        size = hi - lo
        local_c = (lo + hi) / 2.0
        local_c[:2] += np.asarray(self.shift)
        world_c = scene.objects[obj].pos + mat @ local_c
        axis = self.along or ("x" if size[0] < size[1] else "y")
        direction = mat[:, 0] if axis == "x" else mat[:, 1]
        wlo, whi = scene.aabbs[obj]
        bottom, top = float(wlo[2]), float(whi[2])
        z = max(
            bottom + self.floor_margin,
            (bottom + top) / 2 if top - bottom < 2 * self.top_depth else top - self.top_depth,
        )
        return np.array([world_c[0], world_c[1], z]), closing_yaw(direction)

    def holds(self, scene: Scene, obj: str, gap: float) -> bool:
        return obj in scene.contacts and gap > self.min_gap


@dataclass
class RimGrasp:
    """Pinch the wall of a bowl (or a mug) at its rim, the fingers closing radially.

    The rim point is chosen once per attempt among ``n`` angles: the wall must be near vertical there, the outer
    finger needs free space, and points facing the robot (-x) are preferred because the arm reaches them without
    twisting. A bowl tilted more than `TILTED` is held where its rim stands highest instead. ``radius`` is the wall's
    distance from the object's axis at grasp height, ``depth`` how far below the rim top the pads close.
    """

    radius: float = 0.049
    depth: float = 0.016  # pads at the top 1.2 cm slip off the slanted wall; deeper, the inner finger hits the base
    min_gap: float = 0.0005
    tol: float = 0.012  # xy alignment needed before descending: the pads straddle a thin wall with cm to spare
    n: int = 16
    avoid: tuple[float, ...] = ()  # local angles (rad) to stay away from (a mug's handle)
    local_angle: float | None = None
    # Descend with the fingers half open (`HALF_OPEN`) when the open hand has less room than this at every rim
    # point: a bowl in a drawer leaves the open outer finger ≤ 2 mm from the drawer's wall (measured), and the
    # pads only need to straddle a ~5 mm wall.
    narrow_below: float = 0.006
    preshape: float = 0.0  # gripper closure to descend with, chosen with the rim point (0: fully open)

    def _rim(self, scene: Scene, obj: str, angle: float) -> tuple[np.ndarray, np.ndarray]:
        mat = quat_mat(scene.objects[obj].quat)
        lo, hi = scene.local_aabbs[obj]
        c = (lo + hi) / 2.0
        radial = np.array([np.cos(angle), np.sin(angle), 0.0])
        local = np.array([c[0], c[1], hi[2] - self.depth]) + self.radius * radial
        return scene.objects[obj].pos + mat @ local, mat @ radial

    def choose(self, scene: Scene, obj: str, orient: Orient = top_down, place: Room | None = None) -> None:
        self.local_angle, space = self._choose(scene, obj, orient, place, half=False)
        self.preshape = 0.0
        if space < self.narrow_below:
            # (the hand's own box is sampled coarsely: a tie here still frees the fingers, which is what touches)
            angle, half_space = self._choose(scene, obj, orient, place, half=True)
            if half_space >= space:
                self.local_angle, self.preshape = angle, HALF_OPEN

    def _choose(self, scene: Scene, obj: str, orient: Orient, place: Room | None, half: bool) -> tuple[float, float]:
        """(best local rim angle, the hand's room there) for the open or half-open hand."""
        best, best_score, best_space = 0.0, -np.inf, 0.0
        hand_yaw = float(np.arctan2(-scene.eef_mat[0, 0], scene.eef_mat[1, 0]))
        tilted = float(quat_mat(scene.objects[obj].quat)[2, 2]) < np.cos(TILTED)
        # upright: the flattest wall, a little for the height; tilted: the rim's height outweighs the rest
        flat_gain, height_gain = (0.0, 200.0) if tilted else (3.0, 2.0)
        for k in range(self.n):
            a = 2 * np.pi * k / self.n
            if any(abs(np.angle(np.exp(1j * (a - b)))) < 1.0 for b in self.avoid):
                continue
            point, radial = self._rim(scene, obj, a)
            flat = np.linalg.norm(radial[:2])
            if flat < 0.8:  # the wall leans more than ~35 degrees here
                continue
            # The gripper goes straight down to the rim: it must miss everything but this bowl (the cabinet
            # top over a drawer, a neighbour, the cabinet's side when the hand is turned along it).
            space = gripper_clearance(scene, point, orient(point, closing_yaw(radial)), exclude={obj}, half=half)
            if place is not None:  # ... and it must fit where the bowl goes (under a cabinet top, say)
                space = min(space, place(point, closing_yaw(radial)))
            facing = -radial[0] / flat  # +1 when the point faces the robot
            turn = abs(wrap_yaw(closing_yaw(radial) - hand_yaw))  # how far the hand must turn
            reach = float(np.linalg.norm(point[:2] - scene.robot_base[:2]))  # top-down grasps fail beyond ~0.8 m
            score = (
                flat_gain * flat
                + 8.0 * min(space, 0.03)
                - 200.0 * max(self.narrow_below - space, 0.0)  # a hand that would touch outweighs facing and turn
                + 0.3 * facing
                + height_gain * point[2]
                - 0.2 * turn
                - 10.0 * max(reach - 0.7, 0.0)
            )
            if score > best_score:
                best, best_score, best_space = a, score, space
        return best, best_space

    def pose(self, scene: Scene, obj: str) -> tuple[np.ndarray, float]:
        if self.local_angle is None:
            self.choose(scene, obj)
        point, radial = self._rim(scene, obj, float(self.local_angle))
        return point, closing_yaw(radial)

    def holds(self, scene: Scene, obj: str, gap: float) -> bool:
        return obj in scene.contacts and gap > self.min_gap


def mug_body(scene: Scene, obj: str) -> tuple[np.ndarray, float, float]:
    """(local xy of the body's axis, its outer radius, the local angle the handle points at) of mug ``obj``: the
    body's diameter is the box's narrow horizontal side, and the handle is at the end of the long side whose
    outermost geoms are narrow across (a handle bar) rather than wide (a wall)."""
    lo, hi = scene.local_aabbs[obj]
    size = hi - lo
    long_axis = 0 if size[0] >= size[1] else 1
    radius = 0.5 * float(size[1 - long_axis])
    local_c, local_h = local_boxes(scene, obj)
    widths = []
    for end, sign in ((lo[long_axis], -1.0), (hi[long_axis], 1.0)):
        near = np.abs(local_c[:, long_axis] + sign * local_h[:, long_axis] - end) < 0.006
        widths.append(float(np.max(local_h[near, 1 - long_axis])) if np.any(near) else 0.0)
    handle_sign = -1.0 if widths[0] < widths[1] else 1.0  # the narrow end holds the handle
    center = (lo[:2] + hi[:2]) / 2.0
    body_end = hi[long_axis] if handle_sign < 0 else lo[long_axis]
    center[long_axis] = body_end + handle_sign * radius
    handle_angle = float(np.arctan2(*(np.eye(2)[long_axis] * handle_sign)[::-1]))
    return center, radius, handle_angle


@dataclass
class MugGrasp(RimGrasp):
    """`RimGrasp` on a mug: the body is a circle at one end of the object's box (the handle sticks out of the
    other), so the rim is centred on the body, not on the box, and the handle's side is left alone.

    The body's outer diameter is the box's narrow horizontal side; the handle is at the end of the long side
    whose outermost geoms are narrow across (a handle bar) rather than wide (a wall).
    """

    inset: float = 0.008  # grasp this far inside the outer wall
    depth: float = 0.015
    body: tuple[float, float, float] | None = None  # local (x, y) of the body axis, and its outer radius

    def choose(self, scene: Scene, obj: str, orient: Orient = top_down, place: Room | None = None) -> None:
        center, radius, handle = mug_body(scene, obj)
        self.body = (float(center[0]), float(center[1]), radius)
        self.radius = radius - self.inset
        self.avoid = (handle,)
        super().choose(scene, obj, orient, place)

    def _rim(self, scene: Scene, obj: str, angle: float) -> tuple[np.ndarray, np.ndarray]:
        if self.body is None:
            center, radius, _ = mug_body(scene, obj)
            self.body = (float(center[0]), float(center[1]), radius)
        mat = quat_mat(scene.objects[obj].quat)
        _, hi = scene.local_aabbs[obj]
        radial = np.array([np.cos(angle), np.sin(angle), 0.0])
        local = np.array([self.body[0], self.body[1], hi[2] - self.depth]) + self.radius * radial
        return scene.objects[obj].pos + mat @ local, mat @ radial


__all__ = [
    "FINGER_HALF_DEPTH",
    "HALF_OPEN",
    "MAX_OPENING",
    "TIP_PAST_SITE",
    "BoxGrasp",
    "MugGrasp",
    "RimGrasp",
    "closing_yaw",
    "gripper_clearance",
    "mug_body",
    "quat_mat",
    "wrap_yaw",
]
