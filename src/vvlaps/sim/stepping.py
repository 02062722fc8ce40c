"""One control step of robosuite's ``env.step``, with one MuJoCo forward pass per physics substep instead of three.

robosuite runs, in each of the 25 substeps of a 20 Hz control step: ``sim.forward()``, the controller's update
(another ``sim.forward()``), then ``mj_step`` (a third forward pass, then the integration). The two extra passes
recompute what ``mj_step`` computes anyway. MuJoCo's documented split does the same work once: ``mj_step1``
(position and velocity stages: kinematics, Jacobians, mass matrix, bias forces, contacts), the controller reads
those and writes ``ctrl``, ``mj_step2`` (actuation, acceleration, constraint solver, integration). With the
Euler and implicit integrators this is bit-identical to ``mj_step`` (tests/test_replay.py checks it against
``env.step`` on every suite's first task); RK4 falls back to ``env.step``.

In the substeps after the first, the controller and gripper computation runs through `vvlaps.sim.arm_control`
when the env fits it (same arithmetic without robosuite's per-call glue; ~2x faster control steps).

What ``env.step`` also does and this skips: observable updates (all observables are disabled in our envs; the
simulator reads the sensors it needs when an observation is asked for) and building an observation dict.
"""

from __future__ import annotations

import mujoco
import numpy as np

from vvlaps.sim.arm_control import ArmControl


def _no_forward() -> None:
    """Stands in for ``MjSim.forward`` during the controller update: ``mj_step1`` has just run."""


def supports_split_step(env) -> bool:
    return int(env.sim.model._model.opt.integrator) != int(mujoco.mjtIntegrator.mjINT_RK4)


def arm_control(env, cached: ArmControl | None) -> ArmControl | None:
    """``cached`` if it still belongs to ``env``'s controller (robosuite builds a new one at every reset), else
    a new `ArmControl`, or None when the env's robot does not fit it."""
    if cached is not None and cached.c is env.robots[0].controller and cached.d is env.sim.data._data:
        return cached
    return ArmControl(env) if ArmControl.fits(env) else None


def step_control(env, action: np.ndarray, arm: ArmControl | None = None) -> float:
    """Advance ``env`` (a LIBERO/robosuite env) by one control step of ``action``; returns the reward.

    ``arm``: `arm_control(env, ...)` to compute the substeps after the first without robosuite's glue."""
    if env.done:
        raise ValueError("executing action in terminated episode")  # as robosuite's own step
    env.timestep += 1
    sim = env.sim
    m, d = sim.model._model, sim.data._data
    policy_step = True  # robosuite: only the first substep of a control step sets a new controller goal
    sim.forward = _no_forward  # an instance attribute shadows the method; removed below
    try:
        for _ in range(int(env.control_timestep / env.model_timestep)):
            mujoco.mj_step1(m, d)
            if arm is None or policy_step:  # the goal-setting substep always takes robosuite's own path
                env._pre_action(action, policy_step)
            else:
                arm.substep(action)
            mujoco.mj_step2(m, d)
            policy_step = False
    finally:
        del sim.forward
    env.cur_time += env.control_timestep  # robosuite adds it once per control step (no float drift)
    reward, _, _ = env._post_action(action)  # reward, horizon, LIBERO's state-dependent visuals
    return float(reward)
