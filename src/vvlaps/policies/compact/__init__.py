"""The built-in compact VLA: a small PyTorch policy with a readout embedding, trained by behaviour cloning."""

from vvlaps.policies.compact.checkpoint import Checkpoint, CheckpointError, load_checkpoint, save_checkpoint
from vvlaps.policies.compact.config import CompactConfig, TrainConfig
from vvlaps.policies.compact.model import CompactVLA
from vvlaps.policies.compact.policy import CompactPolicy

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
