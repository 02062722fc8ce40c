"""`vvlaps grid` (run / resume an evaluation grid), `grid-status` (its progress, from the store), `grid-export` /
`grid-import` (a store to a portable file and back, to merge grids run in pieces) and `report`."""

from __future__ import annotations

import argparse
import dataclasses
import signal
import sys
import time

from vvlaps.cli.args import (
    check_output_file,
    input_file,
    nonneg_int,
    output_dir,
    output_file,
    positive_float,
    search_option,
)
from vvlaps.cli.fields import add_fields, given
from vvlaps.grid.config import GridConfig

# `grid` flags made from GridConfig fields; `search` and `value_head` have flags of their own (KEY=VALUE items;
# DIR or suite=DIR pairs), `suite_tasks` none.
_BY_HAND = ("suite_tasks", "search", "value_head", "policy")
_FIELDS = [f.name for f in dataclasses.fields(GridConfig)]
GRID_FLAGS = tuple(name for name in _FIELDS if name not in _BY_HAND)


def _grid_config(args: argparse.Namespace) -> GridConfig:
    """Preset (base) < YAML file < flags: a flag always wins, so a YAML grid can be narrowed for a quick look."""
    from vvlaps.grid.config import load_grid_config
    from vvlaps.grid.presets import get_grid_preset
    from vvlaps.search.config import parse_overrides

    base = get_grid_preset(args.preset) if args.preset else None
    cfg = load_grid_config(args.config, base) if args.config else (base or GridConfig())
    changes = given(args, GRID_FLAGS)  # comma lists as text: GridConfig splits and types them
    if args.tasks is not None:
        changes["suite_tasks"] = {}  # --tasks means these ids in every suite
    if args.search is not None:
        changes["search"] = {**cfg.search, **parse_overrides(args.search)}
    if args.value_head is not None:
        changes["value_head"] = _value_heads(args.value_head)
    if args.policy is not None:
        changes["policy"] = _per_suite_policy(args.policy)
    return cfg.replace(**changes) if changes else cfg


def _value_heads(text: str) -> str | dict[str, str]:
    """``DIR`` (every suite) or ``libero_object=DIR,libero_goal=DIR2``."""
    from vvlaps.errors import ConfigError

    if "=" not in text:
        return text
    items = [item.split("=", 1) for item in text.split(",") if item]
    if any(len(kv) != 2 or not all(kv) for kv in items):
        raise ConfigError(f"bad --value-head '{text}'", "write DIR, or suite=DIR,suite=DIR")
    return dict(items)


def _per_suite_policy(text: str) -> str | dict[str, str]:
    """``SPEC`` (every suite) or ``libero_object=SPEC,libero_goal=SPEC2`` (a spec may hold '=' itself, as
    ``expert:noise=0.1`` does: it is a mapping only when every item starts with a suite name and '=')."""
    from vvlaps.sim.suites import is_suite

    items = text.split(",")
    if all("=" in item and is_suite(item.split("=", 1)[0]) for item in items):
        return dict(item.split("=", 1) for item in items)
    return text


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _cmd_grid(args: argparse.Namespace) -> int:
    from vvlaps.grid.driver import GridPlan, run_grid

    cfg = _grid_config(args)
    if args.dry_run:
        return _dry_run(cfg, GridPlan.build(cfg))
    check_output_file(cfg.db, "--db")  # from a flag, a YAML file or a preset: checked before anything runs
    signal.signal(signal.SIGTERM, _raise_interrupt)  # `kill` stops as cleanly as Ctrl-C: the run is marked
    try:
        out = run_grid(cfg, every_s=args.progress_every, live=False if args.no_live else None)
    except KeyboardInterrupt:
        print("interrupted: rerun the same command to resume (finished episodes are kept)", file=sys.stderr)
        return 130
    print(
        f"grid {cfg.name}: {out.done} episodes stored this run, {out.already_done} were already stored, "
        f"{out.failed} failed, {out.duplicates} duplicates dropped; {out.total} in the grid; store {out.db} "
        f"(config {out.config_hash}); {out.wall_s / 60:.1f} min"
    )
    return 1 if out.failed else 0


def _dry_run(cfg, plan) -> int:
    from pathlib import Path

    from rich.console import Console

    from vvlaps.grid.live import GridView
    from vvlaps.progress import fmt_duration
    from vvlaps.store import ResultStore

    done: dict[str, tuple[bool, float]] = {}
    if Path(cfg.db).is_file():
        with ResultStore(cfg.db) as store:
            done = store.summaries()
    view = GridView(cfg.name, plan.jobs, done, cfg.workers, live=False)
    Console().print(view.table(title=f"grid '{cfg.name}' (dry run, config {plan.config_hash})"))
    todo = [j for j in plan.jobs if j.key not in done]
    bound = sum(j.budget_s or 0.0 for j in todo)
    print(
        f"{len(plan.jobs)} episodes, {len(todo)} to run; planned episodes take at most "
        f"{fmt_duration(bound)} of budget in all (≈ {fmt_duration(bound / cfg.workers)} on {cfg.workers} workers, "
        "plus the VLA episodes)"
    )
    return 0


def _cmd_grid_status(args: argparse.Namespace) -> int:
    from rich.console import Console

    from vvlaps.grid.driver import grid_status
    from vvlaps.progress import fmt_duration
    from vvlaps.store import ResultStore

    view, run, alive = grid_status(args.db, args.config_hash)
    Console().print(view.table())
    if run is None:
        print("no run recorded for this grid yet")
    else:
        since = time.time() - run["heartbeat_at"]
        state = (
            f"running (pid {run['pid']} on {run['host']}, heartbeat {fmt_duration(since)} ago)"
            if alive
            else f"{run['status']}"
            + (f": no heartbeat for {fmt_duration(since)}, the driver died; rerun its command to resume"
               if run["status"] == "running" else "")
        )  # fmt: skip
        print(f"run {run['run_id']} ({run['backend']}, {run['workers']} workers): {state}")
    with ResultStore(args.db) as store:
        errors = store.errors()
    for e in errors[len(errors) - min(args.errors, len(errors)) :]:  # [-0:] would be all of them
        j = e["job"]
        last = e["error"].strip().splitlines()[-1] if e["error"].strip() else "?"
        print(f"failed: {j['condition']} {j['suite']}/{j['task_id']} init {j['init_state']}: {last}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from vvlaps.report.grid_report import build_report

    res = build_report(
        args.db,
        args.out,
        value_heads=args.value_head,
        value_data=args.value_data,
        task_suites=args.per_task,
        config_hash=args.config_hash,
    )
    print(f"report of {res['episodes']} episodes: {res['markdown']}, {res['html']} and {len(res['figures'])} figures")
    return 0


def _cmd_grid_export(args: argparse.Namespace) -> int:
    from vvlaps.store.transfer import export_store

    n = export_store(args.db, args.out, args.suites)
    print(f"exported {n} episodes of {args.db} to {args.out}")
    return 0


def _cmd_grid_import(args: argparse.Namespace) -> int:
    from vvlaps.store.transfer import import_files

    added, kept = import_files(args.db, args.files)
    print(f"{args.db}: {added} episodes added, {kept} already there")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    g = sub.add_parser(
        "grid",
        help="run (or resume) an evaluation grid into a SQLite results store",
        description="Conditions × suites × tasks × init states × budgets × seeds. Rerun the same command to resume: "
        "finished episodes are skipped. Settings: --preset < --config YAML < flags.",
    )
    g.add_argument("--config", help="a YAML grid file (docs/grid.md)")
    g.add_argument("--preset", help="a built-in grid as the base: paper, budget-curve, shift or smoke")
    for name in _FIELDS:  # in the fields' order, so --help reads like the docs
        if name == "search":
            g.add_argument(
                "--search", nargs="*", type=search_option, metavar="KEY=VALUE", help="MCTS overrides, e.g. c_puct=1.4"
            )
        elif name == "value_head":
            g.add_argument("--value-head", help="value head DIR for every suite, or suite=DIR,suite=DIR")
        elif name == "policy":
            g.add_argument("--policy", help="a policy spec for every suite, or suite=SPEC,suite=SPEC")
        elif name in GRID_FLAGS:
            add_fields(g, GridConfig, [name], only_given=True)
    g.add_argument("--dry-run", action="store_true", help="print the cells and what is left to run, then stop")
    g.add_argument(
        "--progress-every", type=positive_float, default=30.0, help="seconds between progress lines (no TTY)"
    )
    g.add_argument("--no-live", action="store_true", help="progress lines even on a terminal")
    g.set_defaults(func=_cmd_grid)

    s = sub.add_parser("grid-status", help="progress of a grid from its results store (any process, any time)")
    s.add_argument("--db", required=True)
    s.add_argument("--config-hash", help="a grid config stored in the db (default: that of the latest run)")
    s.add_argument("--errors", type=nonneg_int, default=5, help="show the last N failed episodes")
    s.set_defaults(func=_cmd_grid_status)

    e = sub.add_parser("grid-export", help="a results store as one portable .jsonl.gz (configs and episodes)")
    e.add_argument("--db", type=input_file, required=True)
    e.add_argument("--out", type=output_file, required=True, help="the .jsonl.gz to write (its folder must exist)")
    e.add_argument("--suites", nargs="+", metavar="SUITE", help="only these suites' episodes (default: all)")
    e.set_defaults(func=_cmd_grid_export)

    m = sub.add_parser(
        "grid-import",
        help="merge grid-export files into a results store (created if absent); episodes already there are kept",
    )
    m.add_argument("--db", type=output_file, required=True)
    m.add_argument("files", nargs="+", type=input_file, help="files written by `vvlaps grid-export`")
    m.set_defaults(func=_cmd_grid_import)

    r = sub.add_parser("report", help="the paper's tables and figures from a results store (markdown + HTML)")
    r.add_argument("--db", required=True)
    r.add_argument("--out", type=output_dir, required=True, help="output folder (its parent must exist)")
    r.add_argument("--value-head", nargs="*", default=[], help="value head dirs for the dataset table")
    r.add_argument("--value-data", nargs="*", default=[], help="`vvlaps collect` files for the dataset table")
    r.add_argument("--per-task", nargs="*", metavar="SUITE", help="suites with a per-task table (default: all)")
    r.add_argument("--config-hash", help="only the episodes run under this grid config")
    r.set_defaults(func=_cmd_report)
