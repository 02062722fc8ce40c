"""The one jitted Octo call: action chunks and the readout embedding from ONE transformer pass.

`OctoModel.sample_actions` runs the transformer and then throws its outputs away, so the readout the value head
needs would cost a second pass. This function repeats `sample_actions`' body (octo-models/octo:
octo/model/octo_model.py) and also returns the readout (the `readout_action` token group of
octo/model/octo_module.py; docs/octo.md).

Imported only after `octo` imported successfully, so importing jax here at the top is safe.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp


def unnormalize(actions: Any, stats: dict[str, Any], normalization: str = "normal") -> Any:
    """Octo's ``normal`` or ``bounds`` un-normalisation, with the same float operations as `sample_actions`.

    The head may emit padded action dims, so slice to the statistics' length first; dims whose ``mask`` is False
    (the LIBERO gripper) were never normalised in training and stay as they are.
    """
    mask = stats["mask"]
    actions = actions[..., : mask.shape[-1]]
    if normalization == "normal":
        return jnp.where(mask, (actions * stats["std"]) + stats["mean"], actions)
    if normalization == "bounds":
        return jnp.where(mask, (actions + 1) * (stats["p99"] - stats["p01"]) / 2 + stats["p01"], actions)
    raise ValueError(f"unknown normalization {normalization!r}")


def row_keys(base_key: jax.Array, digests: jax.Array) -> jax.Array:
    """One PRNG key per batch row, from the policy's seed key and the row's input digest (uint32[B, 2]).

    Keys depend on what a row shows, not on its position in the batch or on how many calls came before, so
    the same observation gives the same chunk alone, in any batch, padded into any bucket, at any time.
    """
    return jax.vmap(lambda d: jax.random.fold_in(jax.random.fold_in(base_key, d[0]), d[1]))(digests)


@partial(jax.jit, static_argnames=("readout_key", "head_name", "normalization"))
def chunks_and_readouts(
    model: Any,
    observations: dict[str, Any],
    tasks: dict[str, Any],
    stats: dict[str, Any],
    base_key: jax.Array,
    digests: jax.Array,
    *,
    readout_key: str = "readout_action",
    head_name: str = "action",
    normalization: str = "normal",
) -> tuple[jax.Array, jax.Array]:
    """Sample one action chunk per row and read out the embedding the head was conditioned on.

    Args:
        model: the `OctoModel`, passed as an argument (a pytree) as `sample_actions` passes ``self``: closing
            over it would bake ~200M parameters into the compiled program as constants.
        observations: Octo's observation dict, every leaf (B, W, ...), with ``timestep_pad_mask`` (B, W).
        tasks: `create_tasks` output tiled to B rows.
        stats: the chosen dataset's action statistics: ``mean``/``std`` (normal) or ``p01``/``p99`` (bounds)
            float32[A], and ``mask`` bool[A].
        base_key: the policy's seed key.
        digests: uint32[B, 2], a digest of each row's inputs (see `row_keys`).
        readout_key: the head's readout group (``heads.action.kwargs.readout_key`` in the checkpoint config).
        head_name: which head samples the actions.
        normalization: how training normalised the actions (``normal`` | ``bounds``).

    Returns:
        actions float32[B, H, A] (un-normalised, gripper still in Octo's [0, 1] convention) and readouts
        float32[B, D].
    """
    outs = model.run_transformer(observations, tasks, observations["timestep_pad_mask"], train=False)
    # The readout group is (B, W, n_readout, D); the head mean-pools over the readout tokens (use_map=False in
    # every released head) and predicts from the last window step, so this is exactly its conditioning vector.
    readouts = outs[readout_key].tokens[:, -1].mean(axis=-2)
    action_dim = stats["mask"].shape[-1]

    def one_row(row_outs: dict[str, Any], key: jax.Array) -> jax.Array:
        # Octo's diffusion head draws its noise with shape (B, W, H*A) from one key, so a row's sample would
        # depend on the batch size and on its place in the batch. vmapping over rows with one key each makes a
        # batched call equal one-at-a-time calls. The module is bound here, inside the vmap, because flax scopes
        # must be used at the trace level they were created at.
        head = model.module.bind({"params": model.params}).heads[head_name]
        single = jax.tree_util.tree_map(lambda x: x[None], row_outs)
        # train=False explicitly: predict_action's own default is train=True.
        actions = head.predict_action(single, rng=key, train=False, embodiment_action_dim=action_dim)
        return actions[0]

    actions = jax.vmap(one_row)(outs, row_keys(base_key, digests))
    actions = unnormalize(actions, stats, normalization)
    return actions.astype(jnp.float32), readouts.astype(jnp.float32)
