"""`vvlaps compare`: one episode under VLA, VLAPS and V-VLAPS, side by side (what `make demo` runs)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vvlaps.cli.args import output_file, positive_float
from vvlaps.cli.common import add_planning_flags, planned_episode, planning_inputs, policy_spec

if TYPE_CHECKING:
    from vvlaps.eval.runner import EpisodeResult


def _summary(res: EpisodeResult) -> dict[str, Any]:
    totals = res.search_totals()
    spreads = [d.search.value_spread.get("root") for d in res.decision_stats if d.search.value_spread]
    return {
        "condition": res.condition,
        "success": res.success,
        "steps": res.steps,
        "decisions": res.decisions,
        "wall_s": res.wall_time_s,
        "iterations": totals.iterations,
        "sim_steps": totals.sim_steps,
        "max_depth": totals.max_depth,
        "solved_decisions": totals.solved,
        "timed_out": res.timed_out,
        "root_level_timeout": res.root_level_timeout,
        "root_value_spread": spreads[:3],
    }


def _cmd_compare(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from vvlaps.errors import ConfigError
    from vvlaps.eval.runner import run_episode
    from vvlaps.eval.video import VideoRecorder
    from vvlaps.io import write_json
    from vvlaps.policies.registry import check_trained_for, default_render_mode, make_policy
    from vvlaps.provenance import provenance
    from vvlaps.search.mcts import check_fit
    from vvlaps.sim import make_simulator
    from vvlaps.sim.gl import probe
    from vvlaps.sim.suites import get_task

    task = get_task(args.suite, args.task)
    task.init_state(args.init_state)
    policy = make_policy(policy_spec(args.policy), task, seed=args.seed)
    check_trained_for(policy, args.suite, [args.task], args.allow_suite_mismatch)
    if policy.readout_dim == 0:
        raise ConfigError(f"{policy.name} has no readout", "compare needs a VLA (V-VLAPS reads its readout)")
    library, cfg, value_fn = planning_inputs(policy, args.library, args.value, args.preset, args.search, vvlaps=True)
    check_fit(policy, cfg=cfg)  # the VLAPS episode runs without the head: leaf_eval=value would fail it
    if args.video:
        VideoRecorder(args.video)  # validates the path now
        probe()
    sim = make_simulator(args.suite, args.task, render=default_render_mode(policy))
    results = [run_episode(sim, policy, args.init_state, seed=args.seed)]
    if args.trees:
        Path(args.trees).mkdir(exist_ok=True)
    for vf in (None, value_fn):
        video = VideoRecorder(args.video) if (args.video and vf is not None) else None
        trees = Path(args.trees) / ("vvlaps" if vf is not None else "vlaps") if args.trees else None
        results.append(
            planned_episode(args, sim, policy, library, cfg, vf, video, trees=trees, tree_images=args.tree_images)
        )
        if video is not None:
            video.save()
    rows = [_summary(r) for r in results]
    t = Table(
        title=f"{task.key} init {args.init_state}: '{task.instruction}' — {policy.name}, "
        f"budget {args.budget:.0f} s per planned episode"
    )
    for col in (
        "condition",
        "success",
        "steps",
        "decisions",
        "wall s",
        "iterations",
        "sim steps",
        "max depth",
        "solved searches",
        "budget out",
        "root Q_θ spread",
    ):
        t.add_column(col, justify="left" if col == "condition" else "right")
    for r in rows:
        spread = ", ".join(f"{x:.3f}" for x in r["root_value_spread"] if x is not None) or "-"
        t.add_row(
            r["condition"],
            "yes" if r["success"] else "no",
            str(r["steps"]),
            str(r["decisions"]),
            f"{r['wall_s']:.1f}",
            str(r["iterations"]),
            str(r["sim_steps"]),
            str(r["max_depth"]),
            str(r["solved_decisions"]),
            "yes" if r["timed_out"] else "no",
            spread if r["condition"] == "vvlaps" else "-",
        )
    console = Console()
    # Piped (make demo, CI logs) rich assumes 80 columns and truncates every header; this table needs ~130.
    (console if console.is_terminal else Console(width=132)).print(t)
    if args.out:
        write_json(
            args.out,
            {
                "summary": rows,
                "episodes": [r.to_json() for r in results],
                "search": cfg.to_json(),
                "provenance": provenance(),
            },
        )
        print(f"wrote {args.out}" + (f" and {args.video}" if args.video else ""))
    if args.trees:
        print(f"trees in {args.trees}/vlaps and {args.trees}/vvlaps: vvlaps view {args.trees}/vvlaps")
    sim.close()
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser("compare", help="one episode under VLA, VLAPS and V-VLAPS, side by side")
    c.add_argument("--policy", default="compact", help="a VLA spec or checkpoint directory (default: the shipped one)")
    add_planning_flags(c)
    c.add_argument("--init-state", type=int, default=0, help="a fixed init state (default 0)")
    c.add_argument("--budget", type=positive_float, default=120.0, help="wall budget of each planned episode (s)")
    c.add_argument("--video", type=output_file, help="mp4 of the V-VLAPS episode (its folder must exist)")
    c.add_argument("--out", type=output_file, help="JSON with the three episode records (its folder must exist)")
    c.set_defaults(func=_cmd_compare)
