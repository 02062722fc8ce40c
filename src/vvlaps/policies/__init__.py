"""The policy layer: the `Policy` protocol, scripted experts, the compact VLA and the Octo adapter."""

from vvlaps.policies.base import Policy, PolicyOutput

__all__ = ["Policy", "PolicyOutput"]
