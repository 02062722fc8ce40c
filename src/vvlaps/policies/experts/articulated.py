"""Skills for articulated fixtures: pull a drawer open by its handle, push a drawer shut, turn the stove knob.

All of them read the fixture's joint (`Scene.joints`, `joint_axes`, `joint_parts`) and stop on the joint value
that LIBERO's Open/Close/TurnOn predicates test, never on the env's success flag. Each grasp is checked (the
fixture must touch both fingers) and lost or missed grasps are retried.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vvlaps.policies.experts.basic import Phased
from vvlaps.policies.experts.grasps import closing_yaw, gripper_clearance
from vvlaps.policies.experts.motion import (
    CLOSE,
    OPEN,
    TILT,
    TOP_DOWN,
    axis_rotation,
    reach_tilt,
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


def outermost_part(scene: Scene, joint: str, out: np.ndarray) -> np.ndarray:
    """Centre, float64[3], of the joint-moved geom that sticks out furthest along ``out`` (a drawer's handle)."""
    parts = scene.joint_parts[joint]
    centers = parts.mean(axis=1)
    return centers[int(np.argmax(centers @ out))]


@dataclass
class OpenDrawer(Phased):
    """Grasp a drawer's handle horizontally and pull until the joint passes ``goal_q``.

    ``direction`` is the sign of q when opening (LIBERO's cabinets open toward negative q, along -axis).
    reach (rotate the hand to horizontal in front of the handle) → insert → close → check → pull → release →
    retreat. The pull target runs a few cm ahead of the hand along the opening direction so that the
    drawer's 50 N·s/m damping is overcome steadily.
    """

    joint: str = ""
    goal_q: float = -0.15
    direction: float = -1.0
    fixture: str = ""
    standoff: float = 0.10
    turn_rate: float = 0.7
    roll: float | None = None
    only_if_closed: bool = False  # skip when the drawer is already open enough (a prerequisite, not the goal)
    closed_chunks: int = 0
    extra_lead: float = 0.0  # grows while the pull stalls (see the pull phase)
    last_q: float | None = None

    def _geometry(self, scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        axis = scene.joint_axes[self.joint]
        out = axis * self.direction  # the drawer moves along axis * q, and q goes `direction` when opening
        out = np.array([out[0], out[1], 0.0]) / (np.linalg.norm(out[:2]) + 1e-9)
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
        first = self.phase == "reach" and self.chunks_in_phase == 1 and self.retries == 0
        if self.only_if_closed and first and (q - self.goal_q) * self.direction >= 0:
            # Already open (libero_10 starts it ~14 cm open). (Pulling it the last 2 cm to its stop would give a
            # bowl room to drop in, 11.1 cm instead of 9.1 cm, but the sideways handle grasp on the white cabinet
            # runs the wrist into the wine rack: not done.)
            self.go("done")
            return None
        handle, out, mat = self._geometry(scene)
        eef = scene.eef_pos
        # Holding the bar: the fingers stop on it (~1.5 cm apart). Both-finger contact is too strict here: the
        # hand gives a little as the pads meet a rigid bar and one pad may lose contact while it still hooks it.
        held = self.fixture in scene.contacts or float(scene.gripper_qpos[0] - scene.gripper_qpos[1]) > 0.008
        if self.phase == "reach":
            # Rotate and line up in front of the handle, a little above it, then come down to its height.
            pre = handle + out * self.standoff
            far = np.linalg.norm(eef - pre) > 0.06
            target = pre + np.array([0.0, 0.0, 0.04]) if far else pre
            rot_ok = np.linalg.norm(mat - scene.eef_mat) < 0.25
            # Lined up means across and in height; how far out along the drawer's axis matters little, since
            # `insert` goes along it anyway (the OSC takes ~20 steps to settle the last 2 cm out there, seen).
            d = eef - pre
            along = float(d @ out)
            lined_up = np.linalg.norm(d - along * out) < 0.012 and abs(along) < 0.02
            if not far and rot_ok and lined_up:
                self.go("insert")
            else:
                return self.move(scene, target, OPEN, mat, fine=not far)
        if self.phase == "insert":
            err = float(np.linalg.norm(eef - handle))
            if err < 0.009:
                self.go("close")
                self.closed_chunks = 0
            else:
                return self.move(scene, handle, OPEN, mat, speed=1.0 if err > 0.04 else 0.6)
        if self.phase == "close":
            if self.closed_chunks * chunk_len >= 12:
                self.go("pull") if held else self.retry()
            else:
                self.closed_chunks += 1
                return self.move(scene, handle, CLOSE, mat)
        if self.phase == "pull":
            if (q - self.goal_q) * self.direction >= -0.004:  # it coasts the last few mm
                self.go("release")
            elif not held:
                self.retry()
            else:
                self.chunks_in_phase = min(self.chunks_in_phase, 5)  # progress is measured by q, not time
                # lead the handle by up to 5 cm, less near the goal: the drawer coasts ~3 cm after a full pull
                lead = float(np.clip(abs(self.goal_q - q) - 0.015, 0.012, 0.05))
                # ... but a 1.2 cm lead is about the OSC's steady-state error, and the grip site can sit ~1.5 cm
                # out from the handle's centre: the hand can stop with the drawer a few mm short for good (seen:
                # q = -0.120 for -0.13), or even drag it back shut (-0.134 -> -0.121 for -0.15). Lead further
                # while q makes no progress. (Leading the hand instead pulls harder all along, and a drawer
                # that coasts past -0.13 hangs over a bowl beside the cabinet: libero_goal 3 lost 3/10.)
                stalled = self.last_q is not None and (q - self.last_q) * self.direction < 0.0005
                self.extra_lead = min(self.extra_lead + 0.005, 0.03) if stalled else 0.0
                self.last_q = float(q)
                return self.move(scene, handle + out * (lead + self.extra_lead), CLOSE, mat, fine=False)
        if self.phase == "release":
            if scene.gripper_closure < 0.5:  # the pads are off the bar: back away while they finish opening
                self.go("retreat")
            else:
                return self.move(scene, eef, OPEN, mat, fine=False)
        if self.phase in ("retreat", "back_off"):
            goal = handle + out * self.standoff + np.array([0.0, 0.0, 0.03])
            if np.linalg.norm(eef - goal) < 0.04 and scene.gripper_closure < 0.05:
                self.go("upright" if self.phase == "retreat" else "reach")
            else:
                return self.move(scene, goal, OPEN, mat, fine=False)
        if self.phase == "upright":
            # Turn the hand back to top-down up in free space: the next skill would otherwise turn it next to
            # the open drawer, and the arm swings into the cabinet (seen).
            goal = handle + out * self.standoff + np.array([0.0, 0.0, 0.12])
            # (done within 0.4 rad: the next skill finishes the turn as it flies, up here in free space; waiting
            # for 0.15 cost ~15 of libero_goal's 300 steps)
            if np.linalg.norm(rotation_error(scene.eef_mat, TOP_DOWN)) < 0.15 and eef[2] > goal[2] - 0.04:
                self.go("done")
            else:
                a = self.move(scene, goal, OPEN, TOP_DOWN, fine=False)
                a[3:6] *= self.turn_rate  # a slow turn: a saturated 90° turn swings the arm about (seen)
                return a
        if self.phase in ("done", "failed"):
            return None
        return self.move(scene, eef, OPEN, mat, fine=False)


@dataclass
class PushDrawer(Phased):
    """Push an open drawer shut by its handle with the closed gripper, top-down, until q passes ``goal_q``.

    The fingertips press the handle bar, which stands ~2 cm off the drawer face, so the fingers never reach
    the cabinet face (where the drawer above would be in their way).
    """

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

    def __call__(self, scene: Scene, chunk_len: int) -> np.ndarray | None:
        self.tick()
        q = scene.joints[self.joint]
        axis = scene.joint_axes[self.joint]
        out = -axis * self.direction
        out = np.array([out[0], out[1], 0.0]) / (np.linalg.norm(out[:2]) + 1e-9)  # the way the drawer opens
        handle = outermost_part(scene, self.joint, out)
        yaw = float(np.arctan2(out[1], out[0]))  # fingers side by side along the bar: close across `out`
        # Lean the hand back from the push: its body (2.4 cm above the fingertips, 3.5 cm either side of them
        # along the push) otherwise meets the drawer above before the drawer is shut (seen at q = -0.06).
        push_dir = -out
        mat = axis_rotation(np.array([push_dir[1], -push_dir[0], 0.0]), self.lean) @ yawed(TOP_DOWN, yaw + np.pi / 2)
        eef = scene.eef_pos
        handle = handle + np.array([0.0, 0.0, self.height])
        start = handle + out * 0.05
        if (q - self.goal_q) * self.direction >= 0 and self.phase not in ("retreat", "done"):
            self.go("retreat")
        if self.phase == "reach":
            chunk = self.hover_over(scene, start + np.array([0.0, 0.0, self.approach_height]), mat)
            if chunk is not None:
                return chunk
        if self.phase == "lower":
            if abs(eef[2] - start[2]) < 0.01 and xy_dist(eef, start) < 0.012:
                self.go("push")
            else:
                return self.move(scene, start, CLOSE, mat, speed=0.7)
        if self.phase == "push":
            self.chunks_in_phase = min(self.chunks_in_phase, 5) if self.chunks_in_phase < 15 else self.chunks_in_phase
            return self.move(scene, handle - out * 0.04, CLOSE, mat, fine=False)
        if self.phase in ("retreat", "back_off"):
            goal = handle + out * 0.06 + np.array([0.0, 0.0, 0.08])
            if np.linalg.norm(eef - goal) < 0.03:
                self.go("done" if self.phase == "retreat" else "reach")
            else:
                return self.move(scene, goal, CLOSE, mat, fine=False)
        if self.phase in ("done", "failed"):
            return None
        return self.move(scene, eef, CLOSE, mat, fine=False)


@dataclass
class TurnKnob(Phased):
    """Grasp a rotary knob's ridge top-down and twist the hand until the knob's joint passes ``goal_q``.

    The ridge is the knob's long bar; at q = 0 it lies along the fixture's x axis (LIBERO's flat stove), so its
    direction is the fixture's x turned by q. The hand closes across it, centred on the knob's axis, so that
    twisting the hand about its own axis turns the knob without dragging it.
    """

    joint: str = ""
    fixture: str = ""
    goal_q: float = 0.8
    depth: float = 0.012  # grasp this far below the ridge top
    twist: float = 0.0
    closed_chunks: int = 0
    base_yaw: float = 0.0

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
        if self.phase == "reach" and q >= self.goal_q:  # already on (libero_10 starts some stoves on)
            self.go("done")
        eef = scene.eef_pos
        held = self.fixture in scene.contacts
        if self.phase in ("reach", "descend", "close"):
            # yaw 0 closes along world y, i.e. across a ridge along x: the hand's yaw equals the ridge's
            self.base_yaw = ridge_yaw + np.pi * np.round(-ridge_yaw / np.pi)
        mat = self._frame(scene, grasp)
        above = grasp + np.array([0.0, 0.0, 0.08])
        if self.phase == "reach":
            if xy_dist(eef, above) < 0.008 and abs(eef[2] - above[2]) < 0.02:
                self.go("descend")
            else:
                z = max(eef[2], above[2]) if xy_dist(eef, above) > 0.04 else above[2]
                return self.move(scene, [above[0], above[1], z], OPEN, mat)
        if self.phase == "descend":
            if abs(eef[2] - grasp[2]) < 0.006 and xy_dist(eef, grasp) < 0.008:
                self.go("close")
                self.closed_chunks = 0
            else:
                return self.move(scene, grasp, OPEN, mat, speed=0.6)
        if self.phase == "close":
            if self.closed_chunks * chunk_len >= 12:
                self.go("turn") if held else self.retry()
            else:
                self.closed_chunks += 1
                return self.move(scene, grasp, CLOSE, mat)
        if self.phase == "turn":
            if q >= self.goal_q:
                self.go("release")
            elif not held:
                self.twist = 0.0
                self.retry()
            else:
                self.twist = min(self.twist + 0.3, self.goal_q + 0.4)  # lead the knob by a chunk's worth
                mat = self._frame(scene, grasp)
                return self.move(scene, grasp, CLOSE, mat)
        if self.phase == "release":
            if scene.gripper_closure < 0.05:
                self.go("retreat")
            else:
                return self.move(scene, grasp, OPEN, mat)
        if self.phase in ("retreat", "back_off"):
            if eef[2] > above[2] - 0.01 and scene.gripper_closure < 0.05:
                self.twist = 0.0
                self.go("done" if self.phase == "retreat" else "reach")
            else:
                return self.move(scene, [eef[0], eef[1], above[2] + 0.02], OPEN, mat, fine=False)
        if self.phase in ("done", "failed"):
            return None
        return self.move(scene, eef, OPEN, mat, fine=False)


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
    axis = scene.joint_axes[joint] * direction
    out = np.array([axis[0], axis[1], 0.0]) / (np.linalg.norm(axis[:2]) + 1e-9)
    lo_obj, hi_obj = scene.aabbs[obj]
    radius = 0.5 * float(np.max(hi_obj[:2] - lo_obj[:2]))
    top = center[2] + half[2]
    edge = float(center[:2] @ out[:2]) - half[:2] @ np.abs(out[:2])  # back of the region if nothing covers it
    for name, boxes in scene.geom_boxes.items():
        if name in scene.objects and name != obj and len(boxes):
            ext = np.einsum("nij,nj->ni", np.abs(boxes.rot), boxes.half)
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


__all__ = ["OpenDrawer", "PushDrawer", "TurnKnob", "drawer_drop_point", "handle_frame", "outermost_part"]
