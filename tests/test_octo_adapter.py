"""The Octo adapter (`vvlaps.policies.octo`) against the fake `octo` package in tests/fake_octo.

Octo itself cannot be installed here; the fake reproduces its inference interface over a tiny jax network, so
these tests check OUR side numerically: what we feed (cameras, rotation, resizing, window, tasks), what we take
back (readout pooling, un-normalisation, the gripper), batching/buckets, determinism and the errors. Everything
else is real: jax, the LIBERO simulator, the CLI.
"""

from __future__ import annotations

import dataclasses
import json
import sys

import numpy as np
import pytest
from PIL import Image

from octo_checkpoints import (  # noqa: F401  (fixtures)
    ARM_MEAN,
    ARM_STD,
    FAKE,
    INSTRUCTION,
    LIBERO_MASK,
    STATS,
    base_obs,
    ckpt,
    direct_outputs,
    direct_readout,
    fake_octo,
    object_task,
    policy,
    random_obs,
    write_checkpoint,
)
from test_errors import assert_one_line_error, vvlaps
from vvlaps.errors import ConfigError
from vvlaps.policies.base import Policy
from vvlaps.sim.suites import get_task
from vvlaps.sim.types import AGENTVIEW, WRIST, CameraSpec

# ------------------------------------------------------------------------------------------- attributes, cameras


@pytest.mark.slow
def test_policy_attributes_and_cameras(policy, ckpt):
    assert isinstance(policy, Policy)
    # Rendered at the fine-tuning data's 256² (both cameras), fed at the model's input sizes.
    assert policy.cameras == (CameraSpec(AGENTVIEW, 256, 256), CameraSpec(WRIST, 256, 256))
    assert policy.spec.images == (
        ("image_primary", CameraSpec(AGENTVIEW, 256, 256)),
        ("image_wrist", CameraSpec(WRIST, 128, 128)),
    )
    assert (policy.chunk_len, policy.readout_dim, policy.privileged) == (4, 32, False)
    assert policy.name == f"octo:{ckpt.name}@200"  # the latest step, pinned
    assert policy.stats_key == "libero_object_no_noops"
    assert policy.render_mode == "exact"


@pytest.mark.sim
def test_cameras_and_window_follow_the_example_batch(tmp_path, base_obs, object_task):
    from vvlaps.policies.octo import make_octo_policy

    path = write_checkpoint(tmp_path / "primary_only", sizes={"primary": 224}, window=2, steps=(5,))
    p = make_octo_policy(str(path), object_task)
    assert p.cameras == (CameraSpec(AGENTVIEW, 256, 256),) and p.spec.window == 2
    assert make_octo_policy(f"{path},render=model", object_task).cameras == (CameraSpec(AGENTVIEW, 224, 224),)
    obs = dataclasses.replace(base_obs, images={AGENTVIEW: base_obs.images[AGENTVIEW][:224, :224].copy()})
    out = p.act([obs], INSTRUCTION)  # no wrist image needed, none fed
    assert out.chunks.shape == (1, 4, 7) and out.readouts.shape == (1, 32)
    # A checkpoint that also tokenizes proprio would run out of distribution without it: refused.
    config = json.loads((path / "config.json").read_text())
    config["model"]["observation_tokenizers"]["proprio"] = {
        "name": "LowdimObsTokenizer",
        "kwargs": {"obs_keys": ["proprio"]},
    }
    (path / "config.json").write_text(json.dumps(config))
    with pytest.raises(ConfigError, match=r"tokenizer 'proprio' reads \['proprio'\], which vvlaps does not feed"):
        make_octo_policy(str(path), object_task)


@pytest.mark.sim
def test_real_simulator_renders_the_declared_sizes_and_steps_the_chunk(object_sim, policy, object_task):
    object_sim.reset(0)
    obs = object_sim.observe(policy.cameras)
    assert obs.images[AGENTVIEW].shape == (256, 256, 3) and obs.images[WRIST].shape == (256, 256, 3)
    out = policy.act([obs], object_task.instruction)
    assert out.chunks.dtype == np.float32 and out.chunks.shape == (1, 4, 7)
    assert out.readouts.dtype == np.float32 and out.readouts.shape == (1, 32)
    assert set(np.unique(out.chunks[..., -1])) <= {-1.0, 1.0}
    assert object_sim.step_chunk(out.chunks[0]).steps == 4


# ------------------------------------------------------------------------------------------------ pre-processing


@pytest.mark.sim
def test_images_are_fed_as_given_and_not_rotated_again(policy, base_obs):
    obs = random_obs(base_obs, 1)
    got = policy.act([obs], INSTRUCTION).readouts
    images = {"image_primary": obs.images[AGENTVIEW][None], "image_wrist": obs.images[WRIST][None]}
    np.testing.assert_allclose(got, direct_readout(policy.model, images), atol=1e-6)
    rotated = {k: np.ascontiguousarray(v[:, ::-1, ::-1]) for k, v in images.items()}
    assert np.abs(got - direct_readout(policy.model, rotated)).max() > 1e-3


@pytest.mark.sim
def test_images_of_other_sizes_are_resized_with_tf_lanczos(policy, base_obs, fake_octo):
    from vvlaps.policies.octo.images import resize_lanczos3

    obs = random_obs(base_obs, 2, sizes={AGENTVIEW: (256, 256), WRIST: (256, 256)})  # wrist rendered at 256
    got = policy.act([obs], INSTRUCTION).readouts
    wrist = Image.fromarray(obs.images[WRIST])
    lanczos = resize_lanczos3(obs.images[WRIST], 128, 128)
    nearest = np.asarray(wrist.resize((128, 128), Image.Resampling.NEAREST))
    primary = obs.images[AGENTVIEW][None]
    np.testing.assert_allclose(
        got, direct_readout(policy.model, {"image_primary": primary, "image_wrist": lanczos[None]}), atol=1e-6
    )
    assert (
        np.abs(got - direct_readout(policy.model, {"image_primary": primary, "image_wrist": nearest[None]})).max()
        > 1e-3
    )
    with pytest.raises(AssertionError, match="does not match example batch"):  # what unresized input would hit
        direct_readout(policy.model, {"image_primary": primary, "image_wrist": obs.images[WRIST][None]})
    with pytest.raises(ConfigError, match="uint8"):
        policy.act([dataclasses.replace(obs, images={AGENTVIEW: obs.images[AGENTVIEW] / 255.0, WRIST: lanczos})], "x")
    with pytest.raises(ConfigError, match="no robot0_eye_in_hand image"):
        policy.act([dataclasses.replace(obs, images={AGENTVIEW: obs.images[AGENTVIEW]})], INSTRUCTION)


# ----------------------------------------------------------------------------------------------- post-processing


def test_gripper_mapping():
    from vvlaps.policies.octo.processing import libero_gripper

    raw = np.array([0.0, 0.2, 0.49, 0.5, 0.51, 1.0, 1.7, -0.3])  # Octo-LIBERO: 1 = open, 0 = closed
    np.testing.assert_array_equal(libero_gripper(raw), [1, 1, 1, 0, -1, -1, -1, 1])  # LIBERO: -1 open, +1 close


def test_unnormalize_applies_mean_std_only_where_masked():
    from vvlaps.policies.octo.forward import unnormalize

    a = np.arange(16, dtype=np.float32).reshape(2, 8) / 10  # the head may emit padded dims: sliced to 7
    mean, std = np.arange(7, dtype=np.float32), np.full(7, 2.0, np.float32)
    out = np.asarray(unnormalize(a, {"mean": mean, "std": std, "mask": np.array(LIBERO_MASK)}))
    assert out.shape == (2, 7)
    np.testing.assert_allclose(out[:, :6], a[:, :6] * 2.0 + mean[:6], rtol=1e-6)
    np.testing.assert_array_equal(out[:, 6], a[:, 6])


@pytest.mark.sim
def test_unnormalization_and_gripper_end_to_end(ckpt, object_task, base_obs):
    from vvlaps.policies.octo import make_octo_policy

    obs = [random_obs(base_obs, s) for s in range(10, 18)]
    libero = make_octo_policy(str(ckpt), object_task).act(obs, INSTRUCTION).chunks
    ident = make_octo_policy(f"{ckpt},stats=identity", object_task).act(obs, INSTRUCTION).chunks
    flip = make_octo_policy(f"{ckpt},stats=flip_gripper", object_task).act(obs, INSTRUCTION).chunks
    # Same model, same noise: the head's normalised output is `ident`'s arm; libero's arm is it * std + mean.
    np.testing.assert_allclose(libero[..., :6], ident[..., :6] * np.array(ARM_STD) + np.array(ARM_MEAN), atol=1e-6)
    np.testing.assert_array_equal(libero[..., 6], ident[..., 6])  # mask False: the gripper is not un-normalised
    assert {-1.0, 1.0} <= set(np.unique(ident[..., 6]))  # both gripper commands occur in this sample
    np.testing.assert_array_equal(flip[..., 6], -ident[..., 6])  # g -> 1 - g flips the binarised command


# ------------------------------------------------------------------------------------------- readout, batching


@pytest.mark.sim
def test_readout_is_the_mean_over_readout_tokens_at_the_last_window_step(tmp_path, base_obs, object_task):
    from vvlaps.policies.octo import make_octo_policy

    p = make_octo_policy(str(write_checkpoint(tmp_path / "w2", window=2, readouts=3, steps=(7,))), object_task)
    obs = [random_obs(base_obs, 3), random_obs(base_obs, 4)]
    got = p.act(obs, INSTRUCTION).readouts
    images = {
        "image_primary": np.stack([o.images[AGENTVIEW] for o in obs]),
        "image_wrist": np.stack([o.images[WRIST] for o in obs]),
    }
    tokens = np.asarray(direct_outputs(p.model, images, window=2)["readout_action"].tokens)
    assert tokens.shape == (2, 2, 3, 32)
    np.testing.assert_allclose(got, tokens[:, -1].mean(axis=-2), atol=1e-6)
    for wrong in (tokens[:, -1, 0], tokens[:, 0].mean(axis=-2), tokens.mean(axis=(1, 2))):
        assert np.abs(got - wrong).max() > 1e-3


@pytest.mark.sim
def test_batches_equal_one_at_a_time_through_bucket_padding(policy, base_obs):
    from vvlaps.policies.octo import forward
    from vvlaps.policies.octo.policy import OctoPolicy

    p = OctoPolicy(policy.model, "libero_object", buckets=(1, 4))
    obs = [random_obs(base_obs, s) for s in range(20, 26)]
    batched = p.act(obs, INSTRUCTION)  # 6 rows = a full 4-bucket + 2 rows padded to 4
    assert sorted(p.compile_seconds) == [4]
    singles = [p.act([o], INSTRUCTION) for o in obs]
    np.testing.assert_allclose(batched.chunks, np.concatenate([s.chunks for s in singles]), atol=1e-5)
    np.testing.assert_allclose(batched.readouts, np.concatenate([s.readouts for s in singles]), atol=1e-5)
    assert sorted(p.compile_seconds) == [1, 4]
    compiled = forward.chunks_and_readouts._cache_size()
    p.act(obs[:3], INSTRUCTION)
    p.act(obs[1:2], INSTRUCTION)
    assert forward.chunks_and_readouts._cache_size() == compiled  # no new shapes, no recompiles
    assert (p.bucket_for(1), p.bucket_for(2), p.bucket_for(4)) == (1, 4, 4)


@pytest.mark.sim
def test_deterministic_per_seed(policy, ckpt, object_task, base_obs):
    from vvlaps.policies.octo import make_octo_policy

    a, b = random_obs(base_obs, 30), random_obs(base_obs, 31)
    first = policy.act([a, b], INSTRUCTION)
    again = make_octo_policy(str(ckpt), object_task, seed=0).act([a, b], INSTRUCTION)
    np.testing.assert_array_equal(first.chunks, again.chunks)  # same observations + same seed -> same chunks
    swapped = policy.act([b, a], INSTRUCTION)
    np.testing.assert_allclose(swapped.chunks[::-1], first.chunks, atol=1e-5)  # not tied to the batch position
    assert np.abs(first.chunks[0, :, :6] - first.chunks[1, :, :6]).max() > 1e-3
    other = make_octo_policy(str(ckpt), object_task, seed=1)
    seed1 = other.act([a, b], INSTRUCTION)
    assert np.abs(seed1.chunks[..., :6] - first.chunks[..., :6]).max() > 1e-3  # the seed drives the noise
    np.testing.assert_array_equal(seed1.readouts, first.readouts)  # the readout does not depend on the noise
    other.reset(0)
    np.testing.assert_array_equal(other.act([a, b], INSTRUCTION).chunks, first.chunks)


# ------------------------------------------------------------------------------------------------------ errors


@pytest.mark.slow
def test_stats_key_is_chosen_per_suite_and_missing_keys_are_listed(tmp_path, object_task):
    from vvlaps.policies.octo import make_octo_policy

    only = {k: STATS["libero_spatial_no_noops"] for k in ("libero_spatial_no_noops", "libero_goal_no_noops")}
    path = write_checkpoint(tmp_path / "spatial_goal", stats=only, steps=(1,))
    with pytest.raises(ConfigError) as err:
        make_octo_policy(str(path), object_task)
    msg = str(err.value)
    assert "no action statistics for libero_object" in msg and "libero_object_no_noops" in msg
    assert "it has: libero_goal_no_noops, libero_spatial_no_noops" in msg and "stats=KEY" in msg
    assert make_octo_policy(str(path), get_task("libero_spatial", 0)).stats_key == "libero_spatial_no_noops"
    assert make_octo_policy(f"{path},stats=libero_goal_no_noops", object_task).stats_key == "libero_goal_no_noops"
    with pytest.raises(ConfigError, match="no action statistics for 'libero_90'"):
        make_octo_policy(f"{path},stats=libero_90", object_task)
    bare = write_checkpoint(tmp_path / "bare", stats={"libero_90": STATS["libero_spatial_no_noops"]}, steps=(1,))
    assert make_octo_policy(str(bare), get_task("libero_90", 0)).stats_key == "libero_90"
    flat = write_checkpoint(tmp_path / "flat", stats=STATS["libero_object_no_noops"], steps=(1,))
    assert make_octo_policy(str(flat), get_task("libero_goal", 0)).stats_key == "action"


@pytest.mark.slow
def test_checkpoint_spec_and_path_errors(ckpt, tmp_path, object_task, policy):
    from vvlaps.policies.octo import make_octo_policy, parse_spec

    assert parse_spec("/a/user@host/ckpt@300000,stats=libero_90") == parse_spec("/a/user@host/ckpt@300000").__class__(
        "/a/user@host/ckpt", 300000, "libero_90"
    )
    cases = {
        "/does/not/exist": "Octo checkpoint /does/not/exist does not exist",
        str(tmp_path): "is not an Octo checkpoint: it has no config.json",
        f"{ckpt}@300": "has no step 300; available steps: 100, 200",
        f"{ckpt}@latest": "a step is written @STEP with an integer",  # read literally: no such folder
        f"{ckpt},temperature=0": "bad octo policy option 'temperature=0'",
        f"{ckpt},jpeg=0": "bad octo policy option jpeg=0",
        f"{ckpt},jpeg=101": "bad JPEG quality 101",
        f"{ckpt},render=big": "bad octo policy option render=big",
        f"{ckpt},norm=minmax": "bad Octo normalisation 'minmax'",
        "": "the octo policy needs a checkpoint",
        "hf://rail-berkeley/octo-base-1.5@300000": "cannot load a chosen step from hf://",
        "hf://rail-berkeley/octo-base-1.5": "HF_HUB_OFFLINE=1",  # Octo's own load failed (no hub): wrapped
    }
    for rest, fragment in cases.items():
        with pytest.raises(ConfigError) as err:
            make_octo_policy(rest, object_task)
        assert fragment in str(err.value), (rest, str(err.value))
        assert "\n" not in str(err.value)
    older = make_octo_policy(f"{ckpt}@100", object_task)
    assert older.name.endswith("@100")
    assert (
        np.abs(older.model.params["heads_action"]["kernel"] - policy.model.params["heads_action"]["kernel"]).max() > 0
    )


def test_missing_octo_dependency_is_named(monkeypatch, object_task):
    from vvlaps.policies.octo import OctoUnavailableError, make_octo_policy

    for name in [m for m in sys.modules if m == "octo" or m.startswith("octo.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "jax", None)  # Octo is there, one of its dependencies is not
    with pytest.raises(OctoUnavailableError, match=r"Octo is installed but importing it failed: .*jax"):
        make_octo_policy("/does/not/exist", object_task)


def test_cli_without_octo_says_how_to_install():
    # Hermetic even where Octo is installed: a first meta-path finder answers for `octo` exactly as Python does
    # when a package is absent.
    proc = vvlaps_with_python(["-c", WITHOUT_OCTO, "run", "--policy", "octo:/does/not/exist"])
    assert_one_line_error(proc, "the octo policy needs the Octo package, which is not installed", "docs/octo.md")
    assert "not on PyPI" in proc.stderr and "does not exist" not in proc.stderr


@pytest.mark.slow
def test_cli_with_octo_and_a_wrong_path_says_the_path_is_wrong():
    import os

    env = {"PYTHONPATH": os.pathsep.join(filter(None, [str(FAKE), os.environ.get("PYTHONPATH")]))}
    proc = vvlaps("run", "--policy", "octo:/does/not/exist", env=env)
    assert_one_line_error(proc, "error: Octo checkpoint /does/not/exist does not exist", "config.json")


WITHOUT_OCTO = """
import sys

class NoOcto:
    def find_spec(self, name, path=None, target=None):
        if name == "octo" or name.startswith("octo."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)

sys.meta_path.insert(0, NoOcto())
from vvlaps.cli import main
sys.exit(main(sys.argv[1:]))
"""


def vvlaps_with_python(args: list[str]):
    import os
    import subprocess

    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=300, env=dict(os.environ))
