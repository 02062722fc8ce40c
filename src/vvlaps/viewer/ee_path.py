"""The end-effector path of a node's incoming chunk, replayed from its parent's exact snapshot after the episode.

A chunk is 4 delta end-effector actions; where the gripper actually went is what shows whether a candidate moved
toward the object. `vvlaps run/compare/grid --tree-images N` stores, for the same first N nodes that get
thumbnails, ``"ee_paths"``: node id -> [[x, y, z], ...] in metres (world frame, robot0_eef_pos as the policy
observes it): the parent's position, then one after each executed control step. The replay is bit-exact (the
search stepped the same actions from the same snapshot; a simulator test checks that it reaches the node's own
state), so the path is the one the search saw, and it costs the budget nothing.
"""

from __future__ import annotations

import numpy as np


def ee_position(sim) -> list[float]:
    """robot0_eef_pos now, rounded to 0.1 mm (finer digits cost bytes and show nothing on a page)."""
    return np.round(sim.observe(()).ee_pos, 4).tolist()


def chunk_ee_paths(sim, tree, n: int) -> dict[str, list[list[float]]]:
    """The path of every non-root node among the first ``n`` (creation order) whose parent's state is known.

    Restores states into ``sim``: call it when the episode is over."""
    out: dict[str, list[list[float]]] = {}
    for v in range(1, min(n, tree.size)):
        p = int(tree.parent[v])
        if tree.states[p] is None or tree.states[v] is None:
            continue
        sim.restore(tree.states[p])
        points = [ee_position(sim)]
        for action in tree.cand[p, tree.edge[v]][: tree.steps[v] - tree.steps[p]]:
            sim.step_chunk(action[None])
            points.append(ee_position(sim))
        out[str(v)] = points
    return out
