"""Geometry helpers shared by the skills: region boxes as LIBERO tests them, hand yaw, obstacle heights."""

from __future__ import annotations

import numpy as np

from vvlaps.sim.types import Scene


def quat_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a MuJoCo (w, x, y, z) quaternion."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def site_half_extents(scene: Scene, site: str) -> np.ndarray:
    """World half-extents of a BDDL region box as LIBERO's `in_box` computes them (``|R @ size|``)."""
    return np.abs(quat_mat(scene.sites[site].quat) @ scene.site_sizes[site])


def local_boxes(scene: Scene, obj: str) -> tuple[np.ndarray, np.ndarray]:
    """(centres, half extents) of ``obj``'s collision boxes in its own frame, each box's extents along that frame's
    axes (a box turned inside the object counts by its bounding extents)."""
    mat = quat_mat(scene.objects[obj].quat)
    boxes = scene.geom_boxes[obj]
    centers = (boxes.center - scene.objects[obj].pos) @ mat
    halves = np.einsum("nij,nj->ni", np.abs(np.einsum("ji,njk->nik", mat, boxes.rot)), boxes.half)
    return centers, halves


def door_panel(scene: Scene, joint: str) -> np.ndarray:
    """World AABB, [2, 3], of a hinged door's panel: the largest of the parts its joint moves."""
    parts = scene.joint_parts[joint]
    return parts[int(np.argmax(np.prod(parts[:, 1] - parts[:, 0] + 1e-4, axis=1)))]


def points_clearance(scene: Scene, pts: np.ndarray, exclude: set[str]) -> float:
    """Smallest distance (capped at 1 m) from any of the world points ``pts`` [n, 3] to any colliding geom of
    anything not in ``exclude`` (0 for a point inside one), by per-geom oriented boxes."""
    best = 1.0
    for name, boxes in scene.geom_boxes.items():
        if name in exclude or not len(boxes):
            continue
        d = pts[:, None, :] - boxes.center[None]  # every point against every box: [points, boxes, 3]
        local = np.einsum("mji,pmj->pmi", boxes.rot, d)
        out = np.linalg.norm(np.maximum(np.abs(local) - boxes.half[None], 0.0), axis=2)
        best = min(best, float(out.min()))
    return best


def wrist_margin(yaw: float, azimuth: float) -> float:
    """Room (rad) left to the Panda's last joint (limits ±2.9) for a top-down hand at ``yaw`` (unwrapped) whose
    position lies at ``azimuth`` around the robot's base: q7 ≈ 0.8 - (yaw - azimuth), measured within 0.05."""
    return 2.9 - abs(0.8 - (yaw - azimuth))


def wrist_half_turn(scene: Scene, point, yaw: float) -> bool:
    """Whether a top-down hand at ``point`` should take ``yaw`` plus a half turn (the hand is symmetric under
    one): the one that leaves the Panda's last joint more room. The other may lie through its limit from where
    the hand is (seen: libero_90 task 3, the hand stuck turned sideways 40 cm over the cabinet)."""
    az = azimuth(scene, point)
    room = [max(wrist_margin(yaw + k * np.pi, az) for k in (t - 2, t, t + 2)) for t in (0, 1)]
    return room[1] > room[0]


def azimuth(scene: Scene, point) -> float:
    """Direction (rad) of ``point`` around the robot's base."""
    d = np.asarray(point, dtype=np.float64)[:2] - scene.robot_base[:2]
    return float(np.arctan2(d[1], d[0]))


def eef_yaw(mat: np.ndarray) -> float:
    """Yaw about world z of a grip-site frame that is `TOP_DOWN` turned by that yaw."""
    return float(np.arctan2(-mat[0, 0], mat[1, 0]))


def obstacle_top(scene: Scene, start_xy, goal_xy, radius: float, exclude: set[str]) -> float:
    """Highest top of any colliding geom (not excluded) that comes within ``radius`` of the segment start→goal
    horizontally. Per-geom oriented boxes: a turned cabinet's overall box would reach far over the table."""
    a, b = np.asarray(start_xy, float), np.asarray(goal_xy, float)
    ts = np.linspace(0.0, 1.0, max(2, int(np.linalg.norm(b - a) / 0.02) + 2))
    pts = a[None] + ts[:, None] * (b - a)[None]
    top = -np.inf
    for name, boxes in scene.geom_boxes.items():
        if name in exclude or not len(boxes):
            continue
        tops = boxes.center[:, 2] + np.einsum("nj,nj->n", np.abs(boxes.rot[:, 2, :]), boxes.half)
        for p in pts:  # horizontal distance: put the point at each box's own height
            q = np.concatenate([np.repeat(p[None], len(boxes), 0), boxes.center[:, 2:]], axis=1)
            local = np.einsum("nji,nj->ni", boxes.rot, q - boxes.center)
            near = np.linalg.norm(np.maximum(np.abs(local) - boxes.half, 0.0), axis=1) < radius + 0.02
            if np.any(near):
                top = max(top, float(tops[near].max()))
    return top


def slide_out(scene: Scene, obj: str) -> np.ndarray | None:
    """Where to move the hand holding ``obj``, at its height + 2 cm, so that nothing is above the object (an open
    drawer over a bowl next to the cabinet, a cabinet top over a bowl in its drawer); None if nothing is."""
    lo, hi = scene.aabbs[obj]
    radius = 0.5 * float(np.max(hi[:2] - lo[:2]))
    eef = scene.eef_pos

    def blockers(shift: np.ndarray) -> list[np.ndarray]:
        center = (lo[:2] + hi[:2]) / 2.0 + shift
        found = []
        for name, boxes in scene.geom_boxes.items():
            if name == obj or not len(boxes):
                continue
            ext = boxes.world_half()
            above = boxes.center[:, 2] - ext[:, 2] > hi[2] + 0.002
            gap = np.maximum(np.abs(boxes.center[:, :2] - center) - ext[:, :2], 0.0)
            found += list(boxes.center[above & (np.linalg.norm(gap, axis=1) < radius + 0.01), :2])
        return found

    def wall_gaps(shift: np.ndarray) -> np.ndarray:
        # horizontal distance from the shifted object's centre to every oriented box at its own level
        center = (lo[:2] + hi[:2]) / 2.0 + shift
        gaps = []
        for name, boxes in scene.geom_boxes.items():
            if name == obj or not len(boxes):
                continue
            zext = np.einsum("nj,nj->n", np.abs(boxes.rot[:, 2, :]), boxes.half)
            level = (boxes.center[:, 2] + zext > lo[2] + 0.01) & (boxes.center[:, 2] - zext < hi[2])
            q = np.concatenate([np.repeat(center[None], len(boxes), 0), boxes.center[:, 2:]], axis=1)
            local = np.einsum("nji,nj->ni", boxes.rot, q - boxes.center)
            dist = np.linalg.norm(np.maximum(np.abs(local) - boxes.half, 0.0), axis=1)
            gaps.append(np.where(level, dist, np.inf))
        return np.concatenate(gaps) if gaps else np.zeros(0)

    over = blockers(np.zeros(2))
    if not over:
        return None
    # A slide must not drag the object into a wall beside it (a drawer's side: the rim pinch lets go).
    here = wall_gaps(np.zeros(2))

    def into_wall(shift: np.ndarray) -> bool:
        there = wall_gaps(shift)
        return bool(np.any((there < radius + 0.01) & (there < here - 0.005)))

    away = (lo[:2] + hi[:2]) / 2.0 - np.mean(over, axis=0)
    away /= np.linalg.norm(away) + 1e-9
    for dist in (0.03, 0.05, 0.07, 0.09):
        shifts = [dist * np.array([np.cos(a), np.sin(a)]) for a in np.linspace(0, 2 * np.pi, 12, endpoint=False)]
        free = [sh for sh in shifts if not blockers(sh) and not into_wall(sh)]
        if free:
            shift = max(free, key=lambda sh: float(sh @ away))  # straight out from under, not sideways
            return np.array([eef[0] + shift[0], eef[1] + shift[1], eef[2] + 0.02])
    return None


__all__ = [
    "azimuth",
    "door_panel",
    "eef_yaw",
    "local_boxes",
    "obstacle_top",
    "points_clearance",
    "quat_mat",
    "site_half_extents",
    "slide_out",
    "wrist_margin",
]
