"""A journal of finished episodes, so that an evaluation that stops (killed, machine restarted) resumes where it
stopped instead of from its first episode.

`experts eval` and `eval-policy` with ``--out X.json`` append each finished episode to ``X.json.episodes.jsonl``
(one JSON line: the job and its outcome, both frozen dataclasses of plain fields) and read it back on the next
run of the same command: those episodes are not run again. The first line records the settings every episode
shares (suite, policy, noise, render mode...); a journal written under other settings is refused, since mixing
its episodes into this run's summary would report neither. Once the summary is written the journal is removed.
A policy is named by its spec (``compact:DIR``): retraining into the same folder between two runs of a command is
not noticed, so delete the journal then.
(A 500-episode expert run, ~1.5 h on one worker, was lost at its 497th episode before this existed.)
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vvlaps.errors import ConfigError


def journal_path(out: str | os.PathLike) -> Path:
    return Path(f"{out}.episodes.jsonl")


def _key(job: Any) -> str:
    return json.dumps(dataclasses.asdict(job), sort_keys=True)


def _last_byte(path: Path) -> bytes:
    """The file's last byte (b"" if it is empty or absent), without reading the rest again."""
    if not path.exists() or path.stat().st_size == 0:
        return b""
    with path.open("rb") as f:
        f.seek(-1, os.SEEK_END)
        return f.read(1)


class EpisodeJournal:
    """Finished ``(job, outcome)`` pairs on disk, one line each, appended and flushed as they come in."""

    def __init__(self, path: str | os.PathLike, settings: dict[str, Any], outcome_type: type) -> None:
        self.path = Path(path)
        self.settings = json.loads(json.dumps(settings))  # as it will read back (tuples become lists)
        self.outcome_type = outcome_type
        self.done: dict[str, Any] = self._read() if self.path.exists() else {}
        self._file = None

    def _read(self) -> dict[str, Any]:
        lines = [ln for ln in self.path.read_text().splitlines() if ln.strip()]
        head = json.loads(lines[0]) if lines else {}
        if head.get("settings") != self.settings:
            raise ConfigError(
                f"{self.path} holds episodes run with other settings ({head.get('settings')}): "
                "rerun with those settings to resume it, or delete it to start over"
            )
        done = {}
        for ln in lines[1:]:
            try:
                rec = json.loads(ln)
            except json.JSONDecodeError:  # the last line of a run killed mid-write
                continue
            done[json.dumps(rec["job"], sort_keys=True)] = self.outcome_type(**rec["outcome"])
        return done

    def outcome(self, job: Any) -> Any | None:
        """The recorded outcome of ``job``, or None if it has not run."""
        return self.done.get(_key(job))

    def record(self, job: Any, outcome: Any) -> None:
        if self._file is None:
            last = _last_byte(self.path)
            self._file = self.path.open("a")
            if not last:
                self._file.write(json.dumps({"settings": self.settings}) + "\n")
            elif last != b"\n":  # a line cut off by a kill: end it, so the next one stands alone
                self._file.write("\n")
        line = {"job": dataclasses.asdict(job), "outcome": dataclasses.asdict(outcome)}
        self._file.write(json.dumps(line) + "\n")
        self._file.flush()
        self.done[_key(job)] = outcome

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def run_journalled(
    fn: Callable, jobs: list, workers: int, progress: bool, path: Path | None, settings: dict, outcome_type: type
) -> list[tuple[Any, Any]]:
    """`run_episodes`, resumed from and recorded in the journal at ``path`` (when one is given)."""
    from vvlaps.runtime.workers import run_episodes

    if path is None:
        return run_episodes(fn, jobs, workers, progress)
    log = EpisodeJournal(path, settings, outcome_type)
    if log.done:
        n = sum(log.outcome(j) is not None for j in jobs)
        print(f"resuming: {n} of {len(jobs)} episodes are in {path}", file=sys.stderr)
    try:
        return run_episodes(fn, jobs, workers, progress, log)
    finally:
        log.close()


def shared_settings(jobs: list, fields: tuple[str, ...]) -> dict[str, list]:
    """The values the jobs take for each field (sorted): what a journal must agree on to be resumed."""
    return {k: sorted({getattr(j, k) for j in jobs}, key=repr) for k in fields}
