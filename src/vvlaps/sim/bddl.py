"""A small reader for the parts of LIBERO's BDDL files that experts and reports need (no robosuite import)."""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

Predicate = tuple[str, ...]  # e.g. ("in", "alphabet_soup_1", "basket_1_contain_region"), lower-cased


def _parse(text: str) -> list:
    tokens = re.findall(r"\(|\)|[^\s()]+", text)
    stack: list[list] = [[]]
    for tok in tokens:
        if tok == "(":
            stack.append([])
        elif tok == ")":
            done = stack.pop()
            stack[-1].append(done)
        else:
            stack[-1].append(tok)
    return stack[0]


def _section(tree: list, name: str) -> list | None:
    for node in tree:
        if isinstance(node, list):
            if node and node[0] == name:
                return node
            found = _section(node, name)
            if found is not None:
                return found
    return None


@dataclass(frozen=True)
class BddlProblem:
    goal: tuple[Predicate, ...]
    obj_of_interest: tuple[str, ...]
    objects: tuple[str, ...]
    fixtures: tuple[str, ...]


def _names(section: list | None) -> tuple[str, ...]:
    if section is None:
        return ()
    flat = [t for t in section[1:] if isinstance(t, str)]
    out, i = [], 0
    while i < len(flat):  # "name - type" pairs
        if i + 2 < len(flat) + 1 and i + 1 < len(flat) and flat[i + 1] == "-":
            out.append(flat[i])
            i += 3
        else:
            i += 1
    return tuple(out)


@functools.cache
def read_bddl(path: str) -> BddlProblem:
    with open(path, encoding="utf-8") as f:
        tree = _parse(f.read())
    goal = _section(tree, ":goal")
    preds: list[Predicate] = []
    if goal is not None:
        body = goal[1]
        items = body[1:] if body and str(body[0]).lower() == "and" else [body]
        preds = [tuple(str(t).lower() for t in p) for p in items if isinstance(p, list)]
    interest = _section(tree, ":obj_of_interest")
    return BddlProblem(
        goal=tuple(preds),
        obj_of_interest=tuple(t for t in (interest or [])[1:] if isinstance(t, str)),
        objects=_names(_section(tree, ":objects")),
        fixtures=_names(_section(tree, ":fixtures")),
    )


def bddl_language(path: str) -> str | None:
    """The text of a BDDL file's ``(:language ...)`` clause (the instruction LIBERO's env carries), or None."""
    import re

    with open(path, encoding="utf-8") as f:
        m = re.search(r"\(:language\s+(.*?)\)\s*$", f.read(), re.MULTILINE)
    return m.group(1).strip() if m else None
