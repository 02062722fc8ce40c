"""Multi-layer readouts of the compact VLA (``compact:DIR,readout=last|mean|concat``) and the value heads on them."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import make_tiny_policy
from test_errors import assert_one_line_error, vvlaps
from vvlaps.errors import ConfigError
from vvlaps.policies.compact import CompactPolicy
from vvlaps.search.mcts import check_fit
from vvlaps.sim.types import AGENTVIEW, WRIST, Observation
from vvlaps.value.model import ValueHead, save_value_head

INSTRUCTION = "pick up the alphabet soup and place it in the basket"


def _obs(policy, seed: int) -> Observation:
    rng = np.random.default_rng(seed)
    size = policy.cfg.image_size
    images = {cam: rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for cam in (AGENTVIEW, WRIST)}
    ee, aa, grip = rng.normal(size=3), rng.normal(size=3), rng.normal(size=2)
    return Observation(images, ee, aa, grip, np.zeros(7), state=None)  # type: ignore[arg-type]  # not simulated


def test_every_option_gives_the_same_chunks_and_its_own_features():
    base = make_tiny_policy([INSTRUCTION], n_layers=2)
    obs = [_obs(base, s) for s in range(3)]
    last = base.act(obs, INSTRUCTION)
    mean = CompactPolicy(base.ckpt, name="t", readout_layers="mean")
    concat = CompactPolicy(base.ckpt, name="t", readout_layers="concat")
    out_mean, out_concat = mean.act(obs, INSTRUCTION), concat.act(obs, INSTRUCTION)
    np.testing.assert_array_equal(out_mean.chunks, last.chunks)  # hooks read, they do not change the pass
    np.testing.assert_array_equal(out_concat.chunks, last.chunks)
    d = base.cfg.d_model
    assert (base.readout_dim, mean.readout_dim, concat.readout_dim) == (24, d, 2 * d)
    assert out_mean.readouts.shape == (3, d) and out_concat.readouts.shape == (3, 2 * d)
    per_layer = out_concat.readouts.reshape(3, 2, d)
    np.testing.assert_allclose(out_mean.readouts, per_layer.mean(axis=1), atol=1e-6)
    assert np.abs(per_layer[:, 0] - per_layer[:, 1]).max() > 1e-3  # two layers, two different states
    assert mean.name == "t,readout=mean" and mean.settings == {"readout_layers": "mean"}
    # A second call reads only its own layers (none left over from the first), batch 1 as batch 3 to float error.
    np.testing.assert_allclose(mean.act(obs[:1], INSTRUCTION).readouts, out_mean.readouts[:1], atol=1e-5)
    with pytest.raises(ConfigError, match="bad readout option 'first'"):
        CompactPolicy(base.ckpt, readout_layers="first")


def test_a_head_refuses_features_of_another_option():
    base = make_tiny_policy([INSTRUCTION], n_layers=2)
    mean = CompactPolicy(base.ckpt, name="t", readout_layers="mean")
    head = ValueHead(mean.readout_dim, 8, meta={"readout_layers": "concat"})
    with pytest.raises(ConfigError, match="trained on readout=concat features but t,readout=mean emits readout=mean"):
        check_fit(mean, value_fn=head)
    check_fit(mean, value_fn=ValueHead(mean.readout_dim, 8, {"readout_layers": "mean"}))
    old = ValueHead(24, 8)  # a head from before the option existed: trained on the last layer's readout
    check_fit(base, value_fn=old)
    with pytest.raises(ConfigError, match="readout=last features"):
        check_fit(mean, value_fn=old)


def test_the_cli_refuses_a_mismatched_head_in_one_line(tmp_path):
    from vvlaps.policies.compact import save_checkpoint

    base = make_tiny_policy([INSTRUCTION], n_layers=2)
    save_checkpoint(tmp_path / "vla", base.ckpt)
    save_value_head(tmp_path / "head", ValueHead(base.readout_dim, 8))  # trained on the default readouts
    proc = vvlaps(
        "run", "--policy", f"compact:{tmp_path / 'vla'},readout=concat", "--planner", "vvlaps", "--budget", "5",
        "--library", "vlaps-public", "--value", str(tmp_path / "head"),
    )  # fmt: skip
    assert_one_line_error(proc, "trained on readout=last features", ",readout=last")
    assert_one_line_error(vvlaps("run", "--policy", f"compact:{tmp_path / 'vla'},layers=2"), "unknown compact option")
