"""Skills for drawers: pull one open by its handle, push one shut (the stove knob is `knob.py`, the door `door.py`).

Both read the drawer's joint (`Scene.joints`, `joint_axes`, `joint_parts`) and stop on the joint value that
LIBERO's Open/Close predicates test, never on the env's success flag. The handle grasp is checked (the fixture
must touch the fingers, or hold them apart) and a lost or missed grasp is retried.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import ClassVar

import numpy as np

from vvlaps.policies.experts.basic import Phased
from vvlaps.policies.experts.geometry import obstacle_top, wrist_half_turn
from vvlaps.policies.experts.grasps import closing_yaw, gripper_clearance
from vvlaps.policies.experts.motion import (
    CLOSE,
    OPEN,
    TOP_DOWN,
    axis_rotation,
    rotation_error,
    xy_dist,
    yawed,
)
from vvlaps.sim.types import Scene


def handle_frame(out: np.ndarray) -> np.ndarray:
    """Grip-site orientation for a horizontal grasp of a horizontal bar that faces ``out`` (unit, horizontal):
    the fingertips point into the fixture (-out) and close vertically, above and below the bar. A top-down
    pinch cannot work on LIBERO's cabinets: the bar stands 1.6 cm off the drawer face and a Panda finger is
    ~2.2 cm thicker than its pad.

    Built as the top-down frame that closes along ``out``, tipped 90° about the horizontal axis across ``out``:
    one quarter turn away from top-down. (The same grasp with the frame twisted a half turn about the fingers is
    a 120-180° turn from top-down; the OSC swings the arm about on such turns, into the cabinet.)
    """
    out = np.asarray(out, dtype=np.float64)
    yaw = closing_yaw(out)
    axis = np.cross(np.array([0.0, 0.0, -1.0]), -out)
    return axis_rotation(axis, np.pi / 2) @ yawed(TOP_DOWN, yaw)


def opening_direction(scene: Scene, joint: str, direction: float = -1.0) -> np.ndarray:
    """Horizontal unit vector, float64[3], along which the drawer of ``joint`` opens: it moves along axis * q,
    and q goes ``direction`` when opening (LIBERO's cabinets: negative)."""
    axis = scene.joint_axes[joint] * direction
    return np.array([axis[0], axis[1], 0.0]) / (np.linalg.norm(axis[:2]) + 1e-9)


def outermost_box(scene: Scene, joint: str, out: np.ndarray) -> np.ndarray:
    """World AABB, float64[2, 3], of the joint-moved geom that sticks out furthest along ``out`` (a drawer's
    handle)."""
    parts = scene.joint_parts[joint]
    return parts[int(np.argmax(parts.mean(axis=1) @ out))]


def outermost_part(scene: Scene, joint: str, out: np.ndarray) -> np.ndarray:
    """Centre, float64[3], of `outermost_box`."""
    return outermost_box(scene, joint, out).mean(axis=0)


class DrawerPhase(StrEnum):
    """`OpenDrawer`'s phases, in the order one chunk may pass through them."""

    REACH = "reach"  # turn the hand horizontal and line up in front of the handle
    INSERT = "insert"  # forward onto the handle
    CLOSE = "close"  # close on the bar, then check the grasp
    PULL = "pull"  # pull along the opening direction until the joint passes the goal
    RELEASE = "release"
    RETREAT = "retreat"  # back out in front of the drawer ...
    BACK_OFF = "back_off"  # (a retry: the same, then reach again)
    UPRIGHT = "upright"  # ... and turn the hand back to top-down up in free space
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class DrawerNow:
    """What `OpenDrawer` reads from one chunk's scene."""

    scene: Scene
    chunk_len: int
    q: float  # the drawer's joint
    handle: np.ndarray
    out: np.ndarray  # horizontal unit vector the drawer opens along
    mat: np.ndarray  # the grasp's hand orientation
    held: bool


@dataclass
class OpenDrawer(Phased):
    """Grasp a drawer's handle horizontally and pull until the joint passes ``goal_q``.

    ``direction`` is the sign of q when opening (LIBERO's cabinets open toward negative q, along -axis).
    reach (rotate the hand to horizontal in front of the handle) → insert → close → check → pull → release →
    retreat → upright. The pull target runs a few cm ahead of the hand along the opening direction so that the
    drawer's 50 N·s/m damping is overcome steadily.
    """

    phases: ClassVar[type[StrEnum]] = DrawerPhase
    joint: str = ""
    goal_q: float = -0.15
    direction: float = -1.0
    fixture: str = ""
    standoff: float = 0.10
    turn_rate: float = 0.7
    roll: float | None = None  # hand roll about the fingers; None: the one with most room, chosen at the start
    only_if_closed: bool = False  # skip when the drawer is already open enough (a prerequisite, not the goal)
    closed_chunks: int = field(default=0, init=False)
    extra_lead: float = field(default=0.0, init=False)  # grows while the pull stalls (see `on_pull`)
    last_q: float | None = field(default=None, init=False)

    def _geometry(self, scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = opening_direction(scene, self.joint, self.direction)
        handle = outermost_part(scene, self.joint, out)
        if self.roll is None:
            # The hand's long side runs along the closing direction, ±0.105 m: held vertically at the middle
            # drawer it reaches down onto the plate. Roll it about the fingers by the angle that leaves it most
            # room (the fingers wrap the handle, so the cabinet itself does not count).
            rolls = (0.0, 0.4, -0.4)
            room = [
                gripper_clearance(scene, handle, self._frame(out, r), exclude={self.fixture}, rise=0.0, steps=1)
                for r in rolls
            ]
            self.roll = rolls[int(np.argmax(np.minimum(room, 0.03) + 0.001 * (np.arange(3) == 0)))]
        return handle, out, self._frame(out, self.roll)

    @staticmethod
    def _frame(out: np.ndarray, roll: float) -> np.ndarray:
        return axis_rotation(-out, roll) @ handle_frame(out)

    def __call__(self, scene: Scene, chunk_len: int) -> np.ndarray | None:
        self.tick()
        q = scene.joints[self.joint]
        first = self.phase == DrawerPhase.REACH and self.chunks_in_phase == 1 and self.retries == 0
        if self.only_if_closed and first and (q - self.goal_q) * self.direction >= 0:
            # Already open (libero_10 starts it ~14 cm open). (Pulling it the last 2 cm to its stop would give a
            # bowl room to drop in, 11.1 cm instead of 9.1 cm, but the sideways handle grasp on the white cabinet
            # runs the wrist into the wine rack: not done.)
            self.go(DrawerPhase.DONE)
            return None
        handle, out, mat = self._geometry(scene)
        # Holding the bar: the fingers stop on it (~1.5 cm apart). Both-finger contact is too strict here: the
        # hand gives a little as the pads meet a rigid bar and one pad may lose contact while it still hooks it.
        held = self.fixture in scene.contacts or float(scene.gripper_qpos[0] - scene.gripper_qpos[1]) > 0.008
        return self.run_phases(DrawerNow(scene, chunk_len, q, handle, out, mat, held))

    def on_reach(self, now: DrawerNow) -> np.ndarray | None:
        # Rotate and line up in front of the handle, a little above it, then come down to its height.
        scene, eef, out = now.scene, now.scene.eef_pos, now.out
        pre = now.handle + out * self.standoff
        far = np.linalg.norm(eef - pre) > 0.06
        target = pre + np.array([0.0, 0.0, 0.04]) if far else pre
        rot_ok = np.linalg.norm(now.mat - scene.eef_mat) < 0.25
        # Lined up means across and in height; how far out along the drawer's axis matters little, since
        # `insert` goes along it anyway (the OSC takes ~20 steps to settle the last 2 cm out there, seen).
        d = eef - pre
        along = float(d @ out)
        lined_up = np.linalg.norm(d - along * out) < 0.012 and abs(along) < 0.02
        if not far and rot_ok and lined_up:
            self.go(DrawerPhase.INSERT)
            return None
        return self.move(scene, target, OPEN, now.mat, fine=not far)

    def on_insert(self, now: DrawerNow) -> np.ndarray | None:
        err = float(np.linalg.norm(now.scene.eef_pos - now.handle))
        if err < 0.009:
            self.go(DrawerPhase.CLOSE)
            self.closed_chunks = 0
            return None
        return self.move(now.scene, now.handle, OPEN, now.mat, speed=1.0 if err > 0.04 else 0.6)

    def on_close(self, now: DrawerNow) -> np.ndarray | None:
        if self.closed_chunks * now.chunk_len >= 12:
            self.go(DrawerPhase.PULL) if now.held else self.retry()
            return None
        self.closed_chunks += 1
        return self.move(now.scene, now.handle, CLOSE, now.mat)

    def on_pull(self, now: DrawerNow) -> np.ndarray | None:
        q = now.q
        if (q - self.goal_q) * self.direction >= -0.004:  # it coasts the last few mm
            self.go(DrawerPhase.RELEASE)
            return None
        if not now.held:
            self.retry()
            return None
        self.chunks_in_phase = min(self.chunks_in_phase, 5)  # progress is measured by q, not time
        # lead the handle by up to 5 cm, less near the goal: the drawer coasts ~3 cm after a full pull
        lead = float(np.clip(abs(self.goal_q - q) - 0.015, 0.012, 0.05))
        # ... but a 1.2 cm lead is about the OSC's steady-state error, and the grip site can sit ~1.5 cm out
        # from the handle's centre: the hand can stop with the drawer a few mm short for good (seen: q = -0.120
        # for -0.13), or even drag it back shut (-0.134 -> -0.121 for -0.15). Lead further while q makes no
        # progress. (Leading the hand instead pulls harder all along, and a drawer that coasts past -0.13 hangs
        # over a bowl beside the cabinet: libero_goal 3 lost 3/10.)
        stalled = self.last_q is not None and (q - self.last_q) * self.direction < 0.0005
        self.extra_lead = min(self.extra_lead + 0.005, 0.03) if stalled else 0.0
        self.last_q = float(q)
        return self.move(now.scene, now.handle + now.out * (lead + self.extra_lead), CLOSE, now.mat, fine=False)

    def on_release(self, now: DrawerNow) -> np.ndarray | None:
        if now.scene.gripper_closure < 0.5:  # the pads are off the bar: back away while they finish opening
            self.go(DrawerPhase.RETREAT)
            return None
        return self.move(now.scene, now.scene.eef_pos, OPEN, now.mat, fine=False)

    def on_retreat(self, now: DrawerNow) -> np.ndarray | None:
        goal = now.handle + now.out * self.standoff + np.array([0.0, 0.0, 0.03])
        if np.linalg.norm(now.scene.eef_pos - goal) < 0.04 and now.scene.gripper_closure < 0.05:
            self.go(DrawerPhase.UPRIGHT if self.phase == DrawerPhase.RETREAT else DrawerPhase.REACH)
            return None
        return self.move(now.scene, goal, OPEN, now.mat, fine=False)

    on_back_off = on_retreat  # then reach again

    def on_upright(self, now: DrawerNow) -> np.ndarray | None:
        # Turn the hand back to top-down up in free space: the next skill would otherwise turn it next to the
        # open drawer, and the arm swings into the cabinet (seen).
        scene = now.scene
        goal = now.handle + now.out * self.standoff + np.array([0.0, 0.0, 0.12])
        # (done within 0.4 rad: the next skill finishes the turn as it flies, up here in free space; waiting for
        # 0.15 cost ~15 of libero_goal's 300 steps)
        if np.linalg.norm(rotation_error(scene.eef_mat, TOP_DOWN)) < 0.15 and scene.eef_pos[2] > goal[2] - 0.04:
            self.go(DrawerPhase.DONE)
            return None
        a = self.move(scene, goal, OPEN, TOP_DOWN, fine=False)
        a[3:6] *= self.turn_rate  # a slow turn: a saturated 90° turn swings the arm about (seen)
        return a

    def idle(self, now: DrawerNow) -> np.ndarray:
        return self.move(now.scene, now.scene.eef_pos, OPEN, now.mat, fine=False)


class ShutPhase(StrEnum):
    """`PushDrawer`'s phases, in the order one chunk may pass through them."""

    REACH = "reach"  # fly over the push's start point
    LOWER = "lower"  # down in front of the handle
    PUSH = "push"
    RETREAT = "retreat"  # shut: up and away
    BACK_OFF = "back_off"  # (a retry: the same, then reach again)
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class ShutNow:
    """What `PushDrawer` reads from one chunk's scene."""

    scene: Scene
    handle: np.ndarray  # the point pressed on
    out: np.ndarray  # horizontal unit vector the drawer opens along
    mat: np.ndarray


@dataclass
class PushDrawer(Phased):
    """Push an open drawer shut by its handle with the closed gripper, top-down, until q passes ``goal_q``.

    The fingertips press the handle bar, which stands ~2 cm off the drawer face, so the fingers never reach
    the cabinet face (where the drawer above would be in their way).
    """

    phases: ClassVar[type[StrEnum]] = ShutPhase
    joint: str = ""
    goal_q: float = 0.005
    direction: float = 1.0  # sign of q when closing
    approach_height: float = 0.08
    lean: float = 0.8
    # Press this far above the bar's centre. At the centre the leaned hand ends up wedged between the table (its
    # back edge) and the face of the drawer above, 1-2 mm short of shut (white cabinet, libero_10 task 3: q stops
    # at -0.0013, and LIBERO wants q > 0); 5 mm up it shuts (seeds 1-4: q = +0.0002..0.0006), 1-2 cm up the
    # hand meets the drawer above sooner.
    height: float = 0.005
    fixture: str = ""  # the cabinet, not an obstacle in front of its own handle
    # Press the drawer's face beside the bar when something stands in front of the bar: a bowl beside libero_90's
    # white cabinet reaches 5 mm over the bottom drawer's bar and stops the fingers coming down (task 22, seeds
    # 0, 2, 3). Pressing higher instead meets the drawer above: the bottom drawer's face ends ~1 cm over its bar.
    offsets: tuple[float, ...] = (0.0, 0.045, -0.045, 0.075, -0.075)
    offset: float | None = field(default=None, init=False)
    half_turn: bool | None = field(default=None, init=False)  # the push yaw plus a half turn (chosen once)

    def __call__(self, scene: Scene, chunk_len: int) -> np.ndarray | None:
        self.tick()
        q = scene.joints[self.joint]
        out = opening_direction(scene, self.joint, -self.direction)  # (`direction`: q's sign when closing)
        handle = outermost_part(scene, self.joint, out)
        if self.offset is None:
            self.offset = self._clear_offset(scene, handle, out)
        handle = handle + np.array([-out[1], out[0], 0.0]) * self.offset
        yaw = float(np.arctan2(out[1], out[0])) + np.pi / 2  # fingers side by side along the bar
        if self.half_turn is None:
            self.half_turn = wrist_half_turn(scene, handle, yaw)
        yaw += np.pi if self.half_turn else 0.0
        # Lean the hand back from the push: its body (2.4 cm above the fingertips, 3.5 cm either side of them
        # along the push) otherwise meets the drawer above before the drawer is shut (seen at q = -0.06).
        push_dir = -out
        mat = axis_rotation(np.array([push_dir[1], -push_dir[0], 0.0]), self.lean) @ yawed(TOP_DOWN, yaw)
        handle = handle + np.array([0.0, 0.0, self.height])
        if (q - self.goal_q) * self.direction >= 0 and self.phase not in (ShutPhase.RETREAT, ShutPhase.DONE):
            self.go(ShutPhase.RETREAT)
        return self.run_phases(ShutNow(scene, handle, out, mat))

    def _clear_offset(self, scene: Scene, handle: np.ndarray, out: np.ndarray) -> float:
        """The first of `offsets` along the bar where nothing within 2 cm of the fingers' way down and in stands
        higher than 1.5 cm under the bar; failing that, the one with the lowest obstacle."""
        across = np.array([-out[1], out[0], 0.0])
        exclude = {self.fixture} if self.fixture else set()

        def top(off: float) -> float:
            at = handle + across * off
            return obstacle_top(scene, (at + out * 0.05)[:2], at[:2], 0.0, exclude)

        tops = [top(o) for o in self.offsets]
        clear = [o for o, t in zip(self.offsets, tops, strict=True) if t < handle[2] - 0.015]
        return clear[0] if clear else self.offsets[int(np.argmin(tops))]

    def _start(self, now: ShutNow) -> np.ndarray:
        return now.handle + now.out * 0.05

    def on_reach(self, now: ShutNow) -> np.ndarray | None:
        return self.hover_over(now.scene, self._start(now) + np.array([0.0, 0.0, self.approach_height]), now.mat)

    def on_lower(self, now: ShutNow) -> np.ndarray | None:
        eef, start = now.scene.eef_pos, self._start(now)
        if abs(eef[2] - start[2]) < 0.01 and xy_dist(eef, start) < 0.012:
            self.go(ShutPhase.PUSH)
            return None
        return self.move(now.scene, start, CLOSE, now.mat, speed=0.7)

    def on_push(self, now: ShutNow) -> np.ndarray:
        self.chunks_in_phase = min(self.chunks_in_phase, 5) if self.chunks_in_phase < 15 else self.chunks_in_phase
        return self.move(now.scene, now.handle - now.out * 0.04, CLOSE, now.mat, fine=False)

    def on_retreat(self, now: ShutNow) -> np.ndarray | None:
        goal = now.handle + now.out * 0.06 + np.array([0.0, 0.0, 0.08])
        if np.linalg.norm(now.scene.eef_pos - goal) < 0.03:
            self.go(ShutPhase.DONE if self.phase == ShutPhase.RETREAT else ShutPhase.REACH)
            return None
        return self.move(now.scene, goal, CLOSE, now.mat, fine=False)

    on_back_off = on_retreat  # then reach again

    def idle(self, now: ShutNow) -> np.ndarray:
        return self.move(now.scene, now.scene.eef_pos, CLOSE, now.mat, fine=False)


def drawer_drop_point(
    scene: Scene, region: str, joint: str, obj: str, direction: float = -1.0, margin: float = 0.005
) -> tuple[np.ndarray, float]:
    """(xy, bottom z) at which to let ``obj`` down into the open drawer of ``region``.

    The region box (LIBERO's In test) reaches back under the cabinet's top; the object has to come down in
    front of the top's edge, so it is centred one radius (plus ``margin``) out from that edge, along the way the
    drawer opens, and across on the region's centre line.
    """
    from vvlaps.policies.experts.geometry import site_half_extents

    center = scene.sites[region].pos
    half = site_half_extents(scene, region)
    out = opening_direction(scene, joint, direction)
    lo_obj, hi_obj = scene.aabbs[obj]
    radius = 0.5 * float(np.max(hi_obj[:2] - lo_obj[:2]))
    top = center[2] + half[2]
    edge = float(center[:2] @ out[:2]) - half[:2] @ np.abs(out[:2])  # back of the region if nothing covers it
    for name, boxes in scene.geom_boxes.items():
        if name in scene.objects and name != obj and len(boxes):
            ext = boxes.world_half()
            over = (boxes.center[:, 2] - ext[:, 2] > top - 0.006) & (boxes.center[:, 2] - ext[:, 2] < top + 0.05)
            inside = np.all(np.abs(boxes.center[:, :2] - center[:2]) < ext[:, :2] + half[:2], axis=1)
            for c, e in zip(boxes.center[over & inside], ext[over & inside], strict=True):
                edge = max(edge, float(c[:2] @ out[:2] + e[:2] @ np.abs(out[:2])))
    # The drawer's front panel is ~2.9 cm behind its handle bar (measured on LIBERO's cabinets): centre the
    # object in the gap between the covering edge and that panel, but never closer than a radius to the edge.
    handle = outermost_part(scene, joint, out)
    front = float(handle[:2] @ out[:2]) - 0.029
    along = max(edge + radius + margin, 0.5 * (edge + front))
    across = center[:2] - out[:2] * float(center[:2] @ out[:2])
    return across + out[:2] * along, float(center[2] - half[2])


__all__ = [
    "DrawerPhase",
    "OpenDrawer",
    "PushDrawer",
    "ShutPhase",
    "drawer_drop_point",
    "handle_frame",
    "opening_direction",
    "outermost_box",
    "outermost_part",
]
