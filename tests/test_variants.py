"""LIBERO-PRO's variants as suites: names, base suites and protocols, missing assets, bundles on their base's
variants, and per family a real simulator that builds, resets, replays bit-exactly and judges success as its base."""

from __future__ import annotations

import numpy as np
import pytest

from test_errors import assert_one_line_error, vvlaps
from test_replay import _chunks, assert_same
from vvlaps.errors import ConfigError, UnknownSuiteError
from vvlaps.sim.suites import EvalProtocol, check_suite, get_task, suite_instructions
from vvlaps.sim.variants import BASE_SUITES, base_suite, family_of, grouped, registered

# One variant per family that ships its assets (`vvlaps tasks --all`), each perturbing a different base suite.
FAMILIES = {
    "lan": "libero_object_lan",
    "object": "libero_goal_object",
    "swap": "libero_spatial_swap",
    "task": "libero_10_task",
    "with_<object>": "libero_object_with_mug",
}


def test_every_registered_benchmark_is_a_suite_under_its_base_protocol():
    names = registered()
    assert len(names) == 83 and set(BASE_SUITES) <= set(names)
    for name in names:
        check_suite(name)
    assert base_suite("libero_10_swap") == "libero_10" and base_suite("libero_100") is None
    assert (base_suite("libero_object"), family_of("libero_goal_with_green_mug")) == ("libero_object", "with_<object>")
    assert sum(len(v) for v in grouped().values()) == 83 and list(grouped())[:5] == list(BASE_SUITES)
    assert EvalProtocol.for_suite("libero_goal_swap") == EvalProtocol.for_suite("libero_goal")
    assert EvalProtocol.for_suite("libero_10_lan", "vlaps") == EvalProtocol.for_suite("libero_10", "vlaps")
    assert EvalProtocol.for_suite("libero_study_table").max_steps == 600  # no base: LIBERO's own limit
    with pytest.raises(UnknownSuiteError, match="tasks --all"):
        check_suite("libero_object_swapp")


def test_missing_assets_and_init_states_fail_in_one_line():
    with pytest.raises(ConfigError, match=r"libero_spatial_env task 0 cannot load: its BDDL file .*libero_spatial_env"):
        get_task("libero_spatial_env", 0)
    trigger = get_task("libero_object_with_trigger", 0)  # its BDDL ships, its init states do not
    assert trigger.num_init_states == 0
    with pytest.raises(ConfigError, match=r"ships no fixed init states.*--reset-seed N"):
        trigger.init_state(0)
    with pytest.raises(ConfigError, match="libero_100 registers no tasks"):
        get_task("libero_100", 0)
    proc = vvlaps("run", "--suite", "libero_goal_temp", "--task", "1")
    assert_one_line_error(proc, "LIBERO benchmark libero_goal_temp task 1 cannot load", "is missing")


def test_language_and_task_variants_carry_their_bddl_instruction():
    base, lan = suite_instructions("libero_object"), suite_instructions("libero_object_lan")
    assert len(base) == len(lan) and all(a != b for a, b in zip(base, lan, strict=True))
    assert lan[0] == "grab alphabet soup and put it into basket"  # the BDDL's (:language), a paraphrase
    # libero_object_task task 0 is registered as the alphabet soup; its BDDL's goal is the cream cheese.
    assert get_task("libero_object_task", 0).instruction == "Pick the cream cheese and place it in the basket"
    assert "cream_cheese" in " ".join(" ".join(p) for p in get_task("libero_object_task", 0).problem.goal)
    assert suite_instructions("libero_object_swap") == base  # a swap moves objects, not words


def test_bundles_run_on_their_base_suites_variants_only():
    from vvlaps.policies.registry import check_trained_for, make_policy

    task = get_task("libero_object", 0)
    weak = make_policy("compact:libero_object_weak", task)
    for variant in ("libero_object_swap", "libero_object_lan", "libero_object_with_mug"):
        check_trained_for(weak, variant, [0, 1])
    with pytest.raises(ConfigError, match="trained for libero_object, not for libero_goal_swap task 0"):
        check_trained_for(weak, "libero_goal_swap", [0])


def test_a_bundle_runs_the_unseen_tasks_it_was_built_for(tmp_path):
    """libero_90's bundle is measured on task 6, which no expert demonstrates: its checkpoint lists that
    instruction as `evaluated_unseen` (saved and loaded with it), which lets that task run without
    --allow-suite-mismatch while a task it was neither trained nor built for is still refused."""
    from conftest import make_tiny_policy
    from vvlaps.policies.compact import CompactPolicy, save_checkpoint
    from vvlaps.policies.registry import check_trained_for
    from vvlaps.sim.suites import suite_instructions

    names = suite_instructions("libero_90")
    tiny = make_tiny_policy([names[1], names[3]])
    with pytest.raises(ConfigError, match="not for libero_90 task 6 "):
        check_trained_for(tiny, "libero_90", [1, 6])
    tiny.ckpt.evaluated_unseen = [names[6]]
    policy = CompactPolicy.load(save_checkpoint(tmp_path / "bundle", tiny.ckpt))
    assert policy.evaluated_unseen == [names[6]] and policy.instructions == [names[1], names[3]]
    check_trained_for(policy, "libero_90", [1, 3, 6])
    with pytest.raises(ConfigError, match="not for libero_90 task 0 "):
        check_trained_for(policy, "libero_90", [0, 6])


@pytest.mark.sim
@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_variant_builds_resets_replays_and_judges_success(family):
    from vvlaps.policies.experts import ScriptedExpert
    from vvlaps.sim import make_simulator
    from vvlaps.sim.replay import replay

    suite = FAMILIES[family]
    sim = make_simulator(suite, 0)
    try:
        assert sim.task.instruction == suite_instructions(suite)[0]  # what a policy is handed is the variant's
        root = sim.reset(0)
        chunks = _chunks(seed=len(suite))[:3]
        reference = replay(sim, root, chunks)
        assert reference[-1].state != root
        sim.reset(1)
        assert_same(replay(sim, root, chunks), reference)  # bit-exact from another state
        sim.restore(root)
        assert not sim.success  # the base suite's goal predicates, not yet met
        expert = ScriptedExpert(sim.task)  # the base suite's planner reads this variant's scene
        out = expert.act([sim.observe((), privileged=True)], sim.task.instruction)
        assert out.chunks.shape == (1, 4, 7) and np.isfinite(out.chunks).all()
    finally:
        sim.close()


@pytest.mark.sim
def test_a_variant_without_its_object_meshes_fails_in_one_line():
    proc = vvlaps("run", "--suite", "libero_object_with_red_box", "--task", "0", "--policy", "expert")
    assert_one_line_error(proc, "LIBERO benchmark libero_object_with_red_box task 0 cannot load:", "red_box.xml")
