"""The evaluation conditions, below `grid/` (which runs them) and `report/` (which tabulates them).

Their order is the report's column order; `PLANNED` conditions search (so an episode has a budget), `VALUED` ones
read a value head; `NAMES` are the paper's names for them.
"""

from __future__ import annotations

CONDITIONS: tuple[str, ...] = ("vla", "vlaps", "vvlaps", "vvlaps-plus")
PLANNED: frozenset[str] = frozenset({"vlaps", "vvlaps", "vvlaps-plus"})
VALUED: frozenset[str] = frozenset({"vvlaps", "vvlaps-plus"})  # conditions that read a value head
NAMES: dict[str, str] = {"vla": "VLA", "vlaps": "VLAPS", "vvlaps": "V-VLAPS", "vvlaps-plus": "V-VLAPS+"}
