"""`vvlaps value-compare`: one table over value-head variants (paper MSE, HL-Gauss, refined rounds, readouts).

Per variant: the training record's val MSE against the constant predictor; AUROC for eventual success on
held-out rollouts (init states the head never saw), overall and by decision step; and, when a grid store of
V-VLAPS episodes searched with the head is given, the planned success with its Wilson interval, root-level
timeouts, and Q_θ among the root's children (mean spread, and the range over all searches).

The spec is a JSON file: ``{"variants": [{"name": ..., "head": DIR, "heldout": F.h5, "db": F.sqlite?,
"budget": seconds?, "validation": GLOB?}, ...]}``; a variant's held-out rollouts must carry the readout option its
head was trained on. ``validation`` matches `vvlaps run --reset-seed ... --value DIR --out F.json` records of the
variant's head on seeded random resets (e.g. from `scripts/validate_presets.sh`): the episodes a shipped default
is chosen on, since the grid's fixed init states are evaluation episodes.
"""

from __future__ import annotations

import glob
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vvlaps.errors import ConfigError

STEP_COLUMNS = ("0-9", "10-19", "20-29", "30-39")  # decision-step bins of `value.report.auroc_by_step` shown


@dataclass(frozen=True)
class Variant:
    name: str
    head: str
    heldout: str
    db: str | None = None
    budget: float | None = None  # only the store's V-VLAPS episodes at this budget (seconds)
    validation: str | None = None  # glob of `vvlaps run` records of this head on random resets


def load_spec(path: str | Path) -> list[Variant]:
    path = Path(path)
    try:
        spec = json.loads(path.read_text())
        variants = [Variant(**v) for v in spec["variants"]]
    except FileNotFoundError:
        raise ConfigError(f"no comparison spec at {path}", "write one: see `vvlaps value-compare --help`") from None
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ConfigError(
            f"{path} is not a comparison spec ({exc})", 'use {"variants": [{"name", "head", "heldout", "db"?}]}'
        ) from None
    for v in variants:
        for what, p in (("head", Path(v.head) / "value_head.json"), ("heldout", Path(v.heldout))):
            if not p.is_file():
                raise ConfigError(f"variant {v.name!r}: no {what} at {p}", "fix the path in the spec")
        if v.db is not None and not Path(v.db).is_file():
            raise ConfigError(f"variant {v.name!r}: no grid store at {v.db}", "run its grid or drop the db key")
        if v.validation is not None:
            validation_records(v)
    return variants


def validation_records(v: Variant) -> list[dict[str, Any]]:
    """The variant's validation episodes: V-VLAPS on seeded random resets, searched with the variant's head."""
    paths = [Path(p) for p in sorted(glob.glob(v.validation))]
    if not paths:
        raise ConfigError(f"variant {v.name!r}: no episode records match {v.validation}", "fix the validation glob")
    records = []
    for p in paths:
        try:
            r = json.loads(p.read_text())
            head, reset, planner = r["config"]["value"], r["reset_seed"], r["config"]["planner"]
        except (json.JSONDecodeError, KeyError, TypeError):
            raise ConfigError(f"{p} is not a `vvlaps run` record", "match only `vvlaps run --out` files") from None
        if reset is None or planner != "vvlaps":
            raise ConfigError(
                f"{p} is not a V-VLAPS episode on a random reset", "validate with --planner vvlaps --reset-seed"
            )
        if head is None or Path(head).resolve() != Path(v.head).resolve():
            raise ConfigError(f"{p} searched with value head {head}, not {v.head}", "pass --value with the head")
        records.append(r)
    return records


def outcomes(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Success with its Wilson interval, budgets and root-level timeouts of episode records (a grid store's rows
    and `vvlaps run` records carry the same fields)."""
    from vvlaps.report.aggregate import wilson

    k, n = sum(r["success"] for r in episodes), len(episodes)
    return {
        "episodes": n,
        "successes": k,
        "wilson95": wilson(k, n),
        "budgets": sorted({r["budget_s"] for r in episodes}),
        "root_level_timeouts": sum(r["root_level_timeout"] for r in episodes),
    }


def validated(v: Variant) -> dict[str, Any]:
    rs = validation_records(v)
    return {**outcomes(rs), "starts": sorted([r["task_id"], r["reset_seed"]] for r in rs)}


def planned(db: str, budget: float | None = None) -> dict[str, Any]:
    """V-VLAPS episodes of a grid store (at ``budget`` seconds, or all): success, root-level timeouts, and the
    root children's Q_θ."""
    from vvlaps.store import ResultStore

    with ResultStore(db) as store:
        rows = [r for r in store.episodes() if r["condition"] == "vvlaps" and budget in (None, r["budget_s"])]
    spreads, lows, highs = [], [], []
    for r in rows:
        for d in r["decision_stats"]:
            s = d.get("value_spread") or {}
            if s.get("root") is not None:
                spreads.append(s["root"])
            if s.get("root_min") is not None:
                lows.append(s["root_min"])
                highs.append(s["root_max"])
    return {
        **outcomes(rows),
        "root_spread_mean": float(np.mean(spreads)) if spreads else None,
        "root_q_range": [float(min(lows)), float(max(highs))] if lows else None,
    }


def variant_row(v: Variant) -> dict[str, Any]:
    from vvlaps.value import load_value_head
    from vvlaps.value.dataset import load_value_data
    from vvlaps.value.report import auroc, auroc_by_step

    head = load_value_head(v.head)
    held = load_value_data(v.heldout)
    trained_on = head.meta.get("readout_layers", "last")
    if held.attrs.get("readout_layers", "last") != trained_on or held.readouts.shape[1] != head.readout_dim:
        raise ConfigError(
            f"variant {v.name!r}: its head reads readout={trained_on} ({head.readout_dim}-d) features but "
            f"{v.heldout} holds readout={held.attrs.get('readout_layers', 'last')} ({held.readouts.shape[1]}-d)",
            "collect the held-out rollouts with the head's readout option",
        )
    rec = head.meta.get("training") or {}
    cfg = rec.get("train_config") or {}
    pred = head(held.readouts)
    by_step = {r["steps"]: r["auroc"] for r in auroc_by_step(pred, held)}
    return {
        "name": v.name,
        "head": v.head,
        "loss": cfg.get("loss", "mse"),
        "balance": cfg.get("balance", "rebalance"),
        "readout": trained_on,
        "refined_round": (head.meta.get("refined") or {}).get("round", 0),
        "train_rows": (rec.get("dataset") or {}).get("train"),
        "val_mse": rec.get("val_mse"),
        "val_mse_constant": rec.get("val_mse_constant"),
        "val_mse_ratio": rec.get("val_mse_ratio"),
        "heldout": v.heldout,
        "heldout_rows": len(held),
        "heldout_auroc": auroc(pred, held.success),
        "heldout_auroc_by_step": by_step,
        "planned": planned(v.db, v.budget) if v.db else None,
        "validation": validated(v) if v.validation else None,
    }


def _f(x: Any, digits: int = 3) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def compare_markdown(rows: list[dict[str, Any]]) -> str:
    steps = " | ".join(f"AUROC {s}" for s in STEP_COLUMNS)
    lines = [
        f"| variant | loss | balance | readout | train rows | val MSE / constant | held-out AUROC | {steps} "
        "| V-VLAPS success [95 % CI] | root-level timeouts | root Q spread | root Q range "
        "| validation: random resets (root-level timeouts) |",
        "|" + " --- |" * (12 + len(STEP_COLUMNS)),
    ]
    for r in rows:
        p = r["planned"]
        if p:
            lo, hi = p["wilson95"]
            pct = 100 * p["successes"] / max(p["episodes"], 1)
            success = f"{p['successes']}/{p['episodes']} = {pct:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"
            timeouts, spread = str(p["root_level_timeouts"]), _f(p["root_spread_mean"])
            q = "—" if p["root_q_range"] is None else f"{p['root_q_range'][0]:.2f} … {p['root_q_range'][1]:.2f}"
        else:
            success = timeouts = spread = q = "not run"
        val = r.get("validation")
        validation = f"{val['successes']}/{val['episodes']} ({val['root_level_timeouts']})" if val else "not run"
        ratio = f"{_f(r['val_mse'])} / {_f(r['val_mse_constant'])} ({_f(r['val_mse_ratio'], 2)})"
        by_step = " | ".join(_f(r["heldout_auroc_by_step"].get(s), 2) for s in STEP_COLUMNS)
        lines.append(
            f"| {r['name']} | {r['loss']} | {r['balance']} | {r['readout']} | {r['train_rows']} | {ratio} | "
            f"{_f(r['heldout_auroc'])} | {by_step} | {success} | {timeouts} | {spread} | {q} | {validation} |"
        )
    return "\n".join(lines) + "\n"


def value_compare(spec: str | Path, out: str | Path) -> list[dict[str, Any]]:
    """Write ``value_heads.json`` and ``value_heads.md`` in ``out``; every variant is checked before any is read."""
    from vvlaps.io import atomic_path, write_json
    from vvlaps.provenance import provenance

    variants = load_spec(spec)
    rows = [variant_row(v) for v in variants]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "value_heads.json", {"variants": rows, "spec": str(spec), "provenance": provenance()})
    with atomic_path(out / "value_heads.md") as tmp:
        tmp.write_text(compare_markdown(rows))
    return rows
