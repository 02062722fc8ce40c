"""Shared fixtures. Every test runs the real LIBERO simulator; envs are built once per module (~5 s each)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import pytest


@pytest.fixture(scope="module")
def object_sim():
    from vvlaps.sim import make_simulator

    sim = make_simulator("libero_object", 0)
    yield sim
    sim.close()
