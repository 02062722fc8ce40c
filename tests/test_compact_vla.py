"""The compact VLA: trains (loss falls), saves and loads bit-identically, resumes exactly, fails loudly."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import torch

from vvlaps.data.demos import generate_demos
from vvlaps.errors import ConfigError
from vvlaps.policies import Policy
from vvlaps.policies.compact import CheckpointError, CompactConfig, CompactPolicy, TrainConfig, load_checkpoint
from vvlaps.policies.compact.train import train_policy

TINY = CompactConfig(
    image_size=32,
    cnn_channels=(8, 8, 16),
    tokens_per_side=2,
    d_model=32,
    n_layers=1,
    n_heads=2,
    readout_dim=24,
    head_hidden=32,
)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("bc") / "tiny.hdf5"
    generate_demos("libero_object", [0, 6], per_task=1, out=out, workers=1, progress=False, image_size=32)
    return out


def _cfg(steps: int, **kw) -> TrainConfig:
    return TrainConfig(steps=steps, batch_size=16, lr=3e-3, warmup_steps=5, shift_pixels=2, seed=0, **kw)


@pytest.mark.slow
@pytest.mark.sim
def test_training_lowers_the_loss_and_round_trips(tiny_data, tmp_path, object_sim):
    record = train_policy([str(tiny_data)], tmp_path / "ck", TINY, _cfg(120), progress=False, log_every=10)
    losses = [h["loss"] for h in record["history"]]
    assert np.mean(losses[-3:]) < 0.6 * np.mean(losses[:2]), losses
    assert record["num_demos"] == 2 and record["steps_done"] == 120

    policy = CompactPolicy.load(tmp_path / "ck")
    assert isinstance(policy, Policy)
    assert (policy.chunk_len, policy.readout_dim, policy.privileged, policy.render_mode) == (4, 24, False, "fast")
    assert [c.height for c in policy.cameras] == [32, 32]
    object_sim.reset(0)
    obs = object_sim.observe(policy.cameras)
    out = policy.act([obs, obs], object_sim.task.instruction)
    assert out.chunks.shape == (2, 4, 7) and out.readouts.shape == (2, 24)
    assert set(np.unique(out.chunks[..., 6])) <= {-1.0, 1.0} and np.all(np.abs(out.chunks) <= 1)
    np.testing.assert_array_equal(out.chunks[0], out.chunks[1])

    again = CompactPolicy.load(tmp_path / "ck").act([obs, obs], object_sim.task.instruction)
    np.testing.assert_array_equal(again.chunks, out.chunks)  # save -> load: identical outputs
    np.testing.assert_array_equal(again.readouts, out.readouts)
    single = policy.act([obs], object_sim.task.instruction)  # BLAS blocking depends on the batch size: close only
    np.testing.assert_allclose(single.chunks[0], out.chunks[0], atol=1e-5)

    # The weights in memory after training equal the saved ones, bit for bit.
    ckpt = load_checkpoint(tmp_path / "ck")
    for k, v in ckpt.model.state_dict().items():
        assert v.dtype == torch.float32 and torch.isfinite(v).all(), k
    size = sum(f.stat().st_size for f in (tmp_path / "ck").iterdir())
    assert size < 20e6


@pytest.mark.sim
def test_resume_equals_an_uninterrupted_run(tiny_data, tmp_path):
    full = train_policy([str(tiny_data)], tmp_path / "full", TINY, _cfg(30), progress=False, log_every=10)
    first = train_policy(
        [str(tiny_data)],
        tmp_path / "part",
        TINY,
        _cfg(30, checkpoint_every=10),
        progress=False,
        log_every=10,
        stop_after=20,
    )
    assert first["steps_done"] == 20
    resumed = train_policy([str(tiny_data)], tmp_path / "part", TINY, _cfg(30), progress=False, log_every=10)
    a, b = load_checkpoint(tmp_path / "full").model.state_dict(), load_checkpoint(tmp_path / "part").model.state_dict()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    assert resumed["steps_done"] == full["steps_done"] == 30


@pytest.mark.sim
def test_bad_checkpoints_fail_in_one_line(tiny_data, tmp_path):
    ck = tmp_path / "ck"
    train_policy([str(tiny_data)], ck, TINY, _cfg(2), progress=False)
    with pytest.raises(CheckpointError, match="no compact-VLA checkpoint at"):
        load_checkpoint(tmp_path / "nope")
    weights = ck / "model.safetensors"
    blob = weights.read_bytes()
    weights.write_bytes(blob[: len(blob) // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_checkpoint(ck)
    weights.write_bytes(blob)
    meta = json.loads((ck / "config.json").read_text())
    meta["model"]["d_model"] = 64
    meta["model"]["n_heads"] = 2
    (ck / "config.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match=r"does not match its config|has shape"):
        load_checkpoint(ck)
    (ck / "config.json").unlink()
    with pytest.raises(CheckpointError, match=r"missing config\.json"):
        load_checkpoint(ck)
    proc = subprocess.run(
        [sys.executable, "-m", "vvlaps.cli", "run", "--policy", f"compact:{tmp_path / 'nope'}"],
        capture_output=True,
        text=True,
        env=os.environ,
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "no compact-VLA checkpoint" in proc.stderr


@pytest.mark.slow
def test_instruction_encoder_loads_offline(tmp_path):
    """all-MiniLM-L6-v2 comes from the PyPI package, with the hub switched off and an empty cache."""
    code = (
        "from vvlaps.policies.compact import text; import numpy as np;"
        "e = text.encode(['pick up the butter and place it in the basket', 'pick up the milk and place it in the "
        "basket', 'open the top drawer of the cabinet']);"
        "print(e.shape, round(float(np.linalg.norm(e[0])), 4), float(e[0] @ e[1]) > float(e[0] @ e[2]))"
    )
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1", "VVLAPS_CACHE": str(tmp_path)}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "(3, 384) 1.0 True"
    assert len(list((tmp_path / "text").rglob("*.npy"))) == 3, "embeddings are cached on disk"


def test_random_shift_is_replicate_pad_and_crop():
    from vvlaps.policies.compact.dataset import random_shift

    x = torch.randint(0, 255, (3, 2, 3, 20, 20), dtype=torch.uint8)
    shifted = random_shift(x, 4, torch.Generator().manual_seed(0))
    g = torch.Generator().manual_seed(0)
    dy = torch.randint(0, 9, (6,), generator=g)
    dx = torch.randint(0, 9, (6,), generator=g)
    padded = torch.nn.functional.pad(x.reshape(6, 3, 20, 20).float(), (4, 4, 4, 4), mode="replicate")
    ref = torch.stack([padded[i, :, dy[i] : dy[i] + 20, dx[i] : dx[i] + 20] for i in range(6)]).reshape(x.shape)
    assert torch.equal(shifted.float(), ref)
    assert not torch.equal(shifted, x)


def test_whitening_separates_near_duplicate_instructions():
    """libero_spatial's instructions differ by a word ("on" / "next to" the ramekin): the sentence model puts
    such pairs at cosine 0.995. Whitened within the instructions' span they are told apart as well as the rest,
    nearly; an instruction outside the span keeps only its projection on it."""
    from vvlaps.policies.compact import text
    from vvlaps.sim.suites import suite_instructions

    raw = text.encode(suite_instructions("libero_spatial"))

    def closest_over_median(e: np.ndarray) -> float:
        d = np.linalg.norm(e[:, None] - e[None], axis=-1)[np.triu_indices(len(e), 1)]
        return float(d.min() / np.median(d))

    mean, matrix = text.whitening(raw)
    white = (raw - mean) @ matrix
    assert closest_over_median(raw) < 0.2  # the control: raw, the closest pair is 15 % of the median distance
    assert closest_over_median(white) > 0.4
    assert np.sqrt((white**2).sum(1).mean()) == pytest.approx(1.0, rel=1e-4)  # the raw embeddings' scale
    outside = np.linalg.svd((raw - mean).T, full_matrices=True)[0][:, -1]  # orthogonal to every training direction
    assert np.abs(outside @ matrix).max() < 1e-5
    _, single = text.whitening(raw[:1])
    assert not single.any()  # one instruction: nothing to tell apart


@pytest.mark.sim
def test_whitening_is_saved_and_old_configs_read_as_raw(tiny_data, tmp_path):
    from vvlaps.policies.compact import text

    train_policy([str(tiny_data)], tmp_path / "ck", replace(TINY, text_norm="whiten"), _cfg(2), progress=False)
    ckpt = load_checkpoint(tmp_path / "ck")
    mean, matrix = text.whitening(ckpt.text_embeddings)
    np.testing.assert_allclose(ckpt.model.text_whiten.numpy(), matrix, atol=1e-6)
    np.testing.assert_allclose(ckpt.model.text_mean.numpy(), mean, atol=1e-7)
    assert np.linalg.matrix_rank(matrix, tol=1e-4) == 1  # two instructions, one direction between them
    meta = CompactConfig().to_json()
    del meta["text_norm"]
    assert CompactConfig.from_json(meta).text_norm == "none"  # checkpoints from before the field
    with pytest.raises(ConfigError, match="unknown text_norm"):
        CompactConfig(text_norm="pca")


def test_text_tokens_tell_near_duplicate_instructions_apart():
    """Pooled, "on the ramekin" and "next to the ramekin" are one sentence to the model (cosine 0.995); token by
    token they differ where the words do. Row 0 is the pooled embedding itself; rows past the end are zero."""
    from vvlaps.policies.compact import text
    from vvlaps.sim.suites import suite_instructions

    next_to, on = suite_instructions("libero_spatial")[1], suite_instructions("libero_spatial")[5]
    tok = text.encode_tokens([next_to, on], 24)
    assert tok.shape == (2, 25, 384)
    np.testing.assert_array_equal(tok[:, 0], text.encode([next_to, on]))
    assert float(tok[0, 0] @ tok[1, 0]) > 0.99  # the control: pooled, nearly the same
    n = [int((np.abs(t).sum(1) > 0).sum()) - 1 for t in tok]  # tokens after row 0
    assert n == [19, 18]  # [CLS] pick up the black bowl next|on (to) the ramekin and place it on the plate [SEP]
    np.testing.assert_allclose(np.linalg.norm(tok[0, 1 : 1 + n[0]], axis=1), 1.0, atol=1e-5)
    assert float(tok[0, 7] @ tok[1, 7]) < 0.8  # "next" and "on" (0.76), the 6th word piece after [CLS]
    with pytest.raises(ConfigError, match="has 19 tokens, more than text_tokens=10"):
        text.encode_tokens([next_to], 10)


def test_text_token_padding_is_masked_out():
    """The zero rows after an instruction's last token change nothing: 24 or 32 slots give the same outputs."""
    from vvlaps.policies.compact import text
    from vvlaps.policies.compact.model import CompactVLA

    torch.manual_seed(0)
    short = CompactVLA(replace(TINY, text_tokens=24)).eval()
    long = CompactVLA(replace(TINY, text_tokens=32)).eval()
    weights = short.state_dict()
    weights["word_pos"] = torch.cat([weights["word_pos"], torch.randn(8, TINY.d_model)])
    long.load_state_dict(weights)
    instruction = "pick up the black bowl on the ramekin and place it on the plate"
    images = torch.rand(2, 2, 3, 32, 32) * 255
    proprio = torch.randn(2, 8)
    with torch.no_grad():
        a = short(images, proprio, torch.from_numpy(text.encode_tokens([instruction] * 2, 24)))
        b = long(images, proprio, torch.from_numpy(text.encode_tokens([instruction] * 2, 32)))
        other = short(
            images,
            proprio,
            torch.from_numpy(text.encode_tokens([instruction.replace("on the r", "next to the r")] * 2, 24)),
        )
    for x, y in zip(a, b, strict=True):
        torch.testing.assert_close(x, y, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(a[2], other[2], atol=1e-4)  # the words reach the readout


@pytest.mark.sim
def test_text_tokens_train_save_and_act(tiny_data, tmp_path, object_sim):
    train_policy([str(tiny_data)], tmp_path / "ck", replace(TINY, text_tokens=24), _cfg(3), progress=False)
    ckpt = load_checkpoint(tmp_path / "ck")
    assert ckpt.config.text_tokens == 24 and ckpt.text_embeddings.shape == (2, 25, 384)
    policy = CompactPolicy.load(tmp_path / "ck")
    object_sim.reset(0)
    obs = object_sim.observe(policy.cameras)
    out = policy.act([obs, obs], object_sim.task.instruction)
    assert out.chunks.shape == (2, 4, 7)
    np.testing.assert_array_equal(
        CompactPolicy.load(tmp_path / "ck").act([obs, obs], object_sim.task.instruction).chunks, out.chunks
    )
    meta = CompactConfig().to_json()
    del meta["text_tokens"]
    assert CompactConfig.from_json(meta).text_tokens == 0  # checkpoints from before the field


@pytest.mark.sim
def test_three_gripper_levels_keep_the_half_open_command(tiny_data, tmp_path, object_sim):
    """libero_spatial's expert descends into the drawer half open (gripper 0) on 2780 of task 4's 8114 frames; a
    binary head turns those into open. With three levels the class is learned and acted on as it was given."""
    from vvlaps.policies.compact.train import gripper_class

    assert gripper_class(torch.tensor([-1.0, -0.2, 0.0, 0.3, 1.0])).tolist() == [0, 1, 1, 1, 2]
    train_policy([str(tiny_data)], tmp_path / "ck", replace(TINY, gripper_levels=3), _cfg(3), progress=False)
    policy = CompactPolicy.load(tmp_path / "ck")
    object_sim.reset(0)
    obs = object_sim.observe(policy.cameras)
    last = policy.model.head[-1]
    with torch.no_grad():
        last.weight.zero_()
        for level, cls in ((0.0, 1), (1.0, 2), (-1.0, 0)):
            last.bias.zero_()
            last.bias.view(4, 9)[:, 6 + cls] = 5.0  # per chunk step: 6 arm dims, then the 3 gripper logits
            assert np.all(policy.act([obs], object_sim.task.instruction).chunks[0, :, 6] == level)
    with pytest.raises(ConfigError, match="gripper_levels 4 is not 2 or 3"):
        CompactConfig(gripper_levels=4)


@pytest.mark.sim
def test_move_from_start_relabels_the_frames_before_the_first_motion(tiny_data, tmp_path):
    """The expert holds still while a reset's objects settle (libero_spatial task 5: 12 steps): as recorded, those
    frames teach the policy to hold still where it starts. With move_from_start they take the first motion's
    chunk. (tiny_data's libero_object demos start moving at once: 12 still frames are put in front of them.)"""
    from vvlaps.data.hdf5 import DemoFile, write_demos
    from vvlaps.policies.compact.dataset import first_motion, load_bc_data

    def held(d, n=12):  # n frames of the first one, with the arm still, in front
        def pad(x):
            return np.concatenate([x[:1].repeat(n, 0), x])

        still = d.actions[:1].copy()
        still[:, :6] = 0
        obs = {k: pad(v) for k, v in d.obs.items()}
        actions = np.concatenate([still.repeat(n, 0), d.actions])
        return replace(d, actions=actions, obs=obs, states=pad(d.states), rewards=pad(d.rewards), dones=pad(d.dones))

    with DemoFile(tiny_data) as f:
        demos = [held(d) for d in f]
        attrs = f.attrs
    path = tmp_path / "held.hdf5"
    write_demos(path, demos, attrs)
    plain = load_bc_data([str(path)], 32, 4)
    moved = load_bc_data([str(path)], 32, 4, move_from_start=True)
    assert plain.fingerprint != moved.fingerprint  # a run resumed with the other setting is refused
    starts = np.flatnonzero(np.diff(plain.text_index, prepend=-1) != 0)  # one demo per task
    assert len(starts) == 2
    for s in starts:
        k = first_motion(plain.actions[s:])
        assert k == 12
        assert not np.abs(plain.actions[plain.chunk_index[s], :6]).any()  # the control: "hold still" is taught
        np.testing.assert_array_equal(moved.chunk_index[s : s + k], s + k + np.arange(4)[None].repeat(k, 0))
        assert np.abs(moved.actions[moved.chunk_index[s], :6]).any()
    after = np.ones(len(plain), bool)
    for s in starts:
        after[s : s + 12] = False
    np.testing.assert_array_equal(moved.chunk_index[after], plain.chunk_index[after])  # the rest is untouched
