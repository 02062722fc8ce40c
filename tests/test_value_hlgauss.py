"""HL-Gauss value heads (`vvlaps.value.hlgauss`, `train-value --loss hl-gauss`) and class-weighted training."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from test_value import _synthetic
from vvlaps.value import hlgauss
from vvlaps.value.config import ValueTrainConfig
from vvlaps.value.dataset import load_value_data, prepare
from vvlaps.value.model import load_value_head
from vvlaps.value.train import train_value_head


@pytest.mark.parametrize("bins", [11, 51])
def test_targets_sum_to_one_and_their_expectation_is_the_target(bins):
    y = torch.tensor([0.0, 0.013, 0.2, 0.5, 0.77, 0.99, 1.0])
    t = hlgauss.targets(y, bins, hlgauss.sigma_for(bins))
    assert t.shape == (len(y), bins) and (t >= 0).all()
    np.testing.assert_allclose(t.sum(dim=1).numpy(), 1.0, atol=1e-5)
    width = 1.0 / bins
    expect = (t @ hlgauss.centers(bins)).numpy()
    assert np.abs(expect - y.numpy()).max() < width  # the truncation at 0 and 1 pulls the ends inward, by < a bin
    assert abs(expect[3] - 0.5) < 1e-4  # symmetric inside the support
    assert int(t[3].argmax()) == bins // 2
    wide = hlgauss.targets(y, bins, 4 * hlgauss.sigma_for(bins))
    assert (wide.max(dim=1).values < t.max(dim=1).values).all()  # a wider σ spreads the mass


def test_class_weights_have_mean_one_and_favour_the_rare_bins():
    y = np.array([0.0] * 90 + [0.55] * 7 + [0.95] * 3)
    w = hlgauss.bin_weights(y)
    assert w.mean() == pytest.approx(1.0) and w[0] < w[90] < w[97]
    assert w[:90].sum() == pytest.approx(w[90:97].sum()) == pytest.approx(w[97:].sum())  # each bin weighs the same


@pytest.mark.slow
def test_hl_gauss_heads_learn_round_trip_and_regression_heads_still_load(tmp_path):
    data = load_value_data(_synthetic(tmp_path, n_episodes=200))
    prep = prepare(data)
    cfg = ValueTrainConfig(hidden=64, lr=1e-3, epochs=30, loss="hl-gauss", bins=21)
    head, rec = train_value_head(prep, cfg, out=tmp_path / "hl", progress=False)
    assert head.bins == 21 and rec["val_mse"] < 0.7 * rec["val_mse_constant"], rec
    x = prep.val.readouts[:9]
    values = head(x)
    assert ((values >= 0) & (values <= 1)).all()  # an expectation over bin centres in [0, 1]
    loaded = load_value_head(tmp_path / "hl")
    assert loaded.bins == 21 and loaded.meta["training"]["train_config"]["loss"] == "hl-gauss"
    np.testing.assert_array_equal(loaded(x), values)
    # Every row kept and class-weighted instead of the paper's downsampling of the zeros.
    weighted = ValueTrainConfig(hidden=64, lr=1e-3, epochs=30, loss="hl-gauss", bins=21, balance="weights")
    full = prepare(data, rebalanced=False)
    assert len(full.train) + len(full.val) == len(data) > len(prep.train) + len(prep.val)
    _, rec_w = train_value_head(full, weighted, progress=False)
    assert rec_w["val_mse"] < 0.7 * rec_w["val_mse_constant"], rec_w
    shipped = load_value_head("src/vvlaps/assets/compact_libero_object_weak/value_head")
    assert shipped.bins == 1  # written before HL-Gauss: a regression head
