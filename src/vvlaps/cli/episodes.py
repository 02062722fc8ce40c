"""`vvlaps tasks`, `run` (VLA / VLAPS / V-VLAPS), `experts eval`, `eval-policy`."""

from __future__ import annotations

import argparse

from vvlaps.cli.args import nonneg_float, nonneg_int, output_file, positive_float, positive_int
from vvlaps.cli.common import (
    add_mismatch_flag,
    add_planning_flags,
    add_suite_flag,
    planned_episode,
    planning_inputs,
    policy_spec,
    print_per_task,
    write_summary,
)


def _cmd_run(args: argparse.Namespace) -> int:
    from vvlaps.eval.runner import run_episode
    from vvlaps.eval.video import VideoRecorder
    from vvlaps.io import write_json
    from vvlaps.policies.registry import check_trained_for, default_render_mode, make_policy
    from vvlaps.sim import make_simulator
    from vvlaps.sim.gl import probe
    from vvlaps.sim.suites import get_task

    task = get_task(args.suite, args.task, args.limits)
    if args.reset_seed is not None:
        args.init_state = -1  # a seeded random reset: validation, never the evaluation's fixed init states
    else:
        task.init_state(args.init_state)  # validate before the (slow) env is built
    policy = make_policy(args.policy, task, seed=args.seed)
    check_trained_for(policy, args.suite, [args.task], args.allow_suite_mismatch)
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
        result = run_episode(
            sim, policy, args.init_state, seed=args.seed, video=video, config=config, reset_seed=args.reset_seed
        )
    else:
        library, cfg, value_fn = planning
        config["search"] = cfg.to_json()
        result = planned_episode(
            args,
            sim,
            policy,
            library,
            cfg,
            value_fn,
            video,
            config=config,
            reset_seed=args.reset_seed,
            trees=args.trees,
            tree_images=args.tree_images,
        )
    if video is not None:
        video.save()
    if args.out:
        write_json(args.out, result.to_json())
    status = "SUCCESS" if result.success else "FAILURE"
    extra = ""
    if planning is not None:
        totals = result.search_totals()
        extra = (
            f"; {result.condition}: {totals.iterations} iterations, {totals.sim_steps} simulated steps"
            + (", budget ran out" if result.timed_out else "")
            + (" (root-level timeout)" if result.root_level_timeout else "")
        )
    start = f"init {args.init_state}" if args.reset_seed is None else f"reset-seed {args.reset_seed}"
    print(
        f"{sim.task.key} {start} [{result.policy}] {status}: {result.steps} steps "
        f"(limit {result.max_steps}), {result.decisions} decisions, {result.wall_time_s:.1f} s wall"
        + extra
        + (f"; video {args.video}" if args.video else "")
        + (f"; result {args.out}" if args.out else "")
        + (f"; trees {args.trees} (vvlaps view {args.trees})" if args.trees and planning is not None else "")
    )
    sim.close()
    return 0


def _planning_setup(args: argparse.Namespace, policy):
    """(library, search config, value fn or None) for --planner vlaps|vvlaps, validated before any env is built."""
    from vvlaps.errors import ConfigError

    if policy.readout_dim == 0 and args.planner == "vvlaps":
        raise ConfigError(f"{policy.name} has no readout, so V-VLAPS has no value input", "use --planner vlaps")
    if args.budget is None:  # its type already rejects <= 0, NaN and inf
        raise ConfigError("--planner needs a positive --budget in seconds", "e.g. --budget 600 (the paper's)")
    return planning_inputs(policy, args.library, args.value, args.preset, args.search, args.planner == "vvlaps")


def _cmd_experts_eval(args: argparse.Namespace) -> int:

    from vvlaps.eval.expert_eval import ExpertJob, evaluate_expert
    from vvlaps.policies.experts import check_experts
    from vvlaps.runtime.journal import journal_path
    from vvlaps.sim.suites import get_task, ids_or_all, num_tasks, parse_ids

    tasks = ids_or_all(args.tasks, num_tasks(args.suite), "task id")
    specs = {t: get_task(args.suite, t) for t in tasks}
    check_experts(specs.values())
    if args.init_states is not None:
        starts = parse_ids(args.init_states, specs[tasks[0]].num_init_states, "init-state id")
        random_reset = False
    else:
        starts = [args.seed + i for i in range(args.episodes)]
        random_reset = True
    jobs = [ExpertJob(args.suite, t, s, random_reset, args.noise, args.render) for t in tasks for s in starts]
    journal = journal_path(args.out) if args.out else None
    results = evaluate_expert(jobs, args.workers, journal=journal)
    title = (
        f"scripted expert on {args.suite} ({'random resets, seeds ' if random_reset else 'init states '}"
        f"{starts[0]}-{starts[-1]}, noise {args.noise})"
    )
    lines, rows = [], []
    for t in tasks:
        outs = [o for j, o in results if j.task_id == t]
        k = sum(o.success for o in outs)
        steps = sum(o.steps for o in outs if o.success) / max(k, 1)
        lines.append((t, specs[t].instruction, k, len(outs), [f"{steps:.0f}", str(sum(o.retries for o in outs))]))
        rows.append(
            {
                "task": t,
                "instruction": specs[t].instruction,
                "successes": k,
                "episodes": len(outs),
                "failed_starts": [j.start for j, o in results if j.task_id == t and not o.success],
            }
        )
    total = print_per_task(title, lines, ("mean steps", "retries"))
    if args.out:
        write_summary(
            args.out,
            args,
            suite=args.suite,
            random_reset=random_reset,
            starts=starts,
            noise=args.noise,
            success_rate=total / len(jobs),
            tasks=rows,
        )
        journal.unlink(missing_ok=True)
    return 0


def _cmd_eval_policy(args: argparse.Namespace) -> int:

    from vvlaps.eval.policy_eval import PolicyJob, evaluate_policy
    from vvlaps.policies.registry import check_trained_for, default_render_mode, make_policy
    from vvlaps.runtime.journal import journal_path
    from vvlaps.sim.suites import get_task, ids_or_all, num_tasks, parse_ids

    spec = policy_spec(args.policy)
    tasks = ids_or_all(args.tasks, num_tasks(args.suite), "task id")
    first = get_task(args.suite, tasks[0])
    policy = make_policy(spec, first)
    check_trained_for(policy, args.suite, tasks, args.allow_suite_mismatch)
    render = args.render or default_render_mode(policy)
    if args.random_resets is not None:
        # Seeds disjoint from the demonstrations' (attempt_seed(base, t, k) < 10^8 for demo --seed 0–9).
        jobs = [
            PolicyJob(args.suite, t, -1, spec, render, args.seed, reset_seed=args.reset_seed + t * 1000 + k)
            for t in tasks
            for k in range(args.random_resets)
        ]
        starts = f"{args.random_resets} random resets per task (seeds from {args.reset_seed})"
    else:
        init_states = "0-9" if args.init_states is None else args.init_states
        inits = parse_ids(init_states, first.num_init_states, "init-state id")
        jobs = [PolicyJob(args.suite, t, i, spec, render, args.seed) for t in tasks for i in inits]
        starts = f"init states {init_states}"
    journal = journal_path(args.out) if args.out else None
    results = evaluate_policy(jobs, args.workers, journal=journal)
    lines, rows = [], []
    for t in tasks:
        outs = [r for j, r in results if j.task_id == t]
        k = sum(r.success for r in outs)
        lines.append((t, outs[0].instruction, k, len(outs), [f"{sum(r.steps for r in outs) / len(outs):.0f}"]))
        rows.append(
            {
                "task": t,
                "instruction": outs[0].instruction,
                "successes": k,
                "episodes": len(outs),
                ("per_reset_seed" if args.random_resets else "per_init_state"): {
                    (r.init_state if r.reset_seed is None else r.reset_seed): r.success for r in outs
                },
            }
        )
    total = print_per_task(f"{policy.name} on {args.suite}, {starts} ({render} render)", lines, ("mean steps",))
    if args.out:
        write_summary(
            args.out,
            args,
            policy=policy.name,
            spec=spec,
            suite=args.suite,
            starts=starts,
            render=render,
            success_rate=total / len(jobs),
            tasks=rows,
        )
        journal.unlink(missing_ok=True)
    return 0


def register(sub: argparse._SubParsersAction) -> None:

    r = sub.add_parser("run", help="run one episode under the LIBERO evaluation protocol")
    add_planning_flags(r)
    start = r.add_mutually_exclusive_group()
    start.add_argument("--init-state", type=int, default=0, help="a fixed init state (the evaluation's)")
    start.add_argument(
        "--reset-seed", type=nonneg_int, help="start from this seeded random reset instead (validation episodes)"
    )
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
    r.add_argument(
        "--planner",
        default="none",
        choices=["none", "vlaps", "vvlaps"],
        help="none: the reactive VLA; vlaps: MCTS with VLA priors; vvlaps: plus the value head",
    )
    r.add_argument("--budget", type=positive_float, help="wall-time budget of the whole episode in seconds (planners)")
    r.add_argument("--video", type=output_file, help="write an mp4 of the episode here (its folder must exist)")
    r.add_argument("--out", type=output_file, help="write the episode's JSON record here (its folder must exist)")
    r.set_defaults(func=_cmd_run)

    ex = sub.add_parser("experts", help="scripted experts").add_subparsers(dest="experts_command", required=True)
    e = ex.add_parser("eval", help="per-task success of the scripted expert")
    add_suite_flag(e)
    e.add_argument("--tasks", help="task ids, e.g. 0-9 or 0,3 (default: all)")
    group = e.add_mutually_exclusive_group()
    group.add_argument("--init-states", help="fixed init states, e.g. 0-9 (default: random resets)")
    group.add_argument("--episodes", type=positive_int, default=50, help="seeded random resets per task (default 50)")
    e.add_argument("--seed", type=nonneg_int, default=0, help="first random-reset seed")
    e.add_argument("--noise", type=nonneg_float, default=0.0, help="std of Gaussian action noise")
    e.add_argument("--render", default="exact", choices=["exact", "fast"])
    e.add_argument("--workers", type=positive_int, default=2)
    e.add_argument(
        "--out",
        type=output_file,
        help="write the per-task results as JSON here; episodes are journalled beside it (OUT.episodes.jsonl) "
        "as they finish, and the same command run again resumes from them",
    )
    e.set_defaults(func=_cmd_experts_eval)

    ep = sub.add_parser("eval-policy", help="reactive success on the fixed init states, per task")
    ep.add_argument("--policy", required=True, help="a checkpoint directory or a policy spec (compact:DIR, expert)")
    add_suite_flag(ep)
    add_mismatch_flag(ep)
    ep.add_argument("--tasks", help="task ids (default: all)")
    starts = ep.add_mutually_exclusive_group()
    starts.add_argument("--init-states", help="fixed init states, e.g. 0-9 (the default): the evaluation")
    starts.add_argument(
        "--random-resets", type=positive_int, metavar="N", help="N seeded random resets per task instead: validation"
    )
    ep.add_argument(
        "--reset-seed", type=nonneg_int, default=10**8, help="seed of the first random reset (task t: +1000·t)"
    )
    ep.add_argument("--render", choices=["exact", "fast"], help="default: the policy's training render mode")
    ep.add_argument("--seed", type=nonneg_int, default=0)
    ep.add_argument("--workers", type=positive_int, default=2)
    ep.add_argument(
        "--out",
        type=output_file,
        help="write per-task results as JSON here; episodes are journalled beside it (OUT.episodes.jsonl) as they "
        "finish, and the same command run again resumes from them",
    )
    ep.set_defaults(func=_cmd_eval_policy)
