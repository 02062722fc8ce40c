"""Value heads end to end: rollout collection (real simulator), the paper's preparation, training, report."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from conftest import make_tiny_policy
from vvlaps.data.rollouts import RolloutJob, _name, collect_rollouts, merge_rollouts
from vvlaps.errors import ConfigError
from vvlaps.policies.compact import save_checkpoint
from vvlaps.value import load_value_head
from vvlaps.value.dataset import bin_index, load_value_data, prepare, rebalance, split
from vvlaps.value.report import auroc, value_report
from vvlaps.value.train import ValueTrainConfig, train_value_head


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    from vvlaps.sim import get_task

    policy = make_tiny_policy([get_task("libero_object", 0).instruction])
    path = tmp_path_factory.mktemp("vla") / "tiny"
    save_checkpoint(path, policy.ckpt)
    return path


@pytest.mark.sim
def test_collect_records_every_decision_and_resumes(tiny_ckpt, tmp_path):
    out = tmp_path / "rollouts.h5"
    kw = {"workers": 1, "progress": False, "keep_parts": True}
    collect_rollouts("libero_object", f"compact:{tiny_ckpt}", [0], [3], 1, out, **kw)
    parts = tmp_path / "rollouts.h5.parts"
    (first,) = parts.iterdir()
    stamp = first.stat().st_mtime_ns
    summary = collect_rollouts("libero_object", f"compact:{tiny_ckpt}", [0], [3], 2, out, **kw)
    assert first.stat().st_mtime_ns == stamp, "the finished episode is not collected again"
    assert summary["episodes"] == 2 and len(list(parts.glob("*.npz"))) == 2
    data = load_value_data(out)
    assert data.readouts.shape[1] == 24 and len(data) == summary["rows"]
    assert set(data.init_state.tolist()) == {3} and set(data.episode.tolist()) == {0, 1}
    for e in (0, 1):
        m = data.episode == e
        np.testing.assert_array_equal(data.step[m], np.arange(m.sum()))
        if not data.success[m].any():
            assert np.all(data.targets[m] == 0)
    with h5py.File(out, "r") as f:
        assert f.attrs["noise"] == 0.05 and json.loads(f.attrs["init_states"]) == [3]
        assert f.attrs["readout_layers"] == "last"  # the features a head trained on this file will expect
        assert f["episodes/ep_0"].attrs["decisions"] == int((data.episode == 0).sum())
    # episode 0 is noise-free, episode 1 is not: they differ
    assert not np.array_equal(data.readouts[data.episode == 0][:5], data.readouts[data.episode == 1][:5])
    with pytest.raises(ConfigError, match="has no readout"):
        collect_rollouts("libero_object", "expert", [0], [3], 1, tmp_path / "x.h5", workers=1, progress=False)


def _synthetic(tmp_path, n_episodes=60, d=16, seed=0):
    """Rollout shards written as `vvlaps collect` writes them: success iff the first readout coordinate > 0."""
    rng = np.random.default_rng(seed)
    parts = tmp_path / "syn.parts"
    parts.mkdir()
    jobs = []
    for e in range(n_episodes):
        job = RolloutJob("libero_object", e % 10, e % 4, e // 40, "compact:x", "fast", 0.0, str(parts))
        jobs.append(job)
        t = int(rng.integers(8, 30))
        success = bool(e % 3 == 0)
        h = rng.normal(size=(t, d)).astype(np.float32)
        h[:, 0] = (1.0 if success else -1.0) + 0.3 * rng.normal(size=t)
        np.savez(
            parts / _name(job),
            readouts=h,
            env_steps=np.arange(t) * 4,
            actions=np.zeros((4 * t, 7)),
            success=np.array(success),
            meta=json.dumps({"readout_dim": d, "policy": "p", "instruction": "i"}),
        )
    out = tmp_path / "syn.h5"
    merge_rollouts(jobs, parts, out, 0.99, {"suite": "libero_object", "policy": "p", "gamma": 0.99, "noise": 0.05})
    return out


def test_targets_and_the_papers_preparation(tmp_path):
    data = load_value_data(_synthetic(tmp_path))
    for e in np.unique(data.episode):
        m = data.episode == e
        t_last = data.step[m].max()
        expected = 0.99 ** (t_last - data.step[m]) if data.success[m][0] else np.zeros(m.sum())
        np.testing.assert_allclose(data.targets[m], expected)
    assert bin_index(np.array([0.0, 0.05, 0.1, 0.99, 1.0])).tolist() == [0, 0, 1, 9, 9]
    raw_bins = bin_index(data.targets)
    assert (raw_bins == 0).sum() > (raw_bins > 0).sum(), "the synthetic data is skewed to zero, as real data is"
    keep = rebalance(data.targets, seed=0)
    bins = bin_index(data.targets[keep])
    assert (bins == 0).sum() == (bins > 0).sum() == (raw_bins > 0).sum(), "bottom bin cut to the other nine's size"
    assert np.array_equal(keep, rebalance(data.targets, seed=0))
    assert not np.array_equal(keep, rebalance(data.targets, seed=1))
    tr, va = split(1000)
    assert len(va) == 100 and len(np.intersect1d(tr, va)) == 0 and np.array_equal(va, split(1000)[1])
    prep = prepare(data)
    table = prep.table()
    assert table["raw"] == len(data) and table["balanced"] == table["train"] + table["val"]
    assert table["pct_zero"] == pytest.approx(100 * np.mean(data.targets == 0))


@pytest.mark.slow
def test_train_value_head_beats_the_constant_and_round_trips(tmp_path):
    prep = prepare(load_value_data(_synthetic(tmp_path, n_episodes=200)))
    cfg = ValueTrainConfig(hidden=64, lr=1e-3, epochs=30)
    head, rec = train_value_head(prep, cfg, out=tmp_path / "head", progress=False)
    assert rec["val_mse"] < 0.7 * rec["val_mse_constant"], rec
    loaded = load_value_head(tmp_path / "head")
    x = prep.val.readouts[:7]
    np.testing.assert_array_equal(loaded(x), head(x))
    assert loaded.readout_dim == 16 and loaded.meta["training"]["dataset"]["train"] == len(prep.train)
    _, shuffled = train_value_head(
        prep, ValueTrainConfig(hidden=64, lr=1e-3, epochs=30, shuffle_targets=True), progress=False
    )
    assert shuffled["val_mse"] > rec["val_mse"], "shuffled targets carry no signal"
    with pytest.raises(ConfigError, match=r"reads \[B, 16\] readouts"):
        loaded(np.zeros((2, 24), np.float32))


@pytest.mark.slow
def test_value_report(tmp_path):
    from sklearn.metrics import roc_auc_score

    rng = np.random.default_rng(1)
    s, y = rng.normal(size=300), rng.random(300) < 0.4
    assert auroc(s, y) == pytest.approx(roc_auc_score(y, s))
    assert auroc(s, np.zeros(300, bool)) is None
    data_path = _synthetic(tmp_path, n_episodes=120)
    prep = prepare(load_value_data(data_path))
    head, _ = train_value_head(prep, ValueTrainConfig(hidden=32, lr=1e-3, epochs=10), progress=False)
    record = tmp_path / "episode.json"
    record.write_text(
        json.dumps(
            {
                "decision_stats": [
                    {"value_spread": {"root": 0.01, "deeper_mean": 0.2}},
                    {"value_spread": {"root": 0.03, "deeper_mean": None}},
                ]
            }
        )
    )
    res = value_report(head, data_path, tmp_path / "report", searches=[record], tsne_points=300)
    assert res["auroc"] > 0.9 and res["value_spread"]["root"]["mean"] == pytest.approx(0.02)
    # episodes 0-39 are each init state's k = 0 (noise-free), 40-119 k = 1, 2; every third one succeeds
    e = res["episodes"]
    assert (e["episodes"], e["successes"], e["noise_free"]["successes"], e["noisy"]["successes"]) == (120, 40, 14, 26)
    assert e["noisy_share_of_successes"] == pytest.approx(26 / 40)
    for f in (
        "value_report.md",
        "value_report.json",
        "auroc_by_step.png",
        "tsne_readouts.png",
        "value_vs_steps_to_end.png",
        "value_spread.png",
    ):
        assert (tmp_path / "report" / f).stat().st_size > 0, f
    md = (tmp_path / "report" / "value_report.md").read_text()
    assert "AUROC" in md and "40 successful: 14 of 40 noise-free, 26 of 80 with σ = 0.05" in md
