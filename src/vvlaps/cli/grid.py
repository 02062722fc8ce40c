"""`vvlaps grid` (run / resume an evaluation grid), `grid-status` (its progress, from the store) and `report`."""

from __future__ import annotations

import argparse
import signal
import sys
import time

from vvlaps.cli.args import check_output_file, nonneg_int, output_dir, positive_float, positive_int, search_option


def _grid_config(args: argparse.Namespace):
    """Preset (base) < YAML file < flags: a flag always wins, so a YAML grid can be narrowed for a quick look."""
    from vvlaps.grid.config import GridConfig, get_grid_preset, load_grid_config
    from vvlaps.search.config import parse_overrides

    base = get_grid_preset(args.preset) if args.preset else None
    cfg = load_grid_config(args.config, base) if args.config else (base or GridConfig())
    changes = {}
    for name in ("name", "policy", "db", "backend", "address", "workers", "retries", "threads", "search_preset",
                 "library", "render", "limits", "max_steps", "search_workers"):  # fmt: skip
        value = getattr(args, name)
        if value is not None:
            changes[name] = value
    for name in ("conditions", "suites", "budgets", "seeds"):
        value = getattr(args, name)
        if value is not None:
            changes[name] = value  # comma lists: GridConfig splits and types them
    if args.tasks is not None:
        changes |= {"tasks": args.tasks, "suite_tasks": {}}  # --tasks means these ids in every suite
    if args.init_states is not None:
        changes["init_states"] = args.init_states
    if args.search is not None:
        changes["search"] = {**cfg.search, **parse_overrides(args.search)}
    if args.value_head is not None:
        changes["value_head"] = _value_heads(args.value_head)
    if args.videos:
        changes["videos"] = True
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


def register(sub: argparse._SubParsersAction) -> None:
    g = sub.add_parser(
        "grid",
        help="run (or resume) an evaluation grid into a SQLite results store",
        description="Conditions × suites × tasks × init states × budgets × seeds. Rerun the same command to resume: "
        "finished episodes are skipped. Settings: --preset < --config YAML < flags.",
    )
    g.add_argument("--config", help="a YAML grid file (docs/grid.md)")
    g.add_argument("--preset", help="a built-in grid as the base: paper (the paper's grid), budget-curve or smoke")
    g.add_argument("--db", help="results store (default results.sqlite)")
    g.add_argument("--backend", choices=["local", "ray"], help="local process pool (default) or Ray")
    g.add_argument("--address", help="Ray cluster address (e.g. auto or ray://host:10001); default: a local Ray")
    g.add_argument("--workers", type=positive_int, help="episodes in flight (default 2)")
    g.add_argument(
        "--retries", type=nonneg_int, help="retries of an episode that raised or lost its worker (default 2)"
    )
    g.add_argument("--threads", type=positive_int, help="torch threads per worker (default 1)")
    g.add_argument("--name", help="the grid's label in reports")
    g.add_argument("--policy", help="policy spec: compact, compact:DIR, octo:PATH, expert")
    g.add_argument("--conditions", help="comma list of vla, vlaps, vvlaps, vvlaps-plus")
    g.add_argument("--suites", help="comma list of suites")
    g.add_argument("--tasks", help="task ids in every suite: all, 0-9, 0,3 (replaces per-suite selections)")
    g.add_argument("--init-states", help="init-state ids, e.g. 0-9")
    g.add_argument("--budgets", help="comma list of per-episode budgets in seconds, e.g. 600,1800")
    g.add_argument("--seeds", help="comma list of episode seeds")
    g.add_argument("--search-preset", help="MCTS preset: paper, vlaps-public, reference, debug")
    g.add_argument(
        "--search", nargs="*", type=search_option, metavar="KEY=VALUE", help="MCTS overrides, e.g. c_puct=1.4"
    )
    g.add_argument("--library", help="action-chunk library (.npy)")
    g.add_argument("--value-head", help="value head DIR for every suite, or suite=DIR,suite=DIR")
    g.add_argument("--render", choices=["exact", "fast"])
    g.add_argument("--limits", choices=["libero", "vlaps"])
    g.add_argument("--max-steps", type=positive_int, help="override the suites' step limit (smoke tests only)")
    g.add_argument("--search-workers", type=positive_int, help="simulator processes per planned episode (default 1)")
    g.add_argument("--videos", action="store_true", help="record an mp4 of every episode beside the store")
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

    r = sub.add_parser("report", help="the paper's tables and figures from a results store (markdown + HTML)")
    r.add_argument("--db", required=True)
    r.add_argument("--out", type=output_dir, required=True, help="output folder (its parent must exist)")
    r.add_argument("--value-head", nargs="*", default=[], help="value head dirs for the dataset table")
    r.add_argument("--value-data", nargs="*", default=[], help="`vvlaps collect` files for the dataset table")
    r.add_argument("--per-task", nargs="*", metavar="SUITE", help="suites with a per-task table (default: all)")
    r.add_argument("--config-hash", help="only the episodes run under this grid config")
    r.set_defaults(func=_cmd_report)
