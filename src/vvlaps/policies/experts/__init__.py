"""Scripted experts (privileged state) for LIBERO suites."""

from vvlaps.policies.experts.expert import PLANNERS, ScriptedExpert, check_experts

__all__ = ["PLANNERS", "ScriptedExpert", "check_experts"]
