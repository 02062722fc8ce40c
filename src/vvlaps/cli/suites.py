"""``vvlaps tasks``: the suites, their tasks and instructions; ``--all`` every registered benchmark (LIBERO-PRO's
variants included) grouped by base suite; ``--check`` builds and resets each one and says ok or why not."""

from __future__ import annotations

import argparse
import os
import time


def _cmd_tasks(args: argparse.Namespace) -> int:
    if args.check:
        return _check(args.suite)
    if args.all and not args.suite:
        return _list_all()
    return _list_suite_tasks(args.suite)


def _list_suite_tasks(only: str | None) -> int:
    from rich.console import Console
    from rich.table import Table

    from vvlaps.sim.suites import SUITES, EvalProtocol, list_tasks

    console = Console()
    for suite in [only] if only else list(SUITES):
        tasks = list_tasks(suite)
        libero, vlaps = EvalProtocol.for_suite(suite).max_steps, EvalProtocol.for_suite(suite, "vlaps").max_steps
        table = Table(title=f"{suite}: {len(tasks)} tasks, max_steps {libero} (vlaps: {vlaps})")
        table.add_column("task", justify="right")
        table.add_column("instruction")
        table.add_column("init states", justify="right")
        for t in tasks:
            table.add_row(str(t.task_id), t.instruction, str(t.num_init_states))
        console.print(table)
    return 0


def describe(suite: str) -> dict:
    """A benchmark's row of ``tasks --all``: task count, first instruction, fixed init states, assets present."""
    from vvlaps.errors import VvlapsError
    from vvlaps.sim.suites import get_task, num_tasks, suite_instructions
    from vvlaps.sim.variants import family_of

    row: dict = {"suite": suite, "family": family_of(suite), "tasks": 0, "instruction": "", "init_states": "-"}
    try:
        n = num_tasks(suite)
        row |= {"tasks": n, "instruction": (suite_instructions(suite) or ("(no tasks)",))[0]}
        counts = [get_task(suite, t).num_init_states for t in range(n)]
        row["init_states"] = "yes" if all(counts) else ("no" if not any(counts) else f"{sum(map(bool, counts))}/{n}")
        row["assets"] = "ok" if n else "no tasks"
    except VvlapsError as exc:
        from libero.libero import get_libero_path

        root = os.path.normpath(get_libero_path("bddl_files"))
        row["assets"] = str(exc).split(";")[0].replace(root, "bddl_files").split(": ", 1)[-1]
    return row


def _list_all() -> int:
    from rich.console import Console
    from rich.table import Table

    from vvlaps.sim.variants import grouped

    console = Console(width=200)  # one benchmark per line, also when piped
    total = 0
    for base, names in grouped().items():
        table = Table(title=f"{base}: {len(names)} benchmark(s)")
        for col in ("suite", "family", "tasks", "init states", "task 0's instruction", "assets"):
            table.add_column(col)
        for name in names:
            r = describe(name)
            text = r["instruction"] if len(r["instruction"]) <= 60 else r["instruction"][:57] + "..."
            table.add_row(name, r["family"], str(r["tasks"]), r["init_states"], text, r["assets"])
        total += len(names)
        console.print(table)
    console.print(f"{total} registered benchmarks")
    return 0


def _check(only: str | None) -> int:
    """Build and reset task 0 of every benchmark (every task of ``only``): fixed init state 0, else a seeded reset."""
    from vvlaps.sim import make_simulator
    from vvlaps.sim.suites import num_tasks
    from vvlaps.sim.variants import registered

    jobs = [(only, t) for t in range(num_tasks(only))] if only else [(s, 0) for s in registered()]
    failed = 0
    for suite, task in jobs:
        t0 = time.perf_counter()
        try:
            sim = make_simulator(suite, task)
            if sim.task.num_init_states:
                sim.reset(0)
                how = "init state 0"
            else:
                sim.reset_random(0)
                how = "reset-seed 0 (no fixed init states)"
            sim.close()
            print(f"ok     {suite}/{task}: {how}, {time.perf_counter() - t0:.1f} s", flush=True)
        except Exception as exc:  # ours say what is missing; a broken asset fails in robosuite/MuJoCo with its own
            failed += 1
            print(f"error  {suite}/{task}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}", flush=True)
    print(f"{len(jobs) - failed} ok, {failed} error(s) of {len(jobs)}")
    return 1 if failed else 0


def register(sub: argparse._SubParsersAction) -> None:
    t = sub.add_parser("tasks", help="list suites, task ids and instructions (--all: every registered benchmark)")
    t.add_argument("--suite", help="only this suite (a standard one or a LIBERO-PRO variant)")
    t.add_argument("--all", action="store_true", help="every registered benchmark, grouped by base suite")
    t.add_argument("--check", action="store_true", help="build and reset each benchmark; print ok / error")
    t.set_defaults(func=_cmd_tasks)
