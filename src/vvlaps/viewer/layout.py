"""A tidy tree layout (root at the top, one row per depth) and the colours of the viewer.

The layout is Reingold-Tilford in its contour form: each subtree keeps the left and right extent of every one of
its rows; siblings are pushed apart until no row overlaps (``sep`` slots apart) and a parent sits midway over its
first and last child. It runs bottom-up over node ids, which is enough because a record's parents always come
before their children (`search.record.check_record`).
"""

from __future__ import annotations

import math
from typing import Any


def tidy_layout(nodes: list[dict[str, Any]], sep: float = 1.0) -> list[float]:
    """The x of every node in slot units (the leftmost node at 0); y is the node's depth."""
    n = len(nodes)
    kids: list[list[int]] = [[] for _ in range(n)]
    for node in nodes[1:]:
        kids[node["parent"]].append(node["id"])
    for row in kids:
        row.sort(key=lambda c: nodes[c]["edge"])  # candidates in their order at the parent
    offset = [0.0] * n  # x relative to the parent
    contour: list[list[tuple[float, float]] | None] = [None] * n  # per row below v: (left, right) relative to v
    for v in range(n - 1, -1, -1):
        contour[v] = _place_children(kids[v], contour, offset, sep)
        for c in kids[v]:
            contour[c] = None  # merged into v's: keeps memory at one contour per open subtree
    x = [0.0] * n
    for v in range(1, n):
        x[v] = x[nodes[v]["parent"]] + offset[v]
    lo = min(x)
    return [xi - lo for xi in x]


def _place_children(
    children: list[int], contour: list[list[tuple[float, float]] | None], offset: list[float], sep: float
) -> list[tuple[float, float]]:
    if not children:
        return [(0.0, 0.0)]
    pos = [0.0]
    first = contour[children[0]]
    left, right = [lr[0] for lr in first], [lr[1] for lr in first]
    for c in children[1:]:
        rows = contour[c]
        common = min(len(rows), len(right))
        shift = max(right[d] - rows[d][0] for d in range(common)) + sep
        pos.append(shift)
        for d, (lc, rc) in enumerate(rows):
            if d < len(right):
                right[d] = rc + shift
            else:
                left.append(lc + shift)
                right.append(rc + shift)
    mid = (pos[0] + pos[-1]) / 2.0
    for c, p in zip(children, pos, strict=True):
        offset[c] = p - mid
    return [(0.0, 0.0)] + [(lo - mid, hi - mid) for lo, hi in zip(left, right, strict=True)]


# Viridis at 9 stops: dark blue (0) to yellow (1); readable on white and in grey scale.
_VIRIDIS = [
    (68, 1, 84), (71, 44, 122), (59, 81, 139), (44, 113, 142), (33, 144, 141),
    (39, 173, 129), (92, 200, 99), (170, 220, 50), (253, 231, 37),
]  # fmt: skip


def colour(value: float | None) -> str:
    """The fill for a value in [0, 1] (clipped); grey-white for None."""
    if value is None or not math.isfinite(value):
        return "#dddddd"
    t = min(max(value, 0.0), 1.0) * (len(_VIRIDIS) - 1)
    i = min(int(t), len(_VIRIDIS) - 2)
    f = t - i
    rgb = [round(a + (b - a) * f) for a, b in zip(_VIRIDIS[i], _VIRIDIS[i + 1], strict=True)]
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def radius(visits: float, max_visits: float, lo: float = 2.5, hi: float = 7.0) -> float:
    """Area ∝ visits between ``lo`` and ``hi`` px (the root, with every visit, gets ``hi`` + 3)."""
    if max_visits <= 0:
        return lo
    return lo + (hi - lo) * math.sqrt(max(visits, 0.0) / max_visits)
