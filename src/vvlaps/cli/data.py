"""`vvlaps demos`, `collect`, `value-data`, `build-library`: datasets and libraries."""

from __future__ import annotations

import argparse

from vvlaps.cli.args import discount, input_file, nonneg_float, nonneg_int, output_file, positive_int
from vvlaps.cli.common import add_mismatch_flag, add_suite_flag, policy_spec
from vvlaps.cli.fields import add_fields
from vvlaps.data.config import CollectConfig


def _cmd_demos_generate(args: argparse.Namespace) -> int:
    from vvlaps.data.demos import generate_demos
    from vvlaps.sim.suites import ids_or_all, num_tasks

    tasks = ids_or_all(args.tasks, num_tasks(args.suite), "task id")
    counts = generate_demos(
        args.suite,
        tasks,
        args.per_task,
        args.out,
        render=args.render,
        seed=args.seed,
        workers=args.workers,
        image_size=args.image_size,
        noise=args.noise,
        labels=args.labels,
        keep_parts=args.keep_parts,
    )
    short = {t: c for t, c in counts.items() if c < args.per_task}
    print(
        f"wrote {sum(counts.values())} demos of {len(tasks)} tasks to {args.out}"
        + (f"; tasks with fewer successes than asked: {short}" if short else "")
    )
    return 0


def _cmd_demos_info(args: argparse.Namespace) -> int:
    """Per task: counts and lengths, the still frames before the first arm motion (`--move-from-start`) and the
    half-open gripper frames (`--gripper-levels 3`): what decides those two training options."""
    import numpy as np
    from rich.console import Console
    from rich.table import Table

    from vvlaps.data.hdf5 import DemoFile, first_motion, half_open_frames

    by_task: dict[tuple[str, int, str], list[tuple[int, int, int]]] = {}
    with DemoFile(args.file) as f:
        refs = f.refs()
        attrs = f.attrs
        for r in refs:
            a = f.demo_group(r.key)["actions"][()]
            by_task.setdefault((r.suite, r.task_id, r.instruction), []).append(
                (r.length, first_motion(a), half_open_frames(a))
            )
    suites = sorted({suite for suite, _, _ in by_task})
    table = Table(
        title=f"{args.file}: {len(refs)} demos, {sum(r.length for r in refs)} frames"
        f" (render {attrs.get('render_mode', 'unknown')}){': ' + suites[0] if len(suites) == 1 else ''}",
        caption="length: min/mean/max frames; still: frames before the first arm motion, median (max); half open: "
        "frames whose gripper command is nearer 0 than ±1",
    )
    many = len(suites) > 1
    for col in ("suite",) * many + ("task", "demos", "length", "still", "half open", "instruction"):
        table.add_column(
            col, justify="left" if col in ("suite", "instruction") else "right", no_wrap=col != "instruction"
        )
    for (suite, task, instr), rows in sorted(by_task.items()):
        lens, still, half = (np.array(c) for c in zip(*rows, strict=True))
        table.add_row(
            *(suite or "-",) * many,
            str(task) if task >= 0 else "-",
            str(len(lens)),
            f"{lens.min()}/{lens.mean():.0f}/{lens.max()}",
            f"{int(np.median(still))} ({still.max()})",
            f"{half.sum()} of {lens.sum()}",
            instr,
        )
    Console().print(table)
    return 0


def _cmd_collect(args: argparse.Namespace) -> int:
    from vvlaps.data.rollouts import collect_rollouts
    from vvlaps.sim.suites import get_task, ids_or_all, num_tasks, parse_ids

    tasks = ids_or_all(args.tasks, num_tasks(args.suite), "task id")
    inits = parse_ids(args.init_states, get_task(args.suite, tasks[0]).num_init_states, "init-state id")
    spec = policy_spec(args.policy)
    summary = collect_rollouts(
        args.suite,
        spec,
        tasks,
        inits,
        args.episodes_per_state,
        args.out,
        gamma=args.gamma_per_decision,
        noise=args.noise,
        render=args.render,
        workers=args.workers,
        allow_suite_mismatch=args.allow_suite_mismatch,
    )
    print(
        f"collected {summary['episodes']} episodes ({summary['successes']} successes), {summary['rows']} "
        f"decision rows, into {args.out}"
    )
    return 0


def _cmd_value_data_info(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from vvlaps.value.dataset import load_value_data, prepare

    prep = prepare(load_value_data(args.file))
    row = prep.table()
    attrs = prep.raw.attrs
    t = Table(title=f"value dataset {args.file} ({attrs.get('suite')}, {attrs.get('policy')})")
    for col in ("suite", "raw", "% zero", "balanced", "train", "val"):
        t.add_column(col, justify="left" if col == "suite" else "right")
    t.add_row(
        str(attrs.get("suite")),
        str(row["raw"]),
        f"{row['pct_zero']:.1f}",
        str(row["balanced"]),
        str(row["train"]),
        str(row["val"]),
    )
    Console().print(t)
    eps = len(set(prep.raw.episode.tolist()))
    ok = len(set(prep.raw.episode[prep.raw.success].tolist()))
    print(f"{eps} episodes, {ok} successful; init states {sorted(set(prep.raw.init_state.tolist()))}")
    return 0


def _cmd_build_library(args: argparse.Namespace) -> int:
    from vvlaps.search.library import build_library, load_rollout_chunks

    chunks, meta = load_rollout_chunks(args.rollouts, args.chunk_len)
    lib = build_library(chunks, k=args.k, max_points=args.max_points, seed=args.seed, meta=meta)
    path = lib.save(args.out)
    print(
        f"library of {len(lib)} medoid chunks (from {len(chunks)} chunks of {meta['episodes']} successful "
        f"episodes) written to {path} and {path.with_suffix('.json')}"
    )
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    dm = sub.add_parser("demos", help="demonstration datasets").add_subparsers(dest="demos_command", required=True)
    g = dm.add_parser("generate", help="scripted-expert demos from seeded random resets (LIBERO hdf5 layout)")
    add_suite_flag(g)
    g.add_argument("--tasks", help="task ids, e.g. 0-9 (default: all)")
    g.add_argument("--per-task", type=positive_int, default=50, help="successful demos per task")
    g.add_argument(
        "--render",
        default="fast",
        choices=["exact", "fast"],
        help="render mode of the recorded images; train and run the policy in the same mode",
    )
    g.add_argument("--image-size", type=positive_int, default=128)
    g.add_argument("--noise", type=nonneg_float, default=0.0, help="std of Gaussian noise on the expert's actions")
    g.add_argument(
        "--labels",
        default="executed",
        choices=["executed", "clean"],
        help="the actions recorded: those executed, or (clean, with --noise) the expert's noise-free action from "
        "each state the noisy ones reached (DART: data of recovering from drift)",
    )
    g.add_argument("--seed", type=nonneg_int, default=0, help="base seed of the random resets")
    g.add_argument("--workers", type=positive_int, default=2)
    g.add_argument("--keep-parts", action="store_true", help="keep the per-episode shards after merging")
    g.add_argument("--out", type=output_file, required=True, help="the .hdf5 to write (its folder must exist)")
    g.set_defaults(func=_cmd_demos_generate)
    i = dm.add_parser("info", help="counts and lengths per task")
    i.add_argument("file", type=input_file)
    i.set_defaults(func=_cmd_demos_info)

    co = sub.add_parser("collect", help="plain VLA rollouts with readouts and Monte Carlo targets (resumable)")
    co.add_argument("--policy", default="compact", help="a VLA spec or checkpoint directory")
    add_suite_flag(co)
    add_mismatch_flag(co)
    co.add_argument("--tasks", help="task ids (default: all)")
    add_fields(co, CollectConfig)
    co.add_argument(  # the flag's old name, kept working
        "--gamma", type=discount, dest="gamma_per_decision", default=argparse.SUPPRESS, help=argparse.SUPPRESS
    )
    co.add_argument("--render", choices=["exact", "fast"], help="default: the policy's training render mode")
    co.add_argument("--out", type=output_file, required=True, help="the .h5 to write (its folder must exist)")
    co.set_defaults(func=_cmd_collect)

    vd = sub.add_parser("value-data", help="value datasets").add_subparsers(dest="vd_command", required=True)
    vi = vd.add_parser("info", help="the paper's dataset table: raw, % zero, balanced, train, val")
    vi.add_argument("file", type=input_file)
    vi.set_defaults(func=_cmd_value_data_info)

    bl = sub.add_parser("build-library", help="k-medoids action-chunk library from successful rollouts")
    bl.add_argument(
        "--rollouts",
        nargs="+",
        type=input_file,
        required=True,
        help="LIBERO-layout .hdf5 files (demos or collected rollouts) or `vvlaps run --out` .json files",
    )
    bl.add_argument("--k", type=positive_int, default=2000, help="number of medoids (the paper: 2000)")
    bl.add_argument("--chunk-len", type=positive_int, default=4)
    bl.add_argument(
        "--max-points",
        type=positive_int,
        default=10_000,
        help="FasterPAM needs all pairwise distances: cluster at most this many chunks (seeded sample)",
    )
    bl.add_argument("--seed", type=nonneg_int, default=0)
    bl.add_argument(
        "--out", type=output_file, required=True, help="output path (.npy; the .json metadata goes beside it)"
    )
    bl.set_defaults(func=_cmd_build_library)
