"""Golden trees: fixed small searches on the chain world must give exactly the recorded trees.

Each tests/data/golden_tree_<planner>_pool<n>.json holds, per case, the search's settings, its tree
(`Tree.to_json()`), its result (solved, the executed actions, the root child) and its counters. A change to the
search that is meant to preserve behaviour (a refactor of mcts.py) must leave every one of them unchanged; floats
are compared within 1e-12.

The files were generated once and are committed. Regenerate them only when the search is meant to change, and
say why in the commit:

    VVLAPS_REGEN_GOLDEN=1 python -m pytest -q tests/test_search_golden.py

A missing file is a failure, never a silent regeneration.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import pytest

from fakes.bandit import ChainPolicy, ChainPool, ChainValue, ChainWorld, chain_library, run_search
from vvlaps.search.config import get_preset

DATA = Path(__file__).resolve().parent / "data"
REGEN = os.environ.get("VVLAPS_REGEN_GOLDEN") == "1"
TOL = 1e-12
COUNTERS = (
    "iterations",
    "nodes",
    "max_depth",
    "sim_steps",
    "cached_transitions",
    "cached_rollouts",
    "policy_calls",
    "policy_evals",
    "policy_cache_hits",
    "value_nan",
    "abandoned",
    "worker_restarts",
    "solved",
    "solved_at_iteration",
)
PAPER = get_preset("paper")
# name -> (seed, config, submissions whose worker dies); the dying worker needs a pool of two.
CASES: dict[str, tuple[int, Any, tuple[int, ...]]] = {
    "unsolved": (0, PAPER.replace(iterations=48), ()),  # ends by iterations: the root child is sampled by visits
    "solved": (1, PAPER, ()),  # the paper preset, ended by the first simulated success
    "worker_died": (0, PAPER.replace(iterations=48), (3, 100)),
}
FILES = {f"{planner}_pool{size}": (planner, size) for planner in ("vlaps", "vvlaps") for size in (1, 2)}


def record(planner: str, size: int, case: str) -> dict[str, Any]:
    seed, cfg, die_at = CASES[case]
    world = ChainWorld()
    pool = ChainPool(world, size, die_at=frozenset(die_at))
    value_fn = ChainValue() if planner == "vvlaps" else None
    res = run_search(world, ChainPolicy(), chain_library(), cfg, pool, value_fn, seed=seed)
    return {
        "search": {"config": cfg.to_json(), "seed": seed, "pool_size": size, "die_at": list(die_at)},
        "tree": res.tree.to_json(),
        "result": {"solved": res.solved, "root_child": res.root_child, "actions": res.actions.tolist()},
        "stats": {k: getattr(res.stats, k) for k in COUNTERS},
    }


def cases_for(size: int) -> list[str]:
    return [c for c, (_, _, die_at) in CASES.items() if size >= 2 or not die_at]


def render(x: Any, indent: int = 0) -> str:
    """JSON with one tree node, one action or one scalar field per line: golden diffs stay readable."""
    if not isinstance(x, dict | list) or ("id" in x if isinstance(x, dict) else all(_scalar(v) for v in x)):
        return json.dumps(x, sort_keys=True)
    inner = " " * (indent + 1)
    if isinstance(x, dict):
        body = [f"{inner}{json.dumps(k)}: {render(v, indent + 1)}" for k, v in sorted(x.items())]
        return "{\n" + ",\n".join(body) + "\n" + " " * indent + "}"
    return "[\n" + ",\n".join(inner + render(v, indent + 1) for v in x) + "\n" + " " * indent + "]"


def _scalar(x: Any) -> bool:
    return not isinstance(x, dict | list)


def differences(want: Any, got: Any, where: str = "") -> list[str]:
    """Every place where ``got`` differs from ``want``: types and lengths exactly, floats within TOL. A key that
    ``got`` has beyond the recorded ones (a config field or tree statistic added later) is not a difference."""
    if isinstance(want, dict) and isinstance(got, dict):
        if want.keys() - got.keys():
            return [f"{where}: missing keys {sorted(want.keys() - got.keys())}"]
        return [d for k in want for d in differences(want[k], got[k], f"{where}.{k}")]
    if isinstance(want, list) and isinstance(got, list):
        if len(want) != len(got):
            return [f"{where}: length {len(want)} != {len(got)}"]
        return [d for i, (w, g) in enumerate(zip(want, got, strict=True)) for d in differences(w, g, f"{where}[{i}]")]
    if isinstance(want, float) and isinstance(got, float | int) and not isinstance(got, bool):
        return [] if math.isclose(want, got, rel_tol=0.0, abs_tol=TOL) else [f"{where}: {want!r} != {got!r}"]
    return [] if type(want) is type(got) and want == got else [f"{where}: {want!r} != {got!r}"]


@pytest.mark.parametrize("name", sorted(FILES))
def test_search_equals_its_golden_tree(name):
    planner, size = FILES[name]
    path = DATA / f"golden_tree_{name}.json"
    fresh = {case: record(planner, size, case) for case in cases_for(size)}
    fresh = json.loads(json.dumps(fresh))  # as the file stores it: tuples become lists
    if REGEN:
        DATA.mkdir(exist_ok=True)
        path.write_text(render(fresh) + "\n")
    assert path.is_file(), f"{path} is missing: restore it from git (VVLAPS_REGEN_GOLDEN=1 rewrites it)"
    golden = json.loads(path.read_text())
    assert sorted(golden) == sorted(fresh), "the recorded cases"
    for case in fresh:
        for part in ("search", "tree", "result", "stats"):  # the tree first: it is what a refactor must keep
            diff = differences(golden[case][part], fresh[case][part], f"{case}.{part}")
            assert not diff, f"{name}: {len(diff)} difference(s), first: " + "; ".join(diff[:5])


def test_golden_cases_cover_what_they_claim():
    """The recorded searches exercise what they are there for (a regenerated file must too)."""
    for name, (planner, size) in FILES.items():
        golden = json.loads((DATA / f"golden_tree_{name}.json").read_text())
        assert not golden["unsolved"]["result"]["solved"] and golden["unsolved"]["result"]["root_child"] > 0
        assert golden["solved"]["result"]["solved"] and golden["solved"]["stats"]["iterations"] > 10
        depth = max(n["depth"] for n in golden["unsolved"]["tree"]["nodes"])
        assert depth >= 2, name
        values = [n["value_est"] for n in golden["unsolved"]["tree"]["nodes"]]
        assert all(v is None for v in values) if planner == "vlaps" else all(v is not None for v in values)
        if size == 2:
            died = golden["worker_died"]["stats"]
            assert died["worker_restarts"] == 2 and died["abandoned"] == 2
