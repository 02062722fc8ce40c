"""The `vvlaps` command end to end: tasks, one episode with video and JSON, the expert evaluation."""

from __future__ import annotations

import json

import imageio.v2 as imageio
import pytest

from test_errors import vvlaps


def test_tasks_lists_every_suite():
    proc = vvlaps("tasks")
    assert proc.returncode == 0, proc.stderr
    for suite in ("libero_object", "libero_spatial", "libero_goal", "libero_10", "libero_90"):
        assert suite in proc.stdout
    one = vvlaps("tasks", "--suite", "libero_goal")
    assert "open the middle drawer of the cabinet" in one.stdout and "libero_object" not in one.stdout


@pytest.mark.sim
def test_run_writes_video_and_result(tmp_path):
    video, out = tmp_path / "ep.mp4", tmp_path / "ep.json"
    proc = vvlaps(
        "run",
        "--suite",
        "libero_object",
        "--task",
        "0",
        "--init-state",
        "0",
        "--policy",
        "expert",
        "--render",
        "fast",
        "--video",
        str(video),
        "--out",
        str(out),
    )
    assert proc.returncode == 0, proc.stderr
    assert "SUCCESS" in proc.stdout and "libero_object/0 init 0" in proc.stdout
    rec = json.loads(out.read_text())
    assert rec["success"] is True and 0 < rec["steps"] < rec["max_steps"] == 280
    assert len(rec["actions"]) == rec["steps"]
    assert rec["config"]["render"] == "fast" and rec["config_hash"]
    assert rec["provenance"]["git_revision"] and rec["provenance"]["packages"]["mujoco"] != "not installed"
    frames = imageio.mimread(video, memtest=False)
    assert len(frames) == rec["steps"] + 1 and frames[0].shape == (256, 512, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep.json", "ep.mp4"]


@pytest.mark.sim
def test_experts_eval_table_and_json(tmp_path):
    out = tmp_path / "experts.json"
    proc = vvlaps(
        "experts",
        "eval",
        "--suite",
        "libero_object",
        "--tasks",
        "3",
        "--init-states",
        "0,5",
        "--workers",
        "1",
        "--out",
        str(out),
    )
    assert proc.returncode == 0, proc.stderr
    assert "2/2" in proc.stdout
    rec = json.loads(out.read_text())
    assert rec["success_rate"] == 1.0 and rec["tasks"][0]["episodes"] == 2 and not rec["random_reset"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["experts.json"]  # the journal goes once it is summed

    # Resumed: a journal that says init state 0 failed in one step stands for that episode (the expert solves
    # it, as above), and only init state 5 runs.
    from vvlaps.eval.expert_eval import ExpertJob, ExpertOutcome
    from vvlaps.runtime.journal import EpisodeJournal, journal_path

    settings = {"suite": ["libero_object"], "random_reset": [False], "noise": [0.0], "render": ["exact"]}
    log = EpisodeJournal(journal_path(out), settings, ExpertOutcome)
    log.record(ExpertJob("libero_object", 3, 0, False, 0.0, "exact"), ExpertOutcome(False, 1, 0, 0.0))
    log.close()
    again = vvlaps(*proc.args[3:])
    assert again.returncode == 0, again.stderr
    assert "resuming: 1 of 2 episodes" in again.stderr and "1/2" in again.stdout
    rec = json.loads(out.read_text())
    assert rec["tasks"][0]["failed_starts"] == [0] and not journal_path(out).exists()


@pytest.mark.sim
def test_eval_policy_on_random_resets_for_validation(tmp_path):
    out = tmp_path / "val.json"
    proc = vvlaps(
        "eval-policy",
        "--policy",
        "expert",
        "--tasks",
        "3",
        "--random-resets",
        "2",
        "--workers",
        "1",
        "--out",
        str(out),
    )
    assert proc.returncode == 0, proc.stderr
    assert "random resets" in proc.stdout and "2/2" in proc.stdout
    rec = json.loads(out.read_text())
    seeds = rec["tasks"][0]["per_reset_seed"]
    assert sorted(map(int, seeds)) == [10**8 + 3000, 10**8 + 3001] and all(seeds.values())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["val.json"]
    both = vvlaps("eval-policy", "--policy", "expert", "--init-states", "0", "--random-resets", "1")
    assert both.returncode == 2 and "not allowed with" in both.stderr


def test_the_revision_is_read_when_the_command_starts(capsys):
    """A result records the commit the run started from: the CLI reads it before the work, not at the first
    record (with an editable install, a commit landing mid-run was recorded for code that never ran)."""
    from vvlaps.cli import main
    from vvlaps.provenance import git_revision

    git_revision.cache_clear()
    assert main(["tasks", "--suite", "libero_object"]) == 0  # a command that records nothing
    assert git_revision.cache_info().currsize == 1
    capsys.readouterr()
