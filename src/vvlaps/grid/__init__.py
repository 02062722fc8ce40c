"""Experiments at scale: a resumable evaluation grid, run locally or on Ray, written to the results store.

- `config`: `GridConfig` (YAML or flags) and the `paper` / `smoke` / `budget-curve` presets;
- `plan`: defaults resolved and fingerprinted, the cross product expanded, each episode keyed;
- `worker`, `backends`, `driver`: episodes run in workers that return records; the driver alone writes;
- `live`: the progress view.

Below it: `vvlaps.store` (the results store), `vvlaps.report` (the paper's tables and figures from a store) and
`vvlaps.conditions` (the conditions' names and kinds).
"""

from vvlaps.grid.config import GridConfig, get_grid_preset, load_grid_config
from vvlaps.grid.driver import GridPlan, run_grid

__all__ = ["GridConfig", "GridPlan", "get_grid_preset", "load_grid_config", "run_grid"]
