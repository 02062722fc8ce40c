"""Demonstrations: generated from seeded random resets, written in LIBERO's hdf5 layout, resumable."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from vvlaps.data.demos import generate_demos
from vvlaps.data.hdf5 import OBS_KEYS, Demo, DemoFile, policy_view, write_demos
from vvlaps.errors import ConfigError


@pytest.fixture(scope="module")
def demo_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos") / "object.hdf5"
    counts = generate_demos(
        "libero_object", [0], per_task=2, out=out, render="fast", workers=1, progress=False, image_size=64
    )
    assert counts == {0: 2}
    return out


@pytest.mark.sim
def test_generated_file_has_libero_layout(demo_file):
    with h5py.File(demo_file, "r") as f:
        data = f["data"]
        assert json.loads(data.attrs["problem_info"])["language_instruction"] == (
            "pick up the alphabet soup and place it in the basket"
        )
        assert json.loads(data.attrs["env_args"])["env_kwargs"]["camera_heights"] == 64
        assert data.attrs["macros_image_convention"] == "opengl" and data.attrs["num_demos"] == 2
        assert data.attrs["render_mode"] == "fast"
        demo = data["demo_0"]
        t = demo["actions"].shape[0]
        assert demo["actions"].shape == (t, 7) and demo["actions"].dtype == np.float64
        assert demo["obs/agentview_rgb"].shape == (t, 64, 64, 3) and demo["obs/agentview_rgb"].dtype == np.uint8
        assert demo["obs/eye_in_hand_rgb"].shape == (t, 64, 64, 3)
        assert demo["obs/ee_states"].shape == (t, 6) and demo["obs/gripper_states"].shape == (t, 2)
        assert demo["obs/joint_states"].shape == (t, 7)
        assert demo["states"].shape[0] == t and demo["rewards"][-1] == 1 and demo["dones"][-1] == 1
        assert demo["rewards"][:-1].sum() == 0 and demo.attrs["num_samples"] == t
        np.testing.assert_array_equal(demo.attrs["init_state"], demo["states"][0])
        seeds = {int(data[k].attrs["seed"]) for k in ("demo_0", "demo_1")}
        assert len(seeds) == 2, "each demo comes from its own random reset"


@pytest.mark.sim
def test_demo_replays_in_the_simulator(demo_file, object_sim):
    """The recorded actions, replayed from the recorded first state, reach success: the data is consistent."""
    with DemoFile(demo_file) as f:
        d = f.load("demo_0")
    sim = object_sim
    sim.reset_random(d.seed)
    np.testing.assert_allclose(sim.env.sim.get_state().flatten(), d.states[0])
    for a in d.actions:
        sim.step_chunk(a[None])
    assert sim.success and sim.episode_steps == len(d)


def _random_demo(t: int, actions: np.ndarray | None = None, **ids) -> Demo:
    rng = np.random.default_rng(0)
    return Demo(
        **{"suite": "", "task_id": -1, "instruction": "", "seed": -1, **ids},
        actions=rng.uniform(-1, 1, (t, 7)) if actions is None else actions,
        obs={
            k: (
                rng.integers(0, 255, (t, 8, 8, 3), dtype=np.uint8)
                if k.endswith("rgb")
                else rng.normal(size=(t, {"ee_states": 6, "gripper_states": 2, "joint_states": 7}[k]))
            )
            for k in OBS_KEYS
        },
        states=rng.normal(size=(t, 9)),
        rewards=np.zeros(t),
        dones=np.zeros(t),
    )


def test_reader_handles_an_official_single_task_file(tmp_path):
    """LIBERO's own files keep the instruction only in data.attrs['problem_info']."""
    t = 5
    demo = _random_demo(t)
    path = tmp_path / "KITCHEN_SCENE1_open_the_drawer_demo.hdf5"
    write_demos(path, [demo], {"problem_info": {"language_instruction": "open the drawer"}})
    with h5py.File(path, "a") as f:  # strip what only our writer adds
        del f["data/demo_0"].attrs["problem_info"]
    with DemoFile(path) as f:
        (ref,) = f.refs()
        assert ref.instruction == "open the drawer" and ref.length == t
        back = f.load("demo_0")
    np.testing.assert_array_equal(back.obs["agentview_rgb"], demo.obs["agentview_rgb"])
    np.testing.assert_array_equal(policy_view(back.obs["agentview_rgb"])[0], demo.obs["agentview_rgb"][0][::-1, ::-1])


@pytest.mark.sim
def test_generation_resumes_from_its_shards(tmp_path):
    out = tmp_path / "d.hdf5"
    parts = tmp_path / "d.hdf5.parts"
    kw = {"workers": 1, "progress": False, "image_size": 32}
    generate_demos("libero_object", [6], per_task=1, out=out, keep_parts=True, **kw)
    (first,) = parts.glob("*.npz")
    stamp = first.stat().st_mtime_ns
    generate_demos("libero_object", [6], per_task=2, out=out, keep_parts=True, **kw)  # as after a crash
    shards = sorted(parts.glob("*.npz"))
    assert len(shards) == 2 and first in shards
    assert first.stat().st_mtime_ns == stamp, "a finished episode is never recorded again"
    generate_demos("libero_object", [6], per_task=2, out=out, **kw)  # nothing left to record: merge only
    assert not parts.exists(), "shards are removed after a successful merge"
    with DemoFile(out) as f:
        assert len(f.refs()) == 2


def test_bad_demo_files(tmp_path):
    with pytest.raises(ConfigError, match="no demonstration file"):
        DemoFile(tmp_path / "missing.hdf5")
    (tmp_path / "junk.hdf5").write_bytes(b"not hdf5")
    with pytest.raises(ConfigError, match="not a readable hdf5 file"):
        DemoFile(tmp_path / "junk.hdf5")


@pytest.mark.sim
def test_dart_labels_are_the_noise_free_actions_of_the_noisy_run(tmp_path):
    """--labels clean executes the noisy expert (the same states as --labels executed, bit for bit) but records
    its noise-free actions: a chunk's four rows are then one action, as the script gives them, where the executed
    rows each carry their own noise."""
    kw = {"per_task": 1, "workers": 1, "progress": False, "image_size": 32, "noise": 0.3}
    generate_demos("libero_object", [0], out=tmp_path / "noisy.hdf5", **kw)
    generate_demos("libero_object", [0], out=tmp_path / "dart.hdf5", labels="clean", **kw)
    with DemoFile(tmp_path / "noisy.hdf5") as f:
        noisy = f.load(f.refs()[0].key)
        assert f.attrs["action_labels"] == "executed"
    with DemoFile(tmp_path / "dart.hdf5") as f:
        dart = f.load(f.refs()[0].key)
        assert f.attrs["action_labels"] == "clean"
    np.testing.assert_array_equal(dart.states, noisy.states)  # the same noisy episode
    arm = lambda a: a[: len(a) // 4 * 4, :6].reshape(-1, 4, 6)  # noqa: E731  (per chunk)
    assert np.all(arm(dart.actions) == arm(dart.actions)[:, :1])
    assert not np.all(arm(noisy.actions) == arm(noisy.actions)[:, :1])
    assert np.abs(dart.actions[:, :6] - noisy.actions[:, :6]).mean() > 0.1
    with pytest.raises(ConfigError, match="give it a --noise > 0"):
        generate_demos("libero_object", [0], out=tmp_path / "x.hdf5", labels="clean", **{**kw, "noise": 0.0})
    generate_demos("libero_object", [0], out=tmp_path / "y.hdf5", keep_parts=True, **kw)  # (a crashed run's shards)
    with pytest.raises(ConfigError, match=r"recorded with other settings \(labels executed -> clean\)"):
        generate_demos("libero_object", [0], out=tmp_path / "y.hdf5", labels="clean", **kw)


def test_demos_info_counts_the_still_start_and_the_half_open_frames(tmp_path, capsys):
    """The two columns that decide `--move-from-start` and `--gripper-levels 3`, on actions whose answer is known:
    3 still frames then motion, and 2 of the 10 gripper commands half open (0 and 0.4; -0.6 is open)."""
    from test_errors import cli

    actions = np.zeros((10, 7))
    actions[3:, 0] = 0.2
    actions[:, 6] = [-1, -1, -1, -0.6, 0.0, 0.4, 1, 1, 1, 1]
    demo = _random_demo(10, actions, suite="libero_spatial", task_id=4, instruction="pick up the bowl", seed=0)
    path = tmp_path / "demos.hdf5"
    write_demos(path, [demo, demo], {"render_mode": "fast"})
    proc = cli(capsys, "demos", "info", str(path))
    assert proc.returncode == 0, proc.stderr
    row = next(line for line in proc.stdout.splitlines() if "pick up" in line)
    assert "3 (3)" in row and "4 of 20" in row and "libero_spatial" in proc.stdout, proc.stdout
