"""The built-in compact VLA: a small PyTorch policy with a readout embedding, trained by behaviour cloning.

Exports are imported lazily, so `vvlaps.policies.compact.config` (read by the CLI at startup) does not import torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vvlaps.policies.compact.checkpoint import Checkpoint, CheckpointError, load_checkpoint, save_checkpoint
    from vvlaps.policies.compact.config import CompactConfig, TrainConfig
    from vvlaps.policies.compact.model import CompactVLA
    from vvlaps.policies.compact.policy import CompactPolicy

_EXPORTS = {
    "Checkpoint": "checkpoint",
    "CheckpointError": "checkpoint",
    "load_checkpoint": "checkpoint",
    "save_checkpoint": "checkpoint",
    "CompactConfig": "config",
    "TrainConfig": "config",
    "CompactVLA": "model",
    "CompactPolicy": "policy",
}
__all__ = [
    "Checkpoint",
    "CheckpointError",
    "CompactConfig",
    "CompactPolicy",
    "CompactVLA",
    "TrainConfig",
    "load_checkpoint",
    "save_checkpoint",
]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
