"""Results stores to and from a portable file (`vvlaps grid-export` / `grid-import`).

A grid run in pieces (one suite per machine, or per session on a machine whose disk does not outlive it) is
carried as one gzipped JSON-lines file per piece and merged back into one store, which `vvlaps report` then
renders as one table. Line 1 is a header (format, the grid configs the episodes ran under); every other line
is one episode row, its ``actions`` blob base64-encoded. Nothing is pickled. An import checks the whole file
before it writes anything, and keys already in the store are left as they are (`ResultStore.add_episode`).
"""

from __future__ import annotations

import base64
import gzip
import json
from pathlib import Path
from typing import Any

from vvlaps.conditions import CONDITIONS
from vvlaps.errors import ConfigError
from vvlaps.io import atomic_path
from vvlaps.store.results import BOOL_COLUMNS, EPISODE_COLUMNS, JSON_COLUMNS, ResultStore

FORMAT = "vvlaps-grid-export/1"


def export_store(db: str | Path, out: str | Path, suites: list[str] | None = None) -> int:
    """Write every config and episode of ``db`` to ``out`` (.jsonl.gz), or those of ``suites`` only (one file per
    row of a table, each holding the configs its episodes ran under); returns the number of episodes."""
    with ResultStore(db) as store:
        configs = [{"config_hash": c["config_hash"], "resolved": c["resolved"]} for c in store.configs()]
        rows = store.episodes(with_actions=True)
    if suites:
        rows = [r for r in rows if r["suite"] in suites]
        if not rows:
            raise ConfigError(f"{db} holds no episodes of {', '.join(suites)}", "check --suites against the grid's")
        used = {r["config_hash"] for r in rows}
        configs = [c for c in configs if c["config_hash"] in used]
    # (atomic: a stopped export leaves no truncated file under the name a later import would read)
    with atomic_path(out) as tmp, gzip.open(tmp, "wt", encoding="utf-8") as f:
        f.write(json.dumps({"format": FORMAT, "configs": configs}, sort_keys=True) + "\n")
        for r in rows:
            r["actions"] = base64.b64encode(r["actions"]).decode("ascii")
            f.write(json.dumps(r, sort_keys=True, default=float) + "\n")
    return len(rows)


def _read(path: Path) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(configs, episode rows as `add_episode` takes them) from one export file, all checked."""
    where = f"{path} is not a `vvlaps grid-export` file"
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            lines = [json.loads(line) for line in f if line.strip()]
    except (OSError, EOFError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{where} ({type(exc).__name__})", "pass the .jsonl.gz that grid-export wrote") from None
    if not lines or not isinstance(lines[0], dict) or lines[0].get("format") != FORMAT:
        raise ConfigError(f"{where} (no {FORMAT} header)", "pass the .jsonl.gz that grid-export wrote")
    configs = lines[0].get("configs", [])
    hashes = {c.get("config_hash") for c in configs}
    rows = []
    for i, r in enumerate(lines[1:], start=2):
        missing = [c for c in EPISODE_COLUMNS if c != "written_at" and c not in r] if isinstance(r, dict) else ["*"]
        if missing:
            raise ConfigError(f"{path} line {i}: episode without {', '.join(missing[:3])}", "re-export it")
        if r["condition"] not in CONDITIONS or r["config_hash"] not in hashes:
            raise ConfigError(f"{path} line {i}: unknown condition or config for {r['episode_key']}", "re-export it")
        row = {c: r[c] for c in EPISODE_COLUMNS if c != "written_at"}
        for c in JSON_COLUMNS:
            row[c] = json.dumps(row[c], sort_keys=True)
        for c in BOOL_COLUMNS:
            row[c] = int(bool(row[c]))
        try:
            row["actions"] = base64.b64decode(row["actions"], validate=True)
        except (TypeError, ValueError):
            raise ConfigError(f"{path} line {i}: actions are not base64", "re-export it") from None
        rows.append(row)
    return configs, rows


def import_files(db: str | Path, paths: list[str | Path]) -> tuple[int, int]:
    """Merge export files into ``db`` (created if absent); returns (episodes added, already there)."""
    read = [_read(Path(p)) for p in paths]  # every file checked before the store is touched
    added = kept = 0
    with ResultStore(db) as store:
        for configs, rows in read:
            for c in configs:
                store.put_config(c["config_hash"], c["resolved"])
            for row in rows:
                if store.add_episode(row):
                    added += 1
                else:
                    kept += 1
    return added, kept


__all__ = ["FORMAT", "export_store", "import_files"]
