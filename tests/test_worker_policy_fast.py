"""Workers that answer the policy themselves (`ProcessPool(make_policy=...)`), on the bandit world: with one
worker the same search as when the parent answers it; with two, iterations no longer wait for a batched call in
the parent, so the order (and the tree) may differ, but the parent's policy is still asked at the root only."""

from __future__ import annotations

import numpy as np
import pytest

from fakes.bandit import ChainPolicy, ChainPool, ChainValue, ChainWorld, chain_library, run_search
from vvlaps.search.config import get_preset

PAPER = get_preset("paper")


@pytest.mark.parametrize("value", [False, True])
@pytest.mark.parametrize("expansion", ["one", "all"])
def test_one_worker_with_its_own_policy_gives_the_parents_search(value, expansion):
    world, library = ChainWorld(), chain_library()
    head = ChainValue() if value else None
    cfg = PAPER.replace(expansion=expansion, iterations=20)
    parent = ChainPolicy()
    here = run_search(world, parent, library, cfg, ChainPool(world, 1), value_fn=head, seed=1)
    driver = ChainPolicy()
    there = run_search(world, driver, library, cfg, ChainPool(world, 1, policy=ChainPolicy()), value_fn=head, seed=1)
    n = here.tree.size
    assert there.tree.size == n > 3 and here.solved == there.solved
    np.testing.assert_array_equal(here.actions, there.actions)
    for name in ("visits", "value_sum", "value_est", "prior"):
        np.testing.assert_array_equal(getattr(here.tree, name)[:n], getattr(there.tree, name)[:n], err_msg=name)
    assert driver.batches == [1], "the parent's policy answered the root only"
    if expansion == "one":  # (with "all" the parent evaluates a batch's repeated states once each)
        assert there.stats.policy_evals == here.stats.policy_evals == sum(parent.batches), "every answer counted"


def test_two_workers_with_their_own_policy_search_and_solve():
    world, library = ChainWorld(), chain_library()
    driver = ChainPolicy()
    res = run_search(world, driver, library, PAPER, ChainPool(world, 2, policy=ChainPolicy()), ChainValue(), seed=1)
    assert res.solved and driver.batches == [1]
    end, steps = world.replay(world.reset(), res.actions)
    assert end.success and steps == len(res.actions), "the plan found with the workers' policy replays"
    assert res.tree.visits[0] == res.stats.iterations
    assert np.all(np.isfinite(res.tree.value_est[1 : res.tree.size][res.tree.n_cand[1 : res.tree.size] > 0]))
