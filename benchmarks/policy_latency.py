"""Compact-VLA latency: milliseconds per `act()` call at batch 1 and batch 10 (CPU threads as configured).

    python benchmarks/policy_latency.py [--policy compact] [--calls 50] [--out FILE]

Observations are rendered once from the real simulator (task 0, init state 0) and reused, so only the policy
is timed. Prints a table and writes JSON (default benchmarks/results/policy_latency.json).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", default="compact")
    p.add_argument("--suite", default="libero_object")
    p.add_argument("--calls", type=int, default=50)
    p.add_argument("--batches", default="1,10")
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "policy_latency.json"))
    args = p.parse_args(argv)

    import numpy as np
    import torch
    from rich.console import Console
    from rich.table import Table

    from vvlaps.io import write_json
    from vvlaps.policies.registry import default_render_mode, make_policy
    from vvlaps.provenance import provenance
    from vvlaps.sim import make_simulator
    from vvlaps.sim.suites import get_task

    task = get_task(args.suite, 0)
    policy = make_policy(args.policy, task)
    sim = make_simulator(args.suite, 0, render=default_render_mode(policy))
    sim.reset(0)
    obs = sim.observe(policy.cameras)
    rows = []
    for b in (int(x) for x in args.batches.split(",")):
        batch = [obs] * b
        policy.act(batch, task.instruction)  # warm-up
        times = []
        for _ in range(args.calls):
            t0 = time.perf_counter()
            policy.act(batch, task.instruction)
            times.append(time.perf_counter() - t0)
        ms = np.array(times) * 1e3
        rows.append(
            {
                "batch": b,
                "ms_median": float(np.median(ms)),
                "ms_p90": float(np.percentile(ms, 90)),
                "ms_per_observation": float(np.median(ms) / b),
            }
        )
    t = Table(title=f"{policy.name} latency ({torch.get_num_threads()} torch threads, {os.cpu_count()} CPUs)")
    for col in ("batch", "median ms/call", "p90 ms/call", "ms/observation"):
        t.add_column(col, justify="right")
    for r in rows:
        t.add_row(str(r["batch"]), f"{r['ms_median']:.1f}", f"{r['ms_p90']:.1f}", f"{r['ms_per_observation']:.1f}")
    Console().print(t)
    write_json(
        args.out, {"policy": policy.name, "rows": rows, "threads": torch.get_num_threads(), "provenance": provenance()}
    )
    print(f"wrote {args.out}")
    sim.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
