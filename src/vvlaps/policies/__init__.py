"""The policy layer: the `Policy` protocol, scripted experts, the compact VLA and the Octo adapter.

Exports are imported lazily: the CLI reads `vvlaps.policies.compact.config` at startup, and importing it must not
import numpy or torch (Python imports every package above a module first).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vvlaps.policies.base import Policy, PolicyOutput

_EXPORTS = {"Policy": "vvlaps.policies.base", "PolicyOutput": "vvlaps.policies.base"}
__all__ = ["Policy", "PolicyOutput"]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
