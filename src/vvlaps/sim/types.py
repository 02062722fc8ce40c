"""The records and the protocol at the simulator boundary.

A `Simulator` owns one env. Search code only ever talks to it through `snapshot`/`restore`/`step_chunk`/
`observe`, so another simulator is one new file.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np

from vvlaps.sim.state import SimState
from vvlaps.sim.suites import TaskSpec

AGENTVIEW = "agentview"
WRIST = "robot0_eye_in_hand"
RenderMode = Literal["exact", "fast"]


@dataclass(frozen=True)
class CameraSpec:
    """A camera a policy looks through, and the resolution it wants (render cost is resolution-independent)."""

    name: str
    height: int = 128
    width: int = 128


DEFAULT_CAMERAS: tuple[CameraSpec, ...] = (CameraSpec(AGENTVIEW), CameraSpec(WRIST))


@dataclass(frozen=True)
class Pose:
    pos: np.ndarray  # float64[3], world frame
    quat: np.ndarray  # float64[4], (w, x, y, z) as MuJoCo stores it


@dataclass(frozen=True)
class Boxes:
    """Oriented boxes in the world: centres float64[n, 3], rotations float64[n, 3, 3] (box axes as columns),
    half-extents float64[n, 3]."""

    center: np.ndarray
    rot: np.ndarray
    half: np.ndarray

    def __len__(self) -> int:
        return len(self.center)

    def world_half(self) -> np.ndarray:
        """float64[n, 3]: half-extents of each box's world-axis-aligned bounding box."""
        return np.einsum("nij,nj->ni", np.abs(self.rot), self.half)


@dataclass(frozen=True)
class Scene:
    """Privileged state for scripted experts: where things are, not what the cameras see.

    Attributes:
        objects: pose of every BDDL object and fixture body, by BDDL name.
        sites: pose of every BDDL region site (e.g. ``basket_1_contain_region``).
        site_sizes: half-extents of those sites, float64[3].
        joints: qpos of every articulated fixture joint (drawers, knobs, doors), by MuJoCo joint name.
        aabbs: world-frame box [low, high] (float64[2, 3]) around each object's colliding geoms.
        eef_pos / eef_mat: the grip site in the world, float64[3] / float64[3, 3].
        gripper_qpos: the two finger joint positions.
        gripper_action: the Panda gripper's integrated command, float64[2]: [+1, −1] open … [−1, +1] closed.
        contacts: names of BDDL objects currently touching both fingers.
        local_aabbs: each object's colliding-geom box in its own body frame, float64[2, 3] (with the object's quat
            this is an oriented box: what a grasp yaw needs when a box is turned on the table).
        joint_axes / joint_anchors: each such joint's world axis (unit) and a world point on it.
        joint_parts: world AABBs, float64[n, 2, 3], of the colliding geoms that the joint moves (a drawer's
            box and handle, a door's panel and handle, a knob's ridge), one row per geom.
        touching: pairs of BDDL objects / fixtures in contact, each as a sorted (name, name) tuple.
        robot_base: world position of the robot's base body (reach heuristics).
        geom_boxes: the oriented boxes of each object's and fixture's colliding geoms (an articulated fixture's
            overall AABB hides its open drawer and the space under its top; a turned cabinet's thin walls have fat
            AABBs, hence oriented boxes).
    """

    objects: Mapping[str, Pose]
    sites: Mapping[str, Pose]
    site_sizes: Mapping[str, np.ndarray]
    joints: Mapping[str, float]
    aabbs: Mapping[str, np.ndarray]
    eef_pos: np.ndarray
    eef_mat: np.ndarray
    gripper_qpos: np.ndarray
    gripper_action: np.ndarray
    contacts: frozenset[str]
    local_aabbs: Mapping[str, np.ndarray] = field(default_factory=dict)
    joint_axes: Mapping[str, np.ndarray] = field(default_factory=dict)
    joint_anchors: Mapping[str, np.ndarray] = field(default_factory=dict)
    joint_parts: Mapping[str, np.ndarray] = field(default_factory=dict)
    touching: frozenset[tuple[str, str]] = frozenset()
    geom_boxes: Mapping[str, Boxes] = field(default_factory=dict)
    robot_base: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def gripper_closure(self) -> float:
        """0 when the gripper command is fully open, 1 when fully closed (it moves 0.125 per control step)."""
        return float((1.0 - self.gripper_action[0]) / 2.0)


@dataclass(frozen=True)
class Observation:
    """What a policy sees at one decision point.

    Attributes:
        images: camera name -> uint8[H, W, 3], already rotated 180° as LIBERO policies expect.
        ee_pos: end-effector position, float64[3].
        ee_axis_angle: end-effector orientation as an axis-angle vector, float64[3] (LIBERO's ``ee_states``).
        gripper_qpos: finger joint positions, float64[2] (LIBERO's ``gripper_states``).
        joint_pos: arm joint positions, float64[7] (LIBERO's ``joint_states``).
        state: the snapshot this observation was taken in.
        scene: privileged state, only when asked for (scripted experts).
    """

    images: Mapping[str, np.ndarray]
    ee_pos: np.ndarray
    ee_axis_angle: np.ndarray
    gripper_qpos: np.ndarray
    joint_pos: np.ndarray
    state: SimState
    scene: Scene | None = None

    @property
    def proprio(self) -> np.ndarray:
        """float32[8]: ee position, ee axis-angle, gripper fingers (the proprio Octo/LIBERO models use)."""
        return np.concatenate([self.ee_pos, self.ee_axis_angle, self.gripper_qpos]).astype(np.float32)


@dataclass(frozen=True)
class StepResult:
    """The outcome of `step_chunk`.

    Attributes:
        steps: actions actually executed (a chunk stops early at success or at the step limit).
        success: the task's goal holds after the last executed action.
        done: success, or the episode's step limit is reached; stepping further raises.
        reward: LIBERO's sparse reward after the last action (1.0 on success).
    """

    steps: int
    success: bool
    done: bool
    reward: float


@runtime_checkable
class Simulator(Protocol):
    """One simulated copy of one task. All methods are deterministic given the state."""

    task: TaskSpec

    def reset(self, init_state_id: int) -> SimState: ...

    def snapshot(self) -> SimState: ...

    def restore(self, state: SimState) -> None: ...

    def step_chunk(self, actions: np.ndarray) -> StepResult: ...

    def observe(self, cameras: Sequence[CameraSpec] = DEFAULT_CAMERAS, privileged: bool = False) -> Observation: ...

    @property
    def episode_steps(self) -> int: ...

    @property
    def done(self) -> bool: ...

    def close(self) -> None: ...
