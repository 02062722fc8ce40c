"""Per-task tables (markdown) of `vvlaps experts eval --out` files, one section per file, with the targets.

    python scripts/expert_tables.py results/experts/*.json > results/experts/tables.md

A task at or above ``--target`` (80 %, the bar the five-suites work set) is marked ok. The failed starts of each
task are in the JSON files (`failed_starts`), for a rerun of one task (`--tasks N`) seed by seed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def section(path: Path, target: float) -> list[str]:
    d = json.loads(path.read_text())
    prov = d.get("provenance", {})
    starts = d.get("starts", [])
    how = "random resets" if d.get("random_reset") else "init states"
    lines = [
        f"## {d['suite']} ({path.name})",
        "",
        f"{len(starts)} seeded {how} per task ({starts[0]}–{starts[-1]}), noise {d.get('noise', 0.0)}, "
        f"revision {str(prov.get('git_revision', '?'))[:7]}.",
        "",
        "| task | instruction | success | rate | ≥ target |",
        "|---:|---|---:|---:|:---:|",
    ]
    wins = eps = reached = 0
    for t in d["tasks"]:
        k, n = t["successes"], t["episodes"]
        ok = k >= target * n
        wins, eps, reached = wins + k, eps + n, reached + ok
        lines.append(f"| {t['task']} | {t['instruction']} | {k}/{n} | {100 * k / n:.0f} % | {'ok' if ok else '—'} |")
    lines += [
        "",
        f"All: {wins}/{eps} ({100 * wins / eps:.1f} %); {reached} of {len(d['tasks'])} tasks ≥ {100 * target:.0f} %.",
        "",
    ]
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+", type=Path)
    ap.add_argument("--target", type=float, default=0.8)
    args = ap.parse_args()
    out = ["# Scripted-expert success per task", ""]
    for f in args.files:
        out += section(f, args.target)
    print("\n".join(out))


if __name__ == "__main__":
    main()
