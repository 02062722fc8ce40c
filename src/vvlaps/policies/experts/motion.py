"""Motion primitives shared by the scripted experts: OSC delta-pose servoing from privileged state."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vvlaps.sim.types import Scene

# The grip site's world orientation for a top-down grasp at yaw 0 (fingers close along world y). A wrong frame
# here spins the fingers by 90° (LIBERO_FACTS.md).
TOP_DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
OPEN, CLOSE = -1.0, 1.0


def yawed(mat: np.ndarray, yaw: float) -> np.ndarray:
    """``mat`` rotated by ``yaw`` about the world z axis."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ mat


def rotation_error(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World-frame axis-angle vector that rotates ``current`` onto ``target`` (what OSC_POSE deltas are)."""
    r = target @ current.T
    cos = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    if angle < 1e-8:
        return np.zeros(3)
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    norm = np.linalg.norm(axis)
    if norm < 1e-8:  # a half turn: any axis orthogonal to the fixed plane
        w, v = np.linalg.eigh((r + r.T) / 2.0)
        axis = v[:, np.argmax(w)]
        return axis * angle
    return axis / norm * angle


@dataclass(frozen=True)
class Servo:
    """Proportional servo in OSC_POSE action units.

    One full action moves the goal 5 cm / 0.5 rad; the arm covers ~1.1 cm per step at full action, so an error
    of ``pos_scale`` metres saturates the action and a 4-step chunk closes most of a few-cm error without
    overshoot.
    """

    pos_scale: float = 0.04  # metres of error that saturate the action
    ori_scale: float = 0.5  # radians of error that saturate the action
    max_action: float = 1.0

    def action(
        self,
        scene: Scene,
        target_pos: np.ndarray,
        gripper: float,
        target_mat: np.ndarray = TOP_DOWN,
        speed: float = 1.0,
    ) -> np.ndarray:
        dpos = np.clip((np.asarray(target_pos) - scene.eef_pos) / self.pos_scale, -1.0, 1.0) * speed
        dori = np.clip(rotation_error(scene.eef_mat, target_mat) / self.ori_scale, -1.0, 1.0)
        a = np.concatenate([dpos, dori, [gripper]])
        a[:6] = np.clip(a[:6], -self.max_action, self.max_action)
        return a


def xy_dist(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(a)[:2] - np.asarray(b)[:2]))
