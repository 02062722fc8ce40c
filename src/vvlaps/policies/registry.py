"""Policy specs on the command line: ``expert[:noise=0.1]``, ``compact[:DIR]``, ``octo:PATH[@STEP]``."""

from __future__ import annotations

import math
from pathlib import Path

from vvlaps.errors import ConfigError
from vvlaps.policies.base import Policy
from vvlaps.sim.suites import TaskSpec

KINDS = (
    "expert",
    "compact (the shipped checkpoint)",
    "compact:NAME (a shipped one)",
    "compact:DIR[,readout=last|mean|concat]",
    "octo:PATH[@STEP][,stats=KEY][,norm=normal|bounds][,render=N|model][,jpeg=Q]",
)


def _options(text: str) -> dict[str, str]:
    out = {}
    for item in filter(None, text.split(",")):
        if "=" not in item:
            raise ConfigError(f"bad policy option '{item}'", "write options as key=value, e.g. expert:noise=0.1")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def shipped_checkpoint(name: str = "compact_libero_object") -> Path:
    """The compact-VLA checkpoint committed with the package (see MODEL_CARD.md beside it)."""
    return Path(__file__).resolve().parent.parent / "assets" / name


def resolve_compact(rest: str) -> Path:
    """``""`` -> the default shipped checkpoint; a shipped name (e.g. ``libero_object_weak``); else a directory."""
    if not rest:
        return shipped_checkpoint()
    named = shipped_checkpoint().parent / f"compact_{rest}"
    if not Path(rest).exists() and (named / "config.json").is_file():
        return named
    if not Path(rest).exists() and rest in BUILDABLE_BUNDLES:
        raise ConfigError(
            f"no compact_{rest} bundle is installed (shipped: {', '.join(shipped_bundles())})",
            f"build it with `{BUILDABLE_BUNDLES[rest]}` and copy it to {named}, or pass compact:DIR",
        )
    return Path(rest)


# The per-suite bundles of the paper's main table that `scripts/suite_bundle.sh` builds (TARGET: the reactive
# success of the paper's Octo on that suite, its Table 1), for the one-line error when one is not installed yet.
# (libero_object's trains on all 10 demos per task, validated on 10 resets per task: on its first demo only, whole
# tasks flipped between 0 and 10 of 10 from one 100-step piece to the next, results/bundles/README.md.)
# The knobs are in the order `scripts/suite_bundle.sh` writes them into a model card's rebuild line.
BUILDABLE_BUNDLES = {
    "libero_object_paper": (
        "NAME=libero_object_paper PER_TASK=10 EVERY=100 MAX_STEPS=1500 VAL=10 scripts/suite_bundle.sh libero_object 37"
    ),
    # (11 value episodes per init state: spatial's short episodes need them for rows of the paper's order, 16 284
    # against its 28 580. On pooled instruction embeddings tasks 4 and 5 stayed at 0 of 5 and validation at best
    # 70 % after 20 000 steps;
    # per-token ones tell their instructions apart, and three gripper levels keep the expert's half-open descent
    # into the drawer (task 4), which a binary gripper reads as open; task 5's demonstrations hold still for 12
    # steps at the start, which the policy learnt to do for ever (MOVE_FROM_START): docs/design.md; 65, 70, 66, 80,
    # 83 % after 4000 ... 20 000 steps; the shipped compact_libero_spatial, results/bundles/libero_spatial_tgm20k)
    "libero_spatial": (
        "TAG=libero_spatial_tgm20k EVERY=4000 MAX_STEPS=20000 VAL=10 VALUE_EPISODES=11 TEXT_TOKENS=24 "
        "GRIPPER_LEVELS=3 MOVE_FROM_START=1 scripts/suite_bundle.sh libero_spatial 81"
    ),
    # (validated every 4000 steps: each validation here takes ~2 min, 4000 training steps ~11; 57, 75, 81, 79, 68 %
    # after 4000 ... 20 000 steps; the shipped compact_libero_goal, results/bundles/libero_goal_s20k)
    "libero_goal": (
        "TAG=libero_goal_s20k EVERY=4000 MAX_STEPS=20000 VAL=10 VALUE_EPISODES=11 "
        "scripts/suite_bundle.sh libero_goal 88"
    ),
    # (30 demos per task: libero_10's ~350-step demonstrations at 50 per task would be ~17 GB of training frames;
    # libero_spatial's three options: `vvlaps demos info` on its demonstrations gives 12 still frames at the start
    # in all 30 of tasks 0, 1 and 7, 1388 half-open frames of task 3's 6391 (the bowl into the drawer), and its
    # paired instructions differ in a word or two: "the alphabet soup and the tomato sauce"; 7, 17, 24, 33, 32 %
    # after 4000 ... 20 000 steps; the shipped compact_libero_10, results/bundles/libero_10_tgm20k)
    "libero_10": (
        "TAG=libero_10_tgm20k PER_TASK=30 EVERY=4000 MAX_STEPS=20000 VAL=10 TEXT_TOKENS=24 GRIPPER_LEVELS=3 "
        "MOVE_FROM_START=1 scripts/suite_bundle.sh libero_10 38"
    ),
    # (its 10 sampled tasks, `grid.presets.paper_cpu_grid`'s libero_90 sample; the expert cannot open task 6's
    # drawer, so that one has no demonstrations and runs unseen; 20 000 steps: on a 10 000-step schedule
    # validation still rose at its end, 36 → 42 → 48 %, and the evaluation missed the band, results/bundles/;
    # the shipped compact_libero_90 was built by it at 8a8293d, before random resets drew the arm's noise)
    "libero_90": (
        "TAG=libero_90_s20k EVERY=2000 MAX_STEPS=20000 TASKS=1,3,6,15,22,26,42,52,68,73 UNSEEN=6 "
        "scripts/suite_bundle.sh libero_90 57"
    ),
}


def shipped_bundles() -> list[str]:
    """Names of the compact-VLA bundles in the package (``compact:NAME``)."""
    root = shipped_checkpoint().parent
    return sorted(p.name[len("compact_") :] for p in root.glob("compact_*") if (p / "config.json").is_file())


def _beside(policy: Policy, name: str, what: str, flag: str) -> Path:
    root = getattr(policy, "checkpoint_dir", None)
    if root is None or not (Path(root) / name).exists():
        raise ConfigError(f"{policy.name} has no {what} shipped beside it", f"pass {flag}")
    return Path(root) / name


def default_library(policy: Policy) -> Path:
    """The action-chunk library built from this policy's own successful rollouts, stored beside its checkpoint."""
    return _beside(policy, "library.npy", "action-chunk library", "--library FILE.npy")


def default_value_head(policy: Policy) -> Path:
    return _beside(policy, "value_head", "value head", "--value DIR")


def trained_suites(instructions) -> list[str]:
    """The standard suites that share an instruction with ``instructions`` (a policy's training set)."""
    from vvlaps.sim.suites import SUITES, suite_instructions

    known = set(instructions)
    return [s for s in SUITES if known & set(suite_instructions(s))]


def check_trained_for(policy: Policy, suite: str, tasks, allow: bool = False) -> None:
    """A policy that knows its training instructions (a compact VLA) runs only on those, unless ``allow``.

    Another suite's instruction runs without complaint but out of distribution (libero_object's bundle on
    libero_goal scores 0, silently), so the CLI and the grid check every task before any episode starts."""
    known = getattr(policy, "instructions", None)
    if allow or not known:
        return
    from vvlaps.sim.suites import suite_instructions
    from vvlaps.sim.variants import base_suite

    base = base_suite(suite)
    if base is not None and base != suite and base in trained_suites(known):
        return  # a perturbed variant of the suite it was trained on: running it there is the experiment
    names, trained_on = suite_instructions(suite), set(known) | set(getattr(policy, "evaluated_unseen", ()))
    unseen = [t for t in tasks if names[t] not in trained_on]
    if unseen:
        t = unseen[0]
        # (the suites holding most of them: libero_goal's bundle also knows libero_90's "turn on the stove")
        overlap = {s: len(set(known) & set(suite_instructions(s))) for s in trained_suites(known)}
        most = [s for s, n in overlap.items() if n == max(overlap.values())]
        trained = ", ".join(most) or f"{len(known)} other instructions"
        raise ConfigError(
            f"{policy.name} was trained for {trained}, not for {suite} task {t} ('{names[t]}')",
            f"use a bundle trained on {suite}, or pass --allow-suite-mismatch",
        )


def default_render_mode(policy: Policy) -> str:
    """A learned policy must run in the render mode it was trained in; experts do not look at images."""
    return getattr(policy, "render_mode", "exact")


def make_policy(spec: str, task: TaskSpec, seed: int = 0) -> Policy:
    kind, _, rest = spec.partition(":")
    if kind == "expert":
        from vvlaps.policies.experts import ScriptedExpert

        opts = _options(rest)
        unknown = set(opts) - {"noise"}
        if unknown:
            raise ConfigError(f"unknown expert option(s) {sorted(unknown)}", "the expert takes noise=<std>")
        try:
            noise = float(opts.get("noise", 0.0))
        except ValueError:
            noise = math.nan
        if not (math.isfinite(noise) and noise >= 0):
            raise ConfigError(f"bad expert noise '{opts['noise']}'", "write a std >= 0, e.g. expert:noise=0.1")
        return ScriptedExpert(task, action_noise=noise, seed=seed)
    if kind == "compact":
        from vvlaps.policies.compact import CompactPolicy

        where, _, opt_text = rest.partition(",")
        opts = _options(opt_text) if opt_text else {}
        unknown = set(opts) - {"readout"}
        if unknown:
            raise ConfigError(
                f"unknown compact option(s) {sorted(unknown)}", "the compact VLA takes readout=last|mean|concat"
            )
        return CompactPolicy.load(resolve_compact(where), readout_layers=opts.get("readout", "last"))
    if kind == "octo":
        from vvlaps.policies.octo import make_octo_policy

        return make_octo_policy(rest, task, seed=seed)
    raise ConfigError(f"unknown policy '{spec}'", f"choose one of: {', '.join(KINDS)}")
