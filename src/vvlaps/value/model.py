"""The value head V_θ: readout (d) -> 3072 (ReLU) -> 1, as in the paper (~2.4M parameters for d = 768).

Saved as ``value_head.safetensors`` + ``value_head.json`` (readout dim, policy id, suite, training config,
dataset hash). `ValueHead.__call__` is the `ValueFn` the search uses: numpy readouts in, numpy values out.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from vvlaps.errors import ConfigError
from vvlaps.io import atomic_path, write_json

FORMAT = "vvlaps-value-head/1"


class ValueHead(nn.Module):
    """MLP d -> hidden (ReLU) -> 1 (the paper's regression head), or -> ``bins`` logits over [0, 1] (HL-Gauss,
    `vvlaps.value.hlgauss`). Either way ``forward`` returns the value estimate, so the search needs no change."""

    def __init__(self, readout_dim: int, hidden: int = 3072, meta: dict[str, Any] | None = None, bins: int = 1) -> None:
        super().__init__()
        self.readout_dim, self.hidden, self.bins = readout_dim, hidden, bins
        self.net = nn.Sequential(nn.Linear(readout_dim, hidden), nn.ReLU(), nn.Linear(hidden, bins))
        self.meta: dict[str, Any] = dict(meta or {})

    def logits(self, readouts: torch.Tensor) -> torch.Tensor:
        return self.net(readouts)

    def forward(self, readouts: torch.Tensor) -> torch.Tensor:
        out = self.net(readouts)
        if self.bins == 1:
            return out.squeeze(-1)
        from vvlaps.value.hlgauss import expectation

        return expectation(out)

    def __call__(self, readouts):  # type: ignore[override]
        """Tensors in: the differentiable forward. NumPy in (the search's ValueFn): values out, no grad."""
        if isinstance(readouts, torch.Tensor):
            return super().__call__(readouts)
        x = torch.as_tensor(np.asarray(readouts, dtype=np.float32))
        if x.ndim != 2 or x.shape[1] != self.readout_dim:
            raise ConfigError(f"the value head reads [B, {self.readout_dim}] readouts, got {list(x.shape)}")
        was = self.training
        self.eval()
        with torch.no_grad():
            out = super().__call__(x).numpy().astype(np.float64)
        self.train(was)
        return out


def save_value_head(path: str | Path, head: ValueHead) -> Path:
    """Write ``<path>/value_head.safetensors`` and ``value_head.json`` (each atomically)."""
    root = Path(path)
    root.mkdir(parents=True, exist_ok=True)
    with atomic_path(root / "value_head.safetensors") as tmp:
        save_file({k: v.contiguous() for k, v in head.state_dict().items()}, str(tmp), metadata={"format": FORMAT})
    write_json(
        root / "value_head.json",
        {"format": FORMAT, "readout_dim": head.readout_dim, "hidden": head.hidden, "bins": head.bins, **head.meta},
    )
    return root


def load_value_head(path: str | Path) -> ValueHead:
    root = Path(path)
    if root.is_file():
        root = root.parent
    meta_p, w_p = root / "value_head.json", root / "value_head.safetensors"
    if not meta_p.is_file() or not w_p.is_file():
        raise ConfigError(
            f"no value head at {root} (needs value_head.json and value_head.safetensors)",
            "train one with `vvlaps train-value`",
        )
    try:
        meta = json.loads(meta_p.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError):
        meta = None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = f"format {meta.get('format')!r}" if isinstance(meta, dict) else "not a JSON object"
        raise ConfigError(f"{meta_p} is not a vvlaps value head ({found})")
    head = ValueHead(
        int(meta["readout_dim"]),
        int(meta.get("hidden", 3072)),
        {k: v for k, v in meta.items() if k not in ("format", "readout_dim", "hidden", "bins")},
        bins=int(meta.get("bins", 1)),  # heads saved before HL-Gauss existed are regression heads
    )
    try:
        tensors = load_file(str(w_p))
        head.load_state_dict(tensors)
    except (SafetensorError, RuntimeError, OSError) as exc:
        raise ConfigError(
            f"{w_p} does not hold this value head's weights ({str(exc)[:100]})", "retrain or re-download the head"
        ) from None
    return head.eval()
