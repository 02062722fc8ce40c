"""Fake of octo/model/components/base.py: `TokenGroup`, a pytree of tokens (..., n, D) and mask (..., n)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp


@dataclass(frozen=True)
class TokenGroup:
    tokens: Any
    mask: Any

    @classmethod
    def concatenate(cls, groups: list[TokenGroup], axis: int = -2) -> TokenGroup:
        return cls(
            jnp.concatenate([g.tokens for g in groups], axis=axis),
            jnp.concatenate([g.mask for g in groups], axis=axis + 1),
        )


jax.tree_util.register_pytree_node(
    TokenGroup, lambda g: ((g.tokens, g.mask), None), lambda _, children: TokenGroup(*children)
)
