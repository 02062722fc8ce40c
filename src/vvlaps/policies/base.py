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
    """

    name: str
    chunk_len: int
    readout_dim: int
    cameras: tuple[CameraSpec, ...]
    privileged: bool

    def act(self, observations: Sequence[Observation], instruction: str) -> PolicyOutput: ...
