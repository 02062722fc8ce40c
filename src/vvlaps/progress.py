"""Progress for long jobs: a rich bar on a terminal, a plain line every ``every_s`` seconds in a log file."""

from __future__ import annotations

import sys
import time
from types import TracebackType


def fmt_duration(s: float | None) -> str:
    """``45 s``, ``12.5 min``, ``3.1 h``: a duration at the precision a progress line or a report needs."""
    if s is None:
        return "?"
    if s < 120:
        return f"{s:.0f} s"
    return f"{s / 60:.1f} min" if s < 7200 else f"{s / 3600:.1f} h"


class JobProgress:
    """``with JobProgress("demos", total) as p: p.advance(info="...")``."""

    def __init__(
        self, label: str, total: int, completed: int = 0, enabled: bool = True, every_s: float = 30.0, stream=None
    ) -> None:
        self.label, self.total, self.completed, self.enabled = label, total, completed, enabled
        self.every_s, self.info = every_s, ""
        self.stream = stream or sys.stderr
        self._bar = self._task = None
        self._t0 = self._last = time.monotonic()
        self._start = completed

    def __enter__(self) -> JobProgress:
        if self.enabled and self.stream.isatty():
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._bar = Progress(
                TextColumn(f"[bold]{self.label}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[info]}"),
                TimeRemainingColumn(),
                console=Console(file=self.stream),
            )
            self._bar.__enter__()
            self._task = self._bar.add_task(self.label, total=self.total, completed=self.completed, info="")
        return self

    def advance(self, n: int = 1, info: str | None = None) -> None:
        self.completed += n
        if info is not None:
            self.info = info
        if self._bar is not None:
            self._bar.update(self._task, advance=n, info=self.info)
        elif self.enabled and (time.monotonic() - self._last >= self.every_s or self.completed >= self.total):
            self._line()

    def note(self, info: str) -> None:
        self.advance(0, info)

    def _line(self) -> None:
        self._last = time.monotonic()
        done = self.completed - self._start
        rate = done / max(self._last - self._t0, 1e-9)
        eta = (self.total - self.completed) / rate if rate > 0 else float("inf")
        eta_s = f"{eta / 60:.1f} min" if eta != float("inf") else "?"
        print(
            f"[{self.label}] {self.completed}/{self.total} ({100 * self.completed / max(self.total, 1):.0f}%), "
            f"ETA {eta_s}; {self.info}",
            file=self.stream,
            flush=True,
        )

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        if self._bar is not None:
            self._bar.__exit__(et, ev, tb)
