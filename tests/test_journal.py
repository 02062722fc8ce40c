"""The episode journal behind `experts eval --out` and `eval-policy --out`: what it refuses and what it survives.
(Resuming a real run from it: tests/test_cli.py, test_experts_eval_table_and_json.)"""

from __future__ import annotations

import json

from test_errors import assert_one_line_error, vvlaps
from vvlaps.eval.expert_eval import ExpertJob, ExpertOutcome
from vvlaps.runtime.journal import EpisodeJournal, journal_path, shared_settings

JOBS = [ExpertJob("libero_object", 3, s, True, 0.0, "fast") for s in range(3)]
SETTINGS = shared_settings(JOBS, ("suite", "random_reset", "noise", "render"))


def test_a_journal_of_other_settings_is_refused_before_any_episode(tmp_path):
    out = tmp_path / "experts.json"
    log = EpisodeJournal(journal_path(out), {**SETTINGS, "noise": [0.1]}, ExpertOutcome)
    log.record(JOBS[0], ExpertOutcome(True, 100, 0, 1.0))
    log.close()
    before = journal_path(out).read_text()
    proc = vvlaps(
        "experts", "eval", "--suite", "libero_object", "--tasks", "3", "--episodes", "3",
        "--render", "fast", "--out", str(out),
    )  # fmt: skip
    assert_one_line_error(proc, "other settings", "delete it to start over")
    assert journal_path(out).read_text() == before and not out.exists()  # nothing lost, nothing half-written


def test_a_line_cut_off_by_a_kill_is_dropped_and_the_next_stands_alone(tmp_path):
    path = tmp_path / "j.jsonl"
    log = EpisodeJournal(path, SETTINGS, ExpertOutcome)
    log.record(JOBS[0], ExpertOutcome(True, 120, 1, 2.5))
    log.close()
    with path.open("a") as f:  # the process died in the middle of the second record
        f.write('{"job": {"suite": "libero_obj')
    resumed = EpisodeJournal(path, SETTINGS, ExpertOutcome)
    assert resumed.outcome(JOBS[0]) == ExpertOutcome(True, 120, 1, 2.5)
    assert resumed.outcome(JOBS[1]) is None
    resumed.record(JOBS[1], ExpertOutcome(False, 300, 4, 9.0))
    resumed.close()
    lines = path.read_text().splitlines()
    assert len(lines) == 4 and json.loads(lines[-1])["job"]["start"] == 1
    third = EpisodeJournal(path, SETTINGS, ExpertOutcome)
    assert [third.outcome(j) is not None for j in JOBS] == [True, True, False]


def test_a_reactive_episode_result_reads_back_equal(tmp_path):
    """eval-policy journals its EpisodeResults whole (reactive ones: no decision records)."""
    from vvlaps.eval.policy_eval import PolicyJob
    from vvlaps.eval.runner import EpisodeResult

    job = PolicyJob("libero_object", 3, -1, "expert", "fast", 0, reset_seed=10**8 + 3000)
    res = EpisodeResult(
        "libero_object", 3, -1, "pick up the ketchup", "expert", True, 140, 280, 35, 4.2, 0, "fast",
        reset_seed=10**8 + 3000, config={"a": [1, 2]}, provenance={"git_revision": "abc"},
    )  # fmt: skip
    settings = shared_settings([job], ("suite", "policy", "render", "seed"))
    log = EpisodeJournal(tmp_path / "j.jsonl", settings, EpisodeResult)
    log.record(job, res)
    log.close()
    assert EpisodeJournal(tmp_path / "j.jsonl", settings, EpisodeResult).outcome(job) == res
