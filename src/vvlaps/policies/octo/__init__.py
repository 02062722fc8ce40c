"""Octo as the VLA: an adapter from the official `octo` package to vvlaps' `Policy` protocol.

``--policy octo:PATH[@STEP][,stats=KEY][,norm=…][,render=…][,jpeg=Q]`` loads a (LIBERO-finetuned) Octo
checkpoint. Octo, jax and tensorflow are imported only when such a policy is made, so vvlaps runs without
them; docs/octo.md says how to install Octo and load it offline.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from vvlaps.policies.octo.loading import OctoSpec, OctoUnavailableError, parse_spec

if TYPE_CHECKING:
    from vvlaps.policies.octo.policy import OctoPolicy
    from vvlaps.sim.suites import TaskSpec

__all__ = ["OctoSpec", "OctoUnavailableError", "make_octo_policy", "parse_spec"]


def make_octo_policy(rest: str, task: TaskSpec, seed: int = 0) -> OctoPolicy:
    """The policy for ``--policy octo:REST``, where REST is ``PATH[@STEP][,OPTION=VALUE...]`` (`loading.SPEC_FORM`).

    Raises:
        ConfigError: a bad spec, a missing or malformed checkpoint, or no action statistics for the suite.
        OctoUnavailableError: Octo (or one of its dependencies) is not installed.
    """
    from pathlib import Path

    from vvlaps.policies.octo.loading import import_octo, load_model, resolve_checkpoint

    spec = parse_spec(rest)
    octo_model_cls = import_octo()  # before the path: without Octo, installing it is the first thing to fix
    path, step = resolve_checkpoint(spec)
    model = load_model(octo_model_cls, path, step)

    from vvlaps.policies.octo.policy import OctoPolicy

    label = path if "://" in path else Path(path).name
    name = f"octo:{label}@{step if step is not None else 'latest'}"
    return OctoPolicy(
        model,
        task.suite,
        stats_key=spec.stats_key,
        seed=seed,
        name=name,
        folder=path,
        normalization=spec.normalization,
        render_size=spec.render_size,
        jpeg_quality=spec.jpeg_quality,
    )
