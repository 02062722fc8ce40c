"""The one episode loop (`vvlaps.runtime.rollout`) and what runs through it: its hooks, seeded action noise,
planned episodes (the policy's reset, an empty first search), the experts-eval retry count and provenance."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from conftest import make_tiny_policy
from vvlaps.eval.planning import run_planned_episode
from vvlaps.policies.experts import ScriptedExpert
from vvlaps.policies.wrappers import NoisyPolicy
from vvlaps.runtime.rollout import Start, rollout
from vvlaps.search.config import get_preset
from vvlaps.sim import EvalProtocol

SEARCH = get_preset("debug").replace(iterations=2, rollout_steps=8)

pytestmark = pytest.mark.sim


@pytest.fixture
def short_sim(fast_object_sim):
    """libero_object task 0 with a 16-step limit: a whole planned episode takes seconds."""
    saved = fast_object_sim.task
    fast_object_sim.task = dataclasses.replace(saved, protocol=EvalProtocol(max_steps=16))
    yield fast_object_sim
    fast_object_sim.task = saved


def test_hooks_see_every_decision_and_step_and_change_no_physics(object_sim):
    sim = object_sim
    plain = rollout(sim, ScriptedExpert(sim.task), Start(3))
    end = sim.snapshot().digest()
    decisions, steps = [], []
    hooked = rollout(
        sim, ScriptedExpert(sim.task), Start(3), on_decision=decisions.append, on_step=lambda o, a: steps.append(a)
    )
    assert sim.success and plain.decisions == hooked.decisions == len(decisions) > 10
    assert len(steps) == hooked.steps == sim.episode_steps
    assert plain.action_list() == hooked.action_list() == np.array(steps).tolist()
    assert sim.snapshot().digest() == end, "one action at a time (on_step) is the same physics as a whole chunk"
    assert [d.episode_step for d in decisions] == list(range(0, sim.episode_steps, 4))
    assert rollout(sim, ScriptedExpert(sim.task), Start(3), deadline=time.perf_counter()).stopped == "deadline"


def test_noisy_policy_draws_the_documented_stream(object_sim):
    """`vvlaps collect`'s noise: N(0, σ²) on the six arm dims, one [H, 6] draw per chunk from the seed, clipped."""
    sim = object_sim
    sim.reset(0)
    obs = sim.observe(cameras=(), privileged=True)
    expert = ScriptedExpert(sim.task)
    clean = expert.act([obs]).chunks[0].astype(np.float64)
    noisy = NoisyPolicy(ScriptedExpert(sim.task), 0.05, seed=[0, 3, 1])
    rng = np.random.default_rng([0, 3, 1])
    want = clean.copy()
    want[:, :6] = np.clip(clean[:, :6] + rng.normal(0, 0.05, size=(len(clean), 6)), -1, 1)
    first = noisy.act([obs], "").chunks[0]
    assert first.dtype == np.float64 and np.array_equal(first, want) and not np.array_equal(first, clean)
    assert np.array_equal(first[:, 6], clean[:, 6]), "the gripper is never perturbed"
    assert not np.array_equal(noisy.act([obs], "").chunks[0], first), "the stream goes on within an episode"
    noisy.reset(0)
    assert np.array_equal(noisy.act([obs], "").chunks[0], first), "and restarts at every reset"


def test_planned_episode_resets_the_policy(short_sim, public_library, one_torch_thread):
    """A stochastic policy's planned episode must not depend on what the policy did before."""
    sim = short_sim
    policy = NoisyPolicy(make_tiny_policy([sim.task.instruction]), 0.3, seed=1)
    runs = []
    for _ in range(2):
        runs.append(run_planned_episode(sim, policy, public_library, 0, 300.0, SEARCH, seed=0))
        policy.act([sim.observe(policy.cameras)], sim.task.instruction)  # draws from the noise stream
    assert not any(r.timed_out for r in runs), "searches that end by their iteration count are seeded"
    assert runs[0].steps == 16 or runs[0].success
    assert runs[0].actions == runs[1].actions


def test_an_empty_first_search_continues_reactively(short_sim, public_library):
    """``on_budget_exhausted=vla``: a search cut by the clock before it expanded anything hands over to the VLA."""
    sim = short_sim
    policy = make_tiny_policy([sim.task.instruction])
    cfg = SEARCH.replace(on_budget_exhausted="vla")
    for _ in range(5):  # the budget must run out inside the first search, not before it starts
        res = run_planned_episode(sim, policy, public_library, 0, 2e-4, cfg).to_json()
        if res["decision_stats"]:
            break
    (d0,) = res["decision_stats"]
    assert d0["timed_out"] and d0["executed_steps"] == 0 and "plan_steps" not in d0, "an empty first search"
    assert res["timed_out"] and (res["success"] or res["steps"] == 16), "the VLA acted to the end"
    assert len(res["actions"]) == res["steps"]


def test_experts_eval_counts_the_retries_of_every_skill():
    """libero_10 task 0 (two pick-and-places) with noise: here a finished skill retried, a later one too."""
    from vvlaps.eval.expert_eval import ExpertJob, run_expert_job
    from vvlaps.eval.runner import run_episode
    from vvlaps.sim import make_simulator

    outcome = run_expert_job(ExpertJob("libero_10", 0, 7, random_reset=True, noise=0.15))
    sim = make_simulator("libero_10", 0)
    expert = ScriptedExpert(sim.task, action_noise=0.15)
    try:
        res = run_episode(sim, expert, -1, seed=7, reset_seed=7)
    finally:
        sim.close()
    assert (res.success, res.steps) == (outcome.success, outcome.steps), "the same episode"
    every = sum(getattr(s, "retries", 0) for s in expert.finished + expert.skills)
    assert every > sum(getattr(s, "retries", 0) for s in expert.skills), "a skill no longer active retried"
    assert outcome.retries == every


def test_provenance_records_the_thread_settings(monkeypatch):
    import torch

    from vvlaps.provenance import machine

    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    m = machine()
    assert m["torch_threads"] == torch.get_num_threads() and m["omp_num_threads"] == "3"
