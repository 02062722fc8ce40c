"""`vvlaps refine-value`: train a value head on V-VLAPS's own search data and iterate (the paper's future work).

Round r (1 … K) runs planned V-VLAPS episodes with round r-1's head (round 0: the head given) on seeded random
resets — never the suites' fixed init states — and keeps a row for every node its searches built
(`vvlaps.value.search_rows`: the node's readout, and its outcome, rollout and backed-up returns). The head of
round r is trained, by the same recipe as `vvlaps train-value`, on the offline rows it started from plus the rows
of rounds 1 … r with the chosen target, under the same rebalancing (the paper's bottom-bin downsampling by
default). Every episode is its own part file and every round its own folder, so a killed run resumes where it
stopped; each round adds a row to ``refine.json`` / ``refine.md``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from vvlaps.data.config import CollectConfig
from vvlaps.data.rollouts import FORMAT
from vvlaps.errors import ConfigError
from vvlaps.io import atomic_path, write_json
from vvlaps.value.config import REFINE_TARGETS, ValueTrainConfig

# Reset seeds of round r start at SEED_STRIDE * r (+ the run's seed): rounds never replay each other's starts.
SEED_STRIDE = 100_000


@dataclass(frozen=True)
class RefineJob:
    """One planned episode of a round, run in a worker process."""

    suite: str
    task_id: int
    reset_seed: int
    policy: str
    library: str
    head: str
    preset: str
    search: tuple[str, ...]
    budget_s: float
    render: str
    part: str  # where the episode's rows go (npz)


def run_refine_episode(job: RefineJob) -> dict[str, Any]:
    """Search the episode, then write its rows to ``job.part``; returns the episode's summary."""
    from vvlaps.eval.planning import run_planned_episode
    from vvlaps.runtime.workers import worker_library, worker_policy, worker_simulator, worker_value_head
    from vvlaps.search.config import get_preset, parse_overrides
    from vvlaps.value.search_rows import fresh_readouts_from, search_rows

    sim = worker_simulator(job.suite, job.task_id, job.render)
    policy = worker_policy(job.policy, sim.task)
    head = worker_value_head(job.head)
    cfg = get_preset(job.preset).replace(**parse_overrides(list(job.search)))
    found: dict[str, Any] = {}

    def keep(agent) -> None:
        fresh = fresh_readouts_from(sim, policy, sim.task.instruction)
        gamma_decision = float(head.meta.get("gamma") or CollectConfig.gamma_per_decision)
        found["rows"] = search_rows(
            agent.searches, agent.mcts.caches, cfg.gamma, gamma_decision, policy.chunk_len, fresh
        )

    res = run_planned_episode(
        sim,
        policy,
        worker_library(job.library),
        -1,
        job.budget_s,
        cfg,
        value_fn=head,
        seed=job.reset_seed,
        reset_seed=job.reset_seed,
        searched=keep,
    )
    rows = found["rows"]
    summary = {
        "task": job.task_id,
        "reset_seed": job.reset_seed,
        "success": bool(res.success),
        "root_level_timeout": bool(res.root_level_timeout),
        "rows": len(rows),
        "decisions": res.decisions,
    }
    with atomic_path(Path(job.part)) as tmp:
        np.savez_compressed(
            tmp,
            readouts=rows.readouts,
            **{f"target_{t}": getattr(rows, t) for t in REFINE_TARGETS},
            step=rows.step,
            steps_to_success=rows.steps_to_success,
            visits=rows.visits,
            meta=json.dumps(summary),
        )
    return summary


def read_part(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files if k != "meta"}, json.loads(str(z["meta"]))


def read_meta(path: Path) -> dict[str, Any]:
    """A part's episode summary, without loading its rows."""
    with np.load(path, allow_pickle=False) as z:
        return json.loads(str(z["meta"]))


def merged_rows(offline, parts: list[tuple[Path, int]], target: str) -> dict[str, np.ndarray]:
    """The offline `ValueData` rows plus every part's rows whose ``target`` was observed, as collect-format
    columns (G = the target; ``source`` 0 for offline rows, else the round; ``episode`` numbered after the
    offline ones; init state -1: a random reset)."""
    cols: dict[str, list[np.ndarray]] = {
        "readouts": [offline.readouts],
        "G": [offline.targets],
        "step": [offline.step],
        "steps_to_end": [offline.steps_to_end],
        "task": [offline.task],
        "init_state": [offline.init_state],
        "episode": [offline.episode],
        "success": [offline.success],
        "source": [np.zeros(len(offline), np.int64)],
    }
    next_episode = int(offline.episode.max()) + 1 if len(offline) else 0
    for e, (path, round_) in enumerate(parts):
        z, meta = read_part(path)
        g = z[f"target_{target}"]
        ok = np.isfinite(g)
        n = int(ok.sum())
        if n == 0:
            continue
        for key, val in (
            ("readouts", z["readouts"][ok]),
            ("G", g[ok]),
            ("step", z["step"][ok]),
            ("steps_to_end", z["steps_to_success"][ok]),
            ("task", np.full(n, meta["task"])),
            ("init_state", np.full(n, -1)),
            ("episode", np.full(n, next_episode + e)),
            ("success", g[ok] > 0),
            ("source", np.full(n, round_)),
        ):
            cols[key].append(np.asarray(val))
    return {k: np.concatenate(v) for k, v in cols.items()}


def write_rows(path: Path, cols: dict[str, np.ndarray], attrs: dict[str, Any]) -> None:
    """A `vvlaps collect`-format file (no episode actions), so train-value and value-report read it too."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        for k, v in cols.items():
            f.create_dataset(k, data=v)
        f.attrs["format"] = FORMAT
        for k, v in attrs.items():
            f.attrs[k] = json.dumps(v) if isinstance(v, dict | list) else v


def round_row(
    round_: int, episodes: list[dict[str, Any]], record: dict[str, Any], heldout_auroc: float | None, target: str
) -> dict[str, Any]:
    n = len(episodes)
    return {
        "round": round_,
        "target": target,
        "episodes": n,
        "successes": sum(e["success"] for e in episodes),
        "root_level_timeouts": sum(e["root_level_timeout"] for e in episodes),
        "new_rows": sum(e["rows"] for e in episodes),
        "dataset": record["dataset"],
        "val_mse": record["val_mse"],
        "val_mse_constant": record["val_mse_constant"],
        "val_mse_ratio": record["val_mse_ratio"],
        "heldout_auroc": heldout_auroc,
    }


def table_markdown(rows: list[dict[str, Any]]) -> str:
    head = (
        "| round | target | episodes (searched with the round before's head) | planned success | root-level timeouts "
        "| new rows | train rows | val MSE ratio | held-out AUROC |"
    )
    lines = [head, "|" + " --- |" * 9]
    for r in rows:
        auroc = "n/a" if r["heldout_auroc"] is None else f"{r['heldout_auroc']:.3f}"
        ratio = "n/a" if r["val_mse_ratio"] is None else f"{r['val_mse_ratio']:.3f}"
        lines.append(
            f"| {r['round']} | {r['target']} | {r['episodes']} | {r['successes']}/{r['episodes']} | "
            f"{r['root_level_timeouts']} | {r['new_rows']} | {r['dataset']['train']} | {ratio} | {auroc} |"
        )
    return "\n".join(lines) + "\n"


def check_target(target: str) -> None:
    if target not in REFINE_TARGETS:
        raise ConfigError(f"unknown refinement target {target!r}", f"use one of {', '.join(REFINE_TARGETS)}")


@dataclass(frozen=True)
class RefineSetup:
    """What every round shares: the episodes' source and search, the target, and the training recipe."""

    policy: str
    suite: str
    tasks: tuple[int, ...]
    episodes_per_task: int
    budget_s: float
    preset: str = "paper"
    search: tuple[str, ...] = ()
    target: str = "outcome"
    seed: int = 0
    workers: int = 2
    library: str | None = None


def _check(setup: RefineSetup, head_dir: str | Path, data_path: str | Path):
    """(library path, render mode, offline rows, round-0 head), every input checked before an episode runs."""
    from vvlaps.policies.registry import check_trained_for, default_library, default_render_mode, make_policy
    from vvlaps.search.config import get_preset, parse_overrides
    from vvlaps.search.library import ChunkLibrary
    from vvlaps.search.mcts import check_fit
    from vvlaps.sim.suites import get_task
    from vvlaps.value import load_value_head
    from vvlaps.value.dataset import load_value_data

    check_target(setup.target)
    probe = make_policy(setup.policy, get_task(setup.suite, setup.tasks[0]))
    check_trained_for(probe, setup.suite, list(setup.tasks))
    cfg = get_preset(setup.preset).replace(**parse_overrides(list(setup.search)))
    library = Path(setup.library) if setup.library else default_library(probe)
    head = load_value_head(head_dir)
    check_fit(probe, ChunkLibrary.load(library), head, cfg)
    offline = load_value_data(data_path)
    if offline.readouts.shape[1] != probe.readout_dim:
        raise ConfigError(
            f"{data_path} holds {offline.readouts.shape[1]}-d readouts but {probe.name} emits {probe.readout_dim}-d",
            "pass the rollouts the head was trained on (`vvlaps collect` with this policy)",
        )
    return library, default_render_mode(probe), offline, head


def _round_episodes(setup: RefineSetup, r: int, head: Path, library: Path, render: str, rdir: Path, progress: bool):
    """Run (or resume) round r's episodes with ``head``; returns their part files and summaries, in job order."""
    from vvlaps.progress import JobProgress
    from vvlaps.runtime.workers import run_parallel

    parts = rdir / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    jobs = [
        RefineJob(
            setup.suite,
            t,
            setup.seed + SEED_STRIDE * r + e,
            setup.policy,
            str(library),
            str(head),
            setup.preset,
            setup.search,
            setup.budget_s,
            render,
            str(parts / f"t{t:03d}_e{e:03d}.npz"),
        )
        for t in setup.tasks
        for e in range(setup.episodes_per_task)
    ]
    todo = [j for j in jobs if not Path(j.part).is_file()]
    with JobProgress(f"refine round {r}", len(jobs), completed=len(jobs) - len(todo), enabled=progress) as bar:
        for job, s in run_parallel(run_refine_episode, todo, setup.workers):
            outcome = "success" if s["success"] else "failure"
            bar.advance(info=f"task {job.task_id} reset {job.reset_seed}: {outcome}, {s['rows']} rows")
    return [Path(j.part) for j in jobs], [read_meta(Path(j.part)) for j in jobs]


def refine_value(
    setup: RefineSetup,
    head_dir: str | Path,
    data_path: str | Path,
    out: str | Path,
    rounds: int,
    train_cfg: ValueTrainConfig,
    heldout: str | Path | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Run (or resume) ``rounds`` rounds; returns the table's rows (round 0: the head given)."""
    from vvlaps.provenance import provenance
    from vvlaps.value import load_value_head, save_value_head
    from vvlaps.value.dataset import load_value_data, prepare
    from vvlaps.value.report import auroc
    from vvlaps.value.train import train_value_head

    library, render, offline, head0 = _check(setup, head_dir, data_path)
    held = load_value_data(heldout) if heldout else None
    out = Path(out)

    def heldout_auroc(head) -> float | None:
        return None if held is None else auroc(head(held.readouts), held.success)

    rec0 = head0.meta.get("training") or {}
    first = {k: rec0.get(k) for k in ("val_mse", "val_mse_constant", "val_mse_ratio")}
    first["dataset"] = rec0.get("dataset") or {"train": len(offline)}
    rows = [round_row(0, [], first, heldout_auroc(head0), "offline")]
    previous, all_parts = Path(head_dir), []
    for r in range(1, rounds + 1):
        rdir = out / f"round_{r}"
        parts, episodes = _round_episodes(setup, r, previous, library, render, rdir, progress)
        all_parts += [(p, r) for p in parts]
        head_out = rdir / "value_head"
        if (head_out / "value_head.json").is_file():
            head = load_value_head(head_out)
            record = head.meta["training"]
        else:
            attrs = dict(offline.attrs) | {"refine": {"round": r, "target": setup.target, **asdict(setup)}}
            write_rows(rdir / "data.hdf5", merged_rows(offline, all_parts, setup.target), attrs)
            data = load_value_data(rdir / "data.hdf5")
            prep = prepare(data, train_cfg.balance_seed, train_cfg.split_seed, train_cfg.balance == "rebalance")
            head, record = train_value_head(prep, train_cfg, progress=progress)
            head.meta["refined"] = {"round": r, "from": str(previous), "target": setup.target}
            save_value_head(head_out, head)
        rows.append(round_row(r, episodes, record, heldout_auroc(head), setup.target))
        summary = {
            "rounds": rows,
            "setup": asdict(setup),
            "train_config": asdict(train_cfg),
            "head": str(head_dir),
            "data": str(data_path),
            "heldout": str(heldout) if heldout else None,
            "provenance": provenance(),
        }
        write_json(out / "refine.json", summary)
        with atomic_path(out / "refine.md") as tmp:
            tmp.write_text(table_markdown(rows))
        previous = head_out
    return rows
