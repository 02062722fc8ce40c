"""The libero_object scripted expert: succeeds, checks its grasp, retries, and is deterministic."""

from __future__ import annotations

import numpy as np
import pytest

from vvlaps.errors import ConfigError
from vvlaps.eval.runner import run_episode
from vvlaps.policies import Policy
from vvlaps.policies.experts import ScriptedExpert
from vvlaps.sim import get_task


@pytest.mark.sim
def test_expert_is_a_policy_without_readout(object_sim):
    expert = ScriptedExpert(object_sim.task)
    assert isinstance(expert, Policy)
    assert (expert.chunk_len, expert.readout_dim, expert.cameras, expert.privileged) == (4, 0, (), True)
    object_sim.reset(0)
    out = expert.act([object_sim.observe(cameras=(), privileged=True)])
    assert out.chunks.shape == (1, 4, 7) and out.readouts.shape == (1, 0)
    assert np.all(np.abs(out.chunks) <= 1.0)


@pytest.mark.sim
@pytest.mark.parametrize(("task_id", "init_state"), [(0, 0), (6, 7), (7, 4)])  # soup, butter (flat), milk (tall)
def test_expert_solves_libero_object(task_id, init_state):
    from vvlaps.sim import make_simulator

    sim = make_simulator("libero_object", task_id)
    try:
        result = run_episode(sim, ScriptedExpert(sim.task), init_state)
        assert result.success, f"task {task_id} init {init_state}"
        assert 0 < result.steps < sim.task.protocol.max_steps
        assert result.decisions == -(-result.steps // 4)
    finally:
        sim.close()


@pytest.mark.sim
def test_grasp_check_and_retry(object_sim):
    """Pull the object out of the closing fingers: the grasp check must notice, re-open and try again."""
    sim, expert = object_sim, ScriptedExpert(object_sim.task)
    sim.reset(2)
    expert.reset()
    skill = expert.skills[0]
    moved = False
    while not sim.done:
        obs = sim.observe(cameras=(), privileged=True)
        chunk = expert.act([obs]).chunks[0]
        if skill.phase == "close" and not moved:
            env = sim.env
            joint = env.objects_dict[skill.obj].joints[-1]
            qpos = env.sim.data.get_joint_qpos(joint).copy()
            qpos[0] += 0.10  # 10 cm along x: out of reach of the fingers
            env.sim.data.set_joint_qpos(joint, qpos)
            env.sim.forward()
            moved = True
        sim.step_chunk(chunk)
    assert moved
    assert skill.retries >= 1
    assert sim.success, "after the retry the object still ends in the basket"


@pytest.mark.sim
def test_noisy_expert_is_seeded(object_sim):
    runs = [run_episode(object_sim, ScriptedExpert(object_sim.task, action_noise=0.1), 1, seed=s) for s in (3, 3, 4)]
    assert runs[0].actions == runs[1].actions, "same seed, same actions"
    assert runs[0].actions != runs[2].actions
    assert all(r.success for r in runs)


def test_no_expert_for_a_goal_without_a_skill():
    with pytest.raises(
        ConfigError, match=r"no scripted expert for libero_90/35: no skill for \('open', 'microwave_1'\)"
    ):
        ScriptedExpert(get_task("libero_90", 35))
