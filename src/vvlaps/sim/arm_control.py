"""robosuite's OSC arm controller and Panda gripper for the substeps that set no new goal, without the glue.

Of the 25 physics substeps of a control step only the first sets a controller goal (``policy_step``); in the
other 24, ``env._pre_action`` recomputes the OSC torques and the gripper command from the current state. In
robosuite 1.4 that costs ~0.45 ms of Python per substep (measured with cProfile on libero_object: property
lookups such as ``action_limits`` three times a substep, name-to-id lookups, fresh Jacobian buffers, asserts),
about three times the physics itself (``mj_step1`` + ``mj_step2``: 0.14 ms). `ArmControl.substep` does the same
arithmetic in the same order, with robosuite's own (numba-compiled) ``opspace_matrices``, ``orientation_error``
and ``nullspace_torques``, on inputs built the same way (same shapes, same memory layout), so the torques and the
gripper command are bit-identical; only the constants (indices, gains, limits, control ranges) are read once.
tests/test_replay.py checks whole chunks against ``env.step`` on every suite's first task.

It applies only to the configuration every LIBERO env uses (one SingleArm, OSC_POSE without interpolators,
the PandaGripper); `ArmControl.fits` says whether an env qualifies, and other envs keep robosuite's path.
"""

from __future__ import annotations

import mujoco
import numpy as np


def _robosuite_math():
    from robosuite.utils.control_utils import nullspace_torques, opspace_matrices, orientation_error

    return opspace_matrices, orientation_error, nullspace_torques


class ArmControl:
    """The per-substep OSC + gripper computation of one env's robot (constants bound at construction)."""

    @staticmethod
    def fits(env) -> bool:
        from robosuite.controllers.osc import OperationalSpaceController
        from robosuite.models.grippers.panda_gripper import PandaGripper
        from robosuite.robots.single_arm import SingleArm

        if len(env.robots) != 1:
            return False
        robot = env.robots[0]
        c = robot.controller
        return (
            type(robot) is SingleArm
            and type(c) is OperationalSpaceController
            and type(robot.gripper) is PandaGripper
            and c.interpolator_pos is None
            and c.interpolator_ori is None
            and c.impedance_mode == "fixed"
            and c.use_ori
        )

    def __init__(self, env) -> None:
        self.robot = robot = env.robots[0]
        self.c = c = robot.controller
        sim = env.sim
        self.m, self.d = m, d = sim.model._model, sim.data._data
        # Views into MjData's buffers, bound once (MjData keeps them for its lifetime; `stepping.arm_control`
        # rebuilds this object when the env gets a new MjData or controller).
        self.sid, self.nv = sim.model.site_name2id(c.eef_name), m.nv
        self.site_xpos, self.site_xmat = d.site_xpos[self.sid], d.site_xmat[self.sid]
        self.qpos, self.qvel, self.qfrc_bias, self.ctrl = d.qpos, d.qvel, d.qfrc_bias, d.ctrl
        self.qpos_index, self.qvel_index = _as_index(c.qpos_index), _as_index(c.qvel_index)
        self.dof_list = np.asarray(c.qvel_index, dtype=np.intp)  # an index array gathers as the list does
        self.kp_pos, self.kp_ori = np.array(c.kp[0:3]), np.array(c.kp[3:6])
        self.kd_pos, self.kd_ori = c.kd[0:3], c.kd[3:6]
        self.arm_dim = c.control_dim
        self.torque_low, self.torque_high = robot.torque_limits
        self.arm_actuators = _as_index(robot._ref_joint_actuator_indexes)
        self.grip_actuators = _as_index([sim.model.actuator_name2id(a) for a in robot.gripper.actuators])
        ctrl_range = sim.model.actuator_ctrlrange[self.grip_actuators]
        self.grip_bias = 0.5 * (ctrl_range[:, 1] + ctrl_range[:, 0])
        self.grip_weight = 0.5 * (ctrl_range[:, 1] - ctrl_range[:, 0])
        self.grip_step = np.array([-1.0, 1.0]) * robot.gripper.speed  # PandaGripper.format_action's increment
        self.jacp, self.jacr = np.zeros((3, self.nv)), np.zeros((3, self.nv))  # mj_jac zeroes them each call
        self.full_m = np.zeros((self.nv, self.nv))
        self.opspace_matrices, self.orientation_error, self.nullspace_torques = _robosuite_math()

    def substep(self, action: np.ndarray) -> None:
        """``env._pre_action(action, policy_step=False)``: write the arm torques and gripper command to ctrl."""
        c, jacp, jacr, qi = self.c, self.jacp, self.jacr, self.qvel_index
        # Controller.update (robosuite 1.4 via libero_pro's compat shim); mj_step1 has just run the forward pass.
        ee_pos = np.array(self.site_xpos)
        ee_ori_mat = np.array(self.site_xmat.reshape([3, 3]))
        mujoco.mj_jacSite(self.m, self.d, jacp, jacr, self.sid)
        ee_pos_vel, ee_ori_vel = np.dot(jacp, self.qvel), np.dot(jacr, self.qvel)
        joint_pos, joint_vel = np.array(self.qpos[self.qpos_index]), np.array(self.qvel[qi])
        # robosuite gathers these with index lists, which yields Fortran-ordered arrays; numba compiles (and
        # computes) per memory layout, so they are gathered the same way here.
        J_pos, J_ori = np.array(jacp[:, self.dof_list]), np.array(jacr[:, self.dof_list])
        J_full = np.concatenate((J_pos, J_ori))  # what np.vstack does with two 2-d arrays
        mujoco.mj_fullM(self.m, self.d, self.full_m)
        mass_matrix = self.full_m[self.dof_list, :][:, self.dof_list]
        # OperationalSpaceController.run_controller, uncoupled, no interpolators.
        ori_error = self.orientation_error(c.goal_ori, ee_ori_mat)
        position_error = c.goal_pos - ee_pos  # robosuite copies both first: same values
        desired_force = np.multiply(position_error, self.kp_pos) + np.multiply(-ee_pos_vel, self.kd_pos)
        desired_torque = np.multiply(ori_error, self.kp_ori) + np.multiply(-ee_ori_vel, self.kd_ori)
        _, lambda_pos, lambda_ori, nullspace_matrix = self.opspace_matrices(mass_matrix, J_full, J_pos, J_ori)
        wrench = np.concatenate((np.dot(lambda_pos, desired_force), np.dot(lambda_ori, desired_torque)))
        torques = np.dot(J_full.T, wrench) + self.qfrc_bias[qi]
        torques += self.nullspace_torques(mass_matrix, nullspace_matrix, c.initial_joint, joint_pos, joint_vel)
        # SingleArm.control: clip, gripper (PandaGripper.format_action + Manipulator.grip_action), actuate. For
        # finite values (and NaN) minimum(maximum(.)) is np.clip without its dispatch.
        clipped = np.minimum(np.maximum(torques, self.torque_low), self.torque_high)
        gripper = self.robot.gripper
        grip = np.minimum(
            np.maximum(gripper.current_action + self.grip_step * np.sign(action[self.arm_dim :]), -1.0), 1.0
        )
        gripper.current_action = grip
        self.ctrl[self.grip_actuators] = self.grip_bias + self.grip_weight * grip
        self.ctrl[self.arm_actuators] = clipped
        c.ee_pos, c.ee_ori_mat, c.ee_pos_vel, c.ee_ori_vel = ee_pos, ee_ori_mat, ee_pos_vel, ee_ori_vel
        c.joint_pos, c.joint_vel, c.J_pos, c.J_ori, c.J_full = joint_pos, joint_vel, J_pos, J_ori, J_full
        c.mass_matrix, c.torques, self.robot.torques = mass_matrix, torques, clipped


def _as_index(idx) -> slice | np.ndarray:
    """A run of consecutive indices as a slice (a view, not a gather: the same values, no copy), else an array."""
    a = np.asarray(idx, dtype=np.intp)
    if len(a) and np.array_equal(a, np.arange(a[0], a[0] + len(a))):
        return slice(int(a[0]), int(a[0]) + len(a))
    return a
