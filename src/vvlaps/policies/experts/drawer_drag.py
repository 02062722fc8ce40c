"""Open a drawer by a friction drag on its handle bar's top, and push what its open slab would hang over out of
the way first.

`OpenDrawer` grasps the handle bar horizontally: the hand turns a quarter turn there and back, ~34 chunks of
libero_goal's 75 (task 3, seeded resets 0-19). A top drawer has nothing above its bar, so the closed fingertips
can come down on the bar's top, press, and pull the drawer out by friction, with the hand top-down all along:
~19 chunks (same resets; the drawer follows the hand, q -0.127 for -0.13). The chunks saved pay for `clear_of_drawer`'s
push, which the grasp version had no time for (successes took 256-292 of the 300 steps).

A bottom drawer's bar has the middle drawer's bar 5.3 cm over it, so no top-down hand comes down on it, and no
grasp fits (`docs/design.md`). `LevelDrag` slides the level hand in between the two bars instead, its closed fingers
pointing at the drawer's face, and drags the drawer out by the fingers' lower face on the bar's top.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import ClassVar

import numpy as np

from vvlaps.policies.experts.articulated import opening_direction, outermost_box
from vvlaps.policies.experts.basic import Phased
from vvlaps.policies.experts.geometry import wrist_half_turn
from vvlaps.policies.experts.grasps import FINGER_HALF_DEPTH, TIP_PAST_SITE
from vvlaps.policies.experts.handle_geometry import level_mat
from vvlaps.policies.experts.motion import CLOSE, TOP_DOWN, axis_rotation, rotation_error, xy_dist, yawed
from vvlaps.sim.types import Scene


class DragPhase(StrEnum):
    """`DragDrawer`'s phases, in the order one chunk may pass through them."""

    REACH = "reach"  # fly over the bar, a little out from it
    LOWER = "lower"  # the closed fingertips down onto the bar's top
    PULL = "pull"  # press and pull along the opening direction
    RETREAT = "retreat"  # open enough: straight up (the drawer coasts ~3 mm more)
    BACK_OFF = "back_off"  # (a retry: the same, then reach again)
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class DragNow:
    """What `DragDrawer` reads from one chunk's scene."""

    scene: Scene
    q: float
    bar: np.ndarray  # centre of the handle bar
    top: float  # height of the bar's top
    out: np.ndarray  # horizontal unit vector the drawer opens along
    mat: np.ndarray


@dataclass
class DragDrawer(Phased):
    """Drag a drawer open by its handle bar's top with the closed, top-down hand until q passes ``goal_q``.

    Only for a drawer with free space above its bar (a top drawer): below another drawer's bar the hand cannot
    come down (libero_90 task 6, `docs/design.md`). ``direction`` is the sign of q when opening.
    """

    phases: ClassVar[type[StrEnum]] = DragPhase
    joint: str = ""
    goal_q: float = -0.13
    direction: float = -1.0
    press: float = 0.02  # pull target this far below the bar's top: the OSC then presses with a few newtons
    lead: float = 0.03  # ... and this far ahead of the bar along the opening, less near the goal
    coast: float = 0.01  # stop pulling this short of the goal: the drawer coasts on (0.004: -0.154 for -0.13)
    only_if_closed: bool = False  # skip when it is already open enough (a prerequisite, not the goal)
    max_phase_chunks: int = 40
    half_turn: bool | None = field(default=None, init=False)  # the drag yaw plus a half turn (chosen once)

    def __call__(self, scene: Scene, chunk_len: int) -> np.ndarray | None:
        self.tick()
        q = scene.joints[self.joint]
        opened = (q - self.goal_q) * self.direction
        if self.only_if_closed and self.phase == DragPhase.REACH and self.retries == 0 and opened >= 0:
            self.go(DragPhase.DONE)
            return None
        out = opening_direction(scene, self.joint, self.direction)
        box = outermost_box(scene, self.joint, out)
        bar, top = box.mean(axis=0), float(box[1][2])
        yaw = float(np.arctan2(out[1], out[0])) + np.pi / 2  # the fingers side by side across the bar
        if self.half_turn is None:
            self.half_turn = wrist_half_turn(scene, bar, yaw)
        mat = yawed(TOP_DOWN, yaw + (np.pi if self.half_turn else 0.0))
        if opened >= -self.coast and self.phase in (DragPhase.REACH, DragPhase.LOWER, DragPhase.PULL):
            self.go(DragPhase.RETREAT)
        return self.run_phases(DragNow(scene, q, bar, top, out, mat))

    def on_reach(self, now: DragNow) -> np.ndarray | None:
        eef, above = now.scene.eef_pos, np.array([now.bar[0], now.bar[1], now.top + 0.05]) + now.out * 0.05
        if xy_dist(eef, above) < 0.015 and eef[2] > now.top + 0.03:
            self.go(DragPhase.LOWER)
            return None
        # up first, then over: from low beside the drawer (after a push) the fingers came in under the bar's top
        # and pulled at its front face (seen: q stuck at 0)
        z = max(eef[2], above[2]) if xy_dist(eef, above) > 0.05 else above[2]
        xy = above[:2] if eef[2] > now.top + 0.02 else eef[:2]
        return self.move(now.scene, [xy[0], xy[1], z], CLOSE, now.mat, fine=False)

    def on_lower(self, now: DragNow) -> np.ndarray | None:
        z, over = now.scene.eef_pos[2], xy_dist(now.scene.eef_pos, now.bar) < 0.012
        # on the bar (the grip site ~1 cm above the fingertips), or stopped a little higher after a while
        if over and (z < now.top + 0.016 or (self.chunks_in_phase > 4 and z < now.top + 0.03)):
            self.go(DragPhase.PULL)
            return None
        return self.move(now.scene, [now.bar[0], now.bar[1], now.top + 0.005], CLOSE, now.mat, speed=0.5)

    def on_pull(self, now: DragNow) -> np.ndarray | None:
        eef = now.scene.eef_pos
        if eef[2] > now.top + 0.035 or xy_dist(eef, now.bar) > 0.04:  # slipped off the bar
            self.retry()
            return None
        self.chunks_in_phase = min(self.chunks_in_phase, 5)  # progress is measured by q, not time
        t = now.bar + now.out * float(np.clip(abs(self.goal_q - now.q), 0.008, self.lead))
        return self.move(now.scene, [t[0], t[1], now.top - self.press], CLOSE, now.mat, fine=False)

    def on_retreat(self, now: DragNow) -> np.ndarray | None:
        eef = now.scene.eef_pos
        if eef[2] > now.top + 0.08:
            self.go(DragPhase.DONE if self.phase == DragPhase.RETREAT else DragPhase.REACH)
            return None
        return self.move(now.scene, [eef[0], eef[1], now.top + 0.10], CLOSE, now.mat, fine=False)

    on_back_off = on_retreat  # then reach again

    def idle(self, now: DragNow) -> np.ndarray:
        return self.move(now.scene, now.scene.eef_pos, CLOSE, now.mat, fine=False)


class LevelPhase(StrEnum):
    """`LevelDrag`'s phases, in the order one chunk may pass through them."""

    TURN = "turn"  # turn the hand level high up, over the stand-off point (nothing to sweep into there)
    REACH = "reach"  # down to the stand-off point: in front of the bar, the fingertips clear of it
    INSERT = "insert"  # in along the face's normal, the fingers just over the bar's top, under the bar above
    LOWER = "lower"  # the fingers' lower face down onto the bar's top
    PULL = "pull"  # press and pull along the opening direction
    RETREAT = "retreat"  # open enough: back out along the opening
    BACK_OFF = "back_off"  # (a retry: the same, then turn and reach again)
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class LevelNow:
    """What `LevelDrag` reads from one chunk's scene: the grip site's place on the bar, where the fingers' lower
    face lies on the bar's back top edge and the fingertips reach 6 mm past it."""

    scene: Scene
    q: float
    on_bar: np.ndarray
    top: float
    out: np.ndarray
    mat: np.ndarray


@dataclass
class LevelDrag(Phased):
    """Drag a drawer open by its handle bar's top with the level, closed hand, fingers pointing at the drawer's
    face (closing across the bar, so the hand's 21 cm long side lies along it), until q passes ``goal_q``.

    For a drawer with another drawer's bar right above its own (a bottom drawer): the fingers, 2.7 cm thick, slide
    in between the two bars, and the hand stays out in front of the cabinet. libero_90 task 6 (open the bottom
    drawer): 0/50 with every grasp tried (`docs/design.md`), 50/50 with this on seeded resets 0-49 and 50-99, ~85
    steps of 400. ``pitch`` tips the fingers down (rad) so that the wrist passes higher over what stands in front
    of the drawer (the black bowl, ~14 cm out).
    """

    phases: ClassVar[type[StrEnum]] = LevelPhase
    joint: str = ""
    goal_q: float = -0.15
    direction: float = -1.0
    pitch: float = 0.25
    press: float = 0.02  # pull target this far below the bar: the OSC then presses with a few newtons
    lead: float = 0.03  # ... and this far ahead of it along the opening, less near the goal
    coast: float = 0.005  # stop pulling this short of the goal
    standoff: float = 0.06  # the reach point this far out in front of the bar ...
    clear: float = 0.012  # ... and this far over the place on the bar (the insert too)
    max_phase_chunks: int = 30
    _before_retreat: ClassVar[tuple[LevelPhase, ...]] = tuple(LevelPhase)[:5]  # turn ... pull

    def __call__(self, scene: Scene, chunk_len: int) -> np.ndarray | None:
        self.tick()
        q = scene.joints[self.joint]
        out = opening_direction(scene, self.joint, self.direction)
        box = outermost_box(scene, self.joint, out)
        top, centre = float(box[1][2]), box.mean(axis=0)
        level = level_mat(-out)
        mat = axis_rotation(level[:, 0], self.pitch) @ level
        if mat[2, 2] > level[2, 2]:  # the other way about the closing axis tips the fingers down
            mat = axis_rotation(level[:, 0], -self.pitch) @ level
        tip, below = mat[:, 2], mat[:, 1] if mat[2, 1] < 0 else -mat[:, 1]
        edge = centre - out * float((centre - box[0]) @ np.abs(out))  # the bar's back, at its top
        edge[2] = top
        on_bar = edge - below * FINGER_HALF_DEPTH - tip * (TIP_PAST_SITE - 0.006)
        if (q - self.goal_q) * self.direction >= -self.coast and self.phase in self._before_retreat:
            self.go(LevelPhase.RETREAT)
        return self.run_phases(LevelNow(scene, q, on_bar, top, out, mat))

    def _standoff(self, now: LevelNow) -> np.ndarray:
        return now.on_bar + now.out * self.standoff + np.array([0.0, 0.0, self.clear])

    def on_turn(self, now: LevelNow) -> np.ndarray | None:
        eef, start = now.scene.eef_pos, self._standoff(now)
        turned = float(np.linalg.norm(rotation_error(now.scene.eef_mat, now.mat))) < 0.15
        if turned and xy_dist(eef, start) < 0.02:
            self.go(LevelPhase.REACH)
            return None
        return self.move(now.scene, [start[0], start[1], max(start[2] + 0.12, eef[2])], CLOSE, now.mat, fine=False)

    def on_reach(self, now: LevelNow) -> np.ndarray | None:
        start = self._standoff(now)
        if np.linalg.norm(now.scene.eef_pos - start) < 0.012:
            self.go(LevelPhase.INSERT)
            return None
        return self.move(now.scene, start, CLOSE, now.mat)

    def on_insert(self, now: LevelNow) -> np.ndarray | None:
        over = now.on_bar + np.array([0.0, 0.0, self.clear])
        if float((now.scene.eef_pos - over) @ now.out) < 0.006:
            self.go(LevelPhase.LOWER)
            return None
        return self.move(now.scene, over, CLOSE, now.mat, speed=0.6)

    def on_lower(self, now: LevelNow) -> np.ndarray | None:
        z = now.scene.eef_pos[2]
        # on the bar, or stopped a little higher after a while (the bar holds the fingers up)
        if z < now.on_bar[2] + 0.004 or (self.chunks_in_phase > 4 and z < now.on_bar[2] + 0.01):
            self.go(LevelPhase.PULL)
            return None
        return self.move(now.scene, now.on_bar - [0.0, 0.0, 0.01], CLOSE, now.mat, speed=0.5)

    def on_pull(self, now: LevelNow) -> np.ndarray | None:
        eef = now.scene.eef_pos
        if eef[2] > now.on_bar[2] + 0.025 or abs(float((eef - now.on_bar) @ now.out)) > 0.04:  # off the bar
            self.retry()
            return None
        self.chunks_in_phase = min(self.chunks_in_phase, 5)  # progress is measured by q, not time
        t = now.on_bar + now.out * float(np.clip(abs(self.goal_q - now.q), 0.008, self.lead))
        t[2] = now.on_bar[2] - self.press
        return self.move(now.scene, t, CLOSE, now.mat, fine=False)

    def on_retreat(self, now: LevelNow) -> np.ndarray | None:
        eef = now.scene.eef_pos
        if float((eef - now.on_bar) @ now.out) > 0.08 or eef[2] > now.top + 0.1:
            self.go(LevelPhase.DONE if self.phase == LevelPhase.RETREAT else LevelPhase.TURN)
            return None
        back = eef + now.out * 0.05 + np.array([0.0, 0.0, 0.02])
        return self.move(now.scene, back, CLOSE, now.mat, fine=False)

    on_back_off = on_retreat  # then turn and reach again

    def idle(self, now: LevelNow) -> np.ndarray:
        return self.move(now.scene, now.scene.eef_pos, CLOSE, now.mat, fine=False)


def clear_of_drawer(
    joint: str, obj: str, goal_q: float, direction: float = -1.0, margin: float = 0.01, least: float = 0.005
) -> Callable[[Scene], np.ndarray | None]:
    """A `Push` goal: where ``obj`` must stand so that the drawer, opened to ``goal_q``, does not hang over it.

    The drawer's parts whose extent across the opening overlaps the object's are moved out to ``goal_q``; the
    object goes out along the opening until its near edge is ``margin`` beyond their front. None: the slab
    reaches less than ``least`` over the object's edge (a push costs ~10 chunks).
    Measured on libero_goal task 3 (the bowl beside the wooden cabinet): the rim grasp came down with the bowl's
    edge up to ~0.3 cm under the open slab's front, and met the slab from 1.7 cm under it.
    """

    def goal(scene: Scene) -> np.ndarray | None:
        out = opening_direction(scene, joint, direction)[:2]
        across = np.array([-out[1], out[0]])
        shift = scene.joint_axes[joint] * (goal_q - scene.joints[joint])
        lo, hi = scene.aabbs[obj]
        obj_xy = _corners(lo, hi)
        o_along, o_across = obj_xy @ out, obj_xy @ across
        front = -np.inf
        for part_lo, part_hi in scene.joint_parts[joint]:
            xy = _corners(part_lo + shift, part_hi + shift)
            p_across = xy @ across
            if p_across.max() > o_across.min() and p_across.min() < o_across.max():
                front = max(front, float((xy @ out).max()))
        under = front - float(o_along.min())  # how far the slab will reach over the object's edge
        if not np.isfinite(under) or under < least:
            return None
        return scene.objects[obj].pos[:2] + out * (under + margin)

    return goal


def _corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The four horizontal corners, [4, 2], of a world box."""
    return np.array([[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]])


__all__ = ["DragDrawer", "DragPhase", "LevelDrag", "LevelPhase", "clear_of_drawer"]
