"""Helpers shared by the sub-commands."""

from __future__ import annotations


def policy_spec(text: str) -> str:
    """A bare checkpoint directory means the compact VLA stored there."""
    return text if ":" in text or text in ("compact", "expert") else f"compact:{text}"
