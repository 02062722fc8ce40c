"""What recording search trees costs: the searches' own time with and without ``--trees``, in one run.

    python benchmarks/tree_recording.py [--pairs 2] [--iterations 2] [--out FILE]

The same planned episode (the weak libero_object VLA, task 7, init state 0, V-VLAPS) runs ``--pairs`` times
without and with tree recording, alternating, so that drift of a noisy machine hits both alike. Every search
ends by its iteration count (``--iterations``, short rollouts, a budget the clock never reaches), so both arms do
the same work and take the same actions (checked). Recording keeps each search's tree in memory during the
episode and writes the records after it; what it may cost inside the budget is that bookkeeping, measured as the
searches' summed wall time and their CPU time (this process's: the pool is in-process, so it is the whole search;
CPU time is what a noisy shared machine disturbs least). The writing itself (outside the budget: "rest of
episode" also holds the executed steps) and the gzip bytes per node are reported too, with and without
thumbnails (``--tree-images``); "tree B/node" leaves out the thumbnails and end-effector paths.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def episode(sim, policy, library, value_fn, cfg, trees: Path | None, images: int) -> dict:
    from vvlaps.eval.planning import run_planned_episode

    t0 = time.perf_counter()
    res = run_planned_episode(sim, policy, library, 0, 3600.0, cfg, value_fn=value_fn, trees=trees, tree_images=images)
    total = time.perf_counter() - t0
    search = sum(d.search.time["wall"] for d in res.decision_stats)
    files = sorted(trees.glob("*.json.gz")) if trees else []
    return {
        "search_s": search,
        "search_cpu_s": sum(d.search.time["cpu"] for d in res.decision_stats),
        "bytes_plain_tree": sum(_bytes_without_images(f) for f in files),
        "episode_s": total,
        "decisions": len(res.decision_stats),
        "actions": [list(map(float, a)) for a in res.actions],
        "bytes": sum(f.stat().st_size for f in files),
        "nodes": sum(d.search.nodes for d in res.decision_stats),
    }


def _bytes_without_images(path: Path) -> int:
    """The record's gzip size without its frame, thumbnails and end-effector paths: the tree alone."""
    import gzip
    import json

    rec = json.loads(gzip.decompress(path.read_bytes()))
    for key in ("thumbnails", "ee_paths"):
        rec.pop(key, None)
    return len(gzip.compress(json.dumps(rec, separators=(",", ":")).encode(), compresslevel=9, mtime=0))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", type=int, default=2)
    p.add_argument("--iterations", type=int, default=2, help="iterations per search")
    p.add_argument("--rollout-steps", type=int, default=20, help="steps per leaf rollout")
    p.add_argument("--tree-images", type=int, default=8, help="thumbnails per tree in the images arm")
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "tree_recording.json"))
    args = p.parse_args(argv)

    from rich.console import Console
    from rich.table import Table

    from vvlaps.io import write_json
    from vvlaps.policies.registry import default_library, default_render_mode, default_value_head, make_policy
    from vvlaps.provenance import provenance
    from vvlaps.search.config import get_preset
    from vvlaps.search.library import ChunkLibrary
    from vvlaps.sim import make_simulator
    from vvlaps.sim.suites import get_task
    from vvlaps.value import load_value_head

    task = get_task("libero_object", 7)
    policy = make_policy("compact:libero_object_weak", task)
    library = ChunkLibrary.load(default_library(policy))
    value_fn = load_value_head(default_value_head(policy))
    cfg = get_preset("paper").replace(
        iterations=args.iterations, rollout_steps=args.rollout_steps, terminate_on_success=False
    )
    sim = make_simulator("libero_object", 7, render=default_render_mode(policy))
    arms: dict[str, list[dict]] = {"off": [], "trees": [], "trees+images": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.pairs):
            for arm in arms:
                trees = None if arm == "off" else Path(tmp) / f"{arm}_{i}"
                images = args.tree_images if arm == "trees+images" else 0
                arms[arm].append(episode(sim, policy, library, value_fn, cfg, trees, images))
                print(f"pair {i} {arm}: {arms[arm][-1]['search_s']:.1f} s of search", flush=True)
    same = all(r["actions"] == arms["off"][0]["actions"] for rs in arms.values() for r in rs)
    base = statistics.median(r["search_s"] for r in arms["off"])
    base_cpu = statistics.median(r["search_cpu_s"] for r in arms["off"])
    rows = []
    for arm, rs in arms.items():
        search = statistics.median(r["search_s"] for r in rs)
        cpu = statistics.median(r["search_cpu_s"] for r in rs)
        nodes = max(rs[0]["nodes"], 1)
        rows.append(
            {
                "arm": arm,
                "search_s": search,
                "search_ratio": search / base,
                "search_cpu_s": cpu,
                "search_cpu_ratio": cpu / base_cpu,
                "episode_minus_search_s": statistics.median(r["episode_s"] - r["search_s"] for r in rs),
                "decisions": rs[0]["decisions"],
                "nodes": rs[0]["nodes"],
                "bytes_per_node": rs[0]["bytes"] / nodes,
                "tree_bytes_per_node": rs[0]["bytes_plain_tree"] / nodes,
            }
        )
    t = Table(title=f"tree recording, {args.pairs} pair(s), {args.iterations} iterations per search (medians)")
    cols = ("arm", "search wall s", "× off", "search CPU s", "× off", "rest of episode s", "nodes", "B/node")
    for col in (*cols, "tree B/node"):
        t.add_column(col, justify="right")
    for r in rows:
        t.add_row(
            r["arm"],
            f"{r['search_s']:.2f}",
            f"{r['search_ratio']:.3f}",
            f"{r['search_cpu_s']:.2f}",
            f"{r['search_cpu_ratio']:.3f}",
            f"{r['episode_minus_search_s']:.2f}",
            str(r["nodes"]),
            f"{r['bytes_per_node']:.0f}",
            f"{r['tree_bytes_per_node']:.0f}",
        )
    Console().print(t)
    print(f"same actions in every run: {same}")
    write_json(args.out, {"rows": rows, "same_actions": same, "args": vars(args), "provenance": provenance()})
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
