"""From a `GridConfig` to concrete episodes: resolve every default once, fingerprint the inputs, expand, key.

The *resolved* config is a plain JSON document: concrete task ids per suite (the libero_90 sample included), init
states, library and value-head paths with content fingerprints, the full search config, and per (condition,
suite) the *settings* an episode's result depends on. It is stored once in the results store under its hash;
every row points to it. Expansion works from that document alone, so `vvlaps grid-status` can count the grid's
cells from the store without loading a policy.

An episode's key is the hash of (condition, suite, task, init state, budget, seed, settings hash). Hence:
rerunning the same grid skips done episodes; extending a grid (another budget, suite or condition) runs only the
new ones; changing what an episode depends on (search options, library, value head, checkpoint *contents*) makes
new keys, so stale results are never mistaken for new ones. The git revision is deliberately not in the key:
resuming after a small code fix keeps the finished episodes, and every row records the revision it ran under.
The key and the expansion's order live with the store (`vvlaps.store.keys`), which the report reads too.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vvlaps.conditions import PLANNED, VALUED
from vvlaps.errors import ConfigError
from vvlaps.grid.config import CONDITION_PRESETS, GridConfig, select_tasks
from vvlaps.provenance import config_hash
from vvlaps.store.keys import grid_episodes

FORMAT = "vvlaps-grid/1"
_BIG_FILE = 256 << 20  # files above this are fingerprinted by size + mtime, not read (e.g. Octo checkpoints)


@dataclass(frozen=True)
class RunSpec:
    """What every worker needs besides the episode's coordinates (small, picklable: it travels with each job)."""

    policies: tuple[tuple[str, str], ...]  # (suite, policy spec)
    renders: tuple[tuple[str, str], ...]  # (suite, render mode)
    limits: str
    max_steps: int | None
    libraries: tuple[tuple[str, str | None], ...]  # (suite, library path; None without planned conditions)
    search: str  # the SearchConfig as sorted JSON (a dict would make the frozen dataclass unhashable)
    condition_search: tuple[tuple[str, str], ...]  # (condition, JSON) for conditions with their own preset
    value_heads: tuple[tuple[str, str], ...]  # (suite, directory)
    search_workers: int
    videos: bool
    config_hash: str
    trees: bool = False  # after config_hash: a default, for configs stored before trees could be recorded
    tree_images: int = 0

    def policy(self, suite: str) -> str:
        return dict(self.policies)[suite]

    def render(self, suite: str) -> str:
        return dict(self.renders)[suite]

    def library(self, suite: str) -> str | None:
        return dict(self.libraries)[suite]

    def value_head(self, suite: str) -> str:
        return dict(self.value_heads)[suite]

    def search_for(self, condition: str) -> str:
        return dict(self.condition_search).get(condition, self.search)


@dataclass(frozen=True)
class EpisodeJob:
    condition: str
    suite: str
    task_id: int
    init_state: int
    budget_s: float | None  # None for the reactive VLA
    seed: int
    settings_hash: str
    key: str
    spec: RunSpec

    @property
    def cell(self) -> tuple[str, str, float | None]:
        """The report's cell: (suite, condition, budget)."""
        return (self.suite, self.condition, self.budget_s)

    def identity(self) -> dict[str, Any]:
        """The fields that name this episode in the store (its rows and its error records)."""
        return {
            "condition": self.condition,
            "suite": self.suite,
            "task_id": self.task_id,
            "init_state": self.init_state,
            "budget_s": self.budget_s,
            "seed": self.seed,
            "settings_hash": self.settings_hash,
        }

    def label(self) -> str:
        b = "" if self.budget_s is None else f" {self.budget_s:g}s"
        return f"{self.condition}{b} {self.suite}/{self.task_id} init {self.init_state} seed {self.seed}"


def fingerprint(path: str | Path) -> str:
    """Content hash of a file or a directory's files (names + bytes), so a retrained checkpoint gets new keys."""
    p = Path(path)
    h = hashlib.blake2b(digest_size=8)
    files = [p] if p.is_file() else sorted(f for f in p.rglob("*") if f.is_file() and not _ignored(f, p))
    if not files:
        raise ConfigError(f"nothing to fingerprint at {p}")
    for f in files:
        h.update(str(f.relative_to(p) if f != p else f.name).encode())
        st = f.stat()
        if st.st_size > _BIG_FILE:
            h.update(f"{st.st_size}:{st.st_mtime_ns}".encode())
            continue
        with f.open("rb") as fh:
            for block in iter(lambda fh=fh: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def _ignored(f: Path, root: Path) -> bool:
    # Hidden temp files of atomic writes, the library / value head beside a checkpoint (fingerprinted apart), and
    # documentation (a model card edit must not make a grid rerun every episode).
    rel = f.relative_to(root).parts
    return (
        any(part.startswith(".") for part in rel)
        or rel[0] in ("library.npy", "library.json", "value_head")
        or f.suffix == ".md"
    )


def _policy_fingerprint(spec: str, policy: Any) -> str:
    root = getattr(policy, "checkpoint_dir", None)
    if root is not None and Path(root).exists():
        return fingerprint(root)
    _, _, rest = spec.partition(":")
    path = rest.split("@")[0]
    return (
        fingerprint(path) if path and Path(path).exists() else hashlib.blake2b(spec.encode(), digest_size=8).hexdigest()
    )


def resolve(cfg: GridConfig) -> dict[str, Any]:
    """Every default made concrete and checked (one-line errors before any episode starts)."""
    from vvlaps.sim.suites import get_task, num_tasks, parse_ids

    tasks = {s: select_tasks(cfg.suite_tasks.get(s, cfg.tasks), num_tasks(s)) for s in cfg.suites}
    inits: dict[str, list[int]] = {}
    for s in cfg.suites:
        n_init = min(get_task(s, t).num_init_states for t in tasks[s])
        text = ",".join(map(str, cfg.init_states)) if isinstance(cfg.init_states, list) else str(cfg.init_states)
        inits[s] = sorted(set(parse_ids(text, n_init, "init-state id")))
    search_cfg = cfg.search_config()
    search = search_cfg.to_json()
    condition_search = {c: cfg.search_config(c).to_json() for c in cfg.conditions if c in CONDITION_PRESETS}
    loaded: dict[str, Any] = {}  # one policy object per spec, shared by the suites that use it
    inputs = {s: _suite_inputs(cfg, s, tasks[s], search_cfg, loaded) for s in cfg.suites}
    settings: dict[str, dict[str, dict[str, Any]]] = {}
    for c in cfg.conditions:
        settings[c] = {}
        for s in cfg.suites:
            x = inputs[s]
            st = {"policy": x["policy"]["fingerprint"], "render": x["render"], "limits": cfg.limits}
            st["max_steps"] = cfg.max_steps
            if c in PLANNED:  # the VLA's results do not depend on search, library or value head
                st |= {"search": condition_search.get(c, search), "library": x["library"]["fingerprint"]}
                st["search_workers"] = cfg.search_workers
            if c in VALUED:
                st["value_head"] = x["value_head"]["fingerprint"]
            settings[c][s] = {"settings": st, "hash": config_hash(st)}
    return {
        "format": FORMAT,
        "grid": cfg.what(),
        "policies": {s: x["policy"] for s, x in inputs.items()},
        "renders": {s: x["render"] for s, x in inputs.items()},
        "tasks": tasks,
        "init_states": inits,
        "search": search,
        "condition_search": condition_search,
        "libraries": {s: x["library"] for s, x in inputs.items()},
        "value_heads": {s: x["value_head"] for s, x in inputs.items() if x["value_head"]},
        "settings": settings,
    }


def _suite_inputs(cfg: GridConfig, suite: str, tasks: list[int], search_cfg, loaded: dict[str, Any]) -> dict:
    """One suite's policy (its spec, name, fingerprint), render mode, library and value head, each checked."""
    from vvlaps.policies.registry import (
        check_trained_for,
        default_library,
        default_render_mode,
        default_value_head,
        make_policy,
    )
    from vvlaps.sim.suites import get_task

    spec = cfg.policy_for(suite)
    if spec not in loaded:
        loaded[spec] = make_policy(spec, get_task(suite, tasks[0]))
    policy = loaded[spec]
    check_trained_for(policy, suite, tasks, cfg.allow_suite_mismatch)  # every task, before any episode starts
    valued = [c for c in cfg.conditions if c in VALUED]
    if valued and policy.readout_dim == 0:
        raise ConfigError(f"{policy.name} has no readout, so V-VLAPS has no value input", f"drop {', '.join(valued)}")
    library = {"path": None, "fingerprint": None}
    if any(c in PLANNED for c in cfg.conditions):
        from vvlaps.search.library import NAMED_LIBRARIES, ChunkLibrary, named_library_path
        from vvlaps.search.mcts import check_fit

        name = cfg.library or default_library(policy)
        named = name in NAMED_LIBRARIES and not Path(name).exists()
        path = str(named_library_path(name) if named else Path(name).resolve())
        # A broken or misfit library, or value-guided options for VLAPS (no head), fail here, not in every worker.
        check_fit(policy, ChunkLibrary.load(path), cfg=search_cfg if "vlaps" in cfg.conditions else None)
        library = {"path": path, "fingerprint": fingerprint(Path(path).with_suffix(".npy"))}
    head = None
    if valued:
        from vvlaps.value import load_value_head

        if isinstance(cfg.value_head, dict):
            if suite not in cfg.value_head:
                raise ConfigError(f"grid config: value_head has no entry for {suite}", "add one per suite")
            path = cfg.value_head[suite]
        else:
            path = cfg.value_head or default_value_head(policy)
        from vvlaps.search.mcts import check_fit

        check_fit(policy, value_fn=load_value_head(path))  # readout option and width
        head = {"path": str(Path(path).resolve()), "fingerprint": fingerprint(path)}
    pol = {"spec": spec, "name": policy.name, "fingerprint": _policy_fingerprint(spec, policy)}
    pol["readout_dim"] = policy.readout_dim
    return {"policy": pol, "render": cfg.render or default_render_mode(policy), "library": library, "value_head": head}


def resolved_hash(resolved: dict[str, Any]) -> str:
    return config_hash(resolved)


def expand(resolved: dict[str, Any]) -> list[EpisodeJob]:
    """The grid's episodes (`grid_episodes`' order: task by task), each with what a worker needs to run it."""
    g = resolved["grid"]
    spec = RunSpec(
        policies=tuple(sorted((s, p["spec"]) for s, p in resolved["policies"].items())),
        renders=tuple(sorted(resolved["renders"].items())),
        limits=g["limits"],
        max_steps=g["max_steps"],
        libraries=tuple(sorted((s, lib["path"]) for s, lib in resolved["libraries"].items())),
        search=json.dumps(resolved["search"], sort_keys=True),
        condition_search=tuple(
            sorted((c, json.dumps(s, sort_keys=True)) for c, s in resolved.get("condition_search", {}).items())
        ),
        value_heads=tuple(sorted((s, v["path"]) for s, v in resolved["value_heads"].items())),
        search_workers=g["search_workers"],
        videos=bool(g["videos"]),
        trees=bool(g.get("trees", False)),
        tree_images=int(g.get("tree_images", 0)),
        config_hash=resolved_hash(resolved),
    )
    return [EpisodeJob(*e, spec) for e in grid_episodes(resolved)]


def cells(jobs: list[EpisodeJob]) -> list[tuple[str, str, float | None]]:
    """Distinct cells in grid order."""
    return list(dict.fromkeys(j.cell for j in jobs))
