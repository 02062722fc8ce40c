"""MCTS throughput: iterations/s and simulated control steps/s, reference-faithful vs ours, in one run.

    python benchmarks/search_throughput.py [--policy compact] [--seconds 60] [--out FILE]

Same task, policy, library and seed for every mode; each search is time-limited (``--seconds``), with
termination on success switched off so that every mode searches for the whole window:
  (a) reference: what the public VLAPS code does — one env stepped by robosuite's own env.step, both cameras
      rendered at every control step (in LIBERO's default `exact` look), no caches;
  (a') reference with our render mode, to separate rendering from the rest;
  (b) ours, 1 worker (in-process); (c) ours, 2 worker processes.
"Steps/s" counts control steps the workers simulated; "effective" adds the steps answered from the exact
transition cache. Prints a table, writes JSON (default benchmarks/results/search_throughput.json).
"""

from __future__ import annotations

import argparse
import os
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


def run_mode(name: str, policy, library, task, cfg, workers: int, render: str, seconds: float, seed: int):
    from vvlaps.search.mcts import MCTS
    from vvlaps.search.pool import InProcessPool, ProcessPool
    from vvlaps.sim.libero import LiberoSimulator

    sim = LiberoSimulator(task, render=render)
    root = sim.reset(0)
    obs = sim.observe(policy.cameras)
    if workers == 1:
        pool = InProcessPool(sim)
    else:
        pool = ProcessPool(task, workers, render)
        pool.warm_up(root, policy.cameras)  # build the workers' envs and GL contexts outside the timed window
    mcts = MCTS(policy, library, cfg, pool, seed=seed)
    t0 = time.perf_counter()
    res = mcts.search(root, obs, task.instruction, t0 + seconds)
    wall = time.perf_counter() - t0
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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", default="libero_object")
    p.add_argument("--task", type=int, default=0)
    p.add_argument("--policy", default="compact", help="a policy spec, or 'untrained' (the architecture only)")
    p.add_argument("--library", help="a .npy or a shipped name; default: the policy's own, else vlaps-public")
    p.add_argument("--seconds", type=float, default=60.0, help="time window of each search")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "search_throughput.json"))
    args = p.parse_args(argv)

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
        run_mode("ours x1", policy, library, task, ours, 1, ours_render, args.seconds, args.seed),
        run_mode("ours x2", policy, library, task, ours, 2, ours_render, args.seconds, args.seed),
    ]
    ref = rows[0]
    ratios = {
        r["mode"]: {
            "steps": r["sim_steps_per_s"] / ref["sim_steps_per_s"],
            "effective_steps": r["effective_steps_per_s"] / ref["sim_steps_per_s"],
            "iterations": r["iterations_per_s"] / max(ref["iterations_per_s"], 1e-9),
        }
        for r in rows
    }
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
            str(r["max_depth"]),
            f"{r['overshoot_s']:.2f}",
        )
    Console().print(t)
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
            "provenance": provenance(),
        },
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
