"""Selection scores as pluggable callables: ``(tree, node, children) -> score per child``.

`make_score` binds the `SearchConfig` fields of PUCT (`tree.puct_scores`): the VLAPS score [Q] + U, and with
a value head the V-VLAPS score [Q] + λ_V·Q_θ + U (the paper's eq. 2). A new selection rule is one function of
this shape.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from vvlaps.search.config import SearchConfig
from vvlaps.search.tree import Tree, puct_scores

ScoreFn = Callable[[Tree, int, np.ndarray], np.ndarray]


def make_score(cfg: SearchConfig, with_value: bool) -> ScoreFn:
    return functools.partial(
        puct_scores,
        c_puct=cfg.c_puct,
        exploration=cfg.exploration,
        value_weight=cfg.value_weight if with_value else 0.0,
        rollout_q=cfg.rollout_q,
    )
