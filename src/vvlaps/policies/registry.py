"""Policy specs on the command line: ``expert``, ``expert:noise=0.1`` (later ``compact:DIR``, ``octo:PATH@STEP``)."""

from __future__ import annotations

from vvlaps.errors import ConfigError
from vvlaps.policies.base import Policy
from vvlaps.sim.suites import TaskSpec

KINDS = ("expert",)


def _options(text: str) -> dict[str, str]:
    out = {}
    for item in filter(None, text.split(",")):
        if "=" not in item:
            raise ConfigError(f"bad policy option '{item}'", "write options as key=value, e.g. expert:noise=0.1")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def make_policy(spec: str, task: TaskSpec, seed: int = 0) -> Policy:
    kind, _, rest = spec.partition(":")
    if kind == "expert":
        from vvlaps.policies.experts import ScriptedExpert

        opts = _options(rest)
        unknown = set(opts) - {"noise"}
        if unknown:
            raise ConfigError(f"unknown expert option(s) {sorted(unknown)}", "the expert takes noise=<std>")
        return ScriptedExpert(task, action_noise=float(opts.get("noise", 0.0)), seed=seed)
    raise ConfigError(f"unknown policy '{spec}'", f"choose one of: {', '.join(KINDS)}")
