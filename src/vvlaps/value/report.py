"""`vvlaps value-report`: how good is a value head, and where does it separate branches?

- val MSE against the constant (training-mean) predictor, on the paper's 90/10 split of the training data;
- AUROC of V(h_t) for the episode's eventual success, overall and by decision step, on held-out rollouts
  (init states the head never saw: 1, 2, 4, 5, 7, 8);
- mean prediction and mean target against steps-to-end;
- the spread (max - min) of values among the root's children vs deeper nodes, from planned-episode records;
- a t-SNE of readouts coloured by G_t;
- the training episodes' outcomes, noise-free (episode 0 of each init state) and noisy (the others) apart: the
  arm noise is what puts failures beside successes, and the issue asks what share of successes it leaves.
PNG figures and a markdown summary (plus JSON numbers) go to the output folder.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np

from vvlaps.errors import ConfigError
from vvlaps.io import atomic_path, write_json
from vvlaps.value.dataset import ValueData, load_value_data, prepare
from vvlaps.value.model import ValueHead

STEP_BINS = (0, 10, 20, 30, 40, 55, 70, 100, 1000)


def auroc(scores: np.ndarray, labels: np.ndarray) -> float | None:
    """Rank-based AUROC (Mann-Whitney U); None when only one class is present."""
    from scipy.stats import rankdata

    labels = np.asarray(labels, bool)
    n_pos, n_neg = int(labels.sum()), int((~labels).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    ranks = rankdata(scores)
    return float((ranks[labels].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def _savefig(fig, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")


def auroc_by_step(pred: np.ndarray, data: ValueData) -> list[dict[str, Any]]:
    rows = []
    for lo, hi in itertools.pairwise(STEP_BINS):
        m = (data.step >= lo) & (data.step < hi)
        if m.sum() == 0:
            continue
        rows.append(
            {
                "steps": f"{lo}-{hi - 1}",
                "n": int(m.sum()),
                "success_rate": float(data.success[m].mean()),
                "auroc": auroc(pred[m], data.success[m]),
            }
        )
    return rows


def spread_from_records(paths: list[str | Path]) -> dict[str, Any]:
    """Root vs deeper value spread from planned-episode JSON records or a grid's results store (.sqlite)."""
    root, deeper = [], []
    for p in paths:
        if not Path(p).is_file():  # a missing .sqlite would otherwise be created, empty
            raise ConfigError(f"no search record at {p}", "pass `vvlaps run --out` JSON files or a grid .sqlite")
        if str(p).endswith((".sqlite", ".db")):
            from vvlaps.store import ResultStore

            store = ResultStore(p)
            records = [r for r in store.episodes() if r["condition"] == "vvlaps"]
            store.close()
        else:
            try:
                rec = json.loads(Path(p).read_text())
            except (UnicodeDecodeError, json.JSONDecodeError):
                raise ConfigError(f"{p} is not a JSON episode record", "pass `vvlaps run --out` files") from None
            records = rec if isinstance(rec, list) else rec.get("episodes", [rec])
        for r in records:
            for d in r.get("decision_stats", []):
                s = d.get("value_spread") or {}
                if s.get("root") is not None:
                    root.append(s["root"])
                if s.get("deeper_mean") is not None:
                    deeper.append(s["deeper_mean"])

    def summary(x: list[float]) -> dict[str, Any]:
        a = np.asarray(x)
        return {
            "n": len(a),
            "mean": float(a.mean()) if len(a) else None,
            "min": float(a.min()) if len(a) else None,
            "max": float(a.max()) if len(a) else None,
        }

    return {"root": summary(root), "deeper": summary(deeper), "root_values": root, "deeper_values": deeper}


def episode_outcomes(path: str | Path) -> dict[str, Any] | None:
    """Episodes and successes of a `vvlaps collect` file, noise-free and noisy apart (None for other files)."""
    import h5py

    with h5py.File(path, "r") as f:
        if "episodes" not in f:
            return None
        noise = float(f.attrs.get("noise", 0.0))
        eps = [(int(g.attrs["k"]), bool(g.attrs["success"])) for g in f["episodes"].values()]
    noisy = [ok for k, ok in eps if k > 0 and noise > 0]
    clean = [ok for k, ok in eps if not (k > 0 and noise > 0)]
    successes = sum(noisy) + sum(clean)
    return {
        "noise": noise,
        "episodes": len(eps),
        "successes": successes,
        "noise_free": {"episodes": len(clean), "successes": sum(clean)},
        "noisy": {"episodes": len(noisy), "successes": sum(noisy)},
        "noisy_share_of_successes": sum(noisy) / successes if successes else None,
    }


def value_report(
    head: ValueHead,
    data_path: str | Path,
    out: str | Path,
    heldout: str | Path | None = None,
    searches: list[str | Path] | None = None,
    tsne_points: int = 1500,
    seed: int = 0,
) -> dict[str, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    prep = prepare(load_value_data(data_path))
    const = float(np.mean(prep.train.targets))
    val_pred = head(prep.val.readouts)
    res: dict[str, Any] = {
        "dataset": prep.table(),
        "val_mse": float(np.mean((val_pred - prep.val.targets) ** 2)) if len(prep.val) else None,
        "val_mse_constant": float(np.mean((const - prep.val.targets) ** 2)) if len(prep.val) else None,
        "head": head.meta,
        "episodes": episode_outcomes(data_path),
    }
    if res["val_mse"] is not None and res["val_mse_constant"]:
        res["val_mse_ratio"] = res["val_mse"] / res["val_mse_constant"]
    eval_data = load_value_data(heldout) if heldout else prep.raw
    pred = head(eval_data.readouts)
    res["auroc_source"] = str(heldout) if heldout else f"{data_path} (training init states: optimistic)"
    res["auroc"] = auroc(pred, eval_data.success)
    res["auroc_by_step"] = auroc_by_step(pred, eval_data)
    res["heldout_init_states"] = sorted(set(eval_data.init_state.tolist()))
    spread = spread_from_records(searches) if searches else None
    out.mkdir(parents=True, exist_ok=True)  # only now: bad inputs or a mismatched head leave no empty folder

    fig, ax = plt.subplots(figsize=(5, 3.2))
    rows = [r for r in res["auroc_by_step"] if r["auroc"] is not None]
    ax.plot([r["steps"] for r in rows], [r["auroc"] for r in rows], marker="o")
    ax.axhline(0.5, color="grey", lw=0.8, ls="--")
    ax.set(xlabel="decision step", ylabel="AUROC for eventual success", ylim=(0, 1), title="value vs outcome")
    ax.tick_params(axis="x", rotation=30)
    _savefig(fig, out / "auroc_by_step.png")
    plt.close(fig)

    ste = eval_data.steps_to_end
    ok = eval_data.success
    fig, ax = plt.subplots(figsize=(5, 3.2))
    for mask, label in ((ok, "successful episodes"), (~ok, "failed episodes")):
        if mask.any():
            ks = np.unique(ste[mask])
            ax.plot(ks, [pred[mask & (ste == k)].mean() for k in ks], label=f"prediction ({label})")
    if ok.any():
        ks = np.unique(ste[ok])
        ax.plot(ks, [eval_data.targets[ok & (ste == k)].mean() for k in ks], "k--", lw=1, label="target G_t")
    ax.set(xlabel="decision steps to the end of the episode", ylabel="value", title="value vs steps to end")
    ax.legend(fontsize=7)
    _savefig(fig, out / "value_vs_steps_to_end.png")
    plt.close(fig)

    if spread is not None:
        res["value_spread"] = {k: spread[k] for k in ("root", "deeper")}
        fig, ax = plt.subplots(figsize=(5, 3.2))
        ax.boxplot([spread["root_values"] or [np.nan], spread["deeper_values"] or [np.nan]])
        ax.set_xticks([1, 2], ["root's children", "deeper nodes' children"])
        ax.set(ylabel="max - min of Q_θ among siblings", title="value spread during search")
        _savefig(fig, out / "value_spread.png")
        plt.close(fig)

    from sklearn.manifold import TSNE

    rng = np.random.default_rng(seed)
    pick = rng.choice(len(prep.raw), size=min(tsne_points, len(prep.raw)), replace=False)
    emb = TSNE(n_components=2, random_state=seed, init="pca", perplexity=min(30, max(5, len(pick) // 4))).fit_transform(
        prep.raw.readouts[pick]
    )
    fig, ax = plt.subplots(figsize=(4.6, 4))
    sc = ax.scatter(emb[:, 0], emb[:, 1], c=prep.raw.targets[pick], s=4, cmap="viridis", vmin=0, vmax=1)
    fig.colorbar(sc, ax=ax, label="G_t")
    ax.set(title="t-SNE of readouts", xticks=[], yticks=[])
    _savefig(fig, out / "tsne_readouts.png")
    plt.close(fig)

    write_json(out / "value_report.json", res)
    with atomic_path(out / "value_report.md") as tmp:
        tmp.write_text(_markdown(res))
    return res


def _fmt(x: Any) -> str:
    return "n/a" if x is None else f"{x:.3f}" if isinstance(x, float) else str(x)


def _episode_lines(e: dict[str, Any] | None) -> list[str]:
    if not e:
        return []
    share = e["noisy_share_of_successes"]
    return [
        f"- Training episodes: {e['episodes']}, {e['successes']} successful: {e['noise_free']['successes']} of "
        f"{e['noise_free']['episodes']} noise-free, {e['noisy']['successes']} of {e['noisy']['episodes']} with "
        f"σ = {e['noise']:g} arm noise ({'n/a' if share is None else f'{100 * share:.0f} %'} of the successes "
        "from noisy episodes)."
    ]


def _markdown(res: dict[str, Any]) -> str:
    d = res["dataset"]
    lines = [
        "# Value-head report",
        "",
        f"Policy: `{res['head'].get('policy')}`, suite: `{res['head'].get('suite')}`.",
        "",
        "| raw | % zero | balanced | train | val |",
        "|---:|---:|---:|---:|---:|",
        f"| {d['raw']} | {d['pct_zero']:.1f} | {d['balanced']} | {d['train']} | {d['val']} |",
        "",
        f"- val MSE **{_fmt(res['val_mse'])}** vs **{_fmt(res['val_mse_constant'])}** for the constant predictor "
        f"(ratio {_fmt(res.get('val_mse_ratio'))}).",
        f"- AUROC for eventual success: **{_fmt(res['auroc'])}** on {res['auroc_source']} "
        f"(init states {res['heldout_init_states']}).",
        *_episode_lines(res.get("episodes")),
        "",
        "| decision steps | rows | success rate | AUROC |",
        "|---|---:|---:|---:|",
    ]
    lines += [
        f"| {r['steps']} | {r['n']} | {r['success_rate']:.2f} | {_fmt(r['auroc'])} |" for r in res["auroc_by_step"]
    ]
    if "value_spread" in res:
        s = res["value_spread"]
        lines += [
            "",
            "Spread (max - min) of Q_θ among siblings during search:",
            "",
            "| where | decisions | mean | min | max |",
            "|---|---:|---:|---:|---:|",
            *(f"| {k} | {v['n']} | {_fmt(v['mean'])} | {_fmt(v['min'])} | {_fmt(v['max'])} |" for k, v in s.items()),
        ]
    lines += [
        "",
        "![AUROC by step](auroc_by_step.png) ![value vs steps to end](value_vs_steps_to_end.png)",
        "![t-SNE](tsne_readouts.png)" + (" ![spread](value_spread.png)" if "value_spread" in res else ""),
        "",
    ]
    return "\n".join(lines)
