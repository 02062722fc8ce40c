"""The results store: one SQLite file in WAL mode, one committed transaction per finished episode.

Crash safety rests on SQLite itself: a row is either committed whole or absent (a SIGKILL mid-write leaves a WAL
tail that the next open rolls back), ``synchronous=FULL`` makes a commit survive even a power cut, and the
``UNIQUE(episode_key)`` constraint with ``ON CONFLICT DO NOTHING`` means a second writer of the same episode (a
resumed grid, a Ray retry, two drivers on one file) can never add a duplicate. Only the driver writes; workers
return records. Nothing in the file is pickled: configs and per-decision statistics are JSON text, actions a
zlib-compressed float32 blob.
"""

from __future__ import annotations

import json
import os
import socket
import sqlite3
import time
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from vvlaps.conditions import CONDITIONS

# 2: the condition column admits every name in `vvlaps.conditions.CONDITIONS` (1 admitted vla, vlaps, vvlaps
# only). A version-1 store is still read and written, except for the conditions it cannot hold.
SCHEMA_VERSION = 2
_V1_CONDITIONS = ("vla", "vlaps", "vvlaps")

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS configs (
    config_hash TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    resolved TEXT NOT NULL,            -- the full resolved grid config (JSON), stored once
    created_at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS episodes (
    id INTEGER PRIMARY KEY,
    episode_key TEXT NOT NULL UNIQUE,
    config_hash TEXT NOT NULL REFERENCES configs(config_hash),
    settings_hash TEXT NOT NULL,
    condition TEXT NOT NULL CHECK (condition IN ({conditions})),
    suite TEXT NOT NULL,
    task_id INTEGER NOT NULL,
    init_state INTEGER NOT NULL,
    budget_s REAL,                     -- NULL for the reactive VLA
    seed INTEGER NOT NULL,
    instruction TEXT NOT NULL,
    policy TEXT NOT NULL,
    success INTEGER NOT NULL CHECK (success IN (0, 1)),
    steps INTEGER NOT NULL,
    max_steps INTEGER NOT NULL,
    decisions INTEGER NOT NULL,
    wall_time_s REAL NOT NULL,
    timed_out INTEGER NOT NULL,
    root_level_timeout INTEGER NOT NULL,
    render TEXT NOT NULL,
    iterations INTEGER NOT NULL,       -- summed over the episode's searches (0 for the VLA)
    max_depth INTEGER NOT NULL,        -- deepest node of any search
    sim_steps INTEGER NOT NULL,        -- control steps simulated inside searches
    decision_stats TEXT NOT NULL,      -- JSON list, one dict per decision (see vvlaps.search.stats)
    actions BLOB NOT NULL,             -- zlib(float32[steps, 7]) of the executed actions
    actions_hash TEXT NOT NULL,
    video TEXT,                        -- path of the episode's mp4, when recorded
    git_revision TEXT NOT NULL,
    packages TEXT NOT NULL,            -- JSON {package: version}
    machine TEXT NOT NULL,             -- JSON (platform, python, cpus, MUJOCO_GL, torch and OMP threads)
    host TEXT NOT NULL,
    backend TEXT NOT NULL,
    started_at REAL NOT NULL,
    finished_at REAL NOT NULL,
    written_at REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS episodes_cell ON episodes (suite, condition, budget_s);
CREATE TABLE IF NOT EXISTS errors (
    id INTEGER PRIMARY KEY,
    episode_key TEXT NOT NULL,
    config_hash TEXT NOT NULL,
    job TEXT NOT NULL,                 -- JSON of the job's coordinates
    error TEXT NOT NULL,
    run_id INTEGER,
    at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
    run_id INTEGER PRIMARY KEY,
    config_hash TEXT NOT NULL,
    backend TEXT NOT NULL,
    workers INTEGER NOT NULL,
    host TEXT NOT NULL,
    pid INTEGER NOT NULL,
    started_at REAL NOT NULL,
    heartbeat_at REAL NOT NULL,
    finished_at REAL,
    status TEXT NOT NULL,              -- running | finished | interrupted | failed
    total INTEGER NOT NULL,
    todo INTEGER NOT NULL,             -- episodes this run set out to do
    done INTEGER NOT NULL DEFAULT 0,
    failed INTEGER NOT NULL DEFAULT 0,
    running INTEGER NOT NULL DEFAULT 0,
    in_flight TEXT NOT NULL DEFAULT '[]'  -- JSON list of the episode keys running at the last heartbeat
);
"""

EPISODE_COLUMNS = (
    "episode_key",
    "config_hash",
    "settings_hash",
    "condition",
    "suite",
    "task_id",
    "init_state",
    "budget_s",
    "seed",
    "instruction",
    "policy",
    "success",
    "steps",
    "max_steps",
    "decisions",
    "wall_time_s",
    "timed_out",
    "root_level_timeout",
    "render",
    "iterations",
    "max_depth",
    "sim_steps",
    "decision_stats",
    "actions",
    "actions_hash",
    "video",
    "git_revision",
    "packages",
    "machine",
    "host",
    "backend",
    "started_at",
    "finished_at",
    "written_at",
)
# Columns stored as JSON text, and 0/1 integers read back as bools (`episodes`, and `store.transfer` going back).
JSON_COLUMNS = ("decision_stats", "packages", "machine")
BOOL_COLUMNS = ("success", "timed_out", "root_level_timeout")


def encode_actions(actions: list[list[float]] | np.ndarray) -> tuple[bytes, str]:
    """(blob, hash): the hash is of the float32 bytes, so equal rows on two backends have equal hashes."""
    import hashlib

    arr = np.ascontiguousarray(np.asarray(actions, dtype="<f4").reshape(-1, 7))
    return zlib.compress(arr.tobytes(), 6), hashlib.blake2b(arr.tobytes(), digest_size=12).hexdigest()


def decode_actions(blob: bytes) -> np.ndarray:
    return np.frombuffer(zlib.decompress(blob), dtype="<f4").reshape(-1, 7)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def _store_error(path: Path, exc: sqlite3.DatabaseError) -> Exception:
    from vvlaps.errors import ConfigError

    if "locked" in str(exc):
        return ConfigError(
            f"the results store {path} is locked by another process (another grid running on it?)",
            "wait for it to finish, or pass another --db",
        )
    return ConfigError(f"{path} is not a vvlaps results store (SQLite: {exc})", "pass the .sqlite file a grid wrote")


class ResultStore:
    """``with ResultStore(path) as store: ...``; every write method is one transaction."""

    def __init__(self, path: str | os.PathLike, timeout_s: float = 60.0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # isolation_level=None: no implicit transactions; each write below opens and commits its own.
        self.db = sqlite3.connect(self.path, timeout=timeout_s, isolation_level=None)
        try:
            self._open()
        except sqlite3.DatabaseError as exc:  # not SQLite at all, or locked past the timeout
            self.db.close()
            raise _store_error(self.path, exc) from None
        except BaseException:
            self.db.close()
            raise

    def _open(self) -> None:
        from vvlaps.errors import ConfigError

        tables = {r[0] for r in self.db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if tables and "meta" not in tables:  # someone else's database: adding our tables would spoil it
            raise ConfigError(f"{self.path} is an SQLite file but not a vvlaps results store", "pass another --db")
        self.db.row_factory = sqlite3.Row
        self.db.execute("PRAGMA journal_mode=WAL")  # readers (report, grid-status) never block the driver
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.execute("PRAGMA foreign_keys=ON")
        with self._tx():
            # Statement by statement: executescript() would COMMIT the open transaction first.
            schema = SCHEMA.replace("{conditions}", ", ".join(f"'{c}'" for c in CONDITIONS))
            for stmt in filter(str.strip, schema.split(";\n")):
                self.db.execute(stmt)
            self.db.execute(
                "INSERT INTO meta (key, value) VALUES ('schema_version', ?) ON CONFLICT(key) DO NOTHING",
                (str(SCHEMA_VERSION),),
            )
        version = self.db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0]
        if int(version) not in (1, SCHEMA_VERSION):
            raise ConfigError(f"{self.path} has results schema {version}; this vvlaps reads 1 and {SCHEMA_VERSION}")
        self.schema_version = int(version)

    def check_conditions(self, conditions) -> None:
        """Refuse, before any episode runs, a condition this store's schema cannot hold."""
        if self.schema_version == 1 and set(conditions) - set(_V1_CONDITIONS):
            from vvlaps.errors import ConfigError

            extra = sorted(set(conditions) - set(_V1_CONDITIONS))
            raise ConfigError(
                f"{self.path} was made by an older vvlaps and cannot hold condition(s) {', '.join(extra)}",
                "pass a new --db for them",
            )

    @contextmanager
    def _tx(self) -> Iterator[None]:
        # IMMEDIATE takes the write lock up front, so a concurrent writer waits instead of failing mid-way.
        try:
            self.db.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as exc:
            raise _store_error(self.path, exc) from None
        try:
            yield
        except BaseException:
            self.db.execute("ROLLBACK")
            raise
        self.db.execute("COMMIT")

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ configs
    def put_config(self, config_hash: str, resolved: dict[str, Any]) -> None:
        with self._tx():
            self.db.execute(
                "INSERT INTO configs (config_hash, name, resolved, created_at) VALUES (?, ?, ?, ?) "
                "ON CONFLICT(config_hash) DO NOTHING",
                (config_hash, resolved["grid"]["name"], json.dumps(resolved, sort_keys=True), time.time()),
            )

    def config(self, config_hash: str) -> dict[str, Any] | None:
        row = self.db.execute("SELECT resolved FROM configs WHERE config_hash = ?", (config_hash,)).fetchone()
        return None if row is None else json.loads(row[0])

    def configs(self) -> list[dict[str, Any]]:
        rows = self.db.execute("SELECT config_hash, name, resolved, created_at FROM configs ORDER BY created_at")
        return [{**dict(r), "resolved": json.loads(r["resolved"])} for r in rows]

    # ------------------------------------------------------------------ episodes
    def add_episode(self, record: dict[str, Any]) -> bool:
        """Commit one finished episode; False when its key was already stored (nothing is changed then)."""
        row = {**record, "written_at": time.time()}
        values = [row.get(c) for c in EPISODE_COLUMNS]
        sql = (
            f"INSERT INTO episodes ({', '.join(EPISODE_COLUMNS)}) VALUES ({', '.join('?' * len(EPISODE_COLUMNS))}) "
            "ON CONFLICT(episode_key) DO NOTHING"
        )
        with self._tx():
            cur = self.db.execute(sql, values)
        return cur.rowcount == 1

    def episodes(self, with_actions: bool = False) -> list[dict[str, Any]]:
        """Rows as dicts with JSON decoded (actions only when asked: they are the bulk of the file)."""
        cols = [c for c in EPISODE_COLUMNS if with_actions or c != "actions"]
        out = []
        for r in self.db.execute(f"SELECT {', '.join(cols)} FROM episodes ORDER BY id"):
            d = dict(r)
            for k in JSON_COLUMNS:
                d[k] = json.loads(d[k])
            for k in BOOL_COLUMNS:
                d[k] = bool(d[k])
            out.append(d)
        return out

    def summaries(self) -> dict[str, tuple[bool, float]]:
        """episode key -> (success, wall time): what the progress view needs, without the bulky columns."""
        rows = self.db.execute("SELECT episode_key, success, wall_time_s FROM episodes")
        return {r[0]: (bool(r[1]), float(r[2])) for r in rows}

    # ------------------------------------------------------------------ errors and runs
    def add_error(self, key: str, config_hash: str, job: dict[str, Any], error: str, run_id: int | None) -> None:
        with self._tx():
            self.db.execute(
                "INSERT INTO errors (episode_key, config_hash, job, error, run_id, at) VALUES (?, ?, ?, ?, ?, ?)",
                (key, config_hash, json.dumps(job), error[-20000:], run_id, time.time()),
            )

    def errors(self, unresolved_only: bool = True) -> list[dict[str, Any]]:
        """Episodes that raised; by default only those not stored since (a later run may have done them)."""
        sql = "SELECT * FROM errors"
        if unresolved_only:
            sql += " WHERE episode_key NOT IN (SELECT episode_key FROM episodes)"
        return [{**dict(r), "job": json.loads(r["job"])} for r in self.db.execute(sql + " ORDER BY id")]

    def start_run(self, config_hash: str, backend: str, workers: int, total: int, todo: int) -> int:
        now = time.time()
        with self._tx():
            cur = self.db.execute(
                "INSERT INTO runs (config_hash, backend, workers, host, pid, started_at, heartbeat_at, status, total,"
                " todo) VALUES (?, ?, ?, ?, ?, ?, ?, 'running', ?, ?)",
                (config_hash, backend, workers, socket.gethostname(), os.getpid(), now, now, total, todo),
            )
        return int(cur.lastrowid)

    def heartbeat(self, run_id: int, done: int, failed: int, in_flight: list[str]) -> None:
        with self._tx():
            self.db.execute(
                "UPDATE runs SET heartbeat_at = ?, done = ?, failed = ?, running = ?, in_flight = ? WHERE run_id = ?",
                (time.time(), done, failed, len(in_flight), json.dumps(sorted(in_flight)), run_id),
            )

    def finish_run(self, run_id: int, status: str) -> None:
        with self._tx():
            self.db.execute(
                "UPDATE runs SET finished_at = ?, heartbeat_at = ?, status = ?, running = 0, in_flight = '[]' "
                "WHERE run_id = ?",
                (time.time(), time.time(), status, run_id),
            )

    def mark_lost(self, stale_s: float = 600.0) -> int:
        """Runs still marked running whose driver is gone (a dead pid on this host, or a stale heartbeat)."""
        me, now, lost = socket.gethostname(), time.time(), []
        for r in self.db.execute("SELECT run_id, host, pid, heartbeat_at FROM runs WHERE status = 'running'"):
            dead_here = r["host"] == me and r["pid"] != os.getpid() and not _alive(r["pid"])
            if dead_here or now - r["heartbeat_at"] > stale_s:
                lost.append(r["run_id"])
        for run_id in lost:
            with self._tx():
                self.db.execute("UPDATE runs SET status = 'lost', running = 0 WHERE run_id = ?", (run_id,))
        return len(lost)

    def runs(self) -> list[dict[str, Any]]:
        rows = self.db.execute("SELECT * FROM runs ORDER BY run_id")
        return [{**dict(r), "in_flight": json.loads(r["in_flight"])} for r in rows]
