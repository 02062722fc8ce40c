"""Experiments at scale: a resumable evaluation grid, run locally or on Ray, written to the results store.

- `config`: `GridConfig` (YAML or flags) and the `paper` / `smoke` / `budget-curve` presets;
- `plan`: defaults resolved and fingerprinted, the cross product expanded, each episode keyed;
- `worker`, `backends`, `driver`: episodes run in workers that return records; the driver alone writes;
- `live`: the progress view.

Below it: `vvlaps.store` (the results store), `vvlaps.report` (the paper's tables and figures from a store) and
`vvlaps.conditions` (the conditions' names and kinds).

Exports are imported lazily, so `vvlaps.grid.config` (read by the CLI at startup) does not import numpy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vvlaps.grid.config import GridConfig, load_grid_config
    from vvlaps.grid.driver import GridPlan, run_grid
    from vvlaps.grid.presets import get_grid_preset

_EXPORTS = {
    "GridConfig": "config",
    "get_grid_preset": "presets",
    "load_grid_config": "config",
    "GridPlan": "driver",
    "run_grid": "driver",
}
__all__ = ["GridConfig", "GridPlan", "get_grid_preset", "load_grid_config", "run_grid"]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
