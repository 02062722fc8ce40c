"""The `vvlaps` command. Thin: it parses arguments, then calls the layers."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from vvlaps.errors import VvlapsError


def _cmd_tasks(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from vvlaps.sim.suites import MAX_STEPS, SUITES, list_tasks

    suites = [args.suite] if args.suite else list(SUITES)
    console = Console()
    for suite in suites:
        tasks = list_tasks(suite)
        table = Table(
            title=f"{suite}: {len(tasks)} tasks, max_steps {MAX_STEPS['libero'][suite]} "
            f"(vlaps: {MAX_STEPS['vlaps'][suite]})"
        )
        table.add_column("task", justify="right")
        table.add_column("instruction")
        table.add_column("init states", justify="right")
        for t in tasks:
            table.add_row(str(t.task_id), t.instruction, str(t.num_init_states))
        console.print(table)
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from vvlaps.eval.runner import run_episode
    from vvlaps.eval.video import VideoRecorder
    from vvlaps.io import write_json
    from vvlaps.policies.registry import default_render_mode, make_policy
    from vvlaps.sim import make_simulator
    from vvlaps.sim.gl import probe
    from vvlaps.sim.suites import get_task

    task = get_task(args.suite, args.task, args.limits)
    task.init_state(args.init_state)  # validate before the (slow) env is built
    policy = make_policy(args.policy, task, seed=args.seed)
    planning = None
    if args.planner != "none":
        planning = _planning_setup(args, policy)
    args.render = args.render or default_render_mode(policy)
    video = None
    if args.video:
        video = VideoRecorder(args.video)
        probe()  # fail now, not after the episode
    sim = make_simulator(args.suite, args.task, render=args.render, limits=args.limits)
    config = {k: v for k, v in vars(args).items() if k != "func"}
    if planning is None:
        result = run_episode(sim, policy, args.init_state, seed=args.seed, video=video, config=config)
    else:
        from vvlaps.eval.planning import run_planned_episode

        library, cfg, value_fn = planning
        config["search"] = cfg.to_json()
        result = run_planned_episode(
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
            config=config,
        )
    if video is not None:
        video.save()
    if args.out:
        write_json(args.out, result.to_json())
    status = "SUCCESS" if result.success else "FAILURE"
    extra = ""
    if planning is not None:
        it = sum(d["iterations"] for d in result.decision_stats)
        sim_steps = sum(d["sim_steps"] for d in result.decision_stats)
        extra = (
            f"; {result.condition}: {it} iterations, {sim_steps} simulated steps"
            + (", budget ran out" if result.timed_out else "")
            + (" (root-level timeout)" if result.root_level_timeout else "")
        )
    print(
        f"{sim.task.key} init {args.init_state} [{result.policy}] {status}: {result.steps} steps "
        f"(limit {result.max_steps}), {result.decisions} decisions, {result.wall_time_s:.1f} s wall"
        + extra
        + (f"; video {args.video}" if args.video else "")
        + (f"; result {args.out}" if args.out else "")
    )
    sim.close()
    return 0


def _planning_setup(args: argparse.Namespace, policy):
    """(library, search config, value fn or None) for --planner vlaps|vvlaps, validated before any env is built."""
    from vvlaps.errors import ConfigError
    from vvlaps.policies.registry import default_library, default_value_head
    from vvlaps.search.config import get_preset, parse_overrides
    from vvlaps.search.library import ChunkLibrary
    from vvlaps.value import load_value_head

    if policy.readout_dim == 0 and args.planner == "vvlaps":
        raise ConfigError(f"{policy.name} has no readout, so V-VLAPS has no value input", "use --planner vlaps")
    if args.budget is None or args.budget <= 0:
        raise ConfigError("--planner needs a positive --budget in seconds", "e.g. --budget 600 (the paper's)")
    if args.workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {args.workers}")
    library = ChunkLibrary.load(args.library or default_library(policy))
    cfg = get_preset(args.preset).replace(**parse_overrides(args.search))
    value_fn = None
    if args.planner == "vvlaps":
        value_fn = load_value_head(args.value or default_value_head(policy))
    return library, cfg, value_fn


def _cmd_experts_eval(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from vvlaps.eval.expert_eval import ExpertJob, evaluate_expert
    from vvlaps.eval.parallel import parse_ids
    from vvlaps.io import write_json
    from vvlaps.policies.experts import ScriptedExpert
    from vvlaps.provenance import provenance
    from vvlaps.sim.suites import get_task, num_tasks

    tasks = (
        parse_ids(args.tasks, num_tasks(args.suite), "task id") if args.tasks else list(range(num_tasks(args.suite)))
    )
    specs = {t: get_task(args.suite, t) for t in tasks}
    ScriptedExpert(specs[tasks[0]])  # fails fast, in one line, for a suite without an expert
    if args.init_states is not None:
        starts = parse_ids(args.init_states, specs[tasks[0]].num_init_states, "init-state id")
        random_reset = False
    else:
        starts = [args.seed + i for i in range(args.episodes)]
        random_reset = True
    jobs = [ExpertJob(args.suite, t, s, random_reset, args.noise, args.render) for t in tasks for s in starts]
    results = evaluate_expert(jobs, args.workers)
    table = Table(
        title=f"scripted expert on {args.suite} ({'random resets, seeds ' if random_reset else 'init states '}"
        f"{starts[0]}-{starts[-1]}, noise {args.noise})"
    )
    for col in ("task", "instruction", "success", "rate", "mean steps", "retries"):
        table.add_column(col, justify="left" if col == "instruction" else "right")
    rows, total = [], 0
    for t in tasks:
        outs = [o for j, o in results if j.task_id == t]
        k = sum(o.success for o in outs)
        total += k
        steps = sum(o.steps for o in outs if o.success) / max(k, 1)
        table.add_row(
            str(t),
            specs[t].instruction,
            f"{k}/{len(outs)}",
            f"{100 * k / len(outs):.0f}%",
            f"{steps:.0f}",
            str(sum(o.retries for o in outs)),
        )
        rows.append(
            {
                "task": t,
                "instruction": specs[t].instruction,
                "successes": k,
                "episodes": len(outs),
                "failed_starts": [j.start for j, o in results if j.task_id == t and not o.success],
            }
        )
    table.add_section()
    table.add_row("all", "", f"{total}/{len(jobs)}", f"{100 * total / len(jobs):.1f}%", "", "")
    Console().print(table)
    if args.out:
        write_json(
            args.out,
            {
                "suite": args.suite,
                "random_reset": random_reset,
                "starts": starts,
                "noise": args.noise,
                "success_rate": total / len(jobs),
                "tasks": rows,
                "config": {k: v for k, v in vars(args).items() if k != "func"},
                "provenance": provenance(),
            },
        )
    return 0


def _cmd_demos_generate(args: argparse.Namespace) -> int:
    from vvlaps.data.demos import generate_demos
    from vvlaps.eval.parallel import parse_ids
    from vvlaps.sim.suites import num_tasks

    n = num_tasks(args.suite)
    tasks = parse_ids(args.tasks, n, "task id") if args.tasks else list(range(n))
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
        keep_parts=args.keep_parts,
    )
    short = {t: c for t, c in counts.items() if c < args.per_task}
    print(
        f"wrote {sum(counts.values())} demos of {len(tasks)} tasks to {args.out}"
        + (f"; tasks with fewer successes than asked: {short}" if short else "")
    )
    return 0


def _cmd_demos_info(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from vvlaps.data.hdf5 import DemoFile

    with DemoFile(args.file) as f:
        refs = f.refs()
        attrs = f.attrs
    by_task: dict[tuple[str, int, str], list[int]] = {}
    for r in refs:
        by_task.setdefault((r.suite, r.task_id, r.instruction), []).append(r.length)
    table = Table(
        title=f"{args.file}: {len(refs)} demos, {sum(r.length for r in refs)} frames"
        f" (render {attrs.get('render_mode', 'unknown')})"
    )
    for col in ("suite", "task", "instruction", "demos", "min len", "mean len", "max len"):
        table.add_column(col, justify="left" if col in ("suite", "instruction") else "right")
    for (suite, task, instr), lens in sorted(by_task.items()):
        table.add_row(
            suite or "-",
            str(task) if task >= 0 else "-",
            instr,
            str(len(lens)),
            str(min(lens)),
            f"{sum(lens) / len(lens):.0f}",
            str(max(lens)),
        )
    Console().print(table)
    return 0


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
    record = train_policy(args.data, args.out, model_cfg, cfg)
    last = record["history"][-1] if record["history"] else {}
    print(
        f"trained {record['steps_done']} steps on {record['num_demos']} demos ({record['num_frames']} frames) in "
        f"{record['train_seconds']:.0f} s; final loss {last.get('loss', float('nan')):.4f}; checkpoint {args.out}"
    )
    return 0


def _cmd_eval_policy(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from vvlaps.eval.parallel import parse_ids
    from vvlaps.eval.policy_eval import PolicyJob, evaluate_policy
    from vvlaps.io import write_json
    from vvlaps.policies.registry import default_render_mode, make_policy
    from vvlaps.provenance import provenance
    from vvlaps.sim.suites import get_task, num_tasks

    spec = args.policy if ":" in args.policy or args.policy in ("compact", "expert") else f"compact:{args.policy}"
    tasks = (
        parse_ids(args.tasks, num_tasks(args.suite), "task id") if args.tasks else list(range(num_tasks(args.suite)))
    )
    first = get_task(args.suite, tasks[0])
    inits = parse_ids(args.init_states, first.num_init_states, "init-state id")
    policy = make_policy(spec, first)
    render = args.render or default_render_mode(policy)
    jobs = [PolicyJob(args.suite, t, i, spec, render, args.seed) for t in tasks for i in inits]
    results = evaluate_policy(jobs, args.workers)
    table = Table(title=f"{policy.name} on {args.suite}, init states {args.init_states} ({render} render)")
    for col in ("task", "instruction", "success", "rate", "mean steps"):
        table.add_column(col, justify="left" if col == "instruction" else "right")
    rows, total = [], 0
    for t in tasks:
        outs = [r for j, r in results if j.task_id == t]
        k = sum(r.success for r in outs)
        total += k
        table.add_row(
            str(t),
            outs[0].instruction,
            f"{k}/{len(outs)}",
            f"{100 * k / len(outs):.0f}%",
            f"{sum(r.steps for r in outs) / len(outs):.0f}",
        )
        rows.append(
            {
                "task": t,
                "instruction": outs[0].instruction,
                "successes": k,
                "episodes": len(outs),
                "per_init_state": {r.init_state: r.success for r in outs},
            }
        )
    table.add_section()
    table.add_row("all", "", f"{total}/{len(jobs)}", f"{100 * total / len(jobs):.1f}%", "")
    Console().print(table)
    if args.out:
        write_json(
            args.out,
            {
                "policy": policy.name,
                "spec": spec,
                "suite": args.suite,
                "render": render,
                "success_rate": total / len(jobs),
                "tasks": rows,
                "config": {k: v for k, v in vars(args).items() if k != "func"},
                "provenance": provenance(),
            },
        )
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vvlaps", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("tasks", help="list suites, task ids and instructions")
    t.add_argument("--suite", help="only this suite")
    t.set_defaults(func=_cmd_tasks)

    r = sub.add_parser("run", help="run one episode under the LIBERO evaluation protocol")
    r.add_argument("--suite", default="libero_object")
    r.add_argument("--task", type=int, default=0)
    r.add_argument("--init-state", type=int, default=0)
    r.add_argument("--policy", default="expert", help="expert[:noise=<std>] | compact[:DIR] | octo:PATH[@STEP]")
    r.add_argument(
        "--render", choices=["exact", "fast"], help="default: the mode the policy was trained in (exact for experts)"
    )
    r.add_argument(
        "--limits",
        default="libero",
        choices=["libero", "vlaps"],
        help="max_steps per suite: LIBERO's standard or the public VLAPS code's",
    )
    r.add_argument("--seed", type=int, default=0)
    r.add_argument(
        "--planner",
        default="none",
        choices=["none", "vlaps", "vvlaps"],
        help="none: the reactive VLA; vlaps: MCTS with VLA priors; vvlaps: plus the value head",
    )
    r.add_argument("--budget", type=float, help="wall-time budget of the whole episode in seconds (planners)")
    r.add_argument("--workers", type=int, default=1, help="simulator worker processes for the search (1: in-process)")
    r.add_argument("--preset", default="paper", help="search preset: paper, vlaps-public, reference, debug")
    r.add_argument("--search", nargs="*", metavar="KEY=VALUE", help="override search options, e.g. c_puct=1.4")
    r.add_argument("--library", help="action-chunk library (.npy); default: the one shipped with the policy")
    r.add_argument("--value", help="value head directory (vvlaps); default: the one shipped with the policy")
    r.add_argument("--video", help="write an mp4 of the episode here")
    r.add_argument("--out", help="write the episode's JSON record here")
    r.set_defaults(func=_cmd_run)

    ex = sub.add_parser("experts", help="scripted experts").add_subparsers(dest="experts_command", required=True)
    e = ex.add_parser("eval", help="per-task success of the scripted expert")
    e.add_argument("--suite", default="libero_object")
    e.add_argument("--tasks", help="task ids, e.g. 0-9 or 0,3 (default: all)")
    group = e.add_mutually_exclusive_group()
    group.add_argument("--init-states", help="fixed init states, e.g. 0-9 (default: random resets)")
    group.add_argument("--episodes", type=int, default=50, help="seeded random resets per task (default 50)")
    e.add_argument("--seed", type=int, default=0, help="first random-reset seed")
    e.add_argument("--noise", type=float, default=0.0, help="std of Gaussian action noise")
    e.add_argument("--render", default="exact", choices=["exact", "fast"])
    e.add_argument("--workers", type=int, default=2)
    e.add_argument("--out", help="write the per-task results as JSON here")
    e.set_defaults(func=_cmd_experts_eval)

    dm = sub.add_parser("demos", help="demonstration datasets").add_subparsers(dest="demos_command", required=True)
    g = dm.add_parser("generate", help="scripted-expert demos from seeded random resets (LIBERO hdf5 layout)")
    g.add_argument("--suite", default="libero_object")
    g.add_argument("--tasks", help="task ids, e.g. 0-9 (default: all)")
    g.add_argument("--per-task", type=int, default=50, help="successful demos per task")
    g.add_argument(
        "--render",
        default="fast",
        choices=["exact", "fast"],
        help="render mode of the recorded images; train and run the policy in the same mode",
    )
    g.add_argument("--image-size", type=int, default=128)
    g.add_argument("--noise", type=float, default=0.0, help="std of Gaussian noise on the expert's actions")
    g.add_argument("--seed", type=int, default=0, help="base seed of the random resets")
    g.add_argument("--workers", type=int, default=2)
    g.add_argument("--keep-parts", action="store_true", help="keep the per-episode shards after merging")
    g.add_argument("--out", required=True)
    g.set_defaults(func=_cmd_demos_generate)
    i = dm.add_parser("info", help="counts and lengths per task")
    i.add_argument("file")
    i.set_defaults(func=_cmd_demos_info)

    tp = sub.add_parser("train-policy", help="behaviour-clone the compact VLA on LIBERO-layout demos (resumable)")
    tp.add_argument("--data", nargs="+", required=True, help="hdf5 files (ours or the official LIBERO ones)")
    tp.add_argument("--out", required=True, help="checkpoint directory; rerun the same command to resume")
    tp.add_argument("--steps", type=int, default=20_000)
    tp.add_argument("--batch-size", type=int, default=64)
    tp.add_argument("--lr", type=float, default=3e-4)
    tp.add_argument("--seed", type=int, default=0)
    tp.add_argument("--max-demos-per-task", type=int, help="use at most this many demos per instruction")
    tp.add_argument("--image-size", type=int, default=128)
    tp.add_argument("--readout-dim", type=int, default=768)
    tp.add_argument("--d-model", type=int, default=128)
    tp.add_argument("--layers", type=int, default=2)
    tp.add_argument("--checkpoint-every", type=int, default=1000)
    tp.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    tp.set_defaults(func=_cmd_train_policy)

    ep = sub.add_parser("eval-policy", help="reactive success on the fixed init states, per task")
    ep.add_argument("--policy", required=True, help="a checkpoint directory or a policy spec (compact:DIR, expert)")
    ep.add_argument("--suite", default="libero_object")
    ep.add_argument("--tasks", help="task ids (default: all)")
    ep.add_argument("--init-states", default="0-9")
    ep.add_argument("--render", choices=["exact", "fast"], help="default: the policy's training render mode")
    ep.add_argument("--seed", type=int, default=0)
    ep.add_argument("--workers", type=int, default=2)
    ep.add_argument("--out", help="write per-task results as JSON here")
    ep.set_defaults(func=_cmd_eval_policy)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except VvlapsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
