"""MCTS throughput: iterations/s and simulated control steps/s, reference-faithful vs ours, in one run.

    python benchmarks/search_throughput.py [--policy compact] [--seconds 60] [--out FILE]

Same task, policy, library and seed for every mode; each search is time-limited (``--seconds``), with
termination on success switched off so that every mode searches for the whole window:
  (a) reference: what the public VLAPS code does — one env stepped by robosuite's own env.step, both cameras
      rendered at every control step (in LIBERO's default `exact` look), no caches;
  (a') reference with our render mode, to separate rendering from the rest;
  (b) ours, 1 worker (in-process); (c) ours, 2 worker processes that answer the policy themselves (the default),
      and (c') the same with the policy answered in the search's process;
  (d) two episodes searching at once, each in-process (as `vvlaps grid` runs them on 2 workers);
  limit: this machine's bound, measured in every round: VLA rollouts from the root with nothing but restore,
      physics, one render of the policy's cameras and one policy call (batch 1) per chunk. Each mode's
      "of limit" is its steps/s over (that round's limit x the processes it uses).
The x1 / x2 / two-episode / limit rows run in ``--repeats`` interleaved rounds; each shows its median round, and the
scaling ratios are medians of ratios taken within a round (the VM's speed drifts by 20 % between windows).
"Steps/s" counts control steps the workers simulated; "effective" adds the steps answered from the exact
transition cache. Prints a table, writes JSON (default benchmarks/results/search_throughput.json).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def _policy(spec: str, task):
    from vvlaps.policies.compact import CompactConfig, CompactPolicy, CompactVLA
    from vvlaps.policies.compact.checkpoint import Checkpoint, Normalizer
    from vvlaps.policies.registry import make_policy, shipped_checkpoint

    if spec != "untrained" and (spec != "compact" or shipped_checkpoint().is_dir()):
        return make_policy(spec, task)
    import numpy as np  # the architecture's cost without trained weights (before a checkpoint exists)

    cfg = CompactConfig()
    emb = np.ones((1, cfg.text_dim), np.float32) / np.sqrt(cfg.text_dim)
    norm = Normalizer(np.zeros(8, np.float32), np.ones(8, np.float32), np.zeros(6, np.float32), np.ones(6, np.float32))
    return CompactPolicy(Checkpoint(cfg, norm, [task.instruction], emb, CompactVLA(cfg).eval()), name="untrained")


def measure_limit(policy, task, render: str, seconds: float) -> dict:
    """Control steps/s if a search did nothing but its rollouts' own work: VLA rollouts from the root (restore,
    the chunk's physics, one render of the policy's cameras, one policy call per chunk), back to the root at the
    episode's end. Rollouts are where a search spends its steps, so this visits the states it does: physics costs
    depend on contacts (5 ms a step in free space near the root, 7-8 ms once the gripper meets objects)."""
    from vvlaps.sim.libero import LiberoSimulator

    sim = LiberoSimulator(task, render=render)
    root = sim.reset(0)
    root_chunk = policy.act([sim.observe(policy.cameras)], task.instruction).chunks[0]
    phys = render_s = pol = 0.0
    steps = chunks = 0
    t_end = time.perf_counter() + seconds
    state, chunk = root, root_chunk
    while time.perf_counter() < t_end:
        t0 = time.perf_counter()
        sim.restore(state)
        res = sim.step_chunk(chunk)
        state = sim.snapshot()
        t1 = time.perf_counter()
        steps, chunks = steps + res.steps, chunks + 1
        if res.done:
            phys += t1 - t0
            state, chunk = root, root_chunk
            continue
        obs = sim.observe(policy.cameras)
        t2 = time.perf_counter()
        chunk = policy.act([obs], task.instruction).chunks[0]
        t3 = time.perf_counter()
        phys, render_s, pol = phys + t1 - t0, render_s + t2 - t1, pol + t3 - t2
    sim.close()
    return {
        "mode": "limit",
        "chunks": chunks,
        "physics_ms_per_step": 1e3 * phys / steps,
        "render_ms_per_chunk": 1e3 * render_s / chunks,
        "policy_ms_per_chunk": 1e3 * pol / chunks,
        "sim_steps_per_s": steps / (phys + render_s + pol),
    }


def _one_episode_search(args: tuple) -> dict:
    """A whole in-process search in a fresh process (one of the parallel episodes)."""
    spec, suite, task_id, lib_path, cfg_json, render, seconds, seed = args
    from vvlaps.search.config import SearchConfig
    from vvlaps.search.library import ChunkLibrary
    from vvlaps.sim.suites import get_task

    task = get_task(suite, task_id)
    cfg = SearchConfig(**cfg_json)
    return run_mode("episode", _policy(spec, task), ChunkLibrary.load(lib_path), task, cfg, 1, render, seconds, seed)


def run_parallel_episodes(n: int, spec: str, task, lib_path, cfg, render: str, seconds: float, seed: int) -> dict:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    os.environ["OMP_NUM_THREADS"] = str(max(1, (os.cpu_count() or 1) // n))  # as the grid's workers run
    job = (spec, task.suite, task.task_id, str(lib_path), cfg.to_json(), render, seconds)
    with ProcessPoolExecutor(n, mp_context=mp.get_context("spawn")) as ex:
        rows = list(ex.map(_one_episode_search, [(*job, seed + i) for i in range(n)]))
    wall = max(r["wall_s"] for r in rows)
    out = {k: sum(r[k] for r in rows) for k in ("iterations", "sim_steps", "policy_evals", "policy_batches")}
    effective = sum(r["effective_steps_per_s"] for r in rows)
    return {
        "mode": f"{n} episodes at once",
        "workers": n,
        "render": render,
        "wall_s": wall,
        "overshoot_s": wall - seconds,
        **out,
        "iterations_per_s": sum(r["iterations_per_s"] for r in rows),
        "sim_steps_per_s": sum(r["sim_steps_per_s"] for r in rows),
        "effective_steps_per_s": effective,
        "nodes": sum(r["nodes"] for r in rows),
        "max_depth": max(r["max_depth"] for r in rows),
        "time": {k: sum(r["time"][k] for r in rows) for k in rows[0]["time"]},
    }


def run_mode(
    name: str, policy, library, task, cfg, workers: int, render: str, seconds: float, seed: int, worker_policy=False
):
    import torch

    from vvlaps.runtime.workers import driver_threads
    from vvlaps.search.mcts import MCTS
    from vvlaps.search.pool import InProcessPool, ProcessPool, worker_policy_factory
    from vvlaps.sim.libero import LiberoSimulator

    sim = LiberoSimulator(task, render=render)
    root = sim.reset(0)
    obs = sim.observe(policy.cameras)
    threads = torch.get_num_threads()
    if workers == 1:
        pool = InProcessPool(sim)
    else:
        torch.set_num_threads(driver_threads(workers))  # as `vvlaps run --workers N` runs (eval.planning.make_pool)
        # worker_policy: the workers answer the policy themselves (`ProcessPool(make_policy=...)`)
        factory = worker_policy_factory(policy) if worker_policy else None
        pool = ProcessPool(task, workers, render, make_policy=factory)
        pool.warm_up(root, policy.cameras)  # build the workers' envs and GL contexts outside the timed window
    mcts = MCTS(policy, library, cfg, pool, seed=seed)
    t0 = time.perf_counter()
    res = mcts.search(root, obs, task.instruction, t0 + seconds)
    wall = time.perf_counter() - t0
    torch.set_num_threads(threads)
    pool.close()
    sim.close()
    st = res.stats
    effective = st.sim_steps + st.cached_transitions * cfg.chunk_steps
    return {
        "mode": name,
        "workers": workers,
        "render": render,
        "wall_s": wall,
        "overshoot_s": wall - seconds,
        "iterations": st.iterations,
        "iterations_per_s": st.iterations / wall,
        "sim_steps": st.sim_steps,
        "sim_steps_per_s": st.sim_steps / wall,
        "effective_steps_per_s": effective / wall,
        "nodes": st.nodes,
        "max_depth": st.max_depth,
        "policy_evals": st.policy_evals,
        "policy_batches": st.policy_calls,
        "time": st.time,
    }


def _median_row(rows: list[dict]) -> dict:
    """The round with the median steps/s of one mode, with every round's steps/s beside it."""
    ranked = sorted(rows, key=lambda r: r["sim_steps_per_s"])
    return {**ranked[(len(ranked) - 1) // 2], "rounds_sim_steps_per_s": [r["sim_steps_per_s"] for r in rows]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", default="libero_object")
    p.add_argument("--task", type=int, default=0)
    p.add_argument("--policy", default="compact", help="a policy spec, or 'untrained' (the architecture only)")
    p.add_argument("--library", help="a .npy or a shipped name; default: the policy's own, else vlaps-public")
    p.add_argument("--seconds", type=float, default=60.0, help="time window of each search")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--repeats", type=int, default=3, help="interleaved rounds of the x1 / x2 / two-episode / limit rows"
    )
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "search_throughput.json"))
    args = p.parse_args(argv)
    if args.repeats < 1 or args.seconds <= 0:
        p.error("--repeats must be >= 1 and --seconds > 0")

    from rich.console import Console
    from rich.table import Table

    from vvlaps.errors import VvlapsError
    from vvlaps.io import write_json
    from vvlaps.policies.registry import default_library, default_render_mode
    from vvlaps.provenance import provenance
    from vvlaps.search.config import get_preset
    from vvlaps.search.library import ChunkLibrary
    from vvlaps.sim.suites import get_task

    task = get_task(args.suite, args.task)
    policy = _policy(args.policy, task)
    try:
        lib_path = args.library or default_library(policy)
    except VvlapsError:
        lib_path = "vlaps-public"
    library = ChunkLibrary.load(lib_path)
    ours_render = default_render_mode(policy)
    endless = {"iterations": 10**6, "terminate_on_success": False}
    ours = get_preset("paper").replace(**endless)
    reference = get_preset("reference").replace(**endless)
    rows = [
        run_mode("reference", policy, library, task, reference, 1, "exact", args.seconds, args.seed),
        run_mode(
            f"reference ({ours_render} render)",
            policy,
            library,
            task,
            reference,
            1,
            ours_render,
            args.seconds,
            args.seed,
        ),
    ]
    # The scaling rows in interleaved rounds (x1, x2, x2 workers' policy, two episodes; again): on a shared 2-core
    # VM one 30 s window can run 20 % faster or slower than the next, so a ratio is taken within a round.
    rounds = []
    for _ in range(args.repeats):
        rounds.append(
            [
                run_mode("ours x1", policy, library, task, ours, 1, ours_render, args.seconds, args.seed),
                # the default (`make_pool`): the workers answer the policy at the states they reach
                run_mode("ours x2", policy, library, task, ours, 2, ours_render, args.seconds, args.seed, True),
                run_mode(
                    "ours x2, parent's policy", policy, library, task, ours, 2, ours_render, args.seconds, args.seed
                ),
                run_parallel_episodes(2, args.policy, task, lib_path, ours, ours_render, args.seconds, args.seed),
                measure_limit(policy, task, ours_render, min(args.seconds, 30.0)),
            ]
        )
    limits = [rd.pop() for rd in rounds]
    rows += [_median_row([rd[i] for rd in rounds]) for i in range(len(rounds[0]))]
    per_round = [{r["mode"]: r["sim_steps_per_s"] / rd[0]["sim_steps_per_s"] for r in rd[1:]} for rd in rounds]
    # "of limit" within a round (its own limit row); the reference rows, run once, against the median limit
    of_limit = {
        row["mode"]: statistics.median(
            rd[i]["sim_steps_per_s"] / (lim["sim_steps_per_s"] * rd[i]["workers"])
            for rd, lim in zip(rounds, limits, strict=True)
        )
        for i, row in enumerate(rounds[0])
    }
    limit = _median_row(limits)
    ref = rows[0]
    ratios = {
        r["mode"]: {
            "steps": r["sim_steps_per_s"] / ref["sim_steps_per_s"],
            "effective_steps": r["effective_steps_per_s"] / ref["sim_steps_per_s"],
            "iterations": r["iterations_per_s"] / max(ref["iterations_per_s"], 1e-9),
            "of_limit": of_limit.get(r["mode"], r["sim_steps_per_s"] / (limit["sim_steps_per_s"] * r["workers"])),
        }
        for r in rows
    }
    scaling = {m: statistics.median(pr[m] for pr in per_round) for m in per_round[0]}
    t = Table(
        title=f"MCTS throughput, {args.suite} task {args.task}, {policy.name}, {args.seconds:.0f} s per mode "
        f"({os.cpu_count()} CPUs)"
    )
    for col in (
        "mode",
        "render",
        "iter/s",
        "sim steps/s",
        "effective steps/s",
        "x ref (steps)",
        "x ref (effective)",
        "of limit",
        "max depth",
        "overshoot s",
    ):
        t.add_column(col, justify="left" if col in ("mode", "render") else "right")
    for r in rows:
        q = ratios[r["mode"]]
        t.add_row(
            r["mode"],
            r["render"],
            f"{r['iterations_per_s']:.2f}",
            f"{r['sim_steps_per_s']:.0f}",
            f"{r['effective_steps_per_s']:.0f}",
            f"{q['steps']:.2f}",
            f"{q['effective_steps']:.2f}",
            f"{100 * q['of_limit']:.0f}%",
            str(r["max_depth"]),
            f"{r['overshoot_s']:.2f}",
        )
    t.add_section()
    t.add_row("limit", ours_render, "", f"{limit['sim_steps_per_s']:.0f}", "", "", "", "100%", "", "")
    Console().print(t)
    print(
        f"limit per step: physics {limit['physics_ms_per_step']:.2f} ms + (render {limit['render_ms_per_chunk']:.1f} "
        f"ms + policy {limit['policy_ms_per_chunk']:.1f} ms) per chunk; two processes vs ours x1: "
        + ", ".join(f"{k} {v:.2f}x" for k, v in scaling.items())
        + f" (medians of {args.repeats} rounds; each round: "
        + "; ".join(", ".join(f"{v:.2f}" for v in pr.values()) for pr in per_round)
        + ")"
    )
    write_json(
        args.out,
        {
            "suite": args.suite,
            "task": args.task,
            "policy": policy.name,
            "library": str(lib_path),
            "seconds": args.seconds,
            "modes": rows,
            "ratios_vs_reference": ratios,
            "limit": limit,
            "scaling_vs_ours_x1": scaling,
            "scaling_per_round": per_round,
            "provenance": provenance(),
        },
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
