"""Bit-exact replay on the first task of every suite: states, low-dim observations and both camera images."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from vvlaps.sim import SUITES, make_simulator
from vvlaps.sim.replay import replay, replay_in_fresh_process

pytestmark = pytest.mark.sim  # every test here runs the LIBERO simulator


def _chunks(seed: int) -> list[np.ndarray]:
    """Three chunks with rotation deltas, then three with rotation exactly zero (OSC keeps its old goal then)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(6):
        c = rng.uniform(-0.6, 0.6, size=(4, 7))
        c[:, 6] = 1.0 if i % 2 else -1.0
        if i >= 3:
            c[:, 3:6] = 0.0
        out.append(c)
    return out


def assert_same(a, b) -> None:
    assert len(a) == len(b)
    for oa, ob in zip(a, b, strict=True):
        assert oa.state == ob.state, "snapshots differ"
        for name in ("ee_pos", "ee_axis_angle", "gripper_qpos", "joint_pos"):
            np.testing.assert_array_equal(getattr(oa, name), getattr(ob, name), err_msg=name)
        assert oa.images.keys() == ob.images.keys()
        for cam in oa.images:
            np.testing.assert_array_equal(oa.images[cam], ob.images[cam], err_msg=cam)


@pytest.mark.parametrize("suite", SUITES)
def test_bit_exact_replay(suite):
    # LIBERO's own look (``exact``) on its first suite; the others in ``fast``, which renders the same state with
    # lighter meshes ~15x faster: what replays is the state, and their images are compared bit for bit all the same.
    sim = make_simulator(suite, 0, render="exact" if suite == SUITES[0] else "fast")
    try:
        root = sim.reset(0)
        chunks = _chunks(seed=len(suite))
        reference = replay(sim, root, chunks)
        mid = reference[2].state  # a state in the middle of the episode, after rotating chunks
        assert reference[-1].state != root, "the chunks must move something"

        # Restore into an env that has just simulated something else.
        sim.step_chunk(np.tile([0.3, -0.3, 0.2, 0.1, 0.0, -0.1, 1.0], (4, 1)))
        assert_same(replay(sim, root, chunks), reference)

        # Restore twice in a row.
        sim.restore(mid)
        assert_same(replay(sim, root, chunks), reference)

        # Restore into a freshly reset env (its controller still caches the reset pose).
        sim.reset(1)
        assert_same(replay(sim, root, chunks), reference)
        assert_same(replay(sim, mid, chunks[3:]), reference[3:])

        # Our one-forward-pass stepping (vvlaps.sim.stepping) against robosuite's own env.step, and with
        # robosuite's own controller code in place of vvlaps.sim.arm_control.
        assert sim.split_step and sim.fast_arm
        sim.split_step = False
        assert_same(replay(sim, root, chunks), reference)
        sim.split_step, sim.fast_arm = True, False
        assert_same(replay(sim, root, chunks), reference)
        sim.fast_arm = True

        # A pickled snapshot, restored in a second process with its own, differently reset env.
        restored = pickle.loads(pickle.dumps(root))
        assert restored == root and restored.digest() == root.digest()
        assert_same(replay_in_fresh_process(sim, restored, chunks, other_init=2), reference)
    finally:
        sim.close()


def test_state_only_replay_diverges(object_sim):
    """Why SimState carries more than (time, qpos, qvel): restoring only those does not replay."""
    import mujoco

    sim = object_sim
    sim.reset(0)
    chunks = _chunks(seed=1)
    for c in chunks[:3]:
        sim.step_chunk(c)
    state = sim.snapshot()
    expected = replay(sim, state, chunks[3:], cameras=())
    sim.reset(4)
    m, d = sim.env.sim.model._model, sim.env.sim.data._data
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    full = np.array(state.physics)
    sizes = [
        mujoco.mj_stateSize(m, s)
        for s in (mujoco.mjtState.mjSTATE_TIME, mujoco.mjtState.mjSTATE_QPOS, mujoco.mjtState.mjSTATE_QVEL)
    ]
    partial = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, partial, spec)
    n = sum(sizes)
    partial[:n] = full[:n]  # only time, qpos, qvel (what env.get_sim_state() holds)
    mujoco.mj_setState(m, d, partial, spec)
    sim.env.timestep = state.timestep
    sim.env.sim.forward()
    got = [sim.step_chunk(c) and sim.snapshot() for c in chunks[3:]]
    assert not all(g == e.state for g, e in zip(got, expected, strict=True))


def test_split_stepping_equals_env_step_through_a_grasp(object_sim):
    """A whole expert episode (approach, contacts, grasp, lift, place): the same actions and states both ways."""
    from vvlaps.policies.experts import ScriptedExpert

    def episode(split: bool):
        sim = object_sim
        sim.split_step = split
        expert = ScriptedExpert(sim.task, seed=0)
        sim.reset(0)
        states = []
        while not sim.done:
            obs = sim.observe(cameras=(), privileged=True)
            sim.step_chunk(expert.act([obs]).chunks[0])
            states.append(sim.snapshot())
        sim.split_step = True
        return states, sim.success

    split, ok = episode(True)
    robosuite, ok2 = episode(False)
    assert ok and ok2, "the expert solves task 0 from init state 0"
    assert split == robosuite


@pytest.mark.parametrize("start", ["init_state", "random_reset"])
def test_first_observation_equals_a_render_of_its_state(object_sim, start):
    """Equal states give equal observations from the first step: the view after reset and the wait steps is the
    view of that state restored (robosuite's env.step leaves body poses one substep stale)."""
    sim = object_sim
    first = sim.observe() if (sim.reset(0) if start == "init_state" else sim.reset_random(7)) else None
    sim.step_chunk(np.tile([0.2, 0.0, 0.1, 0.0, 0.0, 0.0, 1.0], (4, 1)))  # somewhere else, then back
    sim.restore(first.state)
    again = sim.observe()
    assert again.state == first.state
    for cam in first.images:
        np.testing.assert_array_equal(first.images[cam], again.images[cam], err_msg=cam)
    np.testing.assert_array_equal(first.ee_pos, again.ee_pos)


def test_a_simulator_that_only_restores_renders_as_the_episodes():
    """A search worker builds its env and only ever restores snapshots into it: its view of a state must be the
    episode's. A never-reset env restores the physics exactly but renders the wrist camera differently, so the
    first restore resets it (negative control: skipping that reset changes the wrist image)."""
    from vvlaps.sim.types import CameraSpec

    cams = (CameraSpec("agentview", 32, 32), CameraSpec("robot0_eye_in_hand", 32, 32))
    chunk = np.tile([0.3, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0], (4, 1))
    episode = make_simulator("libero_object", 0, render="fast")
    worker = make_simulator("libero_object", 0, render="fast")
    control = make_simulator("libero_object", 0, render="fast")
    try:
        root = episode.reset(2)
        want = replay(episode, root, [chunk], cams)[0]
        assert_same(replay(worker, root, [chunk], cams), [want])
        control._was_reset = True  # what a worker did before: restore into the built, never-reset env
        got = replay(control, root, [chunk], cams)[0]
        assert got.state == want.state, "the physics replays either way"
        assert not np.array_equal(got.images["robot0_eye_in_hand"], want.images["robot0_eye_in_hand"])
    finally:
        for sim in (episode, worker, control):
            sim.close()
