"""The package's dependency arrows point one way: the results store and the report sit below the grid.

Checked on the source (module-level and lazy imports alike), not by importing, so a lazy `from vvlaps.grid ...`
inside a function is caught too.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
# layer -> the packages nothing it reaches may belong to
BELOW = {
    "vvlaps.conditions": ("vvlaps.grid", "vvlaps.report", "vvlaps.store", "vvlaps.cli"),
    "vvlaps.store": ("vvlaps.grid", "vvlaps.report", "vvlaps.value", "vvlaps.cli"),
    "vvlaps.report": ("vvlaps.grid", "vvlaps.cli"),
    "vvlaps.value": ("vvlaps.grid", "vvlaps.cli"),
}


def _path(mod: str, src: Path) -> Path:
    p = src / mod.replace(".", "/")
    return p / "__init__.py" if p.is_dir() else p.with_suffix(".py")


def imports_of(mod: str, src: Path = SRC) -> set[str]:
    """The vvlaps modules `mod` names in any import statement, and the packages above it (their `__init__` runs)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(_path(mod, src).read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            names |= {node.module, *(f"{node.module}.{a.name}" for a in node.names)}  # `from pkg import module`
        elif isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
    parts = mod.split(".")
    names |= {".".join(parts[:i]) for i in range(2, len(parts))}
    return {n for n in names if n.startswith("vvlaps.") and _path(n, src).exists()} - {mod}


def reached(start: str, src: Path = SRC) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += imports_of(m, src)
    return seen


def modules_of(layer: str, src: Path = SRC) -> list[str]:
    p = _path(layer, src)
    if p.name != "__init__.py":
        return [layer]
    return sorted(
        ".".join(f.relative_to(src).with_suffix("").parts).removesuffix(".__init__") for f in p.parent.rglob("*.py")
    )


def violations(below: dict[str, tuple[str, ...]], src: Path = SRC) -> list[str]:
    out = []
    for layer, above in below.items():
        for mod in modules_of(layer, src):
            out += [f"{mod} reaches {m}" for m in sorted(reached(mod, src)) if m.startswith(above)]
    return out


def test_store_and_report_do_not_reach_the_grid():
    assert len(modules_of("vvlaps.report")) >= 4 and "vvlaps.store.results" in modules_of("vvlaps.store")
    assert violations(BELOW) == []


def test_the_check_catches_a_lazy_upward_import(tmp_path):
    pkg = tmp_path / "vvlaps"
    for sub, text in {
        "__init__.py": "",
        "grid/__init__.py": "",
        "grid/plan.py": "",
        "store/__init__.py": "",
        "store/keys.py": "from vvlaps import helper\n",
        "helper.py": "def f():\n    from vvlaps.grid.plan import expand\n",
    }.items():
        (pkg / sub).parent.mkdir(parents=True, exist_ok=True)
        (pkg / sub).write_text(text)
    hits = violations({"vvlaps.store": ("vvlaps.grid",)}, tmp_path)
    assert hits == ["vvlaps.store.keys reaches vvlaps.grid", "vvlaps.store.keys reaches vvlaps.grid.plan"]
