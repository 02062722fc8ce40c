"""Policies around policies: seeded action noise (`NoisyPolicy`) and the noise itself (`perturb`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vvlaps.policies.base import Policy, PolicyOutput, warm_up
from vvlaps.sim.types import Observation

ARM_DIMS = 6  # OSC delta position + rotation; the gripper (the 7th) is never perturbed


def perturb(chunk: np.ndarray, std: float, rng: np.random.Generator) -> np.ndarray:
    """Add N(0, std²) to the arm dims of ``chunk`` ([H, 7], in place) and clip them to [-1, 1]; returns it.

    One draw of shape [H, 6] per call: the stream a seed gives is part of the recorded data (collect, demos).
    """
    chunk[:, :ARM_DIMS] = np.clip(chunk[:, :ARM_DIMS] + rng.normal(0.0, std, size=(len(chunk), ARM_DIMS)), -1, 1)
    return chunk


class NoisyPolicy:
    """``policy`` with seeded Gaussian noise on its arm actions (the diversity of `vvlaps collect`).

    The stream is seeded by ``seed`` (e.g. ``[task, init state, episode]``) and restarts at every `reset`, so an
    episode's noise depends on that seed alone. Chunks come back as float64: the noise is not rounded to
    float32, the simulator steps float64 actions. Readouts are the inner policy's, of the observed states.
    """

    def __init__(self, policy: Policy, std: float, seed: int | Sequence[int]) -> None:
        self.policy, self.std, self.seed = policy, std, seed
        self.name = f"{policy.name}+noise({std})"
        self.chunk_len = policy.chunk_len
        self.readout_dim = policy.readout_dim
        self.cameras = policy.cameras
        self.privileged = policy.privileged
        self.settings = getattr(policy, "settings", None)
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        inner = getattr(self.policy, "reset", None)
        if inner is not None:
            inner(seed)
        self.rng = np.random.default_rng(self.seed)

    def warmup(self, batch_sizes: Sequence[int] = (1,)) -> float:
        return warm_up(self.policy, batch_sizes)

    def act(self, observations: Sequence[Observation], instruction: str) -> PolicyOutput:
        out = self.policy.act(observations, instruction)
        chunks = out.chunks.astype(np.float64)
        for chunk in chunks:
            perturb(chunk, self.std, self.rng)
        return PolicyOutput(chunks=chunks, readouts=out.readouts)
