"""One source of defaults: the flags made from config dataclasses (`vvlaps.cli.fields`) hold the fields' defaults,
checks and help, and parsing then building gives the dataclass back. Generated from the parser, so a new field
that becomes a flag is covered without a new test."""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import typing

import pytest

from vvlaps.cli import build_parser
from vvlaps.cli.args import Parser
from vvlaps.cli.fields import add_fields, field_default, from_args
from vvlaps.cli.grid import _grid_config
from vvlaps.data.config import CollectConfig
from vvlaps.errors import ConfigError
from vvlaps.grid.config import GridConfig, load_grid_config
from vvlaps.policies.compact.config import CompactConfig, TrainConfig
from vvlaps.value.config import ValueTrainConfig

REQUIRED = {
    "train-policy": ["--data", "{IN}", "--out", "{DIR}"],
    "train-value": ["--data", "d.h5", "--out", "{DIR}"],
    "refine-value": ["--policy", "compact", "--data", "{IN}", "--out", "{DIR}"],
    "collect": ["--out", "{FILE}"],
}
CONFIGS = {
    "train-policy": {TrainConfig, CompactConfig},
    "train-value": {ValueTrainConfig},
    "refine-value": {ValueTrainConfig},
    "grid": {GridConfig},
    "collect": {CollectConfig},
}
OVERLAID = {"grid"}  # flags laid over a preset / YAML config: they default to None (only typed flags count)
# Sample text for the text fields (the numbers, switches and choices are generated below).
TEXT = {
    "name": "x",
    "policy": "expert",
    "conditions": "vla,vlaps",
    "suites": "libero_goal,libero_10",
    "tasks": "0-1",
    "init_states": "3,4",
    "budgets": "30,90",
    "seeds": "1,2",
    "search_preset": "debug",
    "library": "lib.npy",
    "db": "x.sqlite",
    "address": "auto",
}


def _generated(parser: argparse.ArgumentParser) -> dict[str, list[argparse.Action]]:
    """Per sub-command, the actions `add_fields` made."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {
        name: [a for a in p._actions if hasattr(a, "config_field")]
        for name, p in sub.choices.items()
        if any(hasattr(a, "config_field") for a in p._actions)
    }


def _argv(command: str, tmp_path) -> list[str]:
    (tmp_path / "in.h5").touch()
    fill = {"{IN}": str(tmp_path / "in.h5"), "{DIR}": str(tmp_path / "out"), "{FILE}": str(tmp_path / "x.h5")}
    return [command, *(fill.get(a, a) for a in REQUIRED.get(command, []))]


def _build(command: str, args: argparse.Namespace, cls: type, names: list[str]):
    return _grid_config(args) if command == "grid" else from_args(cls, args, names)


def _other_value(cls: type, f: dataclasses.Field) -> tuple[list[str], typing.Any]:
    """Flag text for a valid value other than the default, and that value as the dataclass gets it."""
    default, hint = field_default(f), typing.get_type_hints(cls)[f.name]
    if hint is bool:
        return [], True
    if "choices" in f.metadata:
        value = next(c for c in f.metadata["choices"] if c != default)
    elif f.name in TEXT:
        value = TEXT[f.name]
    elif hint in (int, int | None):
        value = 2 * default if default else 1  # doubled: the compact VLA's sizes must stay divisible
    elif hint is float:
        value = default / 2 if default else 0.5
    else:
        raise AssertionError(f"{cls.__name__}.{f.name}: add a sample value to TEXT")
    return [str(value)], value


def test_every_flag_from_a_config_field_has_its_default_help_and_check(tmp_path):
    generated = _generated(build_parser())
    assert {c: {a.config_field[0] for a in acts} for c, acts in generated.items()} == CONFIGS
    fields_of = {cls: {f.name: f for f in dataclasses.fields(cls)} for cls in set().union(*CONFIGS.values())}
    for command in ("train-value", "refine-value"):
        assert {a.dest for a in generated[command]} == set(fields_of[ValueTrainConfig]), "every field a flag"
    assert {a.dest for a in generated["collect"]} == set(fields_of[CollectConfig]), "every field a flag"
    assert {a.dest for a in generated["grid"]} == set(fields_of[GridConfig]) - {
        "suite_tasks",
        "search",
        "value_head",
        "policy",
    }
    for command, actions in generated.items():
        for action in actions:
            cls, name = action.config_field
            f = fields_of[cls][name]
            default = field_default(f)
            assert action.dest == name
            assert action.default == (None if command in OVERLAID else default), (command, name)
            assert action.help and not action.help.startswith("default"), f"{cls.__name__}.{name}: document it"
            assert ("(default " in action.help) == (default is not None and default is not False), action.help
            if "range" in f.metadata:  # the CLI's checks (vvlaps.cli.args): the default passes, -1 and NaN do not
                assert action.type(str(1 if default is None else default)) == (1 if default is None else default)
                for bad in ("-1", "nan"):
                    with pytest.raises(argparse.ArgumentTypeError):
                        action.type(bad)


@pytest.mark.parametrize("command", sorted(CONFIGS))
def test_parsing_then_building_gives_the_dataclass_back(tmp_path, command):
    parser = build_parser()
    actions = _generated(parser)[command]
    by_cls: dict[type, list[argparse.Action]] = {}
    for a in actions:
        by_cls.setdefault(a.config_field[0], []).append(a)
    plain = parser.parse_args(_argv(command, tmp_path))
    changed_argv, expected = _argv(command, tmp_path), {}
    for cls, acts in by_cls.items():
        assert _build(command, plain, cls, [a.dest for a in acts]) == cls(), f"{command}: defaults"
        for a in acts:
            f = next(f for f in dataclasses.fields(cls) if f.name == a.dest)
            text, value = _other_value(cls, f)
            changed_argv += [a.option_strings[0], *text]
            expected.setdefault(cls, {})[a.dest] = value
    changed = parser.parse_args(changed_argv)
    for cls, acts in by_cls.items():
        want = cls(**expected[cls])
        got = _build(command, changed, cls, [a.dest for a in acts])
        assert got == want
        assert all(getattr(got, name) != getattr(cls(), name) for name in expected[cls]), "every flag changed"
    assert not (tmp_path / "out").exists()


# The flags these commands had before they were generated: scripts and docs use them, so a field rename must not
# rename a flag (metadata={"flag": ...} keeps the old one). A new field adds a flag: add it here.
FLAGS = {
    "train-policy": "batch-size checkpoint-every d-model data gripper-levels image-size layers lr max-demos-per-task "
    "move-from-start out readout-dim seed steps stop-after text-norm text-tokens threads",
    "train-value": "balance balance-seed batch-size bins data epochs hidden loss lr min-lr-ratio out policy seed "
    "shuffle-targets sigma-ratio split-seed",
    "grid": "address allow-suite-mismatch backend budgets conditions config db dry-run init-states library limits "
    "max-steps name no-live policy preset progress-every render retries search search-preset search-workers seeds "
    "suites tasks threads tree-images trees value-head videos workers",
    "refine-value": "balance balance-seed batch-size bins budget data episodes-per-task epochs head heldout hidden "
    "library loss lr min-lr-ratio out policy preset reset-seed rounds search seed shuffle-targets sigma-ratio "
    "split-seed suite target tasks workers",
    "collect": "allow-suite-mismatch episodes-per-state gamma gamma-per-decision init-states noise out policy render "
    "suite tasks workers",
}


def test_the_flag_names_stay():
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for command, names in FLAGS.items():
        flags = {s for a in sub.choices[command]._actions for s in a.option_strings} - {"-h", "--help"}
        assert flags == {f"--{n}" for n in names.split()}, command


def test_grid_flags_override_only_what_they_name(tmp_path):
    """preset < YAML < flags: a flag left out keeps the YAML's (or the preset's) value, even the default one."""
    (tmp_path / "g.yaml").write_text("preset: smoke\nworkers: 5\nsearch:\n  iterations: 5\n  c_puct: '1.4'\n")
    args = build_parser().parse_args(["grid", "--config", str(tmp_path / "g.yaml"), "--retries", "2", "--search",
                                      "cutoff=none", "reuse_tree=yes"])  # fmt: skip
    cfg = _grid_config(args)
    assert (cfg.name, cfg.workers, cfg.retries, cfg.search_preset) == ("smoke", 5, 2, "debug")
    assert cfg.search == {"iterations": 5, "c_puct": 1.4, "cutoff": None, "reuse_tree": True}
    assert _grid_config(build_parser().parse_args(["grid", "--preset", "smoke"])) == GridConfig.from_dict(
        {"preset": "smoke"}
    )


def test_grid_search_overrides_are_typed_and_checked_at_construction(tmp_path):
    cfg = GridConfig(search={"c_puct": "1.4", "iterations": 20, "cutoff": "off", "reuse_tree": "true"})
    assert cfg.search == {"c_puct": 1.4, "iterations": 20, "cutoff": None, "reuse_tree": True}
    assert type(GridConfig(search={"c_puct": 1}).search["c_puct"]) is float  # as `--search c_puct=1` gives it
    assert cfg.search_config().c_puct == 1.4 and cfg.search_config().iterations == 20
    plus = GridConfig(conditions=("vla", "vvlaps-plus"), search={"c_puct": 2.0}).search_config("vvlaps-plus")
    assert (plus.expansion, plus.leaf_eval, plus.c_puct) == ("all", "rollout", 2.0)  # its own preset + overrides
    assert cfg.replace(name="again").search == cfg.search  # typed values parse to themselves
    (tmp_path / "g.yaml").write_text("search: {c_puct: 1.4}\n")
    assert load_grid_config(tmp_path / "g.yaml").what() == GridConfig(search={"c_puct": 1.4}).what()
    for bad, fragment in [
        ({"cpuct": 1.4}, "grid config: unknown search option 'cpuct'; did you mean 'c_puct'?"),
        ({"iterations": 1.5}, "search option iterations takes an integer, got '1.5'"),
        ({"execute": "later"}, "search option execute takes one of plan, first_chunk, got 'later'"),
        ({"gamma": 2}, "gamma must be in (0, 1]"),  # a range, with the grid's preset
        ({"prune_top_k": 5}, "prune_top_k needs expansion=all"),  # a combination
        ([1, 2], "search must map options to values"),
    ]:
        with pytest.raises(ConfigError) as exc:
            GridConfig(search=bad)
        assert fragment in str(exc.value) and "\n" not in str(exc.value)


def test_grid_choices_are_the_layers():
    from vvlaps.grid.config import LIMITS
    from vvlaps.sim.suites import MAX_STEPS

    assert set(LIMITS) == set(MAX_STEPS)


def test_fields_helper_names_checks_and_switches(capsys):
    @dataclasses.dataclass(frozen=True)
    class Example:
        """An example.

        Attributes:
            n_things: how many things, 100%
                of them.
            ratio, fast: shared text.
        """

        n_things: int = dataclasses.field(default=3, metadata={"range": "positive", "flag": "--things"})
        ratio: float = dataclasses.field(default=0.5, metadata={"range": "fraction"})
        fast: bool = False
        label: str = dataclasses.field(default="a", metadata={"help": "a label"})

    p = Parser(prog="example")
    names = add_fields(p, Example)
    assert names == ["n_things", "ratio", "fast", "label"]
    assert from_args(Example, p.parse_args([]), names) == Example()
    got = from_args(Example, p.parse_args(["--things", "7", "--ratio", "1", "--fast", "--label", "b"]), names)
    assert got == Example(7, 1.0, True, "b")
    text = " ".join(p.format_help().split())  # the docstring's entries, continued lines and shared ones too
    assert "--things THINGS how many things, 100% of them (default 3)" in text
    assert "--ratio RATIO shared text (default 0.5)" in text and "--fast shared text" in text
    assert "--label LABEL a label (default a)" in text
    for argv in (["--things", "0"], ["--ratio", "1.5"], ["--n-things", "2"]):
        with pytest.raises(SystemExit) as exc:
            p.parse_args(argv)
        assert exc.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 3  # one line each

    @dataclasses.dataclass
    class On:
        on: bool = True

    with pytest.raises(TypeError, match="must default to False"):
        add_fields(Parser(), On)


def test_startup_stays_light():
    """The flags read their defaults from the config modules: importing those must not import numpy or torch."""
    code = "import sys, vvlaps.cli; vvlaps.cli.build_parser(); print(sorted({'numpy', 'torch'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]"


def test_grid_seeds_take_ranges_as_tasks_do():
    assert GridConfig(seeds="0-2,5").seeds == (0, 1, 2, 5)
    assert GridConfig(seeds=[3, "7"]).seeds == (3, 7)  # YAML lists keep working
    with pytest.raises(ConfigError, match="seed range '4-1' runs backwards; write 1-4"):
        GridConfig(seeds="4-1")
    with pytest.raises(ConfigError, match="seeds must be >= 0"):
        GridConfig(seeds="-1")  # a negative seed, not a range
