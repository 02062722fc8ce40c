"""SimState: immutable, picklable, small, hashed exactly."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

pytestmark = pytest.mark.sim  # every test here runs the LIBERO simulator


def test_snapshot_is_immutable_and_small(object_sim):
    state = object_sim.reset(0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.timestep = 3
    with pytest.raises(ValueError, match="read-only"):
        state.physics[0] = 1.0
    again = pickle.loads(pickle.dumps(state))
    assert again == state
    with pytest.raises(ValueError, match="read-only"):
        again.physics[1] = 0.0
    assert len(pickle.dumps(state)) < 16_000, "a snapshot is a few KB"
    assert state.timestep == 10 and state.time == pytest.approx(0.5), "reset includes the 10 wait steps"


def test_digest_is_exact(object_sim):
    sim = object_sim
    a = sim.reset(0)
    assert sim.snapshot().digest() == a.digest() and hash(sim.snapshot()) == hash(a)
    sim.step_chunk(np.zeros((1, 7)))
    b = sim.snapshot()
    assert b.digest() != a.digest()
    sim.restore(a)
    assert sim.snapshot() == a, "restore then snapshot gives the same state back"
    tweaked = dataclasses.replace(a, gripper_action=a.gripper_action + 1e-12)
    assert tweaked.digest() != a.digest() and tweaked != a


def test_snapshot_restores_success_and_counters(object_sim):
    sim = object_sim
    sim.reset(0)
    state = sim.snapshot()
    sim.step_chunk(np.zeros((4, 7)))
    assert sim.episode_steps == 4
    sim.restore(state)
    assert sim.episode_steps == 0 and not sim.done and not sim.success


@pytest.fixture(scope="module")
def spatial_sim():
    """libero_spatial task 7, "the black bowl on the stove": objects on fixtures' regions, two fixtures that
    LIBERO moves at every reset (the wooden cabinet and the stove)."""
    from vvlaps.sim import make_simulator

    sim = make_simulator("libero_spatial", 7)
    yield sim
    sim.close()


def test_random_reset_depends_on_its_seed_only(spatial_sim):
    """A soft reset puts fixtures home first: the scene of a seed does not depend on the episodes before it."""
    sim = spatial_sim
    sim.reset_random(0)
    first = np.array(sim.env.sim.data.qpos)
    sim.reset_random(5)
    sim.reset(3)
    sim.reset_random(0)
    np.testing.assert_array_equal(np.array(sim.env.sim.data.qpos), first)
    touching = sim.scene().touching
    assert any("bowl" in " ".join(p) and "stove" in " ".join(p) for p in touching), touching


def test_random_reset_starts_the_arm_off_nominal_as_the_init_states_do(spatial_sim):
    """The init states' arm joints scatter ~0.02 rad around the nominal pose; a random reset's do too, drawn
    from its seed (a reset without the draw starts every episode at the nominal pose: a spread of 0)."""
    sim = spatial_sim
    robot = sim.env.robots[0]
    nominal, joints = np.asarray(robot.init_qpos), robot._ref_joint_pos_indexes
    init_dev = np.array([sim.task.init_state(i)[1:][joints] - nominal for i in range(20)])
    rand = []
    for seed in range(20):
        sim.reset_random(seed)
        rand.append(np.array(sim.env.sim.data.qpos[joints]))
    rand_dev = np.array(rand) - nominal
    assert 0.5 < rand_dev.std() / init_dev.std() < 2.0, (rand_dev.std(), init_dev.std())
    assert np.abs(rand_dev.mean(0)).max() < 0.02, "scattered around the nominal pose, not moved off it"
    sim.reset_random(3)
    np.testing.assert_array_equal(sim.env.sim.data.qpos[joints], rand[3])


def test_each_init_state_has_its_own_fixture_layout(spatial_sim):
    """LIBERO draws the fixtures' ~1 cm jitter at every episode's reset: init state i draws it from its own seed,
    the same every time, and different init states get different cabinet poses."""
    sim = spatial_sim
    cabinet = sim.env.sim.model.body_name2id("wooden_cabinet_1_main")
    poses = []
    for i in (0, 1, 2, 0):
        sim.reset(i)
        poses.append(np.array(sim.env.sim.model.body_pos[cabinet]))
    np.testing.assert_array_equal(poses[3], poses[0])
    assert min(np.abs(poses[a] - poses[b]).max() for a, b in ((0, 1), (0, 2), (1, 2))) > 1e-4, poses
