"""Fake of octo/model/octo_module.py and the diffusion action head: a tiny made-up network in jax.numpy.

Only the interface and the data flow are Octo's: per-image 16x16-patch tokens, language tokens, readout tokens
(zeros + a learned positional embedding, per window step and per readout token) that read causally from the
task and the observations, and a head that mean-pools the readout tokens, takes the last window step and denoises
Gaussian noise drawn from one key for the whole batch.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from octo.data.utils.text_processing import VOCAB
from octo.model.components.base import TokenGroup

PATCH = 16


@dataclass(frozen=True)
class DiffusionActionHead:
    readout_key: str = "readout_action"
    action_dim: int = 7
    action_horizon: int = 4
    diffusion_steps: int = 5
    max_action: float = 5.0
    use_map: bool = False

    def init(self, rng: jax.Array, embedding_size: int) -> dict[str, jax.Array]:
        k1, k2 = jax.random.split(rng)
        out = self.action_dim * self.action_horizon
        return {
            "kernel": jax.random.normal(k1, (embedding_size, out)) / jnp.sqrt(embedding_size),
            "bias": 0.5 + 0.2 * jax.random.normal(k2, (out,)),
        }

    def predict_action(
        self,
        transformer_outputs: dict[str, TokenGroup],
        rng: jax.Array,
        train: bool = True,
        embodiment_action_dim: int | None = None,
        *args: Any,
        sample_shape: tuple[int, ...] = (),
        params: dict[str, jax.Array] | None = None,
        **kwargs: Any,
    ) -> jax.Array:
        if train:  # the real head would need a "dropout" rng here
            raise ValueError("fake octo: predict_action(train=True) needs a dropout rng; pass train=False")
        tokens = transformer_outputs[self.readout_key].tokens
        if tokens.ndim != 4:
            raise AssertionError(f"readout tokens must be (batch, window, n, D), got {tokens.shape}")
        batch, window = tokens.shape[:2]
        embeddings = tokens.mean(axis=-2)  # use_map=False: mean over readout tokens -> (B, W, D)
        flat = self.action_horizon * self.action_dim
        mask = jnp.ones((*sample_shape, batch, window, self.action_horizon, self.action_dim), dtype=bool)
        if embodiment_action_dim is not None:
            mask = mask.at[..., embodiment_action_dim:].set(False)
        mask = mask.reshape(*mask.shape[:-2], flat)
        target = jnp.tanh(embeddings @ params["kernel"]) + params["bias"]  # (B, W, H*A)
        rng, key = jax.random.split(rng)
        x = jax.random.normal(key, (*sample_shape, batch, window, flat))  # one key, batch-shaped noise
        for step in range(self.diffusion_steps):
            rng, key = jax.random.split(rng)
            z = jax.random.normal(key, x.shape)
            x = x + 0.5 * (target - x) + (step < self.diffusion_steps - 1) * 0.3 * z
            x = jnp.clip(x, -self.max_action, self.max_action)
            x = jnp.where(mask, x, z)
        actions = x.reshape(*x.shape[:-1], self.action_horizon, self.action_dim)
        return actions[..., -1, :, :]  # only the last window step


@dataclass(frozen=True)
class OctoModule:
    """Static description of the network (hashable, compared by value, as a flax module is)."""

    image_tokenizers: tuple[tuple[str, str], ...]  # (tokenizer name, observation key)
    language: bool
    readouts: tuple[tuple[str, int], ...]
    heads: tuple[tuple[str, DiffusionActionHead], ...]
    token_embedding_size: int
    max_horizon: int

    @classmethod
    def create(
        cls,
        observation_tokenizers: dict[str, Any],
        task_tokenizers: dict[str, Any],
        heads: dict[str, Any],
        readouts: dict[str, int],
        token_embedding_size: int,
        max_horizon: int,
        **kwargs: Any,
    ) -> OctoModule:
        images = tuple(  # the fake tokenizes images only; other tokenizers get no params and are skipped
            (name, spec["kwargs"]["obs_stack_keys"][0])
            for name, spec in observation_tokenizers.items()
            if spec["kwargs"].get("obs_stack_keys")
        )
        head_defs = tuple((name, DiffusionActionHead(**spec["kwargs"])) for name, spec in heads.items())
        return cls(
            images, "language" in task_tokenizers, tuple(readouts.items()), head_defs, token_embedding_size, max_horizon
        )

    def init(self, rng: jax.Array, observations: dict, tasks: dict, pad_mask: Any, train: bool = False) -> dict:
        d = self.token_embedding_size
        keys = iter(jax.random.split(rng, 64))
        tr: dict[str, jax.Array] = {}
        for name, key in self.image_tokenizers:
            if key not in observations:
                continue  # like Octo: a tokenizer whose input is absent from the example batch gets no params
            h, w = observations[key].shape[2:4]
            tr[f"obs_{name}_projection"] = jax.random.normal(next(keys), (PATCH * PATCH * 3, d)) / 40.0
            tr[f"obs_{name}_pos_embedding"] = 0.5 * jax.random.normal(next(keys), ((h // PATCH) * (w // PATCH), d))
        if self.language:
            tr["task_language_embedding"] = jax.random.normal(next(keys), (VOCAB, d))
        for name, n in self.readouts:
            tr[f"readout_{name}_pos_embedding"] = jax.random.normal(next(keys), (self.max_horizon, n, d))
            tr[f"readout_{name}_mix"] = jax.random.normal(next(keys), (d, d)) / jnp.sqrt(d)
        params = {"octo_transformer": tr}
        for name, head in self.heads:
            params[f"heads_{name}"] = head.init(next(keys), d)
        return {"params": params}

    def apply(
        self,
        variables: dict,
        observations: dict,
        tasks: dict,
        pad_mask: Any,
        train: bool = False,
        method: str = "octo_transformer",
    ) -> dict[str, TokenGroup]:
        if method != "octo_transformer":
            raise NotImplementedError(f"fake octo: apply(method={method!r})")
        return _transformer(self, variables["params"]["octo_transformer"], observations, tasks, pad_mask)

    def bind(self, variables: dict) -> _Bound:
        return _Bound(self, variables["params"])


class _BoundHead:
    def __init__(self, head: DiffusionActionHead, params: dict) -> None:
        self.head, self.params = head, params

    def predict_action(self, transformer_outputs: dict, rng: jax.Array, *args: Any, **kwargs: Any) -> jax.Array:
        return self.head.predict_action(transformer_outputs, rng, *args, params=self.params, **kwargs)


class _Bound:
    def __init__(self, module: OctoModule, params: dict) -> None:
        self.heads = {name: _BoundHead(head, params[f"heads_{name}"]) for name, head in module.heads}


def _transformer(module: OctoModule, p: dict, observations: dict, tasks: dict, pad_mask: Any) -> dict:
    pad_mask = jnp.asarray(pad_mask, dtype=bool)
    batch, window = pad_mask.shape
    if window > module.max_horizon:
        raise AssertionError("horizon must be <= max_horizon")
    out: dict[str, TokenGroup] = {}
    task_tokens = []
    if module.language and "language_instruction" in tasks:
        ids = tasks["language_instruction"]["input_ids"]
        mask = jnp.broadcast_to(tasks["pad_mask_dict"]["language_instruction"][:, None], ids.shape)
        out["task_language"] = TokenGroup(jnp.tanh(p["task_language_embedding"][ids]), mask)
        task_tokens.append(out["task_language"])
    if task_tokens:
        out["task"] = TokenGroup.concatenate(task_tokens)
    obs_groups = []
    for name, key in module.image_tokenizers:
        if key not in observations:
            logging.warning("Skipping observation tokenizer: obs_%s", name)
            continue
        img = observations[key].astype(jnp.float32) / 127.5 - 1.0  # Octo's normalize_images: uint8 in
        b, w, h, wd, c = img.shape
        patches = img.reshape(b, w, h // PATCH, PATCH, wd // PATCH, PATCH, c).transpose(0, 1, 2, 4, 3, 5, 6)
        patches = patches.reshape(b, w, (h // PATCH) * (wd // PATCH), PATCH * PATCH * c)
        tokens = jnp.tanh(patches @ p[f"obs_{name}_projection"] + p[f"obs_{name}_pos_embedding"])
        mask = jnp.broadcast_to(pad_mask[:, :, None], tokens.shape[:-1])
        if "pad_mask_dict" in observations:
            mask = mask & observations["pad_mask_dict"][key][:, :, None]
        out[f"obs_{name}"] = TokenGroup(tokens, mask)
        obs_groups.append(out[f"obs_{name}"])
    obs = TokenGroup.concatenate(obs_groups)
    out["obs"] = obs
    # Readouts read causally: at window step t, the valid observation tokens of steps <= t, plus the task.
    m = obs.mask.astype(jnp.float32)[..., None]
    sums = jnp.cumsum((obs.tokens * m).sum(axis=2), axis=1)
    counts = jnp.cumsum(m.sum(axis=2), axis=1)
    context = sums / jnp.maximum(counts, 1.0)
    if task_tokens:
        tm = out["task"].mask.astype(jnp.float32)[..., None]
        context = context + ((out["task"].tokens * tm).sum(1) / jnp.maximum(tm.sum(1), 1.0))[:, None]
    for name, n in module.readouts:
        pos = p[f"readout_{name}_pos_embedding"][:window]  # (W, n, D): zeros + positional embedding
        tokens = jnp.tanh(context @ p[f"readout_{name}_mix"])[:, :, None, :] + pos[None]
        out[f"readout_{name}"] = TokenGroup(tokens, jnp.ones((batch, window, n), dtype=bool))
    return out
