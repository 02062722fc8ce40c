"""Replay a list of chunks from a snapshot, here or in a fresh process: the check behind every tree search."""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from vvlaps.sim.state import SimState
from vvlaps.sim.types import DEFAULT_CAMERAS, CameraSpec, Observation


def replay(sim, state: SimState, chunks: Sequence[np.ndarray], cameras: Sequence[CameraSpec] = DEFAULT_CAMERAS):
    """Restore ``state``, step each chunk, observe after each; returns the observations."""
    sim.restore(state)
    out: list[Observation] = []
    for chunk in chunks:
        sim.step_chunk(chunk)
        out.append(sim.observe(cameras))
    return out


def _replay_job(suite: str, task_id: int, render: str, other_init: int, state: SimState, chunks, cameras):
    from vvlaps.sim import make_simulator

    sim = make_simulator(suite, task_id, render=render)
    sim.reset(other_init)  # a differently reset env: nothing may leak from it into the replay
    try:
        return replay(sim, state, chunks, cameras)
    finally:
        sim.close()


def replay_in_fresh_process(
    sim, state: SimState, chunks: Sequence[np.ndarray], cameras=DEFAULT_CAMERAS, other_init: int = 1
) -> list[Observation]:
    """`replay` in a newly spawned process with its own env (spawn: GL contexts do not survive a fork)."""
    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
        job = pool.submit(
            _replay_job, sim.task.suite, sim.task.task_id, sim.render_mode, other_init, state, list(chunks), cameras
        )
        return job.result()
