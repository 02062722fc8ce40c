"""Named grids (`vvlaps grid --preset NAME`): the paper's, its CPU-scale table, and the experiments of this project.

Each is a `GridConfig` that a YAML file or flags then override field by field (`docs/grid.md`).
"""

from __future__ import annotations

import difflib

from vvlaps.conditions import CONDITIONS
from vvlaps.errors import ConfigError
from vvlaps.grid.config import PAPER_CONDITIONS, GridConfig


def paper_grid() -> GridConfig:
    """The paper's grid (its §4): 3 conditions × 5 suites × 10 tasks × 10 init states × {600, 1800} s."""
    from vvlaps.sim.suites import SUITES

    return GridConfig(
        name="paper",
        conditions=PAPER_CONDITIONS,
        suites=SUITES,
        tasks="all",
        suite_tasks={"libero_90": {"sample": 10, "seed": 0}},
        init_states="0-9",
        budgets=(600.0, 1800.0),
        seeds=(0,),
        search_preset="paper",
    )


def smoke_grid() -> GridConfig:
    """Minutes, not days: every condition on 2 tasks × 2 init states of libero_object with tiny searches."""
    return GridConfig(
        name="smoke",
        suites=("libero_object",),
        tasks="0-1",
        init_states="0-1",
        budgets=(30.0,),
        search_preset="debug",
    )


def budget_curve_grid() -> GridConfig:
    """Success vs budget (the deep-search experiment): the weak libero_object bundle, tasks 0–9 × init states 0–4,
    VLA, VLAPS, V-VLAPS and V-VLAPS+ at 20, 60 and 180 s (widen init_states to 0-9 when time allows)."""
    return GridConfig(
        name="budget-curve",
        policy="compact:libero_object_weak",
        conditions=CONDITIONS,
        suites=("libero_object",),
        tasks="all",
        init_states="0-4",
        budgets=(20.0, 60.0, 180.0),
        search_preset="paper",
    )


def shift_grid() -> GridConfig:
    """Where search rescues a reactive VLA under distribution shift: a libero_object bundle (the weak one; run
    again with ``--policy compact`` for the strong one, in its own store) under VLA and V-VLAPS at 60 s on
    libero_object and three LIBERO-PRO variants of it (objects swapped, instructions paraphrased, another
    object's task), tasks 0–9 × init states 0–4."""
    return GridConfig(
        name="shift",
        policy="compact:libero_object_weak",
        conditions=("vla", "vvlaps"),
        suites=("libero_object", "libero_object_swap", "libero_object_lan", "libero_object_task"),
        tasks="all",
        init_states="0-4",
        budgets=(60.0,),
        search_preset="paper",
    )


# Each suite's paper-matched compact bundle (`scripts/suite_bundle.sh`: reactive success near the paper's Octo on
# that suite, Table 1: 37 / 81 / 88 / 38 / 57 %), for the CPU version of the paper's main table.
PAPER_BUNDLES = {
    "libero_object": "compact:libero_object_paper",
    "libero_spatial": "compact:libero_spatial",
    "libero_goal": "compact:libero_goal",
    "libero_10": "compact:libero_10",
    "libero_90": "compact:libero_90",
}


def paper_cpu_grid() -> GridConfig:
    """The paper's main table at a CPU's scale: the five suites, each with its paper-matched bundle (and the value
    head beside it), × VLA, VLAPS, V-VLAPS and V-VLAPS+ at 60 s, tasks 0–9 × init states 0–4 (libero_90: its 10
    sampled tasks, as in `paper_grid`)."""
    from vvlaps.sim.suites import SUITES

    return GridConfig(
        name="paper-cpu",
        policy=dict(PAPER_BUNDLES),
        conditions=CONDITIONS,
        suites=SUITES,
        tasks="0-9",
        suite_tasks={"libero_90": {"sample": 10, "seed": 0}},
        init_states="0-4",
        budgets=(60.0,),
        search_preset="paper",
    )


GRID_PRESETS = {
    "paper": paper_grid,
    "paper-cpu": paper_cpu_grid,
    "smoke": smoke_grid,
    "budget-curve": budget_curve_grid,
    "shift": shift_grid,
}


def get_grid_preset(name: str) -> GridConfig:
    if name not in GRID_PRESETS:
        close = difflib.get_close_matches(name, GRID_PRESETS, n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise ConfigError(f"unknown grid preset '{name}'", f"{hint}choose one of: {', '.join(GRID_PRESETS)}")
    return GRID_PRESETS[name]()


__all__ = ["GRID_PRESETS", "PAPER_BUNDLES", "get_grid_preset"]
