"""What a grid runs: a dataclass loaded from YAML (or flags), validated field by field (the named presets that
start one are in `presets.py`).

A grid is the cross product conditions × suites × tasks × init states × budgets × seeds. The reactive VLA has no
budget, so it is run once per (suite, task, init state, seed) whatever the budgets are: its column in the paper's
table is one column, and running it twice would only cost time.

Fields split in two: the *what* (everything an episode's result can depend on, plus the layout of the grid),
which is hashed and stored with every row, and the *how* (``RUNTIME_FIELDS``: where results go, which backend,
how many workers), which is not hashed, so moving a grid to Ray or to more workers never re-runs an episode.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vvlaps.conditions import CONDITIONS, PLANNED
from vvlaps.errors import ConfigError

if TYPE_CHECKING:
    from vvlaps.search.config import SearchConfig

PAPER_CONDITIONS: tuple[str, ...] = ("vla", "vlaps", "vvlaps")  # the paper's three, the default
# Conditions with a search preset of their own (the grid's `search` overrides still apply on top of it); the
# others use the grid's `search_preset`.
CONDITION_PRESETS: dict[str, str] = {"vvlaps-plus": "vvlaps-plus"}
BACKENDS: tuple[str, ...] = ("local", "ray")
RENDERS: tuple[str, ...] = ("exact", "fast")
LIMITS: tuple[str, ...] = ("libero", "vlaps")  # the keys of vvlaps.sim.suites.MAX_STEPS (a test checks)
# Not part of the config hash: they change how a grid runs, never what an episode does.
RUNTIME_FIELDS: frozenset[str] = frozenset(
    {"db", "backend", "address", "workers", "retries", "threads", "allow_suite_mismatch"}
)

# A task selection: "all", an id list like "0-4" / "0,3,6", a YAML list [0, 3], or {sample: N, seed: S}
# (N distinct task ids drawn with numpy's default_rng(S), then sorted: the paper's 10 libero_90 tasks).
TaskSelection = str | list[int] | dict[str, int]


@dataclass(frozen=True)
class GridConfig:
    """One evaluation grid. Every field is also a `vvlaps grid` flag (``--init-states`` for ``init_states``) but
    ``suite_tasks``; lists are comma lists there (``--budgets 600,1800``).

    Attributes:
        name: the grid's label in reports and the progress view.
        policy: a registry spec: ``compact`` (the shipped checkpoint), ``compact:DIR``, ``octo:PATH``, ``expert``;
            or a ``{suite: spec}`` mapping, one policy per suite (the paper's main table: each suite's bundle).
        conditions: any of ``vla``, ``vlaps``, ``vvlaps`` (the default three) and ``vvlaps-plus`` (V-VLAPS with the
            ``vvlaps-plus`` search preset).
        suites: LIBERO suites.
        tasks: the task ids (``all``, ``0-9``, ``0,3``) of every suite without an entry in ``suite_tasks`` (the
            ``--tasks`` flag empties ``suite_tasks``: its ids are those of every suite).
        suite_tasks: per-suite task selections (the paper: ``{libero_90: {sample: 10, seed: 0}}``).
        init_states: fixed init-state ids, e.g. ``0-9``.
        budgets: wall-time budgets in seconds of each planned episode.
        seeds: episode seeds (search sampling; the VLA is deterministic), e.g. ``0,1`` or ``0-4``.
        search_preset: the MCTS preset (`vvlaps.search.config`: paper, vlaps-public, reference, debug, ...).
        search: MCTS overrides on top of the preset (YAML ``{c_puct: 1.4}``, flag ``c_puct=1.4``): checked and
            typed against `SearchConfig` here, so the field holds typed values.
        library: the action-chunk library (.npy); unset (None): the one shipped beside the policy.
        value_head: one directory for every suite, a ``{suite: dir}`` mapping (the paper trains one head per
            suite), or unset (None): the head shipped beside the policy.
        render: ``exact`` or ``fast``; unset (None): the policy's training render mode.
        limits: the suites' step limits: ``libero`` (the standard ones) or ``vlaps`` (the public VLAPS code's).
        max_steps: override of the suites' step limit; for smoke tests only (reports flag it).
        search_workers: simulator processes per planned episode (1: in the episode's own process).
        videos: record an mp4 of every episode (beside the database, linked from the report).
        trees: record every search of the planned episodes, one tree record per decision (beside the database,
            ``<db stem>_trees/<episode key>/``; open with ``vvlaps view``; the report links them).
        tree_images: with ``trees``, an agentview thumbnail and the chunk's end-effector path for each tree's
            first N nodes (rendered after the episode: they cost its budget nothing).
        allow_suite_mismatch: run a compact VLA on suites whose instructions it was not trained on (refused by
            default: it runs, but out of distribution).
        db: the SQLite results store.
        backend: ``local`` (a process pool) or ``ray``.
        address: the Ray cluster address (e.g. ``auto`` or ``ray://host:10001``); unset (None): a local Ray.
        workers: episodes in flight.
        retries: retries of an episode that raised or lost its worker.
        threads: torch threads per worker: 1 keeps workers from fighting over cores, and results identical.

    ``allow_suite_mismatch`` and the last six say how to run, not what: they are not hashed (see the module doc).
    """

    name: str = "grid"
    policy: str | dict[str, str] = "compact"
    conditions: tuple[str, ...] = PAPER_CONDITIONS
    suites: tuple[str, ...] = ("libero_object",)
    tasks: TaskSelection = "all"
    suite_tasks: dict[str, TaskSelection] = field(default_factory=dict)
    init_states: str | list[int] = "0-9"
    budgets: tuple[float, ...] = (600.0, 1800.0)
    seeds: tuple[int, ...] = (0,)
    search_preset: str = "paper"
    search: dict[str, Any] = field(default_factory=dict)
    library: str | None = None
    value_head: str | dict[str, str] | None = None
    render: str | None = field(default=None, metadata={"choices": RENDERS})
    limits: str = field(default="libero", metadata={"choices": LIMITS})
    max_steps: int | None = field(default=None, metadata={"range": "positive"})
    search_workers: int = field(default=1, metadata={"range": "positive"})
    videos: bool = False
    trees: bool = False
    tree_images: int = field(default=0, metadata={"range": "nonneg"})
    allow_suite_mismatch: bool = False
    db: str = "results.sqlite"
    backend: str = field(default="local", metadata={"choices": BACKENDS})
    address: str | None = None
    workers: int = field(default=2, metadata={"range": "positive"})
    retries: int = field(default=2, metadata={"range": "nonneg"})
    threads: int = field(default=1, metadata={"range": "positive"})

    def __post_init__(self) -> None:
        # Normalise what YAML gives (lists, ints) into the declared types, then validate.
        set_ = object.__setattr__
        set_(self, "conditions", tuple(str(c) for c in _as_list(self.conditions, "conditions")))
        set_(self, "suites", tuple(str(s) for s in _as_list(self.suites, "suites")))
        set_(self, "budgets", tuple(_number(b, "budgets") for b in _as_list(self.budgets, "budgets")))
        set_(self, "seeds", tuple(s for v in _as_list(self.seeds, "seeds") for s in _seed_range(v)))
        set_(self, "suite_tasks", dict(self.suite_tasks or {}))
        if isinstance(self.policy, dict):
            set_(self, "policy", {str(k): str(v) for k, v in self.policy.items()})
        set_(self, "search", _search_overrides(self.search))
        self._validate()

    def _validate(self) -> None:
        from vvlaps.sim.suites import MAX_STEPS, SUITES, is_suite

        def need(ok: bool, problem: str, fix: str | None = None) -> None:
            if not ok:
                raise ConfigError(f"grid config: {problem}", fix)

        need(bool(self.conditions), "no conditions", f"list some of: {', '.join(CONDITIONS)}")
        for c in self.conditions:
            need(c in CONDITIONS, f"unknown condition '{c}'", f"choose from: {', '.join(CONDITIONS)}")
        need(len(set(self.conditions)) == len(self.conditions), "a condition is listed twice")
        need(bool(self.suites), "no suites", f"list some of: {', '.join(SUITES)}")
        for s in (*self.suites, *self.suite_tasks):
            need(is_suite(s), f"unknown suite '{s}'", f"choose from: {', '.join(SUITES)} or `vvlaps tasks --all`")
        need(len(set(self.suites)) == len(self.suites), "a suite is listed twice")
        if isinstance(self.policy, dict):
            for s in self.policy:
                need(is_suite(s), f"policy names an unknown suite '{s}'", f"choose from: {', '.join(SUITES)}")
            missing = [s for s in self.suites if s not in self.policy]
            need(not missing, f"policy has no entry for {', '.join(missing)}", "add one per suite, or give one spec")
        need(self.tree_images == 0 or self.trees, "tree_images needs trees", "add --trees (trees: true)")
        if PLANNED & set(self.conditions):
            need(bool(self.budgets), "planned conditions need at least one budget", "e.g. budgets: [600, 1800]")
        need(all(b > 0 for b in self.budgets), "budgets must be positive seconds")
        need(len(set(self.budgets)) == len(self.budgets), "a budget is listed twice")
        need(bool(self.seeds) and len(set(self.seeds)) == len(self.seeds), "seeds must be a non-empty distinct list")
        need(all(s >= 0 for s in self.seeds), "seeds must be >= 0")
        need(self.limits in MAX_STEPS, f"unknown limits '{self.limits}'", f"choose from: {', '.join(MAX_STEPS)}")
        need(self.render in (None, *RENDERS), f"unknown render mode '{self.render}'", " or ".join(RENDERS))
        need(self.max_steps is None or self.max_steps >= 1, "max_steps must be >= 1")
        need(self.search_workers >= 1, "search_workers must be >= 1")
        need(self.backend in BACKENDS, f"unknown backend '{self.backend}'", f"choose from: {', '.join(BACKENDS)}")
        need(self.workers >= 1, "workers must be >= 1")
        need(self.retries >= 0 and self.threads >= 1, "retries must be >= 0 and threads >= 1")
        if isinstance(self.value_head, dict):
            for s in self.value_head:
                need(is_suite(s), f"value_head names unknown suite '{s}'")
        for sel in (self.tasks, *self.suite_tasks.values()):
            _check_selection(sel)
        for condition in (None, *self.conditions):  # a bad preset, range or combination fails here, in one line
            self.search_config(condition)

    def policy_for(self, suite: str) -> str:
        """The policy spec of ``suite``'s episodes."""
        return self.policy[suite] if isinstance(self.policy, dict) else self.policy

    def search_config(self, condition: str | None = None) -> SearchConfig:
        """The MCTS config of ``condition``'s episodes (None: the grid's preset's), the overrides applied."""
        from vvlaps.search.config import get_preset

        return get_preset(CONDITION_PRESETS.get(condition or "", self.search_preset)).replace(**self.search)

    # ------------------------------------------------------------------ (de)serialisation
    def what(self) -> dict[str, Any]:
        """The hashed part, JSON-ready."""
        return {k: v for k, v in self.to_json().items() if k not in RUNTIME_FIELDS}

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    def replace(self, **changes: Any) -> GridConfig:
        _check_keys(changes)
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data: dict[str, Any], base: GridConfig | None = None) -> GridConfig:
        """Fields from ``data`` over ``base`` (default: the dataclass defaults); a ``preset`` key picks the base."""
        data = dict(data)
        preset = data.pop("preset", None)
        if preset is not None:
            from vvlaps.grid.presets import get_grid_preset

            base = get_grid_preset(str(preset))
        _check_keys(data)
        return (base or cls()).replace(**data) if data else (base or cls())


def load_grid_config(path: str | Path, base: GridConfig | None = None) -> GridConfig:
    """A YAML grid file (safe_load only: a config file never runs code)."""
    import yaml

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"no grid config at {p}", "write one (docs/grid.md) or use --preset paper")
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p} is not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{p} must hold a mapping of grid fields", "see docs/grid.md")
    return GridConfig.from_dict(data, base)


def select_tasks(selection: TaskSelection, n_tasks: int) -> list[int]:
    """Resolve a task selection against a suite of ``n_tasks`` tasks (sorted, distinct ids)."""
    import numpy as np

    from vvlaps.sim.suites import parse_ids

    _check_selection(selection)
    if isinstance(selection, dict):
        n, seed = int(selection["sample"]), int(selection.get("seed", 0))
        if not 1 <= n <= n_tasks:
            raise ConfigError(f"grid config: cannot sample {n} of {n_tasks} tasks")
        return sorted(int(t) for t in np.random.default_rng(seed).choice(n_tasks, size=n, replace=False))
    if selection == "all":
        return list(range(n_tasks))
    text = ",".join(map(str, selection)) if isinstance(selection, list) else str(selection)
    return sorted(set(parse_ids(text, n_tasks, "task id")))


def _check_selection(sel: Any) -> None:
    ok = (
        isinstance(sel, str)
        or (isinstance(sel, list) and all(isinstance(t, int) for t in sel))
        or (isinstance(sel, dict) and "sample" in sel and set(sel) <= {"sample", "seed"})
    )
    if not ok:
        raise ConfigError(f"grid config: bad task selection {sel!r}", "use all, '0-4', [0, 3] or {sample: 10, seed: 0}")


def _check_keys(data: dict[str, Any]) -> None:
    names = [f.name for f in dataclasses.fields(GridConfig)]
    for key in data:
        if key not in names:
            close = difflib.get_close_matches(key, names, n=1)
            hint = f"did you mean '{close[0]}'?" if close else f"known fields: {', '.join(names)}"
            raise ConfigError(f"grid config: unknown field '{key}'", hint)


def _search_overrides(values: Any) -> dict[str, Any]:
    """YAML's ``search: {c_puct: 1.4}`` as checked, typed field values. `parse_overrides` is the one parser of
    search options: it reads each value's text, as ``--search c_puct=1.4`` gives it."""
    from vvlaps.search.config import SearchConfig, parse_overrides

    if not isinstance(values, dict | None):
        raise ConfigError(f"grid config: search must map options to values, got {values!r}", "e.g. {c_puct: 1.4}")
    names = [f.name for f in dataclasses.fields(SearchConfig)]
    for key in values or {}:
        if str(key).replace("-", "_") not in names:
            close = difflib.get_close_matches(str(key), names, n=1)
            hint = f"did you mean '{close[0]}'?" if close else f"known: {', '.join(names)}"
            raise ConfigError(f"grid config: unknown search option '{key}'", hint)
    return parse_overrides([f"{k}={v}" for k, v in (values or {}).items()])


def _as_list(v: Any, what: str) -> list[Any]:
    if isinstance(v, str):
        return [x.strip() for x in v.split(",") if x.strip()]
    if isinstance(v, int | float):
        return [v]
    if isinstance(v, list | tuple):
        return list(v)
    raise ConfigError(f"grid config: {what} must be a list, got {v!r}")


def _number(v: Any, what: str) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"grid config: {what} holds {v!r}, not a number") from None
    if not math.isfinite(x):
        raise ConfigError(f"grid config: {what} holds {v!r}, not a finite number")
    return x


def _seed_range(v: Any) -> list[int]:
    """One ``seeds`` item: an integer, or a range ``"0-4"`` read by `parse_ids` as `--tasks` is (a leading minus is
    a negative seed, which validation refuses)."""
    a, dash, b = str(v).strip().partition("-") if isinstance(v, str) else ("", "", "")
    if not (dash and a.isdigit() and b.isdigit()):
        return [_integer(v, "seeds")]
    from vvlaps.sim.suites import parse_ids

    return parse_ids(str(v), None, "seed")


def _integer(v: Any, what: str) -> int:
    if isinstance(v, bool) or not (isinstance(v, int) or (isinstance(v, str) and v.strip().lstrip("-").isdigit())):
        raise ConfigError(f"grid config: {what} holds {v!r}, not an integer")
    return int(v)
