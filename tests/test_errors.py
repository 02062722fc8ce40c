"""Bad input and a broken environment give one line naming the problem and the fix, exit 2, and no files."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest

from vvlaps.errors import ConfigError, EpisodeFinishedError, StateMismatchError
from vvlaps.sim import EvalProtocol, make_simulator


def vvlaps(*args: str, env: dict[str, str] | None = None, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "vvlaps.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **(env or {})},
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
    assert_one_line_error(vvlaps("run", "--suite", "libero_100"), "unknown suite 'libero_100'", "libero_object")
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
