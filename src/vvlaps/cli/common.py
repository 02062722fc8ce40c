"""Helpers shared by the sub-commands, and the flags several of them take (one definition, one default each)."""

from __future__ import annotations

import argparse

from vvlaps.cli.args import nonneg_int, output_dir, positive_int, search_option

DEFAULT_SUITE = "libero_object"  # the suite with shipped bundles


def add_suite_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--suite", default=DEFAULT_SUITE, help=f"a LIBERO suite (default {DEFAULT_SUITE})")


def add_mismatch_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--allow-suite-mismatch",
        action="store_true",
        help="run a compact VLA on instructions it was not trained on (refused by default)",
    )


def add_planning_flags(p: argparse.ArgumentParser) -> None:
    """What `vvlaps run` and `vvlaps compare` both take: the task, the seed and the search's inputs."""
    add_suite_flag(p)
    add_mismatch_flag(p)
    p.add_argument("--task", type=int, default=0, help="task id in the suite (default 0)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="episode seed: search sampling (default 0)")
    p.add_argument(
        "--workers", type=positive_int, default=1, help="simulator worker processes for the search (1: in-process)"
    )
    p.add_argument("--preset", default="paper", help="search preset, e.g. paper, vvlaps-plus (default paper)")
    p.add_argument(
        "--search", nargs="*", type=search_option, metavar="KEY=VALUE", help="override search options, e.g. c_puct=1.4"
    )
    p.add_argument("--library", help="action-chunk library (.npy or a shipped name); default: the policy's own")
    p.add_argument("--value", help="value head directory (V-VLAPS); default: the one shipped with the policy")
    p.add_argument(
        "--trees",
        type=output_dir,
        help="write each search's tree here (decision_NNN.json.gz, after the episode); open with `vvlaps view`",
    )
    p.add_argument(
        "--tree-images",
        type=nonneg_int,
        default=0,
        metavar="N",
        help="with --trees: a 64x64 agentview thumbnail of each tree's first N nodes (rendered after the episode)",
    )


def policy_spec(text: str) -> str:
    """A bare checkpoint directory means the compact VLA stored there."""
    return text if ":" in text or text in ("compact", "expert") else f"compact:{text}"


def print_per_task(title: str, lines: list[tuple[int, str, int, int, list[str]]], extra: tuple[str, ...]) -> int:
    """One row per task — (task, instruction, successes, episodes, the ``extra`` columns) — then an "all" row.

    Returns the successes over all tasks.
    """
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    for col in ("task", "instruction", "success", "rate", *extra):
        table.add_column(col, justify="left" if col == "instruction" else "right")
    for t, instruction, k, n, more in lines:
        table.add_row(str(t), instruction, f"{k}/{n}", f"{100 * k / n:.0f}%", *more)
    total, episodes = sum(line[2] for line in lines), sum(line[3] for line in lines)
    table.add_section()
    table.add_row("all", "", f"{total}/{episodes}", f"{100 * total / episodes:.1f}%", *([""] * len(extra)))
    Console().print(table)
    return total


def planned_episode(args, sim, policy, library, cfg, value_fn, video, **extra):
    """`run_planned_episode` with the flags every planning command shares (init state, budget, workers, seed)."""
    from vvlaps.eval.planning import run_planned_episode

    return run_planned_episode(
        sim,
        policy,
        library,
        args.init_state,
        args.budget,
        cfg,
        value_fn=value_fn,
        workers=args.workers,
        seed=args.seed,
        video=video,
        **extra,
    )


def write_summary(path: str, args, **fields) -> None:
    """A command's JSON summary: its own fields, then the resolved config (every flag) and the provenance."""
    from vvlaps.io import write_json
    from vvlaps.provenance import provenance

    config = {k: v for k, v in vars(args).items() if k != "func"}
    write_json(path, {**fields, "config": config, "provenance": provenance()})


def planning_inputs(
    policy, library: str | None, value: str | None, preset: str, search: list[str] | None, vvlaps: bool
):
    """(library, search config, value head or None) for a planned episode, loaded and checked against the policy:
    a library or a value head that does not fit fails here, before any env is built or episode run."""
    from vvlaps.policies.registry import default_library, default_value_head
    from vvlaps.search.config import get_preset, parse_overrides
    from vvlaps.search.library import ChunkLibrary
    from vvlaps.search.mcts import check_fit

    cfg = get_preset(preset).replace(**parse_overrides(search))
    lib = ChunkLibrary.load(library or default_library(policy))
    value_fn = None
    if vvlaps:
        from vvlaps.value import load_value_head

        value_fn = load_value_head(value or default_value_head(policy))
    check_fit(policy, lib, value_fn, cfg)
    return lib, cfg, value_fn
