"""What names an episode in the store: its key, and the keys a resolved grid config stands for.

An episode's key is the hash of (condition, suite, task, init state, budget, seed, settings hash); see
`vvlaps.grid.plan` for why these and nothing else. `grid_episodes` reads only the resolved config the store keeps
under its hash, so both the grid (which runs the episodes) and the report (which selects one config's episodes)
expand a config the same way without the report depending on the grid.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, NamedTuple

from vvlaps.conditions import PLANNED


class GridEpisode(NamedTuple):
    condition: str
    suite: str
    task_id: int
    init_state: int
    budget_s: float | None  # None for the reactive VLA
    seed: int
    settings_hash: str
    key: str


def videos_dir(db: str | Path) -> Path:
    """Where a grid writes its episodes' videos (``<db stem>_videos/<episode key>.mp4``), beside the store."""
    p = Path(db)
    return p.with_name(p.stem + "_videos")


def trees_dir(db: str | Path) -> Path:
    """Where a grid writes its episodes' search trees (``<db stem>_trees/<episode key>/decision_NNN.json.gz``):
    beside the store, so a report can link them relatively."""
    p = Path(db)
    return p.with_name(p.stem + "_trees")


def episode_key(
    condition: str, suite: str, task_id: int, init_state: int, budget_s: float | None, seed: int, settings: str
) -> str:
    payload = json.dumps([condition, suite, task_id, init_state, budget_s, seed, settings])
    return hashlib.blake2b(payload.encode(), digest_size=12).hexdigest()


def grid_episodes(resolved: dict[str, Any]) -> list[GridEpisode]:
    """A resolved grid's episodes, ordered task by task (a worker keeps one simulator; switching tasks costs
    seconds)."""
    g = resolved["grid"]
    out = []
    for suite in g["suites"]:
        for task in resolved["tasks"][suite]:
            for init in resolved["init_states"][suite]:
                for seed in g["seeds"]:
                    for cond in g["conditions"]:
                        sh = resolved["settings"][cond][suite]["hash"]
                        for budget in g["budgets"] if cond in PLANNED else [None]:
                            key = episode_key(cond, suite, task, init, budget, seed, sh)
                            out.append(GridEpisode(cond, suite, task, init, budget, seed, sh, key))
    return out
