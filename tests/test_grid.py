"""The evaluation grid end to end: real simulator, a real (tiny, untrained) compact VLA, the public chunk library,
a value head trained by `vvlaps train-value`, real processes (the grid CLI in subprocesses) and a real local Ray.

Episodes are kept short with ``--max-steps`` (a smoke-test override of the protocol) and short budgets.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import make_tiny_policy
from vvlaps.cli import build_parser, main
from vvlaps.search.record import load_tree

# The grid's own tests: its runs build envs in worker processes; the config-only one shares their artifacts.
pytestmark = pytest.mark.sim

LIBRARY = "vlaps-public"  # shipped in the package
CONDS = ("vla", "vlaps", "vvlaps")
SECTIONS = (
    "Success by suite, condition and budget",
    "Paired comparisons: the same episodes under two conditions",
    "Per-task success",
    "Failure modes",
    "Search statistics and time split",
    "Value-head datasets",
    "Episode videos",
    "Search trees",
    "Provenance",
)
FIGURES = ("success_vs_budget.png", "search_depth.png", "time_split.png", "root_children.png")


@dataclass(frozen=True)
class Artifacts:
    policy: Path
    value_head: Path
    collect: Path
    value_rows: int


def _write_collect_file(path: Path, readout_dim: int = 24, episodes: int = 12, seed: int = 0) -> int:
    """A `vvlaps collect` file (the layout of vvlaps.data.rollouts.merge_rollouts) of made-up readouts."""
    from vvlaps.data.rollouts import FORMAT

    rng = np.random.default_rng(seed)
    cols: dict[str, list[np.ndarray]] = {
        k: [] for k in ("readouts", "G", "step", "steps_to_end", "task", "init_state", "episode", "success")
    }
    for e in range(episodes):
        n, ok = int(rng.integers(5, 15)), bool(e % 3 == 0)
        t = np.arange(n)
        for k, v in (
            ("readouts", rng.normal(size=(n, readout_dim)).astype(np.float32)),
            ("G", 0.99 ** (n - 1 - t) if ok else np.zeros(n)),
            ("step", t),
            ("steps_to_end", n - 1 - t),
            ("task", np.full(n, e % 2)),
            ("init_state", np.full(n, (e % 4) * 3)),
            ("episode", np.full(n, e)),
            ("success", np.full(n, ok)),
        ):
            cols[k].append(v)
    with h5py.File(path, "w") as f:
        for k, v in cols.items():
            f.create_dataset(k, data=np.concatenate(v))
        f.attrs["format"] = FORMAT
        f.attrs["suite"] = "libero_object"
        f.attrs["gamma"] = 0.99
    return int(sum(len(v) for v in cols["G"]))


@pytest.fixture(scope="module")
def art(tmp_path_factory) -> Artifacts:
    from vvlaps.policies.compact import save_checkpoint
    from vvlaps.sim.suites import list_tasks

    root = tmp_path_factory.mktemp("grid_art")
    policy = make_tiny_policy([t.instruction for t in list_tasks("libero_object")])
    save_checkpoint(root / "policy", policy.ckpt)
    rows = _write_collect_file(root / "rollouts.hdf5")
    args = ["train-value", "--data", str(root / "rollouts.hdf5"), "--out", str(root / "value")]
    assert main([*args, "--hidden", "16", "--epochs", "2"]) == 0
    return Artifacts(root / "policy", root / "value", root / "rollouts.hdf5", rows)


def _grid_args(db: Path, art: Artifacts, *extra: str) -> list[str]:
    return [
        "grid",
        "--db",
        str(db),
        "--policy",
        f"compact:{art.policy}",
        "--library",
        str(LIBRARY),
        "--value-head",
        str(art.value_head),
        "--suites",
        "libero_object",
        "--workers",
        "2",
        "--no-live",
        "--progress-every",
        "2",
        *extra,
    ]


def _cli(args: list[str]) -> list[str]:
    return [sys.executable, "-m", "vvlaps.cli", *args]


def _plan(args: list[str]):
    """The plan exactly as the CLI builds it from these arguments."""
    from vvlaps.cli.grid import _grid_config
    from vvlaps.grid.driver import GridPlan

    return GridPlan.build(_grid_config(build_parser().parse_args(args)))


def _sql(db: Path, query: str) -> list[tuple]:
    with sqlite3.connect(db, timeout=30) as con:
        return con.execute(query).fetchall()


def _count(db: Path) -> int:
    try:
        return _sql(db, "SELECT COUNT(*) FROM episodes")[0][0]
    except sqlite3.OperationalError:  # not created yet
        return 0


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            kids = [int(k) for k in Path(f"/proc/{p}/task/{p}/children").read_text().split()]
        except OSError:
            kids = []
        out += kids
        todo += kids
    return out


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"  # a zombie has exited
    except (OSError, IndexError):
        return False


@pytest.mark.slow
def test_sigkill_mid_run_then_resume_loses_only_in_flight_episodes(art, tmp_path):
    db = tmp_path / "kill.sqlite"
    args = _grid_args(db, art, "--conditions", "vla", "--tasks", "0", "--init-states", "0-9", "--max-steps", "20")
    plan_keys = [j.key for j in _plan(args).jobs]
    assert len(plan_keys) == 10
    with open(tmp_path / "run1.log", "w") as log:
        proc = subprocess.Popen(_cli(args), stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 240
        while _count(db) < 2:
            assert proc.poll() is None, (tmp_path / "run1.log").read_text()[-3000:]
            assert time.monotonic() < deadline, "the grid stored no 2 episodes in 4 minutes"
            time.sleep(0.2)
        workers = [p for p in _descendants(proc.pid) if _running(p)]
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    before = {k: (h, w) for k, h, w in _sql(db, "SELECT episode_key, actions_hash, written_at FROM episodes")}
    assert 2 <= len(before) < 10, "the kill must land mid-run"
    assert _sql(db, "PRAGMA integrity_check") == [("ok",)]
    # The orphaned workers notice the driver's death and exit (they would otherwise compete with the resume).
    deadline = time.monotonic() + 15
    while any(_running(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert workers and not any(_running(p) for p in workers)
    # Jobs start in plan order, at most 2 (the workers) at a time: only the in-flight ones may be missing below
    # the last stored episode.
    idx = sorted(plan_keys.index(k) for k in before)
    assert (idx[-1] + 1) - len(idx) <= 2

    res = subprocess.run(_cli(args), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"{10 - len(before)} episodes stored this run, {len(before)} were already stored, 0 failed" in res.stdout
    keys = [k for (k,) in _sql(db, "SELECT episode_key FROM episodes")]
    assert sorted(keys) == sorted(plan_keys)  # nothing lost, nothing duplicated
    assert _sql(db, "SELECT COUNT(DISTINCT episode_key), COUNT(*) FROM episodes") == [(10, 10)]
    after = {k: (h, w) for k, h, w in _sql(db, "SELECT episode_key, actions_hash, written_at FROM episodes")}
    assert all(after[k] == v for k, v in before.items())  # the rows stored before the kill were not rewritten
    assert _sql(db, "PRAGMA integrity_check") == [("ok",)]
    assert [s for (s,) in _sql(db, "SELECT status FROM runs ORDER BY run_id")] == ["lost", "finished"]


@pytest.mark.slow
def test_three_condition_grid_then_report_with_every_section(art, tmp_path, capsys):
    from vvlaps.report.aggregate import fmt_rate
    from vvlaps.store import ResultStore, decode_actions

    db, out = tmp_path / "grid.sqlite", tmp_path / "report"
    args = _grid_args(
        db,
        art,
        "--conditions",
        "vla,vlaps,vvlaps",
        "--tasks",
        "0-1",
        "--init-states",
        "0-1",
        "--budgets",
        "4",
        "--max-steps",
        "12",
        "--search-preset",
        "debug",
        "--videos",
        "--trees",
        "--tree-images",
        "2",
    )
    res = subprocess.run(_cli(args), capture_output=True, text=True, timeout=400)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "12/12 done" in res.stderr and "success so far" in res.stderr  # the progress view's last table
    assert "12 episodes stored this run, 0 were already stored, 0 failed" in res.stdout

    with ResultStore(db) as store:
        rows = store.episodes(with_actions=True)
        configs = store.configs()
        assert (
            store.add_episode(
                {k: v for k, v in rows[0].items()} | {"decision_stats": "[]", "packages": "{}", "machine": "{}"}
            )
            is False
        )
    assert len(rows) == 12 and _count(db) == 12
    assert sorted((r["condition"], r["budget_s"]) for r in rows) == sorted(
        [("vla", None)] * 4 + [("vlaps", 4.0)] * 4 + [("vvlaps", 4.0)] * 4
    )
    (cfg,) = configs
    assert cfg["resolved"]["tasks"] == {"libero_object": [0, 1]} and cfg["resolved"]["search"]["iterations"] == 20
    for r in rows:
        assert r["config_hash"] == cfg["config_hash"] and r["git_revision"] and r["host"] and r["seed"] == 0
        assert "numpy" in r["packages"] and "platform" in r["machine"] and r["machine"]["policy_warmup_s"] >= 0
        assert len(decode_actions(r["actions"])) <= r["steps"] <= 12
        assert Path(r["video"]).is_file()
        if r["condition"] != "vla":  # the budget is the search's, not the env build's (see grid/worker.py)
            assert r["decisions"] >= 1 and r["decision_stats"][0]["time"]["wall"] > 0
        # One tree record per decision of each planned episode, beside the store (none for the VLA).
        folder = tmp_path / "grid_trees" / r["episode_key"]
        files = sorted(folder.glob("decision_*.json.gz"))
        assert len(files) == (r["decisions"] if r["condition"] != "vla" else 0)
        for tree in files[:1]:  # --tree-images 2: the root and its first child, and that child's chunk path
            rec = load_tree(tree)
            assert sorted(rec["thumbnails"]) == ["0", "1"] and list(rec["ee_paths"]) == ["1"]

    assert main(["grid-status", "--db", str(db)]) == 0
    status = capsys.readouterr().out
    assert "12/12 done" in status and status.count("4/4") == 3 and "finished" in status

    assert main(["report", "--db", str(db), "--out", str(out), "--value-data", str(art.collect)]) == 0
    md, page = (out / "report.md").read_text(), (out / "report.html").read_text()
    summary = json.loads((out / "summary.json").read_text())
    for title in SECTIONS:
        assert f"## {title}" in md and f">{title}</h2>" in page
    for fig in FIGURES:
        data = (out / fig).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
        assert f"]({fig})" in md and f'<img src="{fig}"' in page
    for cond, label in (("vla", "VLA"), ("vlaps", "VLAPS 4 s"), ("vvlaps", "V-VLAPS 4 s")):
        crs = [r for r in rows if r["condition"] == cond]
        cell = fmt_rate(sum(r["success"] for r in crs), len(crs))
        assert label in md and cell in md.split("## Per-task")[0]  # the success table's numbers
        fails = [r for r in crs if not r["success"]]
        rlt = sum(r["root_level_timeout"] for r in fails)
        assert f"| **all suites** | **{label}** | **4** | **{len(fails)}** | **{rlt}** |" in md
        (cell_json,) = [c for c in summary["cells"] if c["condition"] == cond]  # the same numbers as JSON
        assert (cell_json["episodes"], cell_json["failures"], cell_json["root_level_timeouts"]) == (4, len(fails), rlt)
        assert len(cell_json["failed_episodes"]) == len(fails) and (cell_json["budget_s"] is None) == (cond == "vla")
    won = {c: {(r["task_id"], r["init_state"]): r["success"] for r in rows if r["condition"] == c} for c in CONDS}
    (pair,) = [p for p in summary["paired"] if (p["a"], p["b"]) == ("vlaps", "vvlaps")]  # the same episodes, paired
    assert pair["pairs"] == 4 and pair["only_b"] == sum(won["vvlaps"][k] and not won["vlaps"][k] for k in won["vlaps"])
    assert "| **average** |" in md and "Wilson" in md
    for task in ("pick up the alphabet soup and place it in the basket", "pick up the cream cheese"):
        assert task in md
    assert (
        "| head value | libero_object | " in md and f"| data rollouts.hdf5 | libero_object | {art.value_rows} |" in md
    )
    links = re.findall(r"\]\(([^)]+\.mp4)\)", md)
    assert len(links) == 12 and all((out / link).resolve().is_file() for link in links)
    assert (
        page.count('.mp4">') == 12
        and page.count("<table>") == sum(ln.startswith("|---") for ln in md.splitlines()) == 10
    )
    assert cfg["config_hash"] in md and "not the LIBERO protocol" in md  # provenance flags --max-steps

    from vvlaps.value.report import spread_from_records

    spread = spread_from_records([db])  # value-report --searches reads a grid's store too: V-VLAPS rows only
    roots = [
        d["value_spread"]["root"]
        for r in rows
        if r["condition"] == "vvlaps"
        for d in r["decision_stats"]
        if (d.get("value_spread") or {}).get("root") is not None
    ]
    assert roots and spread["root"]["n"] == len(roots) and spread["root"]["max"] == pytest.approx(max(roots))

    # `vvlaps value-compare` reads the same store: the V-VLAPS rows' success and root spread
    spec = tmp_path / "heads.json"
    variant = {"name": "tiny", "head": str(art.value_head), "heldout": str(art.collect), "db": str(db)}
    spec.write_text(json.dumps({"variants": [variant, variant | {"name": "other budget", "budget": 9.0}]}))
    assert main(["value-compare", "--spec", str(spec), "--out", str(tmp_path / "cmp")]) == 0
    row, other = json.loads((tmp_path / "cmp" / "value_heads.json").read_text())["variants"]
    assert other["planned"]["episodes"] == 0, "only the episodes at the variant's budget"
    vv = [r for r in rows if r["condition"] == "vvlaps"]
    assert row["planned"]["episodes"] == 4 and row["planned"]["successes"] == sum(r["success"] for r in vv)
    assert row["planned"]["root_spread_mean"] == pytest.approx(np.mean(roots))
    assert "| tiny | mse | rebalance | last |" in (tmp_path / "cmp" / "value_heads.md").read_text()

    # A grid run in pieces is carried as export files and merged back: the same rows, the same table.
    a, b, merged = tmp_path / "a.jsonl.gz", tmp_path / "b.sqlite", tmp_path / "merged.sqlite"
    assert main(["grid-export", "--db", str(db), "--out", str(a)]) == 0
    one = tmp_path / "one_suite.jsonl.gz"
    assert main(["grid-export", "--db", str(db), "--out", str(one), "--suites", rows[0]["suite"]]) == 0
    assert f"exported {len(rows)} episodes" in capsys.readouterr().out  # every row of this one-suite grid
    none = tmp_path / "none.jsonl.gz"
    assert main(["grid-export", "--db", str(db), "--out", str(none), "--suites", "libero_10"]) == 2
    assert "holds no episodes of libero_10; check --suites" in capsys.readouterr().err and not none.exists()
    with ResultStore(b) as half:  # the other half of a grid, as a second machine would hold it
        half.put_config(cfg["config_hash"], cfg["resolved"])
        for r in store_rows(db)[6:]:
            half.add_episode(r)
    assert main(["grid-export", "--db", str(b), "--out", str(tmp_path / "b.jsonl.gz")]) == 0
    assert main(["grid-import", "--db", str(merged), str(a), str(tmp_path / "b.jsonl.gz")]) == 0
    assert "12 episodes added, 6 already there" in capsys.readouterr().out
    keep = [c for c in rows[0] if c != "written_at"]
    with ResultStore(merged) as store:
        again = store.episodes(with_actions=True)
        assert [c["config_hash"] for c in store.configs()] == [cfg["config_hash"]]
    assert [{c: r[c] for c in keep} for r in again] == [{c: r[c] for c in keep} for r in rows]
    assert main(["report", "--db", str(merged), "--out", str(tmp_path / "report2")]) == 0
    cells = json.loads((tmp_path / "report2" / "summary.json").read_text())["cells"]
    assert cells == summary["cells"]


def store_rows(db: Path) -> list[dict]:
    """A store's rows as the driver hands them to `ResultStore.add_episode` (JSON columns as text)."""
    from vvlaps.store import ResultStore
    from vvlaps.store.results import JSON_COLUMNS

    with ResultStore(db) as store:
        rows = store.episodes(with_actions=True)
    for r in rows:
        for k in JSON_COLUMNS:
            r[k] = json.dumps(r[k])
    return rows


@pytest.mark.slow
def test_failed_episodes_are_recorded_retried_and_run_by_the_next_invocation(art, tmp_path, capsys):
    db = tmp_path / "fail.sqlite"
    args = _grid_args(
        db, art, "--conditions", "vla", "--tasks", "0", "--init-states", "0-1", "--max-steps", "8", "--retries", "1"
    )
    # A node without a usable OpenGL: the driver plans fine (it builds no simulator), every worker fails.
    broken = {**os.environ, "MUJOCO_GL": "no-such-gl"}
    res = subprocess.run(_cli(args), capture_output=True, text=True, timeout=300, env=broken)
    assert res.returncode == 1, res.stderr[-3000:]
    assert res.stderr.count("] retry: vla") == 2 and res.stderr.count("] failed: vla") == 2
    assert "0 episodes stored this run, 0 were already stored, 2 failed" in res.stdout
    assert _count(db) == 0 and _sql(db, "SELECT COUNT(*) FROM errors") == [(2,)]
    assert all("MUJOCO_GL" in e for (e,) in _sql(db, "SELECT error FROM errors"))
    assert main(["grid-status", "--db", str(db)]) == 0
    status = capsys.readouterr().out
    assert "0/2 done" in status and "2 failed" in status and status.count("failed: vla libero_object/0") == 2

    res = subprocess.run(_cli(args), capture_output=True, text=True, timeout=300)  # a working GL
    assert res.returncode == 0, res.stderr[-3000:]
    assert "2 episodes stored this run, 0 were already stored, 0 failed" in res.stdout
    assert main(["grid-status", "--db", str(db)]) == 0
    status = capsys.readouterr().out
    assert "2/2 done" in status and "failed: vla" not in status  # errors fixed by a later run are not shown


@pytest.mark.slow
def test_seeded_grid_gives_the_same_rows_on_local_and_ray(art, tmp_path):
    if importlib.util.find_spec("ray") is None:
        pytest.fail("Ray is not installed: pip install -e '.[ray]' (this test must run, not skip)")
    common = [
        "--conditions",
        "vla,vlaps,vvlaps",
        "--tasks",
        "0",
        "--init-states",
        "0",
        "--seeds",
        "0,1",
        "--budgets",
        "300",
        "--max-steps",
        "12",
        "--search-preset",
        "debug",
        "--search",
        "iterations=3",
        "rollout_steps=8",
        "--threads",
        "1",
    ]  # searches end by iterations, never by the clock, on one torch thread per worker: deterministic
    rows = {}
    # Without --address the grid must start a private Ray, even where the environment names a cluster (here a
    # dead one): joining a stranger's cluster, or failing to, would be a surprise.
    env = {**os.environ, "RAY_ADDRESS": "127.0.0.1:1"}
    for backend in ("local", "ray"):
        db = tmp_path / f"{backend}.sqlite"
        res = subprocess.run(
            _cli(_grid_args(db, art, *common, "--backend", backend)),
            capture_output=True,
            text=True,
            timeout=400,
            env=env,
        )
        assert res.returncode == 0, res.stderr[-3000:]
        got = _sql(
            db,
            "SELECT episode_key, condition, success, steps, decisions, iterations, actions_hash, "
            "backend, config_hash FROM episodes ORDER BY episode_key",
        )
        assert {r[7] for r in got} == {backend} and len(got) == 6
        rows[backend] = [r[:7] + r[8:] for r in got]
    assert rows["local"] == rows["ray"]
    assert {r[1] for r in rows["ray"]} == {"vla", "vlaps", "vvlaps"}
    assert all(r[5] > 0 for r in rows["ray"] if r[1] != "vla")  # the planned rows really searched


def test_paper_preset_yaml_and_the_missing_ray_message(art, tmp_path, monkeypatch, capsys):
    from vvlaps.grid.config import load_grid_config, select_tasks

    (tmp_path / "grid.yaml").write_text(
        f"preset: paper\npolicy: compact:{art.policy}\nlibrary: {LIBRARY}\nvalue_head: {art.value_head}\n"
        "search:\n  c_puct: 1.4\nallow_suite_mismatch: true\n"  # one libero_object policy on all five suites
    )
    cfg = load_grid_config(tmp_path / "grid.yaml")
    assert cfg.budgets == (600.0, 1800.0) and cfg.suite_tasks == {"libero_90": {"sample": 10, "seed": 0}}
    plan = _plan(["grid", "--config", str(tmp_path / "grid.yaml"), "--db", str(tmp_path / "p.sqlite")])
    assert len(plan.jobs) == 5 * 10 * 10 * (1 + 2 * 2)  # VLA once, the planners at both budgets
    assert len({j.key for j in plan.jobs}) == len(plan.jobs)
    l90 = plan.resolved["tasks"]["libero_90"]
    assert l90 == select_tasks({"sample": 10, "seed": 0}, 90) and len(set(l90)) == 10 and l90 == sorted(l90)
    assert plan.resolved["search"]["c_puct"] == 1.4
    # VLA episodes do not depend on search options: changing one re-keys only the planned episodes.
    other = _plan(["grid", "--config", str(tmp_path / "grid.yaml"), "--search", "c_puct=1.0"])
    same = {j.key for j in plan.jobs} & {j.key for j in other.jobs}
    assert same == {j.key for j in plan.jobs if j.condition == "vla"}

    out = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys, vvlaps.cli, vvlaps.cli.grid, vvlaps.grid.backends; print('ray' in sys.modules)",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.stdout.strip() == "False"  # Ray is imported only for --backend ray
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    assert main(_grid_args(tmp_path / "r.sqlite", art, "--backend", "ray")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'vvlaps[ray]'" in err[0]
    assert not (tmp_path / "r.sqlite").exists()


def test_paper_cpu_preset_plans_one_bundle_per_suite():
    """`paper-cpu`: 5 suites x 10 tasks (libero_90's sample) x 5 init states x (VLA + 3 planners at 60 s), each
    suite under its own bundle (here all five replaced by one, as the bundles need not be installed)."""
    from vvlaps.grid.config import select_tasks
    from vvlaps.grid.presets import PAPER_BUNDLES, get_grid_preset

    preset = get_grid_preset("paper-cpu")
    assert preset.policy == PAPER_BUNDLES and set(PAPER_BUNDLES) == set(preset.suites)
    one = ",".join(f"{s}=compact:libero_object_weak" for s in preset.suites)
    plan = _plan(["grid", "--preset", "paper-cpu", "--policy", one, "--allow-suite-mismatch"])
    assert len(plan.jobs) == 5 * 10 * 5 * 4 and {j.budget_s for j in plan.jobs} == {None, 60.0}
    assert plan.resolved["tasks"]["libero_90"] == select_tasks({"sample": 10, "seed": 0}, 90)
    assert {j.condition for j in plan.jobs} == {"vla", "vlaps", "vvlaps", "vvlaps-plus"}


def test_one_policy_per_suite(art, tmp_path, capsys):
    """``--policy suite=SPEC,...``: each suite's episodes run that suite's policy; a spec given for every suite and
    the same spec per suite give the same episode keys; a mapping must name every suite and only real ones."""
    import shutil

    other = tmp_path / "other_policy"
    shutil.copytree(art.policy, other)
    (other / "config.json").write_text(
        (other / "config.json").read_text().replace('"format"', '"note": 1, "format"', 1)
    )
    base = ["grid", "--conditions", "vla,vlaps", "--budgets", "5", "--tasks", "0", "--init-states", "0", "--library"]
    base += [LIBRARY, "--suites", "libero_object,libero_spatial", "--allow-suite-mismatch"]
    one = _plan([*base, "--policy", f"compact:{art.policy}"])
    same = _plan([*base, "--policy", f"libero_object=compact:{art.policy},libero_spatial=compact:{art.policy}"])
    mixed = _plan([*base, "--policy", f"libero_object=compact:{art.policy},libero_spatial=compact:{other}"])
    assert [j.key for j in one.jobs] == [j.key for j in same.jobs]
    spec = dict(mixed.jobs[0].spec.policies)
    assert spec == {"libero_object": f"compact:{art.policy}", "libero_spatial": f"compact:{other}"}
    keys = {(j.suite, j.key) for j in one.jobs}, {(j.suite, j.key) for j in mixed.jobs}
    assert {k for s, k in keys[0] if s == "libero_object"} == {k for s, k in keys[1] if s == "libero_object"}
    assert not {k for s, k in keys[0] if s == "libero_spatial"} & {k for s, k in keys[1] if s == "libero_spatial"}
    for policy, fragment in (
        (f"libero_object=compact:{art.policy}", "policy has no entry for libero_spatial"),
        (f"libero_object=compact:{art.policy},libero_1000=x", "unknown"),
    ):
        assert main([*base, "--policy", policy, "--db", str(tmp_path / "x.sqlite"), "--dry-run"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and fragment in err[0], err


def test_a_schema_1_store_is_read_but_refuses_new_conditions(tmp_path):
    """Stores made before vvlaps-plus existed (schema 1) still open; a grid with vvlaps-plus on one stops in one
    line before any episode, and a new store takes every condition."""
    import sqlite3

    from vvlaps.errors import ConfigError
    from vvlaps.store import ResultStore

    old = tmp_path / "old.sqlite"
    with ResultStore(old) as store:
        store.check_conditions(("vla", "vvlaps-plus"))  # a new store holds every condition
    db = sqlite3.connect(old)
    db.execute("UPDATE meta SET value = '1' WHERE key = 'schema_version'")
    db.commit()
    db.close()
    with ResultStore(old) as store:
        assert store.schema_version == 1
        store.check_conditions(("vla", "vlaps", "vvlaps"))
        with pytest.raises(ConfigError, match="cannot hold condition\\(s\\) vvlaps-plus; pass a new --db"):
            store.check_conditions(("vla", "vvlaps-plus"))
