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


def test_random_reset_depends_on_its_seed_only():
    """A soft reset puts fixtures home first: the scene of a seed does not depend on the episodes before it."""
    from vvlaps.sim import make_simulator

    sim = make_simulator("libero_spatial", 7)  # "the black bowl on the stove": placed on a fixture's region
    try:
        sim.reset_random(0)
        first = np.array(sim.env.sim.data.qpos)
        sim.reset_random(5)
        sim.reset(3)
        sim.reset_random(0)
        np.testing.assert_array_equal(np.array(sim.env.sim.data.qpos), first)
        touching = sim.scene().touching
        assert any("bowl" in " ".join(p) and "stove" in " ".join(p) for p in touching), touching
    finally:
        sim.close()
