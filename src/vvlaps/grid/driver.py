"""The grid driver: plan, skip what the store holds, run the rest on a backend, commit each record at once.

The driver is the store's only writer. Each finished episode is one transaction, committed the moment its record
arrives, so a SIGKILL of the driver (or of the machine) loses at most the episodes in flight; rerunning the same
command recomputes the same keys and runs only what is missing.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from vvlaps.grid.config import GridConfig
from vvlaps.grid.plan import EpisodeJob, expand, resolve, resolved_hash
from vvlaps.store import ResultStore, trees_dir, videos_dir

HEARTBEAT_S = 5.0


@dataclass
class GridPlan:
    cfg: GridConfig
    resolved: dict[str, Any]
    config_hash: str
    jobs: list[EpisodeJob]

    @classmethod
    def build(cls, cfg: GridConfig) -> GridPlan:
        resolved = resolve(cfg)
        return cls(cfg, resolved, resolved_hash(resolved), expand(resolved))


@dataclass
class GridOutcome:
    db: str
    config_hash: str
    total: int
    already_done: int
    done: int  # stored by this run
    failed: int
    duplicates: int  # records whose key another writer had stored first (dropped, not duplicated)
    status: str
    wall_s: float


def run_grid(
    cfg: GridConfig, stream: TextIO | None = None, every_s: float = 30.0, live: bool | None = None
) -> GridOutcome:
    from vvlaps.grid.backends import make_backend
    from vvlaps.grid.live import GridView

    t0 = time.monotonic()
    backend = make_backend(  # an unknown backend or a missing Ray fails before planning loads a policy
        cfg.backend, cfg.workers, cfg.retries, cfg.threads, str(Path(cfg.db).resolve()), cfg.address
    )
    plan = GridPlan.build(cfg)
    with ResultStore(cfg.db) as store:
        store.check_conditions(cfg.conditions)
        store.put_config(plan.config_hash, plan.resolved)
        summaries = store.summaries()
        todo = [j for j in plan.jobs if j.key not in summaries]
        already = len(plan.jobs) - len(todo)
        outcome = GridOutcome(cfg.db, plan.config_hash, len(plan.jobs), already, 0, 0, 0, "finished", 0.0)
        view = GridView(cfg.name, plan.jobs, summaries, cfg.workers, stream=stream, every_s=every_s, live=live)
        if not todo:
            view.note(f"[grid {cfg.name}] all {len(plan.jobs)} episodes are already in {cfg.db}: nothing to run")
            return outcome
        if cfg.videos:  # beside the store, so a report can link them relatively
            videos_dir(cfg.db).mkdir(parents=True, exist_ok=True)
        if cfg.trees:
            trees_dir(cfg.db).mkdir(parents=True, exist_ok=True)
        store.mark_lost()  # a SIGKILLed driver never marked its run
        run_id = store.start_run(plan.config_hash, backend.name, cfg.workers, len(plan.jobs), len(todo))
        in_flight: set[str] = set()
        last_beat = 0.0
        outcome.status = "failed"
        view.note(
            f"[grid {cfg.name}] {len(plan.jobs)} episodes, {already} already stored, {len(todo)} to run on "
            f"{backend.name} with {cfg.workers} workers; store {cfg.db} (config {plan.config_hash})"
        )
        try:
            with view, contextlib.ExitStack() as stack:
                events = stack.enter_context(contextlib.closing(backend.run(todo)))  # its cleanup runs now
                for kind, job, payload in events:
                    if kind == "started":
                        in_flight.add(job.key)
                        view.started(job)
                    elif kind == "done":
                        in_flight.discard(job.key)
                        if store.add_episode(payload):
                            outcome.done += 1
                        else:
                            outcome.duplicates += 1
                        view.finished(job, bool(payload["success"]), float(payload["wall_time_s"]))
                    elif kind in ("retry", "failed"):
                        in_flight.discard(job.key)
                        last = str(payload).strip().splitlines()[-1] if payload else "?"
                        if kind == "failed":
                            outcome.failed += 1
                            store.add_error(job.key, plan.config_hash, job.identity(), str(payload), run_id)
                        view.failed(job, final=kind == "failed")
                        view.note(f"[grid {cfg.name}] {kind}: {job.label()}: {last}")
                    else:
                        view.refresh()
                    if time.monotonic() - last_beat >= HEARTBEAT_S:
                        store.heartbeat(run_id, outcome.done, outcome.failed, sorted(in_flight))
                        last_beat = time.monotonic()
            outcome.status = "finished"
        except KeyboardInterrupt:
            outcome.status = "interrupted"
            raise
        finally:
            store.heartbeat(run_id, outcome.done, outcome.failed, [])
            store.finish_run(run_id, outcome.status)
            outcome.wall_s = time.monotonic() - t0
    return outcome


def grid_status(db: str | Path, config_hash: str | None = None, stale_s: float = 60.0):
    """(view, run, alive) for the latest run (or ``config_hash``): the live view rebuilt from the store."""
    from vvlaps.errors import ConfigError
    from vvlaps.grid.live import GridView

    if not Path(db).is_file():
        raise ConfigError(f"no results store at {db}", "run `vvlaps grid` first")
    with ResultStore(db) as store:
        runs = store.runs()
        configs = store.configs()
        if not configs:
            raise ConfigError(f"{db} holds no grid", "run `vvlaps grid` first")
        if config_hash is None:
            config_hash = runs[-1]["config_hash"] if runs else configs[-1]["config_hash"]
        resolved = store.config(config_hash)
        if resolved is None:
            raise ConfigError(f"{db} holds no grid config {config_hash}", "see `vvlaps grid-status --db` for hashes")
        jobs = expand(resolved)
        run = next((r for r in reversed(runs) if r["config_hash"] == config_hash), None)
        view = GridView(resolved["grid"]["name"], jobs, store.summaries(), run["workers"] if run else 1, live=False)
        failed = {e["episode_key"] for e in store.errors()}
    alive = bool(run and run["status"] == "running" and time.time() - run["heartbeat_at"] < stale_s)
    keys = {j.key for j in jobs}
    for k in failed & keys - view.done_keys:
        view.failed_keys.add(k)
        view.cells[view.jobs[k].cell].failed += 1
    if alive and run:  # the keys in flight at the driver's last heartbeat
        for k in set(run["in_flight"]) & keys:
            view.cells[view.jobs[k].cell].running += 1
    if run:  # elapsed: until now for a live run, the run's own length once it ended
        end = run["finished_at"] or (time.time() if alive else run["heartbeat_at"])
        view.t0 = time.monotonic() - (end - run["started_at"])
    return view, run, alive
