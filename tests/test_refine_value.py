"""`vvlaps refine-value` on the real simulator: rows carry their own state's readout; a round trains, records
and resumes; bad input fails in one line before any episode."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vvlaps.cli import main
from vvlaps.value import load_value_head
from vvlaps.value.refine import read_part, write_rows

WEAK = "compact:libero_object_weak"


def _offline(path, d: int = 768, n: int = 400, seed: int = 0):
    """A collect-format file of ``n`` rows (a tenth successful), standing in for the head's offline data."""
    rng = np.random.default_rng(seed)
    success = np.arange(n) % 10 == 0
    cols = {
        "readouts": rng.normal(size=(n, d)).astype(np.float32),
        "G": np.where(success, 0.9, 0.0),
        "step": np.arange(n) % 40,
        "steps_to_end": 40 - np.arange(n) % 40,
        "task": np.full(n, 7),
        "init_state": np.full(n, 3),
        "episode": np.arange(n) // 40,
        "success": success,
    }
    write_rows(path, cols, {"suite": "libero_object", "policy": "p", "gamma": 0.99, "readout_layers": "last"})
    return path


@pytest.mark.sim
def test_rows_carry_the_readout_of_their_own_state(one_torch_thread):
    from vvlaps.eval.planning import run_planned_episode
    from vvlaps.policies.registry import default_library, default_value_head, make_policy
    from vvlaps.search.config import get_preset
    from vvlaps.search.library import ChunkLibrary
    from vvlaps.sim import make_simulator
    from vvlaps.sim.suites import get_task
    from vvlaps.value.search_rows import fresh_readouts_from, search_rows

    policy = make_policy(WEAK, get_task("libero_object", 7))
    sim = make_simulator("libero_object", 7, render=policy.render_mode)
    head = load_value_head(default_value_head(policy))
    got = {}

    def keep(agent):
        fresh = fresh_readouts_from(sim, policy, sim.task.instruction)
        got["rows"] = search_rows(agent.searches, agent.mcts.caches, 0.99, 0.99, 4, fresh)

    cfg = get_preset("paper").replace(iterations=4, rollout_steps=40)  # short searches: several decisions
    lib = ChunkLibrary.load(default_library(policy))
    run_planned_episode(sim, policy, lib, -1, 8.0, cfg, value_fn=head, reset_seed=11, searched=keep)
    rows = got["rows"]
    assert len(rows) >= 3 and rows.readouts.shape[1] == policy.readout_dim
    assert np.all(np.isfinite(rows.outcome)) and np.all((rows.outcome >= 0) & (rows.outcome <= 1))
    for i in [0, len(rows) // 2, len(rows) - 1]:
        sim.restore(rows.states[i])
        want = policy.act([sim.observe(policy.cameras)], sim.task.instruction).readouts[0]
        np.testing.assert_allclose(rows.readouts[i], want, atol=1e-4, err_msg=f"row {i}")
    other = np.array([np.abs(rows.readouts[0] - r).max() for r in rows.readouts[1:]])
    assert other.max() > 1e-3, "the rows are not all one readout (a negative control for the comparison above)"
    sim.close()


def _refine_args(off, out, *extra):
    return [
        "refine-value", "--policy", WEAK, "--data", str(off), "--out", str(out), "--tasks", "7",
        "--episodes-per-task", "1", "--budget", "5", "--workers", "1", "--epochs", "2", "--hidden", "16",
        "--heldout", str(off), "--search", "iterations=4", "rollout_steps=40", *extra,
    ]  # fmt: skip


@pytest.mark.sim
def test_a_round_trains_records_and_resumes(tmp_path, capsys):
    off = _offline(tmp_path / "offline.h5")
    out = tmp_path / "refine"
    assert main(_refine_args(off, out)) == 0
    (part,) = (out / "round_1" / "parts").glob("*.npz")
    cols, meta = read_part(part)
    assert meta["task"] == 7 and meta["reset_seed"] == 100_000 and meta["rows"] == len(cols["target_outcome"]) > 0
    summary = json.loads((out / "refine.json").read_text())
    r0, r1 = summary["rounds"]
    assert r0["round"] == 0 and r1["episodes"] == 1 and r1["new_rows"] == meta["rows"]
    assert r1["dataset"]["raw"] == 400 + meta["rows"], "offline rows plus every observed outcome"
    head = load_value_head(out / "round_1" / "value_head")
    assert head.meta["refined"]["round"] == 1 and head.meta["readout_layers"] == "last"
    assert summary["provenance"]["git_revision"] and r1["heldout_auroc"] is not None
    stamp = part.stat().st_mtime_ns
    assert main(_refine_args(off, out)) == 0
    assert part.stat().st_mtime_ns == stamp, "a finished episode is not run again"
    assert "refine.md" in capsys.readouterr().out


@pytest.mark.sim
def test_bad_input_fails_in_one_line_before_any_episode(tmp_path, capsys):
    off = _offline(tmp_path / "offline.h5", d=16)
    out = tmp_path / "refine"
    assert main(_refine_args(off, out)) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "16-d readouts" in err and "768" in err
    args = [a for a in _refine_args(off, out) if a not in ("--budget", "5")]
    assert main(args) == 2 and "--budget" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main([*_refine_args(off, out), "--target", "value"])
    assert exc.value.code == 2
    assert not out.exists(), "nothing is written for a refused run"
