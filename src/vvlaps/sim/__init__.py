"""The simulator layer: LIBERO suites and protocol, exact snapshots, on-demand rendering.

`LiberoSimulator` is imported lazily: importing `vvlaps.sim` must not import robosuite.
"""

from vvlaps.sim.state import SimState
from vvlaps.sim.suites import (
    MAX_STEPS,
    SUITES,
    WAIT_STEPS,
    EvalProtocol,
    TaskSpec,
    get_task,
    list_tasks,
    num_tasks,
)
from vvlaps.sim.types import (
    AGENTVIEW,
    DEFAULT_CAMERAS,
    WRIST,
    CameraSpec,
    Observation,
    Pose,
    Scene,
    Simulator,
    StepResult,
)

__all__ = [
    "AGENTVIEW",
    "DEFAULT_CAMERAS",
    "MAX_STEPS",
    "SUITES",
    "WAIT_STEPS",
    "WRIST",
    "CameraSpec",
    "EvalProtocol",
    "LiberoSimulator",
    "Observation",
    "Pose",
    "Scene",
    "SimState",
    "Simulator",
    "StepResult",
    "TaskSpec",
    "get_task",
    "list_tasks",
    "make_simulator",
    "num_tasks",
]


def __getattr__(name: str):
    if name == "LiberoSimulator":
        from vvlaps.sim.gl import check_backend

        check_backend()
        from vvlaps.sim.libero import LiberoSimulator

        return LiberoSimulator
    raise AttributeError(name)


def make_simulator(suite: str, task_id: int, render: str = "exact", limits: str = "libero", **kwargs):
    """A `LiberoSimulator` for ``suite``/``task_id`` (validates both; the env is built on first use)."""
    from vvlaps.sim.gl import check_backend

    task = get_task(suite, task_id, limits)
    check_backend()  # importing mujoco itself fails on an unknown MUJOCO_GL
    from vvlaps.sim.libero import LiberoSimulator

    return LiberoSimulator(task, render=render, **kwargs)
