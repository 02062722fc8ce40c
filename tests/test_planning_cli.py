"""`vvlaps run --planner vlaps|vvlaps` and `vvlaps compare` end to end, with a real tiny VLA on disk."""

from __future__ import annotations

import json

import pytest

from conftest import make_tiny_policy
from test_errors import assert_one_line_error, vvlaps
from vvlaps.policies.compact import save_checkpoint
from vvlaps.value import ValueHead, save_value_head

pytestmark = pytest.mark.sim  # every test here runs the LIBERO simulator


@pytest.fixture(scope="module")
def assets(tmp_path_factory, public_library):
    from vvlaps.sim import get_task

    root = tmp_path_factory.mktemp("assets")
    policy = make_tiny_policy([get_task("libero_object", 0).instruction])
    save_checkpoint(root / "vla", policy.ckpt)
    public_library.save(root / "vla" / "library.npy")  # shipped beside the checkpoint: found by default
    save_value_head(root / "vla" / "value_head", ValueHead(24, 16))
    return root / "vla"


def _run(vla, out, *extra, env=None):
    return vvlaps(
        "run",
        "--policy",
        f"compact:{vla}",
        "--task",
        "0",
        "--init-state",
        "1",
        "--budget",
        "8",
        "--preset",
        "debug",
        "--seed",
        "3",
        "--out",
        str(out),
        *extra,
        env=env,
    )


@pytest.mark.slow
def test_vlaps_episode_record_and_determinism(assets, tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    for out in (a, b):
        # 2 iterations (~2 s) fit in the 8 s budget: the first search ends by its iteration count, not the clock
        # One torch thread in both: the VLA's float sums, hence the actions, depend on the thread count.
        proc = _run(assets, out, "--planner", "vlaps", "--search", "iterations=2", env={"OMP_NUM_THREADS": "1"})
        assert proc.returncode == 0, proc.stderr
        assert "vlaps:" in proc.stdout and "iterations" in proc.stdout
    ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
    assert ra["provenance"]["machine"]["torch_threads"] == rb["provenance"]["machine"]["torch_threads"] == 1
    assert ra["condition"] == "vlaps" and ra["budget_s"] == 8.0 and ra["decision_stats"]
    d0 = ra["decision_stats"][0]
    for key in ("iterations", "nodes", "max_depth", "sim_steps", "time", "root_children", "timed_out"):
        assert key in d0
    assert set(d0["time"]) == {"sim", "render", "policy", "value", "tree", "wall", "cpu"}
    assert ra["config"]["search"]["iterations"] == 2, "the resolved search config, recorded with the result"
    assert ra["config"]["search"]["rollout_steps"] == 60, "the debug preset under the override"
    assert ra["wall_time_s"] < 8.0 * 1.05 + 1.0, "budget overshoot"
    # the paper's failure mode: the budget ran out inside the first search, whatever was executed after it
    assert ra["root_level_timeout"] == (not ra["success"] and d0["timed_out"])
    # Searches that end by their iteration count are a function of the seed; one cut by the clock is not.
    n = min(_determined_steps(ra), _determined_steps(rb))
    assert n > 0, "the first search should finish its 2 iterations inside the budget"
    assert ra["actions"][:n] == rb["actions"][:n], "same seed, --workers 1: the same actions"


def _determined_steps(rec: dict) -> int:
    """Executed steps before the first decision whose search the wall-clock budget cut short."""
    n = 0
    for d in rec["decision_stats"]:
        if d["timed_out"]:
            break
        n += d["executed_steps"]
    return n


def test_vvlaps_and_its_errors(assets, tmp_path):
    out = tmp_path / "v.json"
    proc = _run(assets, out, "--planner", "vvlaps", "--search", "iterations=6")
    assert proc.returncode == 0, proc.stderr
    rec = json.loads(out.read_text())
    assert rec["condition"] == "vvlaps" and rec["config"]["search"]["iterations"] == 6
    kids = rec["decision_stats"][0]["root_children"]
    assert kids and any(k["value_est"] is not None for k in kids)
    assert_one_line_error(_run(assets, out, "--planner", "vlaps", "--search", "c_puc=2"), "bad search option")
    assert_one_line_error(_run(assets, out, "--planner", "vlaps", "--preset", "papr"), "did you mean 'paper'")
    assert_one_line_error(vvlaps("run", "--planner", "vvlaps", "--budget", "5"), "has no readout")
    assert_one_line_error(vvlaps("run", "--policy", f"compact:{assets}", "--planner", "vlaps"), "positive --budget")


# A first search completes its first iteration only when that rollout ends: up to 280 steps of libero_object,
# about 4 s on a busy 2-core machine (measured: a 4 s budget then gave searches of 0 iterations).
BUDGET = 8.0


def test_compare_runs_three_conditions_side_by_side(assets, tmp_path):
    out, video = tmp_path / "cmp.json", tmp_path / "v.mp4"
    proc = vvlaps(
        "compare",
        "--policy",
        f"compact:{assets}",
        "--task",
        "0",
        "--init-state",
        "1",
        "--budget",
        str(BUDGET),
        "--preset",
        "debug",
        "--search",
        "iterations=3",
        "--video",
        str(video),
        "--out",
        str(out),
        "--trees",
        str(tmp_path / "trees"),
        "--tree-images",
        "2",
    )
    assert proc.returncode == 0, proc.stderr
    rec = json.loads(out.read_text())
    assert [r["condition"] for r in rec["summary"]] == ["vla", "vlaps", "vvlaps"]
    # One tree per decision of each planned episode, each a record of that decision's search.
    from vvlaps.search.record import load_tree

    for e in rec["episodes"][1:]:
        files = sorted((tmp_path / "trees" / e["condition"]).glob("decision_*.json.gz"))
        assert len(files) == e["decisions"] > 0
        first = load_tree(files[0])
        assert sorted(first["thumbnails"]) == ["0", "1"][: len(first["nodes"])]
        assert first["decision"] == 0 and first["stats"]["iterations"] == e["decision_stats"][0]["iterations"]
    assert [e["condition"] for e in rec["episodes"]][1:] == ["vlaps", "vvlaps"]
    assert all(r["iterations"] > 0 for r in rec["summary"][1:]) and rec["summary"][0]["iterations"] == 0, rec["summary"]
    for r in rec["summary"][1:]:
        assert r["wall_s"] < BUDGET * 1.05 + 1.0, "budget overshoot"
    table = proc.stdout
    assert all(f"│ {c} " in table for c in ("vla", "vlaps", "vvlaps")) and "Q_θ" in table and "iterations" in table
    assert video.is_file() and video.stat().st_size > 1000, "the V-VLAPS episode's video"
