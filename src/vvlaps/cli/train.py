"""`vvlaps train-policy` and `train-value`."""

from __future__ import annotations

import argparse
import dataclasses

from vvlaps.cli.args import input_file, nonneg_int, output_dir, positive_float, positive_int, search_option
from vvlaps.cli.common import add_suite_flag, policy_spec
from vvlaps.cli.fields import add_fields, from_args
from vvlaps.policies.compact.config import CompactConfig, TrainConfig
from vvlaps.value.config import REFINE_TARGETS, ValueTrainConfig

# The fields `train-policy` takes as flags (the rest keep their defaults; render_mode comes from the data).
MODEL_FLAGS = ("image_size", "readout_dim", "d_model", "n_layers", "text_norm", "text_tokens", "gripper_levels")
TRAIN_FLAGS = (
    "steps",
    "batch_size",
    "lr",
    "seed",
    "max_demos_per_task",
    "move_from_start",
    "checkpoint_every",
    "threads",
)
VALUE_FLAGS = tuple(f.name for f in dataclasses.fields(ValueTrainConfig))  # every field


def _cmd_train_policy(args: argparse.Namespace) -> int:
    from vvlaps.data.hdf5 import DemoFile
    from vvlaps.policies.compact.train import train_policy

    modes = set()
    for path in args.data:
        with DemoFile(path) as f:
            modes.add(str(f.attrs.get("render_mode", "exact")))  # official LIBERO files: LIBERO's own look
    if len(modes) > 1:
        from vvlaps.errors import ConfigError

        raise ConfigError(f"the --data files mix render modes {sorted(modes)}", "train on one render mode")
    model_cfg = from_args(CompactConfig, args, MODEL_FLAGS, render_mode=modes.pop())
    cfg = from_args(TrainConfig, args, TRAIN_FLAGS, warmup_steps=min(500, max(1, args.steps // 10)))
    record = train_policy(args.data, args.out, model_cfg, cfg, stop_after=args.stop_after)
    last = record["history"][-1] if record["history"] else {}
    print(
        f"trained {record['steps_done']} steps on {record['num_demos']} demos ({record['num_frames']} frames) in "
        f"{record['train_seconds']:.0f} s; final loss {last.get('loss', float('nan')):.4f}; checkpoint {args.out}"
    )
    return 0


def _cmd_train_value(args: argparse.Namespace) -> int:
    from vvlaps.value.dataset import load_value_data, prepare
    from vvlaps.value.train import train_value_head

    cfg = from_args(ValueTrainConfig, args, VALUE_FLAGS)
    data = load_value_data(args.data)
    if args.policy:
        from vvlaps.errors import ConfigError
        from vvlaps.policies.registry import make_policy
        from vvlaps.sim.suites import get_task

        pol = make_policy(policy_spec(args.policy), get_task(str(data.attrs.get("suite", "libero_object")), 0))
        if pol.readout_dim != data.readouts.shape[1]:
            raise ConfigError(
                f"the data holds {data.readouts.shape[1]}-d readouts but {pol.name} emits {pol.readout_dim}-d ones",
                "collect with this policy",
            )
    rebalanced = cfg.balance == "rebalance"
    prep = prepare(data, balance_seed=cfg.balance_seed, split_seed=cfg.split_seed, rebalanced=rebalanced)
    _, rec = train_value_head(prep, cfg, out=args.out)
    print(
        f"value head trained on {rec['dataset']['train']} rows in {rec['train_seconds']:.0f} s: val MSE "
        f"{rec['val_mse']:.4f} vs {rec['val_mse_constant']:.4f} for the constant predictor "
        f"(ratio {rec['val_mse_ratio']:.2f}); saved to {args.out}"
    )
    return 0


def _cmd_value_report(args: argparse.Namespace) -> int:
    from vvlaps.value import load_value_head
    from vvlaps.value.report import value_report

    res = value_report(load_value_head(args.head), args.data, args.out, heldout=args.heldout, searches=args.searches)
    print(
        f"val MSE {res['val_mse']:.4f} vs {res['val_mse_constant']:.4f} (constant); AUROC {res['auroc']}; "
        f"report in {args.out}/value_report.md"
    )
    return 0


def _cmd_refine_value(args: argparse.Namespace) -> int:
    from vvlaps.sim.suites import ids_or_all, num_tasks
    from vvlaps.value.refine import RefineSetup, refine_value

    if args.budget is None:
        from vvlaps.errors import ConfigError

        raise ConfigError("refine-value needs a positive --budget in seconds per episode", "e.g. --budget 60")
    setup = RefineSetup(
        policy=policy_spec(args.policy),
        suite=args.suite,
        tasks=tuple(ids_or_all(args.tasks, num_tasks(args.suite), "task id")),
        episodes_per_task=args.episodes_per_task,
        budget_s=args.budget,
        preset=args.preset,
        search=tuple(args.search or ()),
        target=args.target,
        seed=args.reset_seed,
        workers=args.workers,
        library=args.library,
    )
    head = args.head
    if head is None:
        from vvlaps.policies.registry import default_value_head, make_policy
        from vvlaps.sim.suites import get_task

        head = default_value_head(make_policy(setup.policy, get_task(setup.suite, setup.tasks[0])))
    cfg = from_args(ValueTrainConfig, args, VALUE_FLAGS)
    rows = refine_value(setup, head, args.data, args.out, args.rounds, cfg, heldout=args.heldout)
    last = rows[-1]
    print(
        f"refined {len(rows) - 1} round(s) in {args.out}: round {last['round']} head trained on "
        f"{last['dataset']['train']} rows, val MSE ratio {last['val_mse_ratio']:.3f}, held-out AUROC "
        f"{last['heldout_auroc'] if last['heldout_auroc'] is not None else 'n/a'}; table in {args.out}/refine.md"
    )
    return 0


def _cmd_value_compare(args: argparse.Namespace) -> int:
    from vvlaps.value.compare import value_compare

    rows = value_compare(args.spec, args.out)
    print(f"{len(rows)} value-head variants compared; table in {args.out}/value_heads.md")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    tp = sub.add_parser("train-policy", help="behaviour-clone the compact VLA on LIBERO-layout demos (resumable)")
    tp.add_argument(
        "--data", nargs="+", type=input_file, required=True, help="hdf5 files (ours or the official LIBERO ones)"
    )
    tp.add_argument(
        "--out", type=output_dir, required=True, help="checkpoint directory; rerun the same command to resume"
    )
    add_fields(tp, TrainConfig, TRAIN_FLAGS)
    add_fields(tp, CompactConfig, MODEL_FLAGS)
    tp.add_argument(
        "--stop-after", type=positive_int, help="stop (with a checkpoint) after this many steps of this run"
    )
    tp.set_defaults(func=_cmd_train_policy)

    tv = sub.add_parser("train-value", help="train a value head on collected rollouts (the paper's recipe)")
    tv.add_argument("--data", required=True, help="a `vvlaps collect` file")
    tv.add_argument(
        "--out", type=output_dir, required=True, help="directory for value_head.safetensors + value_head.json"
    )
    tv.add_argument("--policy", help="check the readout dimension against this policy")
    add_fields(tv, ValueTrainConfig, VALUE_FLAGS)
    tv.set_defaults(func=_cmd_train_value)

    rv = sub.add_parser(
        "refine-value", help="retrain a value head on V-VLAPS's own search data, round by round (resumable)"
    )
    rv.add_argument("--policy", required=True, help="the VLA the searches plan with, e.g. compact:libero_object_weak")
    rv.add_argument("--head", help="round 0's value head directory (default: the one shipped with the policy)")
    rv.add_argument("--data", type=input_file, required=True, help="the `vvlaps collect` file round 0 learned from")
    rv.add_argument("--out", type=output_dir, required=True, help="folder for the rounds; rerun the same to resume")
    rv.add_argument("--rounds", type=positive_int, default=1, help="refinement rounds (default 1)")
    add_suite_flag(rv)
    rv.add_argument("--tasks", help="task ids, e.g. 0-9 (default: all)")
    rv.add_argument(
        "--episodes-per-task", type=positive_int, default=2, help="planned episodes per task and round (default 2)"
    )
    rv.add_argument("--budget", type=positive_float, help="wall seconds per planned episode, e.g. 60")
    rv.add_argument("--preset", default="paper", help="search preset of the episodes (default paper)")
    rv.add_argument("--search", nargs="*", type=search_option, metavar="KEY=VALUE", help="search overrides")
    rv.add_argument("--library", help="action-chunk library (default: the policy's own)")
    rv.add_argument(
        "--target",
        default="outcome",
        choices=REFINE_TARGETS,
        help="which observed return a node's row learns (default outcome: the nearest success found below it)",
    )
    rv.add_argument("--reset-seed", type=nonneg_int, default=0, help="first random-reset seed (each round offsets it)")
    rv.add_argument("--workers", type=positive_int, default=2, help="episodes at once (default 2)")
    rv.add_argument("--heldout", type=input_file, help="rollouts from init states no head saw (AUROC per round)")
    add_fields(rv, ValueTrainConfig, VALUE_FLAGS)
    rv.set_defaults(func=_cmd_refine_value)

    vc = sub.add_parser("value-compare", help="one table over value-head variants (MSE, AUROC by step, V-VLAPS)")
    vc.add_argument(
        "--spec",
        type=input_file,
        required=True,
        help='JSON: {"variants": [{"name": N, "head": DIR, "heldout": F.h5, "db": GRID.sqlite (optional)}]}',
    )
    vc.add_argument("--out", type=output_dir, required=True, help="folder for value_heads.md and value_heads.json")
    vc.set_defaults(func=_cmd_value_compare)

    vr = sub.add_parser("value-report", help="value-head diagnostics: MSE, AUROC by step, spread, t-SNE")
    vr.add_argument("--head", required=True, help="value head directory")
    vr.add_argument("--data", required=True, help="the `vvlaps collect` file the head was trained on")
    vr.add_argument("--heldout", help="rollouts from init states the head never saw (for AUROC)")
    vr.add_argument(
        "--searches",
        nargs="*",
        type=input_file,
        help="planned-episode JSON records or a grid .sqlite (value spread)",
    )
    vr.add_argument("--out", type=output_dir, required=True, help="output folder (markdown, PNG, JSON)")
    vr.set_defaults(func=_cmd_value_report)
