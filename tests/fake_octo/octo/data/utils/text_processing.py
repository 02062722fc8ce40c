"""Fake of octo/data/utils/text_processing.py: `HFTokenizer` without Hugging Face.

The real one wraps ``AutoTokenizer.from_pretrained("t5-base")`` with max_length 16, padding to max_length,
truncation and numpy output; this one maps words to ids with crc32, with the same output dict and shapes.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

VOCAB = 1000


@dataclass(frozen=True)
class HFTokenizer:
    tokenizer_name: str = "t5-base"
    tokenizer_kwargs: dict[str, Any] = field(default_factory=lambda: {"max_length": 16})
    encode_with_model: bool = False

    def __hash__(self) -> int:
        return hash(self.tokenizer_name)

    def encode(self, strings: Sequence[str]) -> dict[str, np.ndarray]:
        length = int(self.tokenizer_kwargs.get("max_length", 16))
        ids = np.zeros((len(strings), length), dtype=np.int32)
        for i, s in enumerate(strings):
            words = [1 + zlib.crc32(w.encode()) % (VOCAB - 1) for w in s.lower().split()][:length]  # truncation
            ids[i, : len(words)] = words
        return {"input_ids": ids, "attention_mask": (ids > 0).astype(np.int32)}
