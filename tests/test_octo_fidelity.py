"""Octo as its LIBERO fine-tuning saw the world: the image pipeline (render size, TF Lanczos, JPEG), the
normalisation read from the checkpoint, warm-up before the clock, provenance, and the bad-input errors.

Against the fake `octo` (tests/fake_octo), as tests/test_octo_adapter.py; the comparison with TensorFlow's own
resize runs only where TensorFlow is installed (the Octo venv of docs/octo.md).
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

from octo_checkpoints import (  # noqa: F401  (fixtures)
    ARM_MEAN,
    ARM_STD,
    FAKE,
    INSTRUCTION,
    STATS,
    action_stats,
    base_obs,
    ckpt,
    direct_readout,
    fake_octo,
    object_task,
    policy,
    random_obs,
    write_checkpoint,
)
from test_errors import assert_one_line_error, vvlaps
from vvlaps.errors import ConfigError
from vvlaps.policies.octo.images import jpeg_round_trip, lanczos_weights, resize_lanczos3
from vvlaps.policies.octo.normalization import normalization_type
from vvlaps.sim.types import AGENTVIEW, WRIST


def smooth_image(seed: int, size: int = 256) -> np.ndarray:
    """A camera-like image: smooth gradients and a few sharp edges (random noise would exaggerate resize gaps)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:size, 0:size] / size
    img = np.stack([128 + 100 * np.sin(6 * x + c) * np.cos(4 * y - c) for c in range(3)], axis=-1)
    for _ in range(6):
        r0, c0 = rng.integers(0, size - 40, 2)
        img[r0 : r0 + 40, c0 : c0 + 40] = rng.integers(0, 256, 3)
    return np.clip(img, 0, 255).astype(np.uint8)


# -------------------------------------------------------------------------------------------------- image pipeline


def test_lanczos_weights_are_tf_antialiased_spans():
    w = lanczos_weights(256, 128)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-6)
    assert (w != 0).sum(axis=1).max() == 12  # radius 3 stretched by the 2x downscale: 12 taps, not 6
    up = lanczos_weights(128, 256)
    assert (up != 0).sum(axis=1).max() <= 6  # upscaling interpolates: no stretch
    same = lanczos_weights(64, 64)
    np.testing.assert_allclose(same, np.eye(64), atol=1e-6)


def test_resize_is_close_to_pil_lanczos_but_not_pil():
    from PIL import Image

    img = smooth_image(0)
    ours = resize_lanczos3(img, 128, 128)
    pil = np.asarray(Image.fromarray(img).resize((128, 128), Image.Resampling.LANCZOS))
    nearest = img[::2, ::2]
    gap = np.abs(ours.astype(int) - pil).mean()
    assert 0 < gap < 0.5  # the same filter, PIL's fixed-point arithmetic: a fraction of a grey level apart
    assert np.abs(ours.astype(int) - nearest).mean() > 2 * gap
    assert resize_lanczos3(img, 256, 256) is img


def test_resize_and_jpeg_match_tensorflow_where_installed():
    tf = pytest.importorskip("tensorflow", reason="TensorFlow is not installed (it comes with Octo's venv)")
    for seed in range(3):
        img = smooth_image(seed)
        ref = tf.image.resize(img, (128, 128), method="lanczos3", antialias=True)
        ref = tf.cast(tf.clip_by_value(tf.round(ref), 0, 255), tf.uint8).numpy()  # dlimp's resize_image
        diff = np.abs(resize_lanczos3(img, 128, 128).astype(int) - ref)
        assert diff.max() <= 1 and diff.mean() < 0.01, (diff.mean(), diff.max())
        for quality in (75, 95):  # the stored data's JPEGs, encoded and decoded by TensorFlow
            tf_jpeg = tf.io.decode_jpeg(tf.io.encode_jpeg(img, quality=quality)).numpy()
            np.testing.assert_array_equal(jpeg_round_trip(img, quality), tf_jpeg)


def test_jpeg_round_trip_moves_pixels_a_little():
    img = smooth_image(1)
    out = jpeg_round_trip(img, 95)
    assert out.shape == img.shape and out.dtype == np.uint8
    assert 0.2 < np.abs(out.astype(int) - img).mean() < 3
    assert np.array_equal(jpeg_round_trip(img, 95), out)  # deterministic


@pytest.mark.sim
def test_jpeg_option_reaches_the_model_and_the_record(ckpt, object_task, base_obs):
    from vvlaps.policies.octo import make_octo_policy

    p = make_octo_policy(f"{ckpt},jpeg=90", object_task)
    obs = random_obs(base_obs, 5, sizes={AGENTVIEW: (256, 256), WRIST: (256, 256)})
    obs = dataclasses.replace(obs, images={k: smooth_image(i) for i, k in enumerate((AGENTVIEW, WRIST))})
    got = p.act([obs], INSTRUCTION).readouts
    primary = jpeg_round_trip(obs.images[AGENTVIEW], 90)
    wrist = resize_lanczos3(jpeg_round_trip(obs.images[WRIST], 90), 128, 128)  # JPEG at the stored size, then resize
    want = direct_readout(p.model, {"image_primary": primary[None], "image_wrist": wrist[None]})
    np.testing.assert_allclose(got, want, atol=1e-6)
    plain = make_octo_policy(str(ckpt), object_task).act([obs], INSTRUCTION).readouts
    assert np.abs(got - plain).max() > 1e-4
    assert p.settings["jpeg_quality"] == 90 and p.settings["render"][WRIST] == [256, 256]
    assert p.settings["model_input"]["image_wrist"] == [128, 128]


# ---------------------------------------------------------------------------------------------------- normalisation


def test_normalization_type_is_read_from_the_training_configs(tmp_path):
    lst = {"dataset_kwargs": {"dataset_kwargs_list": [{"name": "a", "action_proprio_normalization_type": "bounds"}]}}
    (tmp_path / "finetune_config.json").write_text(json.dumps(lst))
    assert normalization_type(tmp_path, {}, "a") == ("bounds", "finetune_config.json")
    assert normalization_type(tmp_path, {}, "a", override="normal") == ("normal", "the norm= option")
    mixed = {"name": "b", "action_proprio_normalization_type": "NormalizationType.NORMAL"}
    lst["dataset_kwargs"]["dataset_kwargs_list"].append(mixed)
    (tmp_path / "finetune_config.json").write_text(json.dumps(lst))
    assert normalization_type(tmp_path, {}, "b")[0] == "normal"  # the entry named like the statistics
    with pytest.raises(ConfigError, match="normalised differently"):
        normalization_type(tmp_path, {}, "libero_object_no_noops")
    (tmp_path / "finetune_config.json").unlink()
    single = {"dataset_kwargs": {"name": "x"}}  # a dataset without the key: Octo's default
    assert normalization_type(tmp_path, single, "x") == ("normal", "config.json")
    oxe = {"dataset_kwargs": {"oxe_kwargs": {"action_proprio_normalization_type": "bounds"}}}
    assert normalization_type(None, oxe, "x")[0] == "bounds"
    with pytest.raises(ConfigError) as err:
        normalization_type(tmp_path, {"model": {}}, "x")
    assert "dataset_kwargs.action_proprio_normalization_type" in str(err.value) and "norm=" in str(err.value)
    with pytest.raises(ConfigError, match="unknown Octo action_proprio_normalization_type 'minmax'"):
        normalization_type(None, {"dataset_kwargs": {"name": "x", "action_proprio_normalization_type": "minmax"}}, "x")


P01 = [-0.9, -0.8, -0.7, -0.3, -0.2, -0.1, 0.0]
P99 = [0.9, 0.6, 0.5, 0.3, 0.25, 0.2, 1.0]


@pytest.mark.sim
def test_bounds_checkpoints_are_unnormalised_with_percentiles(tmp_path, object_task, base_obs):
    from vvlaps.policies.octo import make_octo_policy

    bounds = dict(action_stats([*ARM_MEAN, 0.5], [*ARM_STD, 0.49]))
    bounds["action"] = {**bounds["action"], "p01": P01, "p99": P99}
    path = write_checkpoint(tmp_path / "bounds", stats={**STATS, "libero_object_no_noops": bounds}, steps=(1,))
    entry = {"name": "libero_object_no_noops", "action_proprio_normalization_type": "bounds"}
    kwargs = {"dataset_kwargs_list": [entry]}
    (path / "finetune_config.json").write_text(json.dumps({"dataset_kwargs": kwargs}))
    p = make_octo_policy(str(path), object_task)
    assert (p.normalization, p.normalization_source) == ("bounds", "finetune_config.json")
    obs = [random_obs(base_obs, s) for s in range(40, 44)]
    got = p.act(obs, INSTRUCTION).chunks
    raw = make_octo_policy(f"{path},stats=identity,norm=normal", object_task).act(obs, INSTRUCTION).chunks
    lo, hi = np.array(P01[:6]), np.array(P99[:6])
    np.testing.assert_allclose(got[..., :6], (raw[..., :6] + 1) * (hi - lo) / 2 + lo, atol=1e-6)
    np.testing.assert_array_equal(got[..., 6], raw[..., 6])  # mask False: the gripper as the head emitted it
    with pytest.raises(ConfigError, match="lack p01/p99, which bounds un-normalisation needs"):
        make_octo_policy(f"{path},stats=identity,norm=bounds", object_task)


# ------------------------------------------------------------------------------------------- warm-up, provenance


@pytest.mark.slow
def test_warmup_compiles_every_bucket_the_calls_need(policy):
    from vvlaps.policies.octo.policy import OctoPolicy

    p = OctoPolicy(policy.model, "libero_object", buckets=(1, 4, 8), folder=None, normalization="normal")
    spent = p.warmup((1, 2, 3))
    assert sorted(p.compile_seconds) == [1, 4] and spent >= sum(p.compile_seconds.values()) > 0
    assert p.warmup((1, 4)) < spent and sorted(p.compile_seconds) == [1, 4]  # nothing new to compile
    p.warmup((20,))  # above the largest bucket: split into 8s
    assert sorted(p.compile_seconds) == [1, 4, 8]


def test_search_batch_sizes_cover_every_in_flight_request():
    from vvlaps.eval.planning import policy_batch_sizes
    from vvlaps.policies.base import warm_up
    from vvlaps.search.config import SearchConfig

    assert policy_batch_sizes(SearchConfig(), 1) == (1,)
    assert policy_batch_sizes(SearchConfig(), 2) == (1, 2)
    assert policy_batch_sizes(SearchConfig(expansion="all"), 2)[-1] == 2 * SearchConfig().num_candidates
    assert warm_up(object()) == 0.0  # a policy without warmup (written before the protocol had it)


@pytest.mark.sim
def test_runner_warms_up_before_the_clock_and_records_settings(object_sim, ckpt, object_task):
    from vvlaps.eval.runner import run_episode
    from vvlaps.policies.octo import make_octo_policy
    from vvlaps.sim.suites import EvalProtocol

    p = make_octo_policy(str(ckpt), object_task)  # a fresh policy: nothing compiled yet
    saved = object_sim.task
    object_sim.task = dataclasses.replace(saved, protocol=EvalProtocol(max_steps=8))
    try:
        res = run_episode(object_sim, p, 0, seed=0)
    finally:
        object_sim.task = saved
    assert res.decisions == 2 and 1 in p.compile_seconds
    # compiled in the warm-up, not inside the episode's clock; warmup_s is recorded to the millisecond (the fake
    # model compiles in ~1 ms: 0.00107 s was recorded as 0.001), so the compile time is compared rounded alike
    assert res.warmup_s >= round(p.compile_seconds[1], 3) and p.compile_seconds[1] > 0
    settings = res.config["policy_settings"]
    assert settings["normalization"] == "normal" and settings["stats_key"] == "libero_object_no_noops"
    assert settings["render"] == {AGENTVIEW: [256, 256], WRIST: [256, 256]}
    stack = res.provenance["octo_stack"]
    assert stack["jax"] != "not installed" and {"flax", "orbax-checkpoint", "transformers", "octo"} <= set(stack)


# ---------------------------------------------------------------------------------------------- spec and bad input


def test_paths_with_at_signs_are_read_literally(tmp_path):
    from vvlaps.policies.octo import parse_spec

    assert parse_spec("/ckpts/run@2025-06-21").path == "/ckpts/run@2025-06-21"
    assert parse_spec("/ckpts/run@2025-06-21@300").step == 300
    (tmp_path / "run@2025").mkdir()
    literal = parse_spec(f"{tmp_path}/run@2025")
    assert (literal.path, literal.step) == (f"{tmp_path}/run@2025", None)  # an existing folder wins
    assert parse_spec(f"{tmp_path}/run@2025,render=model,jpeg=95").render_size is None


@pytest.mark.slow
def test_bad_checkpoints_fail_in_one_line_with_exit_2(tmp_path, ckpt):
    import shutil

    env = {"PYTHONPATH": os.pathsep.join(filter(None, [str(FAKE), os.environ.get("PYTHONPATH")]))}
    no_stats = shutil.copytree(ckpt, tmp_path / "no_stats")
    (no_stats / "dataset_statistics.json").unlink()
    wide = shutil.copytree(ckpt, tmp_path / "window")
    config = json.loads((wide / "config.json").read_text())
    (wide / "config.json").write_text(json.dumps({**config, "window_size": 3}))
    cases = {
        str(no_stats): "it has no dataset_statistics.json",
        f"{ckpt},stats=libero_90_no_noops": "no action statistics for 'libero_90_no_noops'; it has:",
        str(wide): "says window_size 3 but its example batch has window 1",
    }
    for spec, message in cases.items():
        proc = vvlaps("run", "--suite", "libero_object", "--task", "0", "--policy", f"octo:{spec}", env=env)
        assert_one_line_error(proc, message)
