"""Write a suite bundle's MODEL_CARD.md from what its build measured (`scripts/suite_bundle.sh` runs it last).

    python scripts/model_card.py BUNDLE_DIR REPORTS_DIR --suite S --target PCT --command "..." [--out F]

Every number comes from the build's own files: the checkpoint's training record (config.json), choice.json and
eval.json, the value report, library.json, and timings.jsonl when the build recorded one. Reads JSON only.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
from pathlib import Path

PAPER = "Neary et al., Table 1"


def read(path: Path) -> dict:
    if not path.is_file():
        sys.exit(f"error: {path} is missing; run the bundle's build (scripts/suite_bundle.sh) to the end first")
    return json.loads(path.read_text())


def param_count(safetensors: Path) -> int:
    """Parameters in a safetensors file, from its JSON header (no tensors are loaded)."""
    with safetensors.open("rb") as f:
        (n,) = struct.unpack("<Q", f.read(8))
        header = json.loads(f.read(n))
    total = 0
    for key, meta in header.items():
        if key != "__metadata__":
            count = 1
            for d in meta["shape"]:
                count *= d
            total += count
    return total


def mb(path: Path) -> float:
    files = [path] if path.is_file() else [p for p in path.rglob("*") if p.is_file()]
    return sum(p.stat().st_size for p in files) / 1e6


def per_task(tasks: list[dict]) -> str:
    ids = [t["task"] for t in tasks]
    if ids == list(range(len(ids))):
        return ", ".join(str(t["successes"]) for t in tasks) + f" of {tasks[0]['episodes']}"
    return ", ".join(f"{t['task']}: {t['successes']}" for t in tasks) + f" (task: successes of {tasks[0]['episodes']})"


def loss_at(history: list[dict], step: int) -> str:
    rows = [h for h in history if h["step"] <= step]
    return f"; loss {rows[-1]['loss']:.3f} at step {rows[-1]['step']}" if rows else ""


def timings(reports: Path) -> str:
    path = reports / "timings.jsonl"
    if not path.is_file():
        return ""
    spent: dict[str, float] = {}
    for line in path.read_text().splitlines():
        row = json.loads(line)
        spent[row["step"]] = spent.get(row["step"], 0.0) + row["seconds"]
    parts = ", ".join(f"{k} {v / 60:.1f} min" for k, v in spent.items())
    return f"Measured on this build's machine: {parts}; {sum(spent.values()) / 3600:.1f} h in all."


def header(name: str, suite: str, target: float, meta: dict, bundle: Path, ev: dict) -> list[str]:
    m, rec = meta["model"], meta["record"]
    tc = rec["train_config"]
    demos = ", ".join(Path(p).name for p in rec["data"])
    n_tasks = len(ev["tasks"])
    ok = sum(t["successes"] for t in ev["tasks"])
    n = sum(t["episodes"] for t in ev["tasks"])
    sizes = (mb(bundle / "model.safetensors"), mb(bundle / "value_head"), mb(bundle / "library.npy"))
    return [
        f"# {name} — {suite}'s paper-matched compact VLA",
        "",
        f"`--policy compact:{name.removeprefix('compact_')}`; the {suite} row of `vvlaps grid --preset paper-cpu`.",
        "A compact VLA whose reactive success sits where the paper's Octo stood on this suite",
        f"({target:.0f} %, {PAPER}), its training length chosen on seeded random-reset validation and then",
        "evaluated once on the fixed init states.",
        "",
        "| | |",
        "|---|---|",
        f"| architecture | FiLM CNN per camera ({' + '.join(m['cameras'])}, {m['image_size']}², "
        f"{m['render_mode']} render) "
        f"→ {m['n_layers']}-layer transformer, d = {m['d_model']}; readout {m['readout_dim']}; chunks of "
        f"{m['chunk_len']} actions |",
        f"| parameters | {param_count(bundle / 'model.safetensors') / 1e6:.2f} M; instruction: frozen "
        f"{m['text_encoder']} |",
        f"| data | `{demos}`: {rec['num_demos']} scripted-expert demos ({rec['num_frames']} frames) on seeded random "
        "resets, never the fixed init states |",
        f"| training | {rec['steps_done']} steps of a {tc['steps']}-step cosine schedule, batch {tc['batch_size']}, "
        f"AdamW {tc['lr']:g}, random shifts ±{tc['shift_pixels']} px, seed {tc['seed']}, {tc['threads']} torch "
        f"threads{loss_at(rec['history'], rec['steps_done'])} |",
        f"| training time | {rec['train_seconds']:.0f} s |",
        f"| reactive success | **{ok}/{n}** on {n_tasks} {suite} tasks × init states 0–9 (per task: "
        f"{per_task(ev['tasks'])}); the paper's Octo: {target:.0f} %, the band ±10 points |",
        f"| bundle size | {mb(bundle):.1f} MB (checkpoint {sizes[0]:.1f}, value head {sizes[1]:.1f}, library "
        f"{sizes[2]:.1f}) |",
        "",
    ]


def choice_section(choice: dict) -> list[str]:
    rates = choice["validation_percent"]
    listed = ", ".join(f"{float(v):.0f}" for v in rates.values())
    steps = ", ".join(rates)
    best = choice["chosen_steps"]
    return [
        f"**How the step count was chosen.** After each training piece (at {steps} steps), `vvlaps eval-policy",
        f"--random-resets` gave {listed} %; the build kept the step count closest to the target: **{best}** steps",
        f"({float(rates[str(best)]):.0f} %). That checkpoint was then evaluated once on the fixed init states.",
        "",
    ]


def value_section(report: dict, head: dict) -> list[str]:
    ds, ep = report["dataset"], report["episodes"]
    tr = head["training"]
    by_step = ", ".join(f"{r['auroc']:.2f} ({r['steps']})" for r in report["auroc_by_step"][:3] if r["auroc"])
    noisy = ep["noisy"]
    return [
        "## Value head (`value_head/`)",
        "",
        f"MLP {head['readout_dim']} → {head['hidden']} (ReLU) → 1, the paper's recipe (Adam "
        f"{tr['train_config']['lr']:g}, cosine, batch {tr['train_config']['batch_size']}, "
        f"{tr['train_config']['epochs']} epochs, MSE), trained in {tr['train_seconds']:.0f} s on rollouts of this",
        "policy",
        f"from init states 0, 3, 6, 9: {ep['episodes']} episodes (noise-free and with σ = {ep['noise']} arm-action",
        f"noise), {ep['successes']} successful, **{ds['raw']} decision rows**, {ds['pct_zero']:.1f} % zero, "
        f"{ds['balanced']} after rebalancing ({ds['train']} train / {ds['val']} val).",
        "",
        f"- Successes: {ep['noise_free']['successes']} of {ep['noise_free']['episodes']} noise-free episodes, "
        f"{noisy['successes']} of {noisy['episodes']} noisy ones ({100 * ep['noisy_share_of_successes']:.0f} % of the "
        "successes come from noisy episodes).",
        f"- val MSE **{report['val_mse']:.4f}** vs **{report['val_mse_constant']:.3f}** for the constant-mean "
        f"predictor (ratio {report['val_mse_ratio']:.3f}).",
        f"- AUROC for eventual success **{report['auroc']:.3f}** on rollouts from init states "
        f"{', '.join(map(str, report['heldout_init_states']))}, which the head never saw; by decision step: {by_step}.",
        "",
    ]


def library_section(lib: dict) -> list[str]:
    sources = ", ".join(f"`{Path(s).name}`" for s in lib["sources"])
    return [
        "## Action-chunk library (`library.npy`)",
        "",
        f"{lib['k']} medoids ({lib['method']}; seed {lib['seed']}) of {lib['num_chunks']} chunks from",
        f"{lib['episodes']} episodes: the successful value rollouts and the demonstrations ({sources}), in the",
        "action space the policy emits.",
        "",
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bundle", type=Path)
    ap.add_argument("reports", type=Path)
    ap.add_argument("--suite", required=True)
    ap.add_argument("--target", type=float, required=True, help="the paper's Octo success on this suite, percent")
    ap.add_argument("--command", required=True, help="the suite_bundle.sh command line that built it")
    ap.add_argument("--out", type=Path, help="default: BUNDLE/MODEL_CARD.md")
    a = ap.parse_args()
    meta = read(a.bundle / "config.json")
    ev, choice = read(a.reports / "eval.json"), read(a.reports / "choice.json")
    value = a.reports / "value"  # (a build's layout; the committed copies in results/bundles/ are flat)
    report = read((value if value.is_dir() else a.reports) / "value_report.json")
    head = read(a.bundle / "value_head" / "value_head.json")
    lib = read(a.bundle / "library.json")
    lines = header(a.bundle.name, a.suite, a.target, meta, a.bundle, ev) + choice_section(choice)
    lines += value_section(report, head) + library_section(lib)
    lines += ["## Rebuild", "", "```bash", a.command, "```", ""]
    # Where the reports are committed (the build's own folder is a local path a reader does not have).
    shipped = f"Reports: `results/bundles/{a.reports.name}/`."
    lines.append(" ".join(part for part in (timings(a.reports), shipped) if part))
    out = a.out or a.bundle / "MODEL_CARD.md"
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
