"""The libero_spatial / libero_goal / libero_10 scripted experts: one real episode per skill kind, no mocks.

Episodes start from fixed init states or seeded random resets, so each case is reproducible. Each must succeed.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import ClassVar

import numpy as np
import pytest

from vvlaps.eval.runner import run_episode
from vvlaps.policies.experts import PLANNERS, ScriptedExpert
from vvlaps.policies.experts.basic import Phased
from vvlaps.sim import get_task

CASES = [
    ("libero_spatial", 0, 0),  # bowl rim grasp -> plate
    # The bowl resting 12.1° tilted on the ramekin, held at its rim's highest point (on its tilt axis it slipped out
    # on every lift until the step limit here).
    ("libero_spatial", 5, 0),
    ("libero_goal", 0, 0),  # pull a drawer open by its handle
    ("libero_goal", 7, 0),  # turn the stove knob
    ("libero_goal", 5, 2),  # push the plate along an L-shaped path
    ("libero_10", 4, 0),  # two mugs (rim grasp clear of the handle) onto two plates
    ("libero_90", 52, 0),  # libero_10's planner on a libero_90 task (one of the paper's 10 sampled)
    # Both failed (400 steps) before: the drawer was shut last, and the bowl to go on top sat under it (task 1);
    # a bowl in front of the bar stopped the fingers coming down, now they press the face beside it (task 22).
    ("libero_90", 1, 0),
    ("libero_90", 22, 0),
    ("libero_90", 73, 0),  # the book turned 45° to fit the caddy's slot, placed by its box (failed before)
    # The butter carried turned into the top drawer, the hand turned back, the drawer shut from the yaw that
    # leaves the wrist room (failed before: the hand met the cabinet's top, then joint 7's limit).
    ("libero_90", 3, 0),
    ("libero_90", 42, 0),  # the pan dragged by its handle under the shelf's board (failed before)
    # The bottom drawer dragged open by its bar's top, the level hand's fingers slid in under the middle drawer's
    # bar (0/50 before with every grasp of the bar: docs/design.md).
    ("libero_90", 6, 0),
    # The mug stood in front of the microwave, then held level by its handle and slid in through the side opening
    # (0/50 before: from above, the hand met the microwave's top), and the door shut.
    ("libero_10", 9, 0),
]


@pytest.mark.sim
@pytest.mark.parametrize(("suite", "task_id", "init_state"), CASES)
def test_expert_solves(suite, task_id, init_state):
    from vvlaps.sim import make_simulator

    sim = make_simulator(suite, task_id)
    try:
        expert = ScriptedExpert(sim.task)
        result = run_episode(sim, expert, init_state)
        assert result.success, f"{suite} task {task_id} init {init_state}: ended in phase {expert.phase}"
        assert 0 < result.steps < sim.task.protocol.max_steps
    finally:
        sim.close()


def test_planners_cover_every_task():
    for suite in ("libero_spatial", "libero_goal", "libero_10"):
        assert suite in PLANNERS
        for task_id in range(10):
            skills = PLANNERS[suite](get_task(suite, task_id))
            assert skills and all(callable(s) for s in skills)
    from vvlaps.grid.config import select_tasks

    for task_id in select_tasks({"sample": 10, "seed": 0}, 90):  # the paper's libero_90 sample
        assert PLANNERS["libero_90"](get_task("libero_90", task_id))


def test_a_skill_has_a_handler_for_each_phase():
    """A phase without its `on_<phase>` handler is caught when the skill's class is defined, not mid-episode."""

    class Phase(StrEnum):
        REACH = "reach"
        BACK_OFF = "back_off"
        DONE = "done"
        FAILED = "failed"

    with pytest.raises(TypeError, match=r"missing: \['back_off'\]"):

        @dataclass
        class Half(Phased):
            phases: ClassVar[type[StrEnum]] = Phase

            def on_reach(self, now):
                return None

    @dataclass
    class Whole(Phased):
        phases: ClassVar[type[StrEnum]] = Phase

        def on_reach(self, now):
            self.go("back_off")

        def on_back_off(self, now):
            return np.zeros(7)

    skill = Whole()
    assert skill.phase is Phase.REACH and skill.run_phases(None) is not None and skill.phase is Phase.BACK_OFF


@pytest.mark.sim
def test_rim_grasp_retries_after_a_miss():
    """Pull the bowl away while the fingers close: the grasp check must notice, re-open and try again."""
    from vvlaps.sim import make_simulator

    sim = make_simulator("libero_spatial", 0)
    try:
        expert = ScriptedExpert(sim.task)
        sim.reset(1)
        expert.reset()
        moved = False
        while not sim.done:
            obs = sim.observe(cameras=(), privileged=True)
            chunk = expert.act([obs]).chunks[0]
            skill = expert.skills[0] if expert.skills else None
            if skill is not None and getattr(skill, "phase", "") == "close" and not moved:
                joint = sim.env.objects_dict[skill.obj].joints[-1]
                qpos = sim.env.sim.data.get_joint_qpos(joint).copy()
                qpos[1] -= 0.08  # 8 cm sideways: out of the fingers' reach
                sim.env.sim.data.set_joint_qpos(joint, qpos)
                sim.env.sim.forward()
                moved = True
            sim.step_chunk(chunk)
        assert moved
        assert expert.retries >= 1
        assert sim.success, "after the retry the bowl still ends on the plate"
    finally:
        sim.close()


@pytest.mark.sim
def test_expert_is_deterministic():
    from vvlaps.sim import make_simulator

    sim = make_simulator("libero_goal", 7)
    try:
        runs = [run_episode(sim, ScriptedExpert(sim.task), 2) for _ in range(2)]
        assert runs[0].actions == runs[1].actions
        assert np.all(np.abs(np.array(runs[0].actions)) <= 1.0)
    finally:
        sim.close()


def test_a_drawer_is_shut_first_unless_something_goes_into_it():
    from vvlaps.policies.experts.suites import step_order

    def kinds(suite: str, task_id: int) -> list[str]:
        goal = tuple(get_task(suite, task_id).problem.goal)
        return [p[0] for p in sorted(goal, key=lambda p: step_order(p, goal))]

    assert kinds("libero_90", 1) == ["close", "on"]  # the bowl goes on top of the cabinet
    assert kinds("libero_90", 3) == ["in", "close"]  # the butter goes into the drawer
    assert kinds("libero_10", 3) == ["in", "close"]
    assert kinds("libero_10", 9) == ["in", "close"]  # the microwave's door, likewise


def test_level_hand_frames():
    """The level hand (`SlideIn`) points its fingers along the way in and closes across it; its top-down twin
    shares the closing axis, so turning between them sweeps the long side nowhere; a rotation step composes back."""
    from vvlaps.policies.experts.handle_geometry import down_mat, level_mat
    from vvlaps.policies.experts.motion import axis_rotation_of, rotation_error

    inward = np.array([0.6, 0.8, 0.0])
    for flip in (False, True):
        mat = level_mat(inward, flip)
        np.testing.assert_allclose(mat.T @ mat, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(mat), 1.0), "a rotation, not a reflection"
        np.testing.assert_allclose(mat[:, 2], inward)  # out of the fingertips: into the box
        assert abs(mat[2, 0]) < 1e-12 and abs(mat[:, 0] @ inward) < 1e-12  # closes level, across the way in
        down = down_mat(mat)
        np.testing.assert_allclose(down[:, 0], mat[:, 0])
        np.testing.assert_allclose(down[:, 2], [0.0, 0.0, -1.0])
        np.testing.assert_allclose(axis_rotation_of(rotation_error(down, mat)) @ down, mat, atol=1e-9)
    assert np.allclose(level_mat(inward, True)[:, 0], -level_mat(inward, False)[:, 0])


@pytest.mark.sim
def test_bowl_pushed_clear_then_top_drawer_dragged_open():
    """libero_goal task 3 from random reset 3, where the open drawer would hang 1.8 cm over the bowl: the bowl is
    pushed out first, the drawer dragged open top-down, and the bowl goes in. Control: the handle-grasp plan
    (24/50 on random resets, `results/experts/`) fails from the same start, its hand stopped by the drawer."""
    from vvlaps.policies.experts.drawer_drag import DragDrawer, clear_of_drawer
    from vvlaps.policies.experts.push import Push
    from vvlaps.policies.experts.suites import skills_for
    from vvlaps.sim import make_simulator

    sim = make_simulator("libero_goal", 3)
    bowl, joint = "akita_black_bowl_1", "wooden_cabinet_1_top_level"

    def run(expert: ScriptedExpert, grasp_plan: bool = False) -> bool:
        sim.reset_random(3)
        expert.reset()
        if grasp_plan:  # Settle, then libero_10's way: the handle grasp, no push (after reset(), which replans)
            expert.skills = [expert.skills[0], *skills_for(tuple(sim.task.problem.goal[0]))]
        while not sim.done:
            sim.step_chunk(expert.act([sim.observe(cameras=(), privileged=True)]).chunks[0])
        return sim.success

    try:
        sim.reset_random(3)
        assert clear_of_drawer(joint, bowl, -0.13)(sim.scene()) is not None, "a push is due from this start"
        expert = ScriptedExpert(sim.task)
        kinds = [type(s) for s in expert.skills]
        assert Push in kinds and DragDrawer in kinds and kinds.index(Push) < kinds.index(DragDrawer)
        assert run(expert), f"ended in phase {expert.phase}"
        assert all(s.phase == "done" for s in expert.finished)
        assert not run(ScriptedExpert(sim.task), grasp_plan=True), "the control must fail, or this shows nothing"
    finally:
        sim.close()
