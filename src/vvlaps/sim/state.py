"""`SimState`: everything a LIBERO env needs to replay bit-exactly (see docs/libero.md).

`env.get_sim_state()` (time, qpos, qvel) alone diverges after one chunk. Exact replay also needs the solver's
warm start, the actuator controls, the Panda gripper's integrated command, the OSC controller's goals and the
env's counters. LIBERO also places fixtures by writing ``model.body_pos``/``body_quat`` at reset, so the
model-side layout travels with the state: a snapshot restored into a differently reset env still replays.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, fields

import numpy as np


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class SimState:
    """An immutable, picklable snapshot of one LIBERO env (a few KB).

    Attributes:
        task_key: ``"<suite>/<task id>"``; restoring into another task's env is refused.
        physics: ``mj_getState(..., mjSTATE_INTEGRATION)``: time, qpos, qvel, act, warm start, ctrl, applied
            forces, eq_active, mocap, userdata (float64[n]).
        body_pos: model.body_pos, float64[nbody, 3] (fixture layout chosen at reset).
        body_quat: model.body_quat, float64[nbody, 4].
        gripper_action: the gripper's integrated command, float64[2].
        goal_pos: OSC position goal, float64[3].
        goal_ori: OSC orientation goal, float64[3, 3] (kept when a rotation delta is exactly zero).
        timestep: env control steps since reset (wait steps included).
        cur_time: env.cur_time.
        success: whether the task's goal holds in this state.
    """

    task_key: str
    physics: np.ndarray
    body_pos: np.ndarray
    body_quat: np.ndarray
    gripper_action: np.ndarray
    goal_pos: np.ndarray
    goal_ori: np.ndarray
    timestep: int
    cur_time: float
    success: bool

    _ARRAYS = ("physics", "body_pos", "body_quat", "gripper_action", "goal_pos", "goal_ori")

    def __post_init__(self) -> None:
        for name in self._ARRAYS:
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    def __setstate__(self, state: dict) -> None:  # unpickled arrays come back writeable: freeze them again
        for k, v in state.items():
            object.__setattr__(self, k, v)
        self.__post_init__()

    def digest(self) -> str:
        """An exact hash: equal iff every field is bit-identical. Keys caches of policy and rollout results."""
        h = hashlib.blake2b(digest_size=16)
        h.update(self.task_key.encode())
        for name in self._ARRAYS:
            h.update(np.ascontiguousarray(getattr(self, name)).tobytes())
        h.update(np.array([self.timestep, self.cur_time, self.success], dtype=np.float64).tobytes())
        return h.hexdigest()

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SimState):
            return NotImplemented
        return all(np.array_equal(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))

    def __hash__(self) -> int:
        return hash(self.digest())

    @property
    def time(self) -> float:
        return float(self.physics[0])
