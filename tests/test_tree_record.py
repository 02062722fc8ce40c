"""Tree records (`vvlaps.search.record`) of real searches on the simulator-free chain world (tests/fakes/bandit.py).

The record must be a faithful copy of the search: its executed path is what the search executes, its score terms
are the ones selection compares, and a file round-trips through write/load, gzip or plain.
"""

from __future__ import annotations

import gzip
import itertools
import json
import math

import numpy as np
import pytest

from fakes.bandit import ChainPolicy, ChainValue, ChainWorld, chain_library, one_chunk_library, run_search
from vvlaps.errors import ConfigError
from vvlaps.search.config import get_preset
from vvlaps.search.record import FORMAT, build_record, check_record, executed_path, load_tree, write_tree
from vvlaps.search.tree import Tree, reroot

PAPER = get_preset("paper")
SLOW = ChainPolicy(speed=0.03125)  # never solves within a few iterations: the root child is executed


def solved_search(cfg=PAPER, value=False):
    return run_search(
        ChainWorld(), ChainPolicy(), chain_library(), cfg, value_fn=ChainValue() if value else None, seed=1
    )


def assert_path_of_tree(record: dict, path: list[int]) -> None:
    nodes = record["nodes"]
    assert path[0] == 0 and nodes[0]["parent"] == -1
    for a, b in itertools.pairwise(path):
        assert nodes[b]["parent"] == a and nodes[a]["children"][nodes[b]["edge"]] == b


def test_a_record_round_trips_through_gzip_and_plain_json(tmp_path):
    res = solved_search(PAPER.replace(expansion="all"), value=True)
    rec = build_record(res, 3, PAPER.replace(expansion="all"))
    assert rec["format"] == FORMAT and rec["decision"] == 3 and len(rec["nodes"]) == res.tree.size
    gz, plain = write_tree(tmp_path / "d3.json.gz", rec), write_tree(tmp_path / "d3.json", rec)
    assert gz.read_bytes()[:2] == b"\x1f\x8b" and json.loads(plain.read_text()) == rec
    assert load_tree(gz) == rec and load_tree(plain) == rec
    assert gz.stat().st_size < plain.stat().st_size / 4, "the chunks compress well"
    json.dumps(rec, allow_nan=False)  # NaN became null: strict JSON
    assert rec["nodes"][0]["chunk"] is None and rec["nodes"][0]["u"] is None
    for v, node in enumerate(rec["nodes"][1:], start=1):  # the incoming chunk, rounded to 4 decimals
        p, e = res.tree.parent[v], res.tree.edge[v]
        np.testing.assert_allclose(node["chunk"], res.tree.cand[p, e], atol=5e-5)
        assert np.array(node["chunk"]).shape == (4, 7)
    # Everything Tree.to_json gives is in the record unchanged, and to_json itself has no new field.
    for mine, theirs in zip(rec["nodes"], res.tree.to_json()["nodes"], strict=True):
        assert {k: mine[k] for k in theirs} == json.loads(json.dumps(theirs))
    assert "created" not in res.tree.to_json()["nodes"][0]
    stats = rec["stats"]
    assert stats["iterations"] == res.stats.iterations and stats["root_psi_vla"] == res.stats.root_psi_vla
    assert stats["value_spread"]["root"] == pytest.approx(res.stats.value_spread["root"])


@pytest.mark.parametrize("execute", ["plan", "first_chunk"])
def test_the_executed_path_follows_a_solved_plan_down_the_tree(execute):
    cfg = PAPER.replace(execute=execute)
    res = solved_search(cfg)
    assert res.solved and res.root_child == -1
    rec = build_record(res, 0, cfg)
    path = rec["executed"]
    assert path == executed_path(res) and len(path) >= 2
    assert_path_of_tree(rec, path)
    tree = res.tree
    along = np.concatenate(
        [tree.cand[p, tree.edge[c]][: tree.steps[c] - tree.steps[p]] for p, c in itertools.pairwise(path)]
    )
    np.testing.assert_array_equal(res.actions[: len(along)], along)  # the plan starts with the path's chunks
    assert rec["executed_steps"] == len(res.actions) == len(along) + rec["executed_beyond_tree"]
    if execute == "first_chunk":
        assert len(path) == 2 and rec["executed_beyond_tree"] == 0


def test_the_executed_path_of_an_unsolved_search_is_the_chosen_root_child():
    cfg = PAPER.replace(iterations=8, rollout_steps=16, terminate_on_success=False)
    res = run_search(ChainWorld(), SLOW, chain_library(), cfg, seed=2)
    assert not res.solved and res.root_child > 0
    rec = build_record(res, 0, cfg)
    assert rec["executed"] == [0, res.root_child] and rec["executed_beyond_tree"] == 0
    assert rec["with_value"] is False and all(n["value_est"] is None for n in rec["nodes"])


def test_created_times_grow_with_node_ids_and_reused_nodes_are_older():
    cfg = PAPER.replace(iterations=12, rollout_steps=16, terminate_on_success=False)
    first = run_search(ChainWorld(), SLOW, chain_library(), cfg, value_fn=ChainValue())
    rec = build_record(first, 0, cfg)
    times = [n["created"] for n in rec["nodes"]]
    assert times[0] == 0.0 and all(b >= a for a, b in itertools.pairwise(times)) and times[-1] > 0
    kids = first.tree.expanded_children(0)
    child = int(kids[np.argmax(first.tree.visits[kids])])  # a child with a subtree to carry over
    sub = reroot(first.tree, child)
    assert sub.created[0] == first.tree.created[child], "reroot keeps the creation times"
    again = run_search(ChainWorld(), SLOW, chain_library(), cfg, value_fn=ChainValue(), root=sub.states[0], reuse=sub)
    rec2 = build_record(again, 1, cfg)
    reused = again.stats.reused_nodes
    assert reused >= 2
    old, new = [n["created"] for n in rec2["nodes"][1:reused]], [n["created"] for n in rec2["nodes"][reused:]]
    assert max(old) < 0 < min(new), "negative: carried over from the earlier search"
    assert all(b >= a for a, b in itertools.pairwise(new))


def test_grow_keeps_creation_times():
    t = Tree(2, 1, 4)
    root = ChainWorld().reset()
    t.add_node(root)
    t.cand_prior[0, 0] = 1.0
    t.add_node(root, 0, 0)
    before = t.created[:2].copy()
    t.grow(5)
    np.testing.assert_array_equal(t.created[:2], before)
    assert np.isnan(t.created[2:]).all() and before[1] >= before[0]


def test_score_terms_equal_a_hand_computation():
    """The hand-computed tree of test_search_fast: goal 1/2, ψ_VLA = 1/(1+e^-5), three iterations, node 1 holds
    2 visits and 2γ^12, node 2 one visit and γ^8; Q_θ = x / goal (1/4 and 1/2)."""
    world = ChainWorld(goal=0.5)
    cfg = PAPER.replace(num_candidates=2, iterations=3, terminate_on_success=False)
    res = run_search(world, ChainPolicy(speed=0.5), one_chunk_library(1.0), cfg, value_fn=ChainValue(goal=0.5))
    rec = build_record(res, 0, cfg)
    g, psi = PAPER.gamma, np.array([1.0, math.exp(-5.0)]) / (1.0 + math.exp(-5.0))
    n1, n2 = rec["nodes"][1], rec["nodes"][2]
    assert (n1["visits"], n2["visits"], rec["nodes"][0]["visits"]) == (2, 1, 3)
    assert n1["u"] == pytest.approx(psi[0] * math.sqrt(3) / 3, abs=1e-12)
    assert n2["u"] == pytest.approx(psi[1] * math.sqrt(3) / 2, abs=1e-12)
    assert n1["q_term"] == pytest.approx(g**12, abs=1e-12) and n2["q_term"] == pytest.approx(g**8, abs=1e-12)
    assert n1["value_term"] == pytest.approx(0.25, abs=1e-12) and n2["value_term"] == pytest.approx(0.5, abs=1e-12)
    assert n1["score"] == pytest.approx(g**12 + psi[0] * math.sqrt(3) / 3 + 0.25, abs=1e-12)
    for n in (n1, n2):
        assert n["score"] == pytest.approx(n["q_term"] + n["value_term"] + n["u"], abs=1e-12)
    # Node 3 (below node 1, its only child): U uses node 1's 2 visits, λ_V·Q_θ = 1/2.
    n3 = rec["nodes"][3]
    assert n3["parent"] == 1 and n3["u"] == pytest.approx(psi[0] * math.sqrt(2) / 2, abs=1e-12)
    # Without the value head the same search records no value term; c_puct scales U alone.
    plain = build_record(res, 0, cfg.replace(c_puct=2.0), with_value=False)
    assert plain["nodes"][1]["value_term"] == 0.0
    assert plain["nodes"][1]["u"] == pytest.approx(2 * n1["u"], abs=1e-12)


def _broken(tmp_path, name: str, data: bytes):
    p = tmp_path / name
    p.write_bytes(data)
    return p


def test_bad_files_raise_one_line_errors_naming_the_file(tmp_path):
    res = solved_search()
    rec = build_record(res, 0, PAPER)
    good = write_tree(tmp_path / "good.json.gz", rec).read_bytes()
    cases = {
        _broken(tmp_path, "trunc.json.gz", good[: len(good) // 2]): "truncated or corrupt gzip",
        _broken(tmp_path, "text.json", b"hello"): "is not a tree JSON",
        _broken(tmp_path, "other.json", json.dumps({"episodes": []}).encode()): "format is None",
        _broken(
            tmp_path, "v2.json", json.dumps({**rec, "format": "vvlaps-tree/2"}).encode()
        ): "format is 'vvlaps-tree/2'",
        tmp_path / "missing.json.gz": "no tree file at",
    }
    bad_parent = json.loads(json.dumps(rec))
    bad_parent["nodes"][2]["parent"] = 5
    cases[_broken(tmp_path, "parent.json", json.dumps(bad_parent).encode())] = "node 2 has parent 5"
    bad_path = {**rec, "executed": [0, len(rec["nodes"]) - 1]}
    if rec["nodes"][-1]["parent"] != 0:
        cases[_broken(tmp_path, "path.json", json.dumps(bad_path).encode())] = "executed path steps from 0"
    for path, fragment in cases.items():
        with pytest.raises(ConfigError) as err:
            load_tree(path)
        msg = str(err.value)
        assert fragment in msg and str(path) in msg and "\n" not in msg, msg
        assert "write_tree" in msg, "the fix is named"
    assert check_record(rec) is None
    assert gzip.decompress(good)  # the good file itself is fine
