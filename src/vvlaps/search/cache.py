"""Exact-state caches shared by the iterations (and decisions) of a search.

Keys are `SimState.digest()` values, so a hit is a bit-identical state: a deterministic policy gives the same
output there, a chunk leads to the same successor and a rollout to the same return. Bounded LRU maps keep the
memory flat over a long episode.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import numpy as np

K = TypeVar("K")
V = TypeVar("V")


@dataclass(frozen=True)
class PolicyEntry:
    """The policy's output at one state, and Q_θ of that state from the same call's readout.

    Attributes:
        chunk: float32[H, 7], the VLA's chunk.
        readout: float32[D].
        value: Q_θ(state), NaN without a value function (or when the head gave a non-finite value).
    """

    chunk: np.ndarray
    readout: np.ndarray
    value: float


@dataclass(frozen=True)
class RolloutEntry:
    """What a leaf rollout from one state returned: ``ret``, and the chunks to a simulated success (or None)."""

    ret: float
    actions: list[np.ndarray] | None


class LRU(Generic[K, V]):
    def __init__(self, max_entries: int, enabled: bool = True) -> None:
        self.max_entries, self.enabled = max_entries, enabled
        self._d: OrderedDict[K, V] = OrderedDict()

    def get(self, key: K) -> V | None:
        if not self.enabled:
            return None
        v = self._d.get(key)
        if v is not None:
            self._d.move_to_end(key)
        return v

    def put(self, key: K, value: V) -> None:
        if not self.enabled:
            return
        self._d[key] = value
        self._d.move_to_end(key)
        while len(self._d) > self.max_entries:
            self._d.popitem(last=False)

    def __contains__(self, key: K) -> bool:
        return self.enabled and key in self._d

    def __len__(self) -> int:
        return len(self._d)


@dataclass
class SearchCaches:
    """policy: digest -> PolicyEntry; transitions: (digest, chunk bytes) -> StepReply without images;
    rollouts: digest -> RolloutEntry."""

    enabled: bool = True
    max_entries: int = 40_000
    policy: LRU[str, PolicyEntry] = field(init=False)
    transitions: LRU[tuple[str, bytes], Any] = field(init=False)  # StepReply (search.pool imports nothing here)
    rollouts: LRU[str, RolloutEntry] = field(init=False)

    def __post_init__(self) -> None:
        self.policy = LRU(self.max_entries, self.enabled)
        self.transitions = LRU(self.max_entries, self.enabled)
        self.rollouts = LRU(self.max_entries, self.enabled)
