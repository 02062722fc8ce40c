"""Where `SlideIn` (handle_insert.py) holds a mug and takes it: the handle, the level hand's frame, the box's
opening and floor, the room the hand and the mug have along the way, and where the mug first stands."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vvlaps.policies.experts.geometry import door_panel, local_boxes, points_clearance, quat_mat, site_half_extents
from vvlaps.policies.experts.grasps import GRIPPER_POINTS, mug_body
from vvlaps.policies.experts.motion import axis_rotation
from vvlaps.sim.types import Scene


@dataclass(frozen=True)
class Handle:
    """A mug's handle in the world: the grip-site point on its outer bar, the horizontal direction it points in,
    and how far its tip lies from the mug's origin along that direction."""

    grip: np.ndarray
    out: np.ndarray
    tip: float


def mug_handle(scene: Scene, obj: str, inset: float = 0.014) -> Handle:
    """The handle of mug ``obj`` (`mug_body` finds its side). The grip site goes ``inset`` in from the tip:
    the outer bar is 0.8 cm thick and the fingertips reach 1.3 cm past the grip site, 1.6 cm short of the body's
    wall (LIBERO's white_yellow_mug, measured); at half height of the geoms that make the tip."""
    _, _, angle = mug_body(scene, obj)
    local_out = np.array([np.cos(angle), np.sin(angle), 0.0])
    pose = scene.objects[obj]
    mat = quat_mat(pose.quat)
    local_c, local_h = local_boxes(scene, obj)
    reach = local_c @ local_out + local_h @ np.abs(local_out)
    tip = float(reach.max())
    bar = reach > tip - 0.006
    z = 0.5 * (float((local_c[bar, 2] - local_h[bar, 2]).min()) + float((local_c[bar, 2] + local_h[bar, 2]).max()))
    local = local_out * (tip - inset)
    local[2] = z
    out = mat @ local_out
    out[2] = 0.0
    return Handle(grip=pose.pos + mat @ local, out=out / np.linalg.norm(out), tip=tip)


def level_mat(inward: np.ndarray, flip: bool = False) -> np.ndarray:
    """Grip-site frame of a level hand whose fingers point along the horizontal ``inward`` and close across it
    (columns: closing axis, across axis, out of the fingertips); ``flip``: the other of the two such frames (a half
    turn about the fingers' direction)."""
    z = np.array([inward[0], inward[1], 0.0]) / np.linalg.norm(inward[:2])
    x = np.array([z[1], -z[0], 0.0]) * (-1.0 if flip else 1.0)
    return np.stack([x, np.cross(z, x), z], axis=1)


def door_normal(scene: Scene, door: str, fixture: str, region: str) -> np.ndarray:
    """Horizontal unit vector into the box: of the fixture's four horizontal axes, the one nearest the normal of
    the door's panel swung shut, toward the region. The panel is the joint's largest part; shut, it lies where the
    joint angle turns it back to 0 (its box centre off the hinge's line tilts that normal by ~0.1 rad)."""
    anchor, axis = scene.joint_anchors[door], scene.joint_axes[door]
    shut = axis_rotation(axis, -scene.joints[door]) @ (door_panel(scene, door).mean(axis=0) - anchor)
    normal = np.array([-shut[1], shut[0], 0.0])
    if float(normal @ (scene.sites[region].pos - anchor - shut)) < 0:
        normal = -normal
    frame = quat_mat(scene.objects[fixture].quat)
    axes = [sign * frame[:, k] * [1.0, 1.0, 0.0] for k in (0, 1) for sign in (1.0, -1.0)]
    best = max(axes, key=lambda a: float(a @ normal) / (np.linalg.norm(a) + 1e-9))
    return best / np.linalg.norm(best)


def down_mat(level: np.ndarray) -> np.ndarray:
    """The top-down frame that closes along the level frame ``level``'s closing axis: turning from it to ``level``
    is a quarter turn about that axis, which sweeps the hand's long side nowhere (turned with a yaw as well, it
    swept into the microwave's open door)."""
    x, z = level[:, 0], np.array([0.0, 0.0, -1.0])
    return np.stack([x, np.cross(z, x), z], axis=1)


@dataclass(frozen=True)
class Opening:
    """A box's side opening, in coordinates along ``inward`` (horizontal, into the box) and ``side`` (across)."""

    inward: np.ndarray
    side: np.ndarray
    front: float  # the region's front face, along inward
    sill: float  # the front edge of the box's floor, along inward
    floor: float  # z of the floor's top
    middle: float  # the region's centre, across


def box_opening(scene: Scene, fixture: str, door: str, region: str) -> Opening:
    """The opening of ``fixture`` that its door ``door`` shuts; the floor is the highest of the box's geoms under
    the region's centre and below it."""
    inward = door_normal(scene, door, fixture, region)
    side = np.array([inward[1], -inward[0], 0.0])
    c, half = scene.sites[region].pos, site_half_extents(scene, region)
    boxes = scene.geom_boxes[fixture]
    ext = boxes.world_half()
    top = boxes.center[:, 2] + ext[:, 2]
    q = np.repeat(c[None], len(boxes.center), axis=0)
    q[:, 2] = boxes.center[:, 2]
    local = np.einsum("nji,nj->ni", boxes.rot, q - boxes.center)
    under = np.flatnonzero(np.all(np.abs(local) <= boxes.half + 1e-3, axis=1) & (top < c[2]))
    front = float(c @ inward - np.abs(half) @ np.abs(inward))
    if len(under):
        k = under[np.argmax(top[under])]
        floor, sill = float(top[k]), float(boxes.center[k] @ inward - ext[k] @ np.abs(inward))
    else:
        floor, sill = float(c[2] - half[2]), front
    return Opening(inward, side, front, sill, floor, float(c @ side))


def mug_points(scene: Scene, obj: str) -> np.ndarray:
    """A ring of points round the mug's body at its bottom and its top, relative to its origin (world axes)."""
    center, radius, _ = mug_body(scene, obj)
    mat = quat_mat(scene.objects[obj].quat)
    lo, hi = scene.local_aabbs[obj]
    a = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    ring = np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)], axis=1)
    pts = [np.column_stack([ring, np.full(len(a), z)]) for z in (lo[2] + 0.005, hi[2] - 0.005)]
    return np.concatenate(pts) @ mat.T


def room(scene: Scene, obj: str, grips: list[np.ndarray], mat: np.ndarray, mug: np.ndarray) -> float:
    """Least room of the level hand (frame ``mat``) and of the mug it holds (``mug``: points relative to the grip
    site) over the grip-site positions ``grips``, against everything but the mug."""
    g = GRIPPER_POINTS
    hand = g[:, :1] * mat[:, 0] + g[:, 1:2] * mat[:, 1] - g[:, 2:3] * mat[:, 2]
    body = np.concatenate([hand, mug])
    return min(points_clearance(scene, body + p, exclude={obj}) for p in grips)


LATERAL = np.arange(-0.08, 0.0801, 0.005)  # lateral positions tried, about the region's centre (m)


def roomiest(candidates, middle: float) -> float:
    """Of the lateral positions, the one whose ``candidates(lateral)`` room is largest (2 cm is enough), nearest the
    region's centre on a tie."""
    return float(max(LATERAL + middle, key=lambda s: min(candidates(s), 0.02) - 0.05 * abs(s - middle)))


@dataclass
class StagingPoint:
    """Where `SlideIn`'s mug first stands: on the table in front of the opening, its body ``gap`` short of the
    box's sill, at the lateral position where the level hand would hold it with most room. Nearer the robot the
    Panda's wrist, 14 cm behind a level hand's grip site, met the porcelain mug that stands 25 cm behind the white
    one (libero_10 task 9, measured). A `PickPlace` target (xy, bottom z), fixed at its first call."""

    obj: str
    fixture: str
    door: str
    region: str
    gap: float = 0.02
    point: tuple[np.ndarray, float] | None = None

    def __call__(self, scene: Scene) -> tuple[np.ndarray, float]:
        if self.point is None:
            op = box_opening(scene, self.fixture, self.door, self.region)
            handle = mug_handle(scene, self.obj)
            origin = scene.objects[self.obj].pos
            mug = mug_points(scene, self.obj)
            along = op.sill - self.gap - float((mug @ op.inward).max())
            lo, _ = scene.aabbs[self.obj]
            mat = level_mat(-handle.out)

            def grip(lateral: float) -> np.ndarray:
                o = along * op.inward + lateral * op.side
                return np.array([o[0], o[1], origin[2]]) + (handle.grip - origin)

            lateral = roomiest(lambda s: room(scene, self.obj, [grip(s)], mat, mug - (handle.grip - origin)), op.middle)
            xy = (along * op.inward + lateral * op.side)[:2]
            self.point = (xy, float(lo[2]))
        return self.point


__all__ = [
    "Handle",
    "Opening",
    "StagingPoint",
    "box_opening",
    "door_normal",
    "down_mat",
    "level_mat",
    "mug_handle",
    "mug_points",
    "room",
    "roomiest",
]
