"""Images rendered on demand equal LIBERO's own camera images; the fast mode keeps the physics identical."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from vvlaps.sim import AGENTVIEW, WRIST, CameraSpec, make_simulator

pytestmark = pytest.mark.sim  # every test here runs the LIBERO simulator


@pytest.fixture(scope="module")
def libero_env():
    """LIBERO's own evaluation env, as every LIBERO tool builds it (camera observables on, MSAA, 128²)."""
    from libero.libero.envs import OffScreenRenderEnv

    from vvlaps.sim import get_task

    env = OffScreenRenderEnv(
        bddl_file_name=get_task("libero_object", 0).bddl_file, camera_heights=128, camera_widths=128
    )
    env.reset()  # as every evaluation does first: it also hides robosuite's gripper-site markers
    yield env
    env.close()


def _put_state(env, state) -> None:
    m, d = env.sim.model._model, env.sim.data._data
    m.body_pos[:] = state.body_pos
    m.body_quat[:] = state.body_quat
    mujoco.mj_setState(m, d, state.physics, mujoco.mjtState.mjSTATE_INTEGRATION)
    env.sim.forward()


def test_render_on_demand_equals_the_envs_camera(object_sim, libero_env):
    sim = object_sim
    sim.reset(0)
    sim.step_chunk(np.tile([0.4, 0.2, -0.3, 0.0, 0.2, 0.0, 1.0], (4, 1)))
    obs = sim.observe()
    env = libero_env.env
    _put_state(env, obs.state)
    env.sim._render_context_offscreen.gl_ctx.make_current()
    own = env._get_observations(force_update=True)  # the env's camera observables, sampled now
    for cam in (AGENTVIEW, WRIST):
        np.testing.assert_array_equal(sim.render(CameraSpec(cam), policy_view=False), own[f"{cam}_image"])
        np.testing.assert_array_equal(obs.images[cam], own[f"{cam}_image"][::-1, ::-1])  # policies see 180°
    np.testing.assert_array_equal(obs.ee_pos, own["robot0_eef_pos"])
    np.testing.assert_array_equal(obs.gripper_qpos, own["robot0_gripper_qpos"])
    np.testing.assert_array_equal(obs.joint_pos, own["robot0_joint_pos"])


def test_images_only_when_asked(object_sim):
    sim = object_sim
    sim.reset(0)
    obs = sim.observe(cameras=())
    assert obs.images == {}
    hi = sim.observe(cameras=(CameraSpec(AGENTVIEW, 256, 256), CameraSpec(WRIST, 64, 96)))
    assert hi.images[AGENTVIEW].shape == (256, 256, 3) and hi.images[WRIST].shape == (64, 96, 3)
    assert hi.images[AGENTVIEW].dtype == np.uint8
    assert all(not o.is_enabled() for o in sim.env._observables.values()), "stepping must not render"


def test_fast_mode_same_physics_lighter_meshes(object_sim):
    fast = make_simulator("libero_object", 0, render="fast")
    try:
        exact = object_sim
        chunks = [np.tile([0.3, -0.2, -0.2, 0.1, 0.0, 0.0, 1.0], (4, 1)), np.tile([0, 0, 0.3, 0, 0, 0, -1.0], (4, 1))]
        for sim in (exact, fast):
            sim.reset(0)
            for c in chunks:
                sim.step_chunk(c)
        assert exact.snapshot() == fast.snapshot(), "the fast mode must not change the physics"
        a, b = exact.observe(), fast.observe()
        m_fast, m_exact = fast.env.sim.model, exact.env.sim.model
        assert m_fast.vis.quality.offsamples == 0 and m_exact.vis.quality.offsamples == 4
        assert m_fast.mesh_facenum.sum() < 0.5 * m_exact.mesh_facenum.sum()
        for cam in (AGENTVIEW, WRIST):
            diff = np.abs(a.images[cam].astype(int) - b.images[cam].astype(int)).mean()
            assert 0 < diff < 12, f"{cam}: fast images should look alike, mean |Δ| = {diff:.2f}"
        # Collision geometry is untouched.
        for g in range(m_exact.ngeom):
            if m_exact.geom_contype[g] and m_exact.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                mid = m_exact.geom_dataid[g]
                assert m_fast.mesh_facenum[mid] == m_exact.mesh_facenum[mid]
    finally:
        fast.close()


def test_fast_mode_uses_its_disk_cache(tmp_path, monkeypatch):
    from vvlaps.sim.fast_render import apply_fast_render, cache_dir

    monkeypatch.setenv("VVLAPS_CACHE", str(tmp_path))
    sim = make_simulator("libero_object", 1)
    model = sim.env.sim.model._model
    first = apply_fast_render(model)
    files = sorted(cache_dir().glob("*.npz"))
    assert files and first["triangles_after"] < 0.2 * first["triangles_before"]
    stamps = [f.stat().st_mtime_ns for f in files]
    sim2 = make_simulator("libero_object", 1)
    again = apply_fast_render(sim2.env.sim.model._model)
    assert again == first
    assert [f.stat().st_mtime_ns for f in sorted(cache_dir().glob("*.npz"))] == stamps, "cache must be reused"
    np.testing.assert_array_equal(sim2.env.sim.model.mesh_face, model.mesh_face)
    sim.close()
    sim2.close()


def test_episode_equals_liberos_own_evaluation_loop(object_sim, libero_env):
    """Our reset + wait steps + stepping is LIBERO's evaluation loop bit for bit, even after other episodes."""
    task = object_sim.task
    libero_env.seed(0)  # what LIBERO's evaluation scripts do: seed, reset, set_init_state, wait, act
    libero_env.reset()
    libero_env.set_init_state(task.init_state(0))
    actions = [np.array([0.3, -0.2, 0.1, 0.1, 0.0, 0.0, 1.0])] * 8
    for a in [np.array(task.protocol.wait_action)] * task.protocol.wait_steps + actions:
        libero_env.step(a)
    sim = object_sim
    sim.reset(3)
    sim.step_chunk(np.full((4, 7), 0.5))  # leave the gripper closed and the controller elsewhere
    sim.reset(0)
    sim.step_chunk(np.array(actions))
    np.testing.assert_array_equal(sim.env.sim.data.qpos, libero_env.env.sim.data.qpos)
    np.testing.assert_array_equal(sim.env.sim.data.qvel, libero_env.env.sim.data.qvel)
