"""`vvlaps value-compare` without the simulator: held-out AUROC of real (tiny) heads, and its bad inputs."""

from __future__ import annotations

import json

import numpy as np

from vvlaps.cli import main
from vvlaps.value.dataset import load_value_data, prepare
from vvlaps.value.refine import write_rows
from vvlaps.value.train import ValueTrainConfig, train_value_head


def _rows(path, n: int = 400, d: int = 8, seed: int = 0, readout: str = "last"):
    """Rows whose eventual success is written in readout coordinate 0 (so a trained head ranks them)."""
    rng = np.random.default_rng(seed)
    success = rng.random(n) < 0.3
    x = rng.normal(size=(n, d)).astype(np.float32)
    x[:, 0] = np.where(success, 1.0, -1.0) + 0.5 * rng.normal(size=n)
    cols = {
        "readouts": x, "G": np.where(success, 0.9, 0.0), "step": np.arange(n) % 35, "steps_to_end": np.zeros(n),
        "task": np.zeros(n), "init_state": np.full(n, 1), "episode": np.arange(n) // 20, "success": success,
    }  # fmt: skip
    write_rows(path, cols, {"suite": "libero_object", "policy": "p", "gamma": 0.99, "readout_layers": readout})
    return path


def _head(tmp_path, name: str, **cfg):
    data = load_value_data(_rows(tmp_path / f"{name}.h5", seed=1))
    head, _ = train_value_head(prepare(data), ValueTrainConfig(hidden=8, epochs=40, lr=1e-2, **cfg), progress=False)
    from vvlaps.value import save_value_head

    save_value_head(tmp_path / name, head)
    return tmp_path / name


def _cli(capsys, *argv):
    try:
        rc = main(list(argv))
    except SystemExit as exc:
        rc = exc.code
    return rc, capsys.readouterr()


def test_the_table_ranks_held_out_rollouts_per_variant(tmp_path, capsys, one_torch_thread):
    held = _rows(tmp_path / "held.h5", seed=2)
    mse, gauss = _head(tmp_path, "mse"), _head(tmp_path, "gauss", loss="hl-gauss", bins=21)
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({"variants": [
        {"name": "paper MSE", "head": str(mse), "heldout": str(held)},
        {"name": "HL-Gauss", "head": str(gauss), "heldout": str(held)},
    ]}))  # fmt: skip
    rc, out = _cli(capsys, "value-compare", "--spec", str(spec), "--out", str(tmp_path / "cmp"))
    assert rc == 0, out.err
    rows = json.loads((tmp_path / "cmp" / "value_heads.json").read_text())["variants"]
    assert [r["loss"] for r in rows] == ["mse", "hl-gauss"]
    for r in rows:
        assert r["heldout_auroc"] > 0.9 and r["heldout_rows"] == 400 and r["planned"] is None
        assert set(r["heldout_auroc_by_step"]) >= {"0-9", "10-19", "20-29", "30-39"}
    md = (tmp_path / "cmp" / "value_heads.md").read_text()
    assert md.count("\n") == 4 and "| HL-Gauss | hl-gauss | rebalance | last |" in md and "not run" in md
    head, rule, first = md.splitlines()[:3]
    assert head.count("|") == rule.count("|") == first.count("|"), "one rule cell per column"


def test_bad_specs_fail_in_one_line(tmp_path, capsys, one_torch_thread):
    head = _head(tmp_path, "mse")
    concat = _rows(tmp_path / "concat.h5", readout="concat")
    cases = [
        ("not json", "is not a comparison spec"),
        (json.dumps({"variants": [{"name": "a", "head": str(tmp_path / "nope"), "heldout": str(concat)}]}), "no head"),
        (json.dumps({"variants": [{"name": "a", "head": str(head), "heldout": str(concat)}]}), "readout=last"),
        (json.dumps({"variants": [{"name": "a", "head": str(head), "heldout": str(concat), "db": "x.sqlite"}]}),
         "no grid store"),
    ]  # fmt: skip
    for text, fragment in cases:
        spec = tmp_path / "spec.json"
        spec.write_text(text)
        rc, out = _cli(capsys, "value-compare", "--spec", str(spec), "--out", str(tmp_path / "cmp"))
        assert rc == 2 and fragment in out.err and out.err.count("\n") == 1, out.err
    assert not (tmp_path / "cmp").exists(), "nothing is written for a refused comparison"


def test_a_missing_spec_is_refused_by_the_flag(tmp_path, capsys):
    rc, out = _cli(capsys, "value-compare", "--spec", str(tmp_path / "none.json"), "--out", str(tmp_path / "o"))
    assert rc == 2 and "--spec" in out.err


def _episode(path, head, success: bool, reset_seed: int | None = 100002000, planner: str = "vvlaps"):
    """The fields of a `vvlaps run --out` record that value-compare reads."""
    record = {
        "task_id": 2, "reset_seed": reset_seed, "success": success, "root_level_timeout": not success,
        "budget_s": 60.0, "config": {"planner": planner, "value": str(head)},
    }  # fmt: skip
    path.write_text(json.dumps(record))


def test_validation_episodes_are_the_heads_own_on_random_resets(tmp_path, capsys, one_torch_thread):
    held, head, other = _rows(tmp_path / "held.h5", seed=2), _head(tmp_path, "mse"), _head(tmp_path, "other")
    (tmp_path / "val").mkdir()
    for k, success in enumerate([True, False, True]):
        _episode(tmp_path / "val" / f"mse_t2_s{k}.json", head, success, reset_seed=100002000 + k)
    _episode(tmp_path / "val" / "other_t2_s0.json", other, True)
    variant = {"name": "paper MSE", "head": str(head), "heldout": str(held)}
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({"variants": [{**variant, "validation": str(tmp_path / "val" / "mse_*.json")}]}))
    rc, out = _cli(capsys, "value-compare", "--spec", str(spec), "--out", str(tmp_path / "cmp"))
    assert rc == 0, out.err
    (row,) = json.loads((tmp_path / "cmp" / "value_heads.json").read_text())["variants"]
    assert (row["validation"]["successes"], row["validation"]["episodes"]) == (2, 3)
    assert row["validation"]["root_level_timeouts"] == 1
    assert "| 2/3 (1) |" in (tmp_path / "cmp" / "value_heads.md").read_text()
    _episode(tmp_path / "val" / "fixed.json", head, True, reset_seed=None)
    _episode(tmp_path / "val" / "vlaps.json", head, True, planner="vlaps")
    for glob, fragment in [("other_*.json", "searched with value head"), ("fixed.json", "random reset"),
                           ("vlaps.json", "random reset"), ("none_*.json", "no episode records")]:  # fmt: skip
        spec.write_text(json.dumps({"variants": [{**variant, "validation": str(tmp_path / "val" / glob)}]}))
        rc, out = _cli(capsys, "value-compare", "--spec", str(spec), "--out", str(tmp_path / "cmp2"))
        assert rc == 2 and fragment in out.err and out.err.count("\n") == 1, out.err
    assert not (tmp_path / "cmp2").exists()
