"""Geometry helpers shared by the skills: region boxes as LIBERO tests them, hand yaw, obstacle heights."""

from __future__ import annotations

import numpy as np

from vvlaps.sim.types import Scene


def site_half_extents(scene: Scene, site: str) -> np.ndarray:
    """World half-extents of a BDDL region box as LIBERO's `in_box` computes them (``|R @ size|``)."""
    w, x, y, z = scene.sites[site].quat
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    return np.abs(rot @ scene.site_sizes[site])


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


__all__ = ["eef_yaw", "obstacle_top", "site_half_extents"]
