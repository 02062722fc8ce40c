"""Bad input and a broken environment give one line naming the problem and the fix, exit 2, and no files."""

from __future__ import annotations

import dataclasses
import json
import os
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

from vvlaps.errors import ConfigError, EpisodeFinishedError, StateMismatchError
from vvlaps.sim import EvalProtocol, make_simulator


def vvlaps(*args: str, env: dict[str, str] | None = None, timeout: int = 300, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "vvlaps.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **(env or {})},
        cwd=cwd,
    )


def assert_one_line_error(proc: subprocess.CompletedProcess, *fragments: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ")
    assert "Traceback" not in proc.stderr
    for f in fragments:
        assert f in lines[0]


def test_unknown_suite():
    assert_one_line_error(vvlaps("run", "--suite", "libero_1000"), "unknown suite 'libero_1000'", "libero_object")
    assert_one_line_error(vvlaps("tasks", "--suite", "spatial"), "unknown suite 'spatial'", "libero_spatial")


def test_task_and_init_state_out_of_range(tmp_path):
    out = tmp_path / "r.json"
    assert_one_line_error(vvlaps("run", "--task", "10", "--out", str(out)), "task 10", "valid task ids are 0-9")
    assert_one_line_error(vvlaps("run", "--suite", "libero_90", "--task", "90"), "valid task ids are 0-89")
    assert_one_line_error(
        vvlaps("run", "--init-state", "50", "--out", str(out)), "init state 50", "valid init-state ids are 0-49"
    )
    assert not out.exists()


@pytest.mark.sim
@pytest.mark.parametrize(
    "env",
    [
        {"MUJOCO_GL": "bogus"},
        # A machine whose EGL has no driver: glvnd finds no vendor library.
        {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl", "__EGL_VENDOR_LIBRARY_FILENAMES": "/nonexistent.json"},
    ],
    ids=["unknown-backend", "no-egl-driver"],
)
def test_no_usable_opengl(tmp_path, env):
    video, out = tmp_path / "ep.mp4", tmp_path / "ep.json"
    proc = vvlaps("run", "--video", str(video), "--out", str(out), env=env)
    assert_one_line_error(proc, "MUJOCO_GL=egl PYOPENGL_PLATFORM=egl", "libosmesa6")
    assert not video.exists() and not out.exists()
    assert list(tmp_path.iterdir()) == [], "no temporary files left behind"


@pytest.mark.sim
def test_stepping_a_finished_episode(object_sim):
    sim = object_sim
    short = dataclasses.replace(sim.task, protocol=EvalProtocol(max_steps=6))
    sim.task = short
    try:
        sim.reset(0)
        res = sim.step_chunk(np.zeros((4, 7)))
        assert (res.steps, res.done) == (4, False)
        res = sim.step_chunk(np.zeros((4, 7)))
        assert (res.steps, res.done, res.success) == (2, True, False), "a chunk stops at the step limit"
        with pytest.raises(EpisodeFinishedError, match="reached its step limit \\(6\\); reset or restore"):
            sim.step_chunk(np.zeros((1, 7)))
    finally:
        sim.task = dataclasses.replace(short, protocol=EvalProtocol.for_suite("libero_object"))


@pytest.mark.sim
def test_bad_actions_and_foreign_states(object_sim):
    sim = object_sim
    state = sim.reset(0)
    with pytest.raises(ConfigError, match=r"shape \[k, 7\]"):
        sim.step_chunk(np.zeros((4, 6)))
    with pytest.raises(ConfigError, match="NaN"):
        sim.step_chunk(np.full((4, 7), np.nan))
    other = make_simulator("libero_object", 1)
    with pytest.raises(StateMismatchError, match="libero_object/0 cannot be restored into libero_object/1"):
        other.restore(state)
    with pytest.raises(ConfigError, match="unknown render mode"):
        make_simulator("libero_object", 0, render="pretty")


# ------------------------------------------------------------------ the CLI: every bad input in one line, exit 2
def cli(capsys, *argv: str) -> subprocess.CompletedProcess:
    """`vvlaps ARGV` in this process (what `python -m vvlaps.cli` runs), for the many cases that fail before any
    import of weight: milliseconds instead of a subprocess's start-up. An unexpected exception fails the test."""
    from vvlaps.cli import main

    try:
        rc = main(list(argv))
    except SystemExit as exc:  # argparse's errors
        rc = exc.code
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(list(argv), rc, out, err)


def _tree(root) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


BAD_VALUES = [
    (["run", "--budget", "nan"], ["--budget", "finite number > 0", "'nan'"]),
    (["run", "--budget", "inf", "--planner", "vlaps"], ["--budget", "'inf'"]),
    (["run", "--budget", "-5"], ["--budget", "'-5'"]),
    (["run", "--budget", "0"], ["--budget", "'0'"]),
    (["compare", "--budget", "nan"], ["--budget", "'nan'"]),
    (["run", "--workers", "0"], ["--workers", "integer >= 1"]),
    (["run", "--seed", "-1"], ["--seed", "integer >= 0"]),
    (["run", "--task", "abc"], ["--task", "'abc'"]),
    (["run", "--render", "pretty"], ["invalid choice: 'pretty'"]),
    (["run", "--policy", "expert:noise=abc"], ["bad expert noise 'abc'"]),
    (["experts", "eval", "--episodes", "-1"], ["--episodes", "'-1'"]),
    (["experts", "eval", "--noise", "nan"], ["--noise", "'nan'"]),
    (["eval-policy", "--policy", "expert", "--random-resets", "0"], ["--random-resets", "'0'"]),
    (["demos", "generate", "--per-task", "0"], ["--per-task", "integer >= 1"]),
    (["collect", "--gamma-per-decision", "1.5"], ["--gamma-per-decision", "(0, 1]"]),
    (["collect", "--episodes-per-state", "0"], ["--episodes-per-state"]),
    (["build-library", "--k", "0"], ["--k", "integer >= 1"]),
    (["train-policy", "--lr", "inf"], ["--lr", "'inf'"]),
    (["train-value", "--min-lr-ratio", "2"], ["--min-lr-ratio", "[0, 1]"]),
    (["grid", "--workers", "0"], ["--workers", "integer >= 1"]),
    (["grid", "--preset", "smoke", "--budgets", "30,inf"], ["budgets", "'inf'", "not a finite number"]),
    (["grid", "--preset", "smoke", "--budgets", "nan"], ["budgets", "'nan'"]),
    (["grid", "--preset", "smoke", "--seeds", "-1"], ["seeds must be >= 0"]),
    (["grid", "--preset", "smoke", "--value-head", "libero_object=h,x"], ["bad --value-head"]),
    (["grid", "--preset", "smoke", "--tree-images", "-1"], ["--tree-images"]),
    (["grid", "--preset", "smoke", "--tree-images", "2"], ["tree_images needs trees", "--trees"]),
    (["grid-status", "--db", "x.sqlite", "--errors", "-1"], ["--errors"]),
]


@pytest.mark.parametrize(("argv", "fragments"), BAD_VALUES, ids=[" ".join(a) for a, _ in BAD_VALUES])
def test_bad_numbers_and_choices(tmp_path, monkeypatch, capsys, argv, fragments):
    monkeypatch.chdir(tmp_path)
    extra = {"run": ["--out", "r.json"], "compare": ["--out", "r.json"], "grid": ["--db", "g.sqlite"]}
    assert_one_line_error(cli(capsys, *argv, *extra.get(argv[0], [])), *fragments)
    assert _tree(tmp_path) == []


BAD_IDS = [
    (["experts", "eval", "--tasks", ""], "empty task id list ''"),
    (["experts", "eval", "--tasks", "5-2"], "task id range '5-2' runs backwards"),
    (["experts", "eval", "--init-states", "0,3,0"], "init-state id 0 is listed twice"),
    (["eval-policy", "--policy", "expert", "--init-states", ""], "empty init-state id list"),
    (["eval-policy", "--policy", "expert", "--tasks", "1-x"], "bad task id list '1-x'"),
    (["demos", "generate", "--tasks", "", "--out", "d.hdf5"], "empty task id list"),
    (["collect", "--policy", "expert", "--init-states", "", "--out", "c.h5"], "empty init-state id list"),
    (["grid", "--preset", "smoke", "--tasks", "", "--dry-run"], "empty task id list"),
    (["grid", "--preset", "smoke", "--init-states", "3-1", "--dry-run"], "init-state id range '3-1' runs backwards"),
]


@pytest.mark.parametrize("command", [["experts", "eval"], ["demos", "generate", "--out", "d.hdf5"]])
def test_every_task_needs_an_expert_before_any_episode(tmp_path, monkeypatch, capsys, command):
    """libero_goal_task's task 7 (turn off the stove) has no skill. Only the first task used to be checked, so
    `demos generate` made its parts folder and recorded task 0's demos before dying at task 7."""
    monkeypatch.chdir(tmp_path)
    argv = [*command, "--suite", "libero_goal_task", "--tasks", "0,7"]
    assert_one_line_error(cli(capsys, *argv), "no scripted expert for libero_goal_task/7")
    assert _tree(tmp_path) == []


@pytest.mark.parametrize(("argv", "fragment"), BAD_IDS, ids=[" ".join(a) for a, _ in BAD_IDS])
def test_bad_id_lists(tmp_path, monkeypatch, capsys, argv, fragment):
    """`--tasks ""` used to mean every task, and `5-2` no task at all."""
    monkeypatch.chdir(tmp_path)
    assert_one_line_error(cli(capsys, *argv), fragment)
    assert _tree(tmp_path) == []


@pytest.mark.parametrize(
    ("option", "fragment"),
    [
        ("c_puct=abc", "argument --search: search option c_puct takes a number, got 'abc'"),
        ("c_puct=nan", "argument --search: search option c_puct must be finite, got 'nan'"),
        ("iterations=1.5", "argument --search: search option iterations takes an integer, got '1.5'"),
        ("cpuct=1", "argument --search: bad search option 'cpuct=1'"),
        ("gamma=2", "gamma must be in (0, 1]"),  # a range: checked with the preset
    ],
)
def test_bad_search_options(tmp_path, capsys, option, fragment):
    out = tmp_path / "x.json"
    run = cli(capsys, "run", "--planner", "vlaps", "--budget", "5", "--search", option, "--out", str(out))
    assert_one_line_error(run, fragment)
    grid = cli(capsys, "grid", "--preset", "smoke", "--search", "iterations=5", option, "--db", str(tmp_path / "g.db"))
    assert_one_line_error(grid, fragment)
    assert _tree(tmp_path) == []


# Every command that writes, with {P} where its output goes; {IN} is an existing (empty) input file.
WRITERS = {
    "run --out": ["run", "--out", "{P}"],
    "run --video": ["run", "--video", "{P}"],
    "compare --out": ["compare", "--out", "{P}"],
    "compare --video": ["compare", "--video", "{P}"],
    "run --trees": ["run", "--planner", "vlaps", "--trees", "{P}"],
    "compare --trees": ["compare", "--trees", "{P}"],
    "view --out": ["view", "{IN}", "--out", "{P}"],
    "experts eval": ["experts", "eval", "--out", "{P}"],
    "eval-policy": ["eval-policy", "--policy", "expert", "--out", "{P}"],
    "demos generate": ["demos", "generate", "--out", "{P}"],
    "collect": ["collect", "--out", "{P}"],
    "train-policy": ["train-policy", "--data", "{IN}", "--out", "{P}"],
    "train-value": ["train-value", "--data", "{IN}", "--out", "{P}"],
    "value-report": ["value-report", "--head", "h", "--data", "{IN}", "--out", "{P}"],
    "build-library": ["build-library", "--rollouts", "{IN}", "--out", "{P}"],
    "grid --db": ["grid", "--preset", "smoke", "--db", "{P}"],
    "report --out": ["report", "--db", "{IN}", "--out", "{P}"],
}


@pytest.mark.parametrize("command", list(WRITERS))
def test_unwritable_output_fails_before_any_work(tmp_path, monkeypatch, capsys, command):
    """`run --out /no/such/dir/x.json` used to run the whole episode, then raise FileNotFoundError."""
    (tmp_path / "in.h5").touch()
    argv = [a.format(P=str(tmp_path / "no" / "such" / "x.out"), IN=str(tmp_path / "in.h5")) for a in WRITERS[command]]
    before = _tree(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert_one_line_error(cli(capsys, *argv), "the directory", "does not exist; create it first")
    assert _tree(tmp_path) == before


@pytest.mark.parametrize(
    ("command", "kind", "fragment"),
    [
        ("run --out", "under a file", "is not a directory"),
        ("run --out", "unwritable", "cannot write in /proc"),
        ("run --out", "a directory", "is a directory"),
        ("demos generate", "a directory", "is a directory"),
        ("build-library", "under a file", "is not a directory"),
        ("train-policy", "a file", "is a file, not a directory"),
        ("report --out", "unwritable", "cannot write in /proc"),
        ("grid --db", "unwritable", "cannot write in /proc"),
    ],
)
def test_output_path_kinds(tmp_path, monkeypatch, capsys, command, kind, fragment):
    (tmp_path / "in.h5").touch()
    (tmp_path / "dir").mkdir()
    path = {
        "under a file": tmp_path / "in.h5" / "x.json",
        "unwritable": "/proc/vvlaps-x",  # writable by nobody, root included
        "a directory": tmp_path / "dir",
        "a file": tmp_path / "in.h5",
    }[kind]
    argv = [a.format(P=str(path), IN=str(tmp_path / "in.h5")) for a in WRITERS[command]]
    before = _tree(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert_one_line_error(cli(capsys, *argv), fragment)
    assert _tree(tmp_path) == before and (tmp_path / "in.h5").stat().st_size == 0


def test_grid_db_from_a_config_file_is_checked(tmp_path, capsys):
    cfg = tmp_path / "g.yaml"
    cfg.write_text(f"preset: smoke\ndb: {tmp_path / 'results' / 'g.sqlite'}\n")
    assert_one_line_error(cli(capsys, "grid", "--config", str(cfg)), "--db", "does not exist; create it first")
    assert _tree(tmp_path) == ["g.yaml"]


def test_results_store_that_is_not_one(tmp_path, capsys):
    junk = tmp_path / "junk.sqlite"
    junk.write_text("not a database\n")
    for argv in (["report", "--db", str(junk), "--out", str(tmp_path / "rep")], ["grid-status", "--db", str(junk)]):
        proc = cli(capsys, *argv)
        assert_one_line_error(proc, "junk.sqlite is not a vvlaps results store", "file is not a database")
    assert_one_line_error(cli(capsys, "report", "--db", str(tmp_path / "none.db"), "--out", str(tmp_path / "rep")))
    # Someone else's SQLite file: refused, and left as it was (no vvlaps tables added, journal mode unchanged).
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as db:
        db.execute("CREATE TABLE notes (x)")
    assert_one_line_error(cli(capsys, "grid-status", "--db", str(other)), "an SQLite file but not a vvlaps results")
    with sqlite3.connect(other) as db:
        assert [r[0] for r in db.execute("SELECT name FROM sqlite_master")] == ["notes"]
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    assert _tree(tmp_path) == ["junk.sqlite", "other.sqlite"]


def test_results_store_locked_by_another_process(tmp_path):
    """Exercised on the store itself: through the CLI the wait before sqlite gives up is the store's 60 s."""
    from vvlaps.store import ResultStore

    db = tmp_path / "r.sqlite"
    ResultStore(db).close()
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLD_LOCK, str(db)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(ConfigError) as exc:
            ResultStore(db, timeout_s=0.2)
    finally:
        holder.communicate("", timeout=30)
    msg = str(exc.value)
    assert "\n" not in msg and f"{db} is locked by another process (another grid running on it?)" in msg
    ResultStore(db, timeout_s=0.2).close()  # free again once the other process let go


_HOLD_LOCK = """
import sqlite3, sys
db = sqlite3.connect(sys.argv[1], isolation_level=None)
db.execute("BEGIN EXCLUSIVE")
print("locked", flush=True)
sys.stdin.read()
"""


@pytest.fixture(scope="module")
def misfits(tmp_path_factory):
    """A value head and a library that do not fit the shipped weak policy (readout 768, chunks of 4), and a head and a
    library whose metadata is not JSON."""
    from vvlaps.search.library import ChunkLibrary
    from vvlaps.value import ValueHead, save_value_head

    root = tmp_path_factory.mktemp("misfits")
    save_value_head(root / "head16", ValueHead(16, 8))
    ChunkLibrary(np.zeros((5, 3, 7))).save(root / "lib3.npy")
    save_value_head(root / "junk_head", ValueHead(768, 8))
    ChunkLibrary(np.zeros((5, 4, 7))).save(root / "junk_lib.npy")
    for meta in (root / "junk_head" / "value_head.json", root / "junk_lib.json"):
        meta.write_text("{truncated")
    return root


MISFITS = {
    "run-value": (["run", "--planner", "vvlaps", "--value", "{R}/head16"], "the value head reads 16-d readouts"),
    "run-library": (
        ["run", "--planner", "vlaps", "--library", "{R}/lib3.npy"],
        "chunks have 3 actions, the policy emits 4",
    ),
    "run-leaf-eval": (
        ["run", "--planner", "vlaps", "--search", "leaf_eval=value"],
        "leaf_eval=value need(s) a value head",
    ),
    "compare-library": (["compare", "--library", "{R}/lib3.npy"], "library chunks have 3 actions"),
    "compare-value": (["compare", "--value", "{R}/head16"], "the value head reads 16-d readouts"),
    "grid-library": (
        ["grid", "--conditions", "vlaps", "--library", "{R}/lib3.npy", "--db", "{R}/g.sqlite"],
        "chunks have 3",
    ),
    "grid-vlaps-value-options": (
        ["grid", "--conditions", "vla,vlaps", "--search-preset", "truncated", "--db", "{R}/g.sqlite"],
        "leaf_eval=truncated need(s) a value head",
    ),
    "head-json": (["run", "--planner", "vvlaps", "--value", "{R}/junk_head"], "is not a vvlaps value head (not a JSON"),
    "library-json": (
        ["compare", "--library", "{R}/junk_lib.npy"],
        "junk_lib.json (the library's metadata) is not JSON",
    ),
}


@pytest.mark.slow  # a model load (and torch) in a subprocess
@pytest.mark.parametrize(("argv", "fragment"), list(MISFITS.values()), ids=list(MISFITS))
def test_bad_value_head_or_library_fails_before_any_env(tmp_path, misfits, argv, fragment):
    """With no usable OpenGL the first env would fail: the misfit's error comes first, so none was built."""
    argv = [a.format(R=misfits) for a in argv]
    budget = ["--budgets", "5", "--tasks", "0", "--init-states", "0"] if argv[0] == "grid" else ["--budget", "5"]
    out = [] if argv[0] == "grid" else ["--out", str(tmp_path / "x.json"), "--video", str(tmp_path / "x.mp4")]
    proc = vvlaps(*argv, "--policy", "compact:libero_object_weak", *budget, *out, env={"MUJOCO_GL": "bogus"})
    assert_one_line_error(proc, fragment)
    assert _tree(tmp_path) == [] and not (misfits / "g.sqlite").exists()


SUITE_MISMATCH = {
    "run": ["run", "--planner", "vlaps", "--budget", "5", "--task", "3"],
    "compare": ["compare", "--budget", "5", "--task", "3", "--out", "{T}/c.json"],
    "eval-policy": ["eval-policy", "--tasks", "1-3"],
    "collect": ["collect", "--tasks", "3", "--out", "{T}/v.h5"],
    "grid": ["grid", "--conditions", "vla", "--tasks", "3", "--init-states", "0", "--db", "{T}/g.sqlite"],
}


@pytest.mark.slow  # a model load (and torch) in a subprocess
@pytest.mark.parametrize("argv", list(SUITE_MISMATCH.values()), ids=list(SUITE_MISMATCH))
def test_a_bundle_on_another_suite_is_refused_unless_allowed(tmp_path, argv):
    """libero_object's bundle on libero_goal task 3: one line naming both suites and the flag, before any env (no
    OpenGL here); with --allow-suite-mismatch the check passes and the first env is what fails."""
    argv = [a.format(T=tmp_path) for a in argv]
    common = ["--policy", "compact:libero_object_weak"]
    suite = ["--suites", "libero_goal"] if argv[0] == "grid" else ["--suite", "libero_goal"]
    proc = vvlaps(*argv, *common, *suite, env={"MUJOCO_GL": "bogus"})
    assert_one_line_error(proc, "was trained for libero_object, not for libero_goal task", "--allow-suite-mismatch")
    task = "1 ('put the bowl on the stove')" if argv[0] == "eval-policy" else "3 ('open the top drawer and put"
    assert f"libero_goal task {task}" in proc.stderr
    assert _tree(tmp_path) == []
    extra = ["--dry-run"] if argv[0] == "grid" else []  # else: the first env build fails (no OpenGL), after the check
    allowed = vvlaps(*argv, *common, *suite, "--allow-suite-mismatch", *extra, env={"MUJOCO_GL": "bogus"})
    assert "was trained for" not in allowed.stderr and (allowed.returncode == 0) == (argv[0] == "grid")


@pytest.mark.slow  # a model load (and torch) in a subprocess
def test_value_report_writes_nothing_on_bad_inputs(tmp_path, misfits):
    from test_value import _synthetic

    data = _synthetic(tmp_path, n_episodes=12, d=16)
    junk = tmp_path / "search.json"
    junk.write_text("{not json")
    out = tmp_path / "report"
    base = ["value-report", "--data", str(data), "--out", str(out)]
    proc = vvlaps(*base, "--head", str(misfits / "head16"), "--searches", str(junk))
    assert_one_line_error(proc, "search.json is not a JSON episode record")
    from vvlaps.value import ValueHead, save_value_head

    save_value_head(tmp_path / "head8", ValueHead(8, 4))
    assert_one_line_error(vvlaps(*base, "--head", str(tmp_path / "head8")), "reads [B, 8] readouts, got [")
    assert not out.exists()


@pytest.mark.slow  # a model load (and torch) in a subprocess
def test_train_value_passes_its_seeds_to_the_preparation(tmp_path):
    """--balance-seed / --split-seed reach `prepare`: the recorded split is the one those seeds give."""
    from test_value import _synthetic
    from vvlaps.value.dataset import load_value_data, prepare
    from vvlaps.value.train import ValueTrainConfig, train_value_head

    data = _synthetic(tmp_path, n_episodes=60, d=16)
    head = tmp_path / "head"
    seeds = ["--balance-seed", "3", "--split-seed", "7"]
    proc = vvlaps("train-value", "--data", str(data), "--out", str(head), "--epochs", "0", "--hidden", "8", *seeds)
    assert proc.returncode == 0, proc.stderr
    rec = json.loads((head / "value_head.json").read_text())["training"]
    assert (rec["train_config"]["balance_seed"], rec["train_config"]["split_seed"]) == (3, 7)
    raw = load_value_data(data)
    cfg = ValueTrainConfig(hidden=8, epochs=0, balance_seed=3, split_seed=7)
    _, expected = train_value_head(prepare(raw, 3, 7), cfg, progress=False)
    _, default = train_value_head(prepare(raw), ValueTrainConfig(hidden=8, epochs=0), progress=False)
    assert rec["val_mse_constant"] == pytest.approx(expected["val_mse_constant"], rel=1e-9)
    assert rec["val_mse_constant"] != pytest.approx(default["val_mse_constant"], rel=1e-6), "another split"


def test_cli_defaults_are_the_layers(tmp_path):
    """The flags whose defaults the layers also hold: one value, checked here rather than imported at startup."""
    import inspect

    from vvlaps.cli import build_parser
    from vvlaps.data.rollouts import DEFAULT_NOISE, collect_rollouts
    from vvlaps.value.dataset import BALANCE_SEED, SPLIT_SEED

    p = build_parser()
    tv = p.parse_args(["train-value", "--data", "d.h5", "--out", str(tmp_path / "h")])
    assert (tv.balance_seed, tv.split_seed) == (BALANCE_SEED, SPLIT_SEED)
    co = p.parse_args(["collect", "--out", str(tmp_path / "c.h5")])
    assert co.gamma_per_decision == inspect.signature(collect_rollouts).parameters["gamma"].default
    assert co.noise == DEFAULT_NOISE
    old = p.parse_args(["collect", "--gamma", "0.9", "--out", str(tmp_path / "c.h5")])
    assert old.gamma_per_decision == 0.9, "the old flag name still works"
    both = p.parse_args(["run", "--search", "prune_top_k=5", "expansion=all"])  # valid together, not one by one
    assert both.search == ["prune_top_k=5", "expansion=all"]
    assert _tree(tmp_path) == []


def test_a_paper_bundle_not_built_yet_names_its_build_command(tmp_path, monkeypatch, capsys):
    """`paper-cpu` names one bundle per suite; one not installed gives one line with the command that builds it,
    and nothing is written (with no bundle shipped at all, so that the test holds once they ship)."""
    from vvlaps.policies import registry

    empty = tmp_path / "assets"
    empty.mkdir()
    monkeypatch.setattr(registry, "shipped_checkpoint", lambda name="compact_libero_object": empty / name)
    db = tmp_path / "g.sqlite"
    proc = cli(capsys, "grid", "--preset", "paper-cpu", "--db", str(db), "--no-live")
    assert proc.returncode == 2
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "no compact_libero_object_paper bundle is installed" in err[0], err
    assert "suite_bundle.sh libero_object 37" in err[0]
    assert not db.exists()
    proc = cli(capsys, "run", "--policy", "compact:libero_90", "--suite", "libero_90", "--task", "1")
    assert proc.returncode == 2 and "scripts/suite_bundle.sh libero_90 57" in proc.stderr


def test_grid_import_checks_every_file_before_it_writes(tmp_path):
    """A file that is not gzip, one without our header, and one with a broken episode line each stop the import
    in one line, and a good file listed before the bad one is not half-imported: no store appears."""
    import gzip

    db = tmp_path / "merged.sqlite"
    junk = tmp_path / "junk.jsonl.gz"
    junk.write_bytes(b"not gzip at all")
    assert_one_line_error(vvlaps("grid-import", "--db", str(db), str(junk)), "is not a `vvlaps grid-export` file")
    other = tmp_path / "other.jsonl.gz"
    with gzip.open(other, "wt") as f:
        f.write('{"rows": []}\n')
    assert_one_line_error(vvlaps("grid-import", "--db", str(db), str(other)), "no vvlaps-grid-export/1 header")
    header = {"format": "vvlaps-grid-export/1", "configs": [{"config_hash": "h", "resolved": {"grid": {"name": "g"}}}]}
    good, bad = tmp_path / "good.jsonl.gz", tmp_path / "bad.jsonl.gz"
    with gzip.open(good, "wt") as f:
        f.write(json.dumps(header) + "\n")
    with gzip.open(bad, "wt") as f:
        f.write(json.dumps(header) + "\n" + json.dumps({"episode_key": "k", "success": True}) + "\n")
    proc = vvlaps("grid-import", "--db", str(db), str(good), str(bad))
    assert_one_line_error(proc, "bad.jsonl.gz line 2: episode without config_hash, settings_hash, condition")
    assert not db.exists()
    missing = vvlaps("grid-export", "--db", str(tmp_path / "none.sqlite"), "--out", str(tmp_path / "x.jsonl.gz"))
    assert_one_line_error(missing, "no file at")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in (bad, good, junk, other))
