"""Value heads: an MLP on the VLA's readout that predicts the Monte Carlo return (V-VLAPS).

Exports are imported lazily, so `vvlaps.value.config` (read by the CLI at startup) does not import torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vvlaps.value.model import ValueHead, load_value_head, save_value_head

__all__ = ["ValueHead", "load_value_head", "save_value_head"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("vvlaps.value.model"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
