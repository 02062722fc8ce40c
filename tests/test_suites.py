"""Suites, tasks, init states and the evaluation protocol (no env is built here)."""

from __future__ import annotations

import pytest

from vvlaps.errors import OutOfRangeError, UnknownSuiteError
from vvlaps.sim.suites import MAX_STEPS, SUITES, WAIT_STEPS, EvalProtocol, get_task, list_tasks, num_tasks


@pytest.mark.parametrize(
    ("suite", "n_tasks", "max_steps", "vlaps_steps"),
    [
        ("libero_spatial", 10, 220, 400),
        ("libero_object", 10, 280, 400),
        ("libero_goal", 10, 300, 600),
        ("libero_10", 10, 520, 800),
        ("libero_90", 90, 400, 800),
    ],
)
def test_suite_tasks_and_protocol(suite, n_tasks, max_steps, vlaps_steps):
    assert num_tasks(suite) == n_tasks
    tasks = list_tasks(suite)
    assert [t.task_id for t in tasks] == list(range(n_tasks))
    assert all(t.instruction and t.instruction == t.instruction.strip() for t in tasks)
    assert len({t.name for t in tasks}) == n_tasks
    assert all(t.num_init_states == 50 for t in tasks)
    assert tasks[0].protocol == EvalProtocol(max_steps=max_steps)
    assert get_task(suite, 0, limits="vlaps").protocol.max_steps == vlaps_steps
    assert tasks[0].protocol.wait_steps == WAIT_STEPS == 10
    assert tasks[0].protocol.wait_action == (0, 0, 0, 0, 0, 0, -1)
    assert tasks[0].problem.goal, "every task has a BDDL goal"


def test_fixed_init_states_are_read_only_copies():
    task = get_task("libero_object", 0)
    s = task.init_state(3)
    assert s.dtype.name == "float64" and s.ndim == 1
    s[:] = 0  # a copy: the cached table is not touched
    assert task.init_state(3).any()


def test_instruction_and_goal_of_a_known_task():
    t = get_task("libero_object", 0)
    assert t.instruction == "pick up the alphabet soup and place it in the basket"
    assert t.problem.goal == (("in", "alphabet_soup_1", "basket_1_contain_region"),)
    assert set(MAX_STEPS) == {"libero", "vlaps"} and set(MAX_STEPS["libero"]) == set(SUITES)


def test_unknown_suite_names_the_choices():
    with pytest.raises(UnknownSuiteError) as e:
        get_task("libero_objects", 0)
    assert "unknown suite 'libero_objects'" in str(e.value)
    assert "libero_object, libero_spatial, libero_goal, libero_10, libero_90" in str(e.value)


def test_task_out_of_range_names_the_valid_range():
    with pytest.raises(OutOfRangeError, match=r"task 10 is out of range for libero_goal; valid task ids are 0-9"):
        get_task("libero_goal", 10)
    with pytest.raises(OutOfRangeError, match=r"valid task ids are 0-89"):
        get_task("libero_90", -1)


def test_init_state_out_of_range_names_the_valid_range():
    with pytest.raises(
        OutOfRangeError, match=r"init state 50 is out of range for libero_10/2; valid init-state ids are 0-49"
    ):
        get_task("libero_10", 2).init_state(50)
