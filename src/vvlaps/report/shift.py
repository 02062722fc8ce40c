"""The report's distribution-shift view: every LIBERO-PRO variant in the store against its base suite.

The paper motivates planning by reactive VLAs failing under distribution shift; this section says, per variant and
condition, how much success dropped from the base suite (percentage points, with both Wilson intervals) and how
many planned failures were root-level timeouts, and draws the rates side by side (`shift.png`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vvlaps.report.aggregate import by_column, column_label, columns, fmt_rate, rate, wilson
from vvlaps.report.markup import Image, Section, Table
from vvlaps.sim.variants import base_suite

FIGURE = "shift.png"


def shift_rows(rows: list[dict[str, Any]]) -> list[tuple[str, str]]:
    """(variant, base) for every variant whose base suite is in the store too, base by base."""
    present = {r["suite"] for r in rows}
    pairs = [(s, base_suite(s)) for s in present if base_suite(s) not in (None, s)]
    return sorted(((v, b) for v, b in pairs if b in present), key=lambda p: (p[1], p[0]))  # type: ignore[misc]


def drop(rows: list[dict[str, Any]], variant: str, base: str, col) -> float | None:
    """Success of ``variant`` minus that of ``base`` in column ``col``, in percentage points."""
    kv, nv = rate([r for r in by_column(rows).get(col, []) if r["suite"] == variant])
    kb, nb = rate([r for r in by_column(rows).get(col, []) if r["suite"] == base])
    return None if not (nv and nb) else 100 * (kv / nv - kb / nb)


def shift_section(rows: list[dict[str, Any]], out: Path) -> Section | None:
    """None when the store holds no variant next to its base suite."""
    pairs = shift_rows(rows)
    if not pairs:
        return None
    cols = columns(rows)
    cell = by_column(rows)
    table = Table(["suite", *map(column_label, cols)], [])
    for base in dict.fromkeys(b for _, b in pairs):
        table.rows.append([base, *(fmt_rate(*rate([r for r in cell.get(c, []) if r["suite"] == base])) for c in cols)])
        for variant, b in pairs:
            if b != base:
                continue
            cells = []
            for c in cols:
                mine = [r for r in cell.get(c, []) if r["suite"] == variant]
                d = drop(rows, variant, base, c)
                text = fmt_rate(*rate(mine)) + ("" if d is None else f" ({d:+.0f} pp)")
                if c[0] != "vla" and mine:
                    text += f", RLT {sum(bool(r['root_level_timeout']) for r in mine)}"
                cells.append(text)
            table.rows.append([f"  {variant}", *cells])
    _plot(rows, pairs, cols, out / FIGURE)
    return Section("Distribution shift: LIBERO-PRO variants against their base suites", anchor="shift").add(
        "Cells: success % [Wilson 95% interval] n, the change from the base suite in percentage points, and for "
        "planned conditions the root-level timeouts (RLT) among the episodes. Same tasks and init states, same "
        "bundle, same budget: the variant is the only change.",
        table,
        Image(FIGURE, "success per variant and condition"),
    )


def _plot(rows, pairs, cols, path: Path) -> None:
    from vvlaps.report.plots import COLORS, _plt, _save

    plt = _plt()
    suites: list[str] = []
    for variant, base in pairs:  # each base suite, then its variants
        suites += [base] if base not in suites else []
        suites.append(variant)
    fig, ax = plt.subplots(figsize=(max(5.0, 1.3 * len(suites)), 3.2))
    width = 0.8 / max(1, len(cols))
    cell = by_column(rows)
    for j, c in enumerate(cols):
        ks = [rate([r for r in cell.get(c, []) if r["suite"] == s]) for s in suites]
        ys = [100 * k / n if n else 0.0 for k, n in ks]
        # Clamped at 0: at k = 0 (or n) the bound equals the rate up to float rounding, which matplotlib refuses.
        err = [[max(0.0, 100 * (k / n - wilson(k, n)[0])) if n else 0 for k, n in ks],
               [max(0.0, 100 * (wilson(k, n)[1] - k / n)) if n else 0 for k, n in ks]]  # fmt: skip
        xs = [i + (j - (len(cols) - 1) / 2) * width for i in range(len(suites))]
        ax.bar(xs, ys, width, yerr=err, capsize=2, color=COLORS.get(c[0], "#444"), label=column_label(c))
    ax.set_xticks(range(len(suites)), [s.replace("libero_", "") for s in suites], rotation=20, ha="right")
    ax.set_ylabel("success %")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=7, ncol=min(4, len(cols)))
    _save(fig, path)
