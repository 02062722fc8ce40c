"""The grid's progress view: done / running / failed and success so far per cell, with an ETA.

On a terminal it is a rich live table; in a log (no TTY) it is one line every ``every_s`` seconds and the full
table at the end. `vvlaps grid-status` builds the same view from the store (another process, or a dead driver).

The ETA sums, over the episodes not yet done, the mean wall time seen so far for that (condition, budget) —
from this run and earlier ones — falling back to the budget (an upper bound for planned episodes) and divides
by the number of workers. It is a rough guide: a planned episode ends early when its search succeeds.
"""

from __future__ import annotations

import sys
import time
from collections import defaultdict
from dataclasses import dataclass
from typing import Any, TextIO

from vvlaps.grid.plan import EpisodeJob
from vvlaps.progress import fmt_duration

Cell = tuple[str, str, float | None]


@dataclass
class CellCount:
    total: int = 0
    done: int = 0
    success: int = 0
    running: int = 0
    failed: int = 0


def cell_label(cell: Cell) -> tuple[str, str, str]:
    suite, cond, budget = cell
    return suite, cond, "-" if budget is None else f"{budget:g} s"


class GridView:
    def __init__(
        self,
        name: str,
        jobs: list[EpisodeJob],
        done: dict[str, tuple[bool, float]],
        workers: int,
        stream: TextIO | None = None,
        every_s: float = 30.0,
        live: bool | None = None,
    ) -> None:
        self.name, self.workers, self.every_s = name, workers, every_s
        self.stream = stream or sys.stderr
        self.live = self.stream.isatty() if live is None else live
        self.cells: dict[Cell, CellCount] = {}
        self.jobs = {j.key: j for j in jobs}
        self.done_keys: set[str] = set()
        self.failed_keys: set[str] = set()
        self.walls: dict[tuple[str, float | None], list[float]] = defaultdict(list)
        for j in jobs:
            c = self.cells.setdefault(j.cell, CellCount())
            c.total += 1
            if j.key in done:
                ok, wall = done[j.key]
                c.done += 1
                c.success += ok
                self.done_keys.add(j.key)
                self.walls[(j.condition, j.budget_s)].append(wall)
        self.t0 = self._last = time.monotonic()
        self._live: Any = None

    # ------------------------------------------------------------------ events
    def started(self, job: EpisodeJob) -> None:
        self.cells[job.cell].running += 1
        self.refresh()

    def finished(self, job: EpisodeJob, success: bool, wall_s: float) -> None:
        c = self.cells[job.cell]
        c.running -= 1
        if job.key not in self.done_keys:  # a duplicate (another driver stored it first) counts once
            c.done += 1
            c.success += success
            self.done_keys.add(job.key)
        self.walls[(job.condition, job.budget_s)].append(wall_s)
        self.refresh()

    def failed(self, job: EpisodeJob, final: bool = True) -> None:
        c = self.cells[job.cell]
        c.running -= 1
        if final:
            c.failed += 1
            self.failed_keys.add(job.key)
        self.refresh()

    def note(self, message: str) -> None:
        """A one-off line (an error, a retry) printed above the live table or into the log."""
        if self._live is not None:
            self._live.console.print(message, markup=False, highlight=False)
        else:
            print(message, file=self.stream, flush=True)

    # ------------------------------------------------------------------ numbers
    def totals(self) -> CellCount:
        t = CellCount()
        for c in self.cells.values():
            t.total, t.done, t.success = t.total + c.total, t.done + c.done, t.success + c.success
            t.running, t.failed = t.running + c.running, t.failed + c.failed
        return t

    def _estimate(self, job: EpisodeJob) -> float | None:
        same = self.walls.get((job.condition, job.budget_s))
        if same:
            return sum(same) / len(same)
        if job.budget_s is not None:
            return job.budget_s
        every = [w for ws in self.walls.values() for w in ws]
        return sum(every) / len(every) if every else None

    def eta_s(self) -> float | None:
        left = [j for k, j in self.jobs.items() if k not in self.done_keys and k not in self.failed_keys]
        if not left:
            return 0.0
        est = [self._estimate(j) for j in left]
        if any(e is None for e in est):
            return None
        return sum(est) / max(1, self.workers)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ rendering
    def table(self, title: str | None = None):
        from rich.table import Table

        t = self.totals()
        table = Table(
            title=title or f"grid '{self.name}': {t.done}/{t.total} done, {t.running} running, {t.failed} failed",
            caption=f"elapsed {fmt_duration(time.monotonic() - self.t0)}, ETA ≈ {fmt_duration(self.eta_s())} "
            f"({self.workers} workers)",
        )
        for col in ("suite", "condition", "budget", "done", "running", "failed", "success so far"):
            # no_wrap on the names: "libero_spatial" squeezed into "libero_spat…" would be ambiguous
            table.add_column(col, justify="left" if col in ("suite", "condition") else "right", no_wrap=col == "suite")
        for cell, c in self.cells.items():
            rate = f"{c.success}/{c.done} ({100 * c.success / c.done:.0f}%)" if c.done else "-"
            table.add_row(*cell_label(cell), f"{c.done}/{c.total}", str(c.running), str(c.failed), rate)
        return table

    def line(self) -> str:
        t = self.totals()
        rate = f"{t.success}/{t.done} ({100 * t.success / t.done:.0f}%)" if t.done else "-"
        return (
            f"[grid {self.name}] {t.done}/{t.total} done ({100 * t.done / max(t.total, 1):.0f}%), {t.running} running, "
            f"{t.failed} failed; success so far {rate}; ETA ≈ {fmt_duration(self.eta_s())}"
        )

    def refresh(self, force: bool = False) -> None:
        if self._live is not None:
            self._live.update(self.table())
        elif force or time.monotonic() - self._last >= self.every_s:
            self._last = time.monotonic()
            print(self.line(), file=self.stream, flush=True)

    def __enter__(self) -> GridView:
        if self.live:
            from rich.console import Console
            from rich.live import Live

            self._live = Live(self.table(), console=Console(file=self.stream), refresh_per_second=2)
            self._live.__enter__()
        else:
            self.refresh(force=True)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._live is not None:
            self._live.update(self.table())
            self._live.__exit__(*exc)
            self._live = None
        else:
            from rich.console import Console

            print(self.line(), file=self.stream, flush=True)
            Console(file=self.stream, width=120).print(self.table())
