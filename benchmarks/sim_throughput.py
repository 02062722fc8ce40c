"""Simulator throughput: snapshot/restore cost, physics-only step cost, and search-style chunk rates.

    python benchmarks/sim_throughput.py [--suite libero_object] [--task 0] [--seconds 20] [--out FILE]

A "chunk" is what a tree search does per expansion: restore a snapshot, run 4 control steps, render both
128x128 cameras for the policy. Rates are compared within this one run (the machines are noisy):
  - libero-default: LIBERO's env as every LIBERO tool builds it, cameras rendered inside every env.step
    (what the public VLAPS code does), 1 process;
  - exact / fast: vvlaps' simulator, images rendered once per chunk, 1 and 2 worker processes.
Prints a table and writes JSON (default benchmarks/results/sim_throughput.json).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

CHUNK = 4


def _chunks(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    c = rng.uniform(-0.5, 0.5, size=(n, CHUNK, 7))
    c[..., 6] = np.sign(c[..., 6])
    return c


def _run_vvlaps(mode: str, suite: str, task: int, seconds: float, barrier, queue) -> None:
    from vvlaps.sim import make_simulator

    sim = make_simulator(suite, task, render=mode)
    root = sim.reset(0)
    chunks = _chunks(64)
    sim.observe()  # builds the GL context (and the fast-mode meshes) outside the timed loop
    barrier.wait()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        sim.restore(root)
        sim.step_chunk(chunks[n % len(chunks)])
        sim.observe()
        n += 1
    queue.put(n / (time.perf_counter() - t0))
    sim.close()


def _run_libero_default(suite: str, task: int, seconds: float, barrier, queue) -> None:
    """LIBERO's stock env: both cameras rendered in every env.step; snapshot/restore as `vvlaps` does it."""
    from libero.libero.envs import OffScreenRenderEnv

    from vvlaps.sim import get_task

    spec = get_task(suite, task)
    env = OffScreenRenderEnv(bddl_file_name=spec.bddl_file, camera_heights=128, camera_widths=128)
    env.seed(0)
    env.reset()
    env.set_init_state(spec.init_state(0))
    flat = env.get_sim_state()
    chunks = _chunks(64)
    barrier.wait()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        env.set_state(flat)  # the public VLAPS restore (time, qpos, qvel)
        env.env.sim.forward()
        for a in chunks[n % len(chunks)]:
            env.step(a)
        n += 1
    queue.put(n / (time.perf_counter() - t0))
    env.close()


def chunk_rate(target, args: tuple, workers: int) -> float:
    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(workers), ctx.Queue()
    procs = [ctx.Process(target=target, args=(*args, barrier, queue)) for _ in range(workers)]
    for p in procs:
        p.start()
    rates = [queue.get(timeout=600) for _ in procs]
    for p in procs:
        p.join()
    return float(sum(rates))


def micro(suite: str, task: int) -> dict[str, float]:
    from vvlaps.sim import make_simulator

    sim = make_simulator(suite, task)
    root = sim.reset(0)
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        sim.snapshot()
    snap_us = (time.perf_counter() - t0) / n * 1e6
    t0 = time.perf_counter()
    for _ in range(n):
        sim.restore(root)
    restore_us = (time.perf_counter() - t0) / n * 1e6
    chunks = _chunks(50, seed=1)
    step_ms = {}
    for split in (False, True):  # robosuite's env.step, then ours (one forward pass per substep)
        sim.split_step = split
        steps = 0
        t0 = time.perf_counter()
        for c in chunks:
            sim.restore(root)
            steps += sim.step_chunk(c).steps
        step_ms[split] = (time.perf_counter() - t0 - len(chunks) * restore_us * 1e-6) / steps * 1e3
    sim.close()
    return {
        "snapshot_us": snap_us,
        "restore_us": restore_us,
        "physics_step_ms": step_ms[True],
        "physics_step_ms_robosuite_env_step": step_ms[False],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", default="libero_object")
    p.add_argument("--task", type=int, default=0)
    p.add_argument("--seconds", type=float, default=20.0, help="timed window per measurement")
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "sim_throughput.json"))
    args = p.parse_args(argv)

    from rich.console import Console
    from rich.table import Table

    from vvlaps.io import write_json
    from vvlaps.provenance import provenance

    m = micro(args.suite, args.task)
    rates = {"libero-default x1": chunk_rate(_run_libero_default, (args.suite, args.task, args.seconds), 1)}
    for mode in ("exact", "fast"):
        for w in (1, 2):
            rates[f"{mode} x{w}"] = chunk_rate(_run_vvlaps, (mode, args.suite, args.task, args.seconds), w)
    ratios = {
        "fast/exact x1": rates["fast x1"] / rates["exact x1"],
        "fast/exact x2": rates["fast x2"] / rates["exact x2"],
        "fast x2 / libero-default x1": rates["fast x2"] / rates["libero-default x1"],
    }

    t = Table(title=f"simulator throughput on {args.suite} task {args.task} ({os.cpu_count()} CPUs)")
    t.add_column("measure")
    t.add_column("value", justify="right")
    t.add_row("snapshot", f"{m['snapshot_us']:.1f} µs")
    t.add_row("restore", f"{m['restore_us']:.1f} µs")
    t.add_row("physics-only control step (ours)", f"{m['physics_step_ms']:.2f} ms")
    t.add_row("physics-only control step (robosuite env.step)", f"{m['physics_step_ms_robosuite_env_step']:.2f} ms")
    t.add_section()
    for k, v in rates.items():
        t.add_row(f"chunks/s {k} (restore + 4 steps + 2 cams)", f"{v:.1f}")
    t.add_section()
    for k, v in ratios.items():
        t.add_row(f"ratio {k}", f"{v:.2f}x")
    Console().print(t)
    write_json(
        args.out,
        {
            "suite": args.suite,
            "task": args.task,
            "seconds": args.seconds,
            **m,
            "chunks_per_s": rates,
            "ratios": ratios,
            "provenance": provenance(),
        },
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
