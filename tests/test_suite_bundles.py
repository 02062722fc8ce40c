"""Each shipped paper-matched suite bundle (`grid.presets.PAPER_BUNDLES`): what it ships, which suite it was
trained for, and a few steps of it with a 2-iteration V-VLAPS search on the real simulator.

A bundle that is not shipped yet has no case here; `test_every_paper_bundle_is_shipped_or_buildable` keeps the
list honest (each one missing is named with the command that builds it).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from test_errors import assert_one_line_error, vvlaps
from test_planning_cli import _determined_steps
from vvlaps.grid.presets import PAPER_BUNDLES
from vvlaps.policies.registry import BUILDABLE_BUNDLES, shipped_bundles, shipped_checkpoint, trained_suites
from vvlaps.sim.suites import suite_instructions

MAX_BUNDLE_BYTES = 20 * 2**20  # the limit per bundle: the wheel stays installable

SHIPPED = {suite: spec.split(":", 1)[1] for suite, spec in PAPER_BUNDLES.items()}
SHIPPED = {suite: name for suite, name in SHIPPED.items() if name in shipped_bundles()}


def _dir(name: str) -> Path:
    return shipped_checkpoint().parent / f"compact_{name}"


def test_every_paper_bundle_is_shipped_or_buildable():
    for suite, spec in PAPER_BUNDLES.items():
        name = spec.split(":", 1)[1]
        assert name in shipped_bundles() or name in BUILDABLE_BUNDLES, f"{suite}: {name} neither shipped nor buildable"
        if name not in shipped_bundles():
            assert f"scripts/suite_bundle.sh {suite} " in BUILDABLE_BUNDLES[name]


@pytest.mark.parametrize("name", shipped_bundles())
def test_model_cards_rebuild_what_ships(name):
    """A card's rebuild command gives this bundle's architecture (whitened or per-token instructions say so), and
    it is the command `BUILDABLE_BUNDLES` gives."""
    from vvlaps.policies.compact.config import CompactConfig

    card = (_dir(name) / "MODEL_CARD.md").read_text()
    model = CompactConfig.from_json(json.loads((_dir(name) / "config.json").read_text())["model"])
    whiten = "TEXT_NORM=whiten" in card or "--text-norm whiten" in card
    assert whiten == (model.text_norm == "whiten"), f"{name}: the card's rebuild line and config.json disagree"
    tokens = f"TEXT_TOKENS={model.text_tokens}" in card or f"--text-tokens {model.text_tokens}" in card
    assert tokens or (model.text_tokens == 0 and "TEXT_TOKENS=" not in card), f"{name}: text_tokens disagree"
    levels = f"GRIPPER_LEVELS={model.gripper_levels}" in card or f"--gripper-levels {model.gripper_levels}" in card
    assert levels or (model.gripper_levels == 2 and "GRIPPER_LEVELS=" not in card), f"{name}: gripper levels disagree"
    if name in BUILDABLE_BUNDLES:
        assert BUILDABLE_BUNDLES[name] in card


@pytest.mark.parametrize("suite", sorted(SHIPPED))
def test_bundle_layout_size_and_suite(suite):
    root = _dir(SHIPPED[suite])
    size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    assert size <= MAX_BUNDLE_BYTES, f"{root.name} is {size / 2**20:.1f} MB"
    for part in ("model.safetensors", "config.json", "library.npy", "library.json", "MODEL_CARD.md"):
        assert (root / part).is_file(), part
    assert (root / "value_head" / "value_head.safetensors").is_file()
    assert not (root / "optimizer.safetensors").exists(), "training state is not shipped"
    config = json.loads((root / "config.json").read_text())
    # (trained on this suite's instructions only; libero_goal's "turn on the stove" is libero_90's too)
    assert suite in trained_suites(config["instructions"])
    assert set(config["instructions"]) <= set(suite_instructions(suite))
    card = (root / "MODEL_CARD.md").read_text()
    assert "scripts/suite_bundle.sh" in card and "reactive success" in card


def _first_trained_task(name: str, suite: str) -> int:
    """The bundle's first task of ``suite`` (libero_90's is built on its 10 sampled tasks, not on task 0)."""
    known = set(json.loads((_dir(name) / "config.json").read_text())["instructions"])
    return next(t for t, text in enumerate(suite_instructions(suite)) if text in known)


def _run(name: str, suite: str, out: Path, *extra: str, task: int = 0):
    return vvlaps(
        "run",
        "--policy",
        f"compact:{name}",
        "--suite",
        suite,
        "--task",
        str(task),
        "--init-state",
        "0",
        "--planner",
        "vvlaps",
        "--budget",
        "8",
        "--preset",
        "debug",
        "--search",
        "iterations=2",
        "--seed",
        "1",
        "--out",
        str(out),
        *extra,
        env={"OMP_NUM_THREADS": "1"},  # the VLA's float sums, hence the actions, depend on the thread count
    )


@pytest.mark.sim
@pytest.mark.slow
@pytest.mark.parametrize("suite", sorted(SHIPPED))
def test_bundle_searches_its_suite_deterministically(suite, tmp_path):
    """Its own library and value head, found beside it; the same seed gives the same actions while the searches
    end by their iteration count."""
    name = SHIPPED[suite]
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    for out in (a, b):
        proc = _run(name, suite, out, task=_first_trained_task(name, suite))
        assert proc.returncode == 0, proc.stderr
    ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
    assert ra["condition"] == "vvlaps" and ra["suite"] == suite
    d0 = ra["decision_stats"][0]
    assert d0["iterations"] == 2 and not d0["timed_out"], d0
    assert any(k["value_est"] is not None for k in d0["root_children"]), "the shipped value head scored the root"
    n = min(_determined_steps(ra), _determined_steps(rb))
    assert n > 0 and ra["actions"][:n] == rb["actions"][:n], "same seed: the same actions"


@pytest.mark.parametrize("suite", sorted(SHIPPED))
def test_bundle_refuses_another_suite(suite, tmp_path):
    other = "libero_goal" if suite != "libero_goal" else "libero_object"
    proc = _run(SHIPPED[suite], other, tmp_path / "x.json")
    assert_one_line_error(proc, f"was trained for {suite}, not for {other} task 0", "--allow-suite-mismatch")
    assert not (tmp_path / "x.json").exists()


def _model_card(bundle: Path, reports: Path, out: Path):
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[1] / "scripts" / "model_card.py"
    command = "NAME=libero_object_paper PER_TASK=10 scripts/suite_bundle.sh libero_object 37"
    args = [str(bundle), str(reports), "--suite", "libero_object", "--target", "37", "--command", command]
    return subprocess.run([sys.executable, str(script), *args, "--out", str(out)], capture_output=True, text=True)


def test_model_card_is_written_from_the_builds_own_files(tmp_path):
    """`scripts/model_card.py` on the shipped libero_object_paper bundle and its committed build reports: the card
    carries their numbers (the evaluation, the validation choice, the value data), not ones typed in; with a report
    missing it names the file in one line and writes nothing."""
    reports = Path(__file__).resolve().parents[1] / "results" / "bundles" / "libero_object_paper"
    card = tmp_path / "MODEL_CARD.md"
    proc = _model_card(_dir("libero_object_paper"), reports, card)
    assert proc.returncode == 0, proc.stderr
    text = card.read_text()
    ev = json.loads((reports / "eval.json").read_text())
    ok = sum(t["successes"] for t in ev["tasks"])
    assert f"**{ok}/100**" in text and "reactive success" in text and "scripts/suite_bundle.sh libero_object 37" in text
    assert "**500** steps" in text and "**16066 decision rows**" in text
    partial = tmp_path / "partial"
    partial.mkdir()
    (partial / "eval.json").write_text((reports / "eval.json").read_text())
    proc = _model_card(_dir("libero_object_paper"), partial, tmp_path / "none.md")
    err = proc.stderr.strip().splitlines()
    assert proc.returncode != 0 and len(err) == 1 and "choice.json is missing" in err[0], proc.stderr
    assert not (tmp_path / "none.md").exists()
