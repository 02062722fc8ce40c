"""The policy boundary: a VLA (or a scripted expert) maps observations to action chunks and readouts."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from vvlaps.errors import ConfigError
from vvlaps.sim.types import CameraSpec, Observation


@dataclass(frozen=True)
class PolicyOutput:
    """One batched policy call.

    Attributes:
        chunks: float32[B, H, 7] action chunks (OSC delta pose + gripper, gripper ±1).
        readouts: float32[B, D] readout embeddings (D = 0 for policies without one, e.g. scripted experts).
    """

    chunks: np.ndarray
    readouts: np.ndarray

    def __post_init__(self) -> None:
        if self.chunks.ndim != 3 or self.chunks.shape[-1] != 7:
            raise ConfigError(f"policy chunks must have shape [B, H, 7], got {list(self.chunks.shape)}")
        if self.readouts.ndim != 2 or self.readouts.shape[0] != self.chunks.shape[0]:
            raise ConfigError(
                f"policy readouts must have shape [B, D] with B={self.chunks.shape[0]}, got {list(self.readouts.shape)}"
            )


@runtime_checkable
class Policy(Protocol):
    """Batched and deterministic: the same observations give the same chunks.

    Attributes:
        name: a short id recorded with every result (e.g. ``expert``, ``compact:<hash>``).
        chunk_len: H, actions per chunk.
        readout_dim: D (0 when the policy has no readout).
        cameras: the cameras (and resolutions) the policy looks through; empty for privileged experts.
        privileged: whether the policy reads `Observation.scene` instead of images.

    Optional: ``settings``, a JSON-ready dict of how inputs are prepared (recorded in every result's config),
    and ``reset(seed)``, called at each episode start.
    """

    name: str
    chunk_len: int
    readout_dim: int
    cameras: tuple[CameraSpec, ...]
    privileged: bool

    def act(self, observations: Sequence[Observation], instruction: str) -> PolicyOutput: ...

    def warmup(self, batch_sizes: Sequence[int]) -> float:
        """Prepare for calls of these batch sizes (e.g. compile them) and return the seconds spent.

        Runners call it before any clock starts, so no budget pays for compilation; 0 for eager policies.
        """
        ...


def warm_up(policy: object, batch_sizes: Sequence[int] = (1,)) -> float:
    """``policy.warmup(batch_sizes)`` in seconds; 0 for a policy written before `Policy` had ``warmup``."""
    warmup = getattr(policy, "warmup", None)
    return float(warmup(tuple(int(n) for n in batch_sizes))) if warmup is not None else 0.0
