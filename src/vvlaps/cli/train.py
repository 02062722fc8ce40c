"""`vvlaps train-policy` and `train-value`."""

from __future__ import annotations

import argparse

from vvlaps.cli.args import fraction, input_file, nonneg_int, output_dir, positive_float, positive_int
from vvlaps.cli.common import policy_spec


def _cmd_train_policy(args: argparse.Namespace) -> int:
    from vvlaps.data.hdf5 import DemoFile
    from vvlaps.policies.compact import CompactConfig, TrainConfig
    from vvlaps.policies.compact.train import train_policy

    modes = set()
    for path in args.data:
        with DemoFile(path) as f:
            modes.add(str(f.attrs.get("render_mode", "exact")))  # official LIBERO files: LIBERO's own look
    if len(modes) > 1:
        from vvlaps.errors import ConfigError

        raise ConfigError(f"the --data files mix render modes {sorted(modes)}", "train on one render mode")
    model_cfg = CompactConfig(
        image_size=args.image_size,
        render_mode=modes.pop(),
        readout_dim=args.readout_dim,
        d_model=args.d_model,
        n_layers=args.layers,
    )
    cfg = TrainConfig(
        steps=args.steps,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        max_demos_per_task=args.max_demos_per_task,
        checkpoint_every=args.checkpoint_every,
        warmup_steps=min(500, max(1, args.steps // 10)),
        threads=args.threads,
    )
    record = train_policy(args.data, args.out, model_cfg, cfg, stop_after=args.stop_after)
    last = record["history"][-1] if record["history"] else {}
    print(
        f"trained {record['steps_done']} steps on {record['num_demos']} demos ({record['num_frames']} frames) in "
        f"{record['train_seconds']:.0f} s; final loss {last.get('loss', float('nan')):.4f}; checkpoint {args.out}"
    )
    return 0


def _cmd_train_value(args: argparse.Namespace) -> int:
    from vvlaps.value.dataset import load_value_data, prepare
    from vvlaps.value.train import ValueTrainConfig, train_value_head

    cfg = ValueTrainConfig(
        hidden=args.hidden,
        lr=args.lr,
        min_lr_ratio=args.min_lr_ratio,
        batch_size=args.batch_size,
        epochs=args.epochs,
        seed=args.seed,
        shuffle_targets=args.shuffle_targets,
        balance_seed=args.balance_seed,
        split_seed=args.split_seed,
    )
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
    prep = prepare(data, balance_seed=cfg.balance_seed, split_seed=cfg.split_seed)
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


def register(sub: argparse._SubParsersAction) -> None:
    tp = sub.add_parser("train-policy", help="behaviour-clone the compact VLA on LIBERO-layout demos (resumable)")
    tp.add_argument(
        "--data", nargs="+", type=input_file, required=True, help="hdf5 files (ours or the official LIBERO ones)"
    )
    tp.add_argument(
        "--out", type=output_dir, required=True, help="checkpoint directory; rerun the same command to resume"
    )
    tp.add_argument("--steps", type=positive_int, default=20_000)
    tp.add_argument("--batch-size", type=positive_int, default=64)
    tp.add_argument("--lr", type=positive_float, default=3e-4)
    tp.add_argument("--seed", type=nonneg_int, default=0)
    tp.add_argument("--max-demos-per-task", type=positive_int, help="use at most this many demos per instruction")
    tp.add_argument("--image-size", type=positive_int, default=128)
    tp.add_argument("--readout-dim", type=positive_int, default=768)
    tp.add_argument("--d-model", type=positive_int, default=128)
    tp.add_argument("--layers", type=positive_int, default=2)
    tp.add_argument("--checkpoint-every", type=positive_int, default=1000)
    tp.add_argument("--threads", type=nonneg_int, default=0, help="torch CPU threads (0: torch's default)")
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
    tv.add_argument("--hidden", type=positive_int, default=3072)
    tv.add_argument("--lr", type=positive_float, default=1e-4)
    tv.add_argument("--min-lr-ratio", type=fraction, default=0.1)
    tv.add_argument("--batch-size", type=positive_int, default=64)
    tv.add_argument("--epochs", type=nonneg_int, default=100, help="0 gives an untrained (random) head: an ablation")
    tv.add_argument("--seed", type=nonneg_int, default=0, help="initialisation and batch order")
    # The paper's preparation (vvlaps.value.dataset): tests check these defaults are its BALANCE_SEED, SPLIT_SEED.
    tv.add_argument("--balance-seed", type=nonneg_int, default=0, help="seed of the bottom-bin downsampling")
    tv.add_argument("--split-seed", type=nonneg_int, default=42, help="seed of the 90/10 train/val split")
    tv.add_argument("--shuffle-targets", action="store_true", help="ablation: permute the targets")
    tv.set_defaults(func=_cmd_train_value)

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
