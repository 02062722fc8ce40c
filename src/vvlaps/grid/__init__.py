"""Experiments at scale: a resumable evaluation grid on a SQLite results store, local or on Ray, and its report.

- `config`: `GridConfig` (YAML or flags) and the `paper` / `smoke` presets;
- `plan`: defaults resolved and fingerprinted, the cross product expanded, each episode keyed;
- `store`: the results store (WAL, one transaction per episode, UNIQUE keys);
- `worker`, `backends`, `driver`: episodes run in workers that return records; the driver alone writes;
- `live`: the progress view; `report` (+ `aggregate`, `plots`, `markup`): the paper's tables and figures.
"""

from vvlaps.grid.config import GridConfig, get_grid_preset, load_grid_config
from vvlaps.grid.driver import GridPlan, run_grid
from vvlaps.grid.store import ResultStore

__all__ = ["GridConfig", "GridPlan", "ResultStore", "get_grid_preset", "load_grid_config", "run_grid"]
