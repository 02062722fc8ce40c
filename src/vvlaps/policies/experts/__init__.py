"""Scripted experts (privileged state) for LIBERO suites."""

from vvlaps.policies.experts.expert import PLANNERS, ScriptedExpert

__all__ = ["PLANNERS", "ScriptedExpert"]
