"""Motion primitives shared by the scripted experts: OSC delta-pose servoing from privileged state."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vvlaps.sim.types import Scene

# The grip site's world orientation for a top-down grasp at yaw 0 (fingers close along world y). A wrong frame
# here spins the fingers by 90° (docs/libero.md).
TOP_DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
OPEN, CLOSE = -1.0, 1.0


def yawed(mat: np.ndarray, yaw: float) -> np.ndarray:
    """``mat`` rotated by ``yaw`` about the world z axis."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ mat


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` about the unit ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def axis_rotation_of(vec: np.ndarray) -> np.ndarray:
    """Rotation by the axis-angle vector ``vec`` (what `rotation_error` returns)."""
    angle = float(np.linalg.norm(vec))
    return np.eye(3) if angle < 1e-9 else axis_rotation(vec / angle, angle)


def reach_tilt(
    mat: np.ndarray, base: np.ndarray, target: np.ndarray, near: float, far: float, gain: float, limit: float
) -> np.ndarray:
    """``mat`` leaned about the horizontal axis across the base→target direction, by an angle that depends on
    the target's horizontal distance from the robot's base.

    Far (beyond ``far``) the fingertips lean away from the robot: a top-down Panda runs out of elbow (joint 4 at
    its limit) ~0.75 m out, and before that the OSC settles 1-3 cm short; leaning 0.3-0.5 rad moves the wrist
    back and reaches 0.86 m to within 2 mm. Near (inside ``near``) they lean toward it: with the elbow folded
    (the stove knob, 0.33 m from the base, 3 cm above its height) a top-down hand oscillates by ±2 cm for
    seconds, and leaning 0.4 rad settles it to 1 mm (all measured). ``gain`` rad per metre, capped at ``limit``.
    """
    u = np.asarray(target, dtype=np.float64)[:2] - np.asarray(base)[:2]
    dist = float(np.linalg.norm(u))
    angle = float(np.clip((dist - far) * gain, 0.0, limit) + np.clip((dist - near) * gain, -limit, 0.0))
    if angle == 0.0 or dist < 1e-6:
        return mat
    u /= dist
    return axis_rotation(np.array([u[1], -u[0], 0.0]), angle) @ mat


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


@dataclass
class Integrator:
    """Integral term on the horizontal part of a `Servo` target: removes its steady-state error.

    robosuite's OSC pulls the arm toward its reset posture in the null space, and far from the robot (x ≳ 0.1 m
    on the kitchen tables) that leaves a P-servo ~1 cm short of its target whatever the gain (measured: the hand
    settles at +1.1 cm x, +0.8 cm z). Near the target the xy error is summed into an offset added to the
    target. Only xy: a descent's target is below the hand on purpose, and summing that would push it down.
    """

    gain: float = 0.3  # fraction of the current error added per call (per chunk)
    window: float = 0.02  # integrate only this close to the target (big moves say nothing about the bias)
    limit: float = 0.025
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def target(self, eef: np.ndarray, target: np.ndarray, integrate: bool = True) -> np.ndarray:
        target = np.asarray(target, dtype=np.float64)
        err = target[:2] - eef[:2]
        if integrate and np.linalg.norm(err) < self.window:
            self.offset[:2] = np.clip(self.offset[:2] + self.gain * err, -self.limit, self.limit)
        return target + self.offset


# (near, far, gain, limit) for `reach_tilt`, as the table-top skills use it
TILT = (0.5, 0.65, 2.5, 0.45)


def xy_dist(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(a)[:2] - np.asarray(b)[:2]))
