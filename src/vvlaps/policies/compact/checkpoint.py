"""Compact-VLA checkpoints: ``config.json`` + ``model.safetensors`` in one directory; never a pickle.

``config.json`` holds the architecture, the normalisation statistics, the training instructions (their frozen
text embeddings are a tensor in the safetensors file, so a known instruction needs no text model) and the
training record. A directory is written complete in a sibling temp dir, then swapped in.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from vvlaps.errors import ConfigError
from vvlaps.policies.compact.config import CompactConfig
from vvlaps.policies.compact.model import CompactVLA

FORMAT = "vvlaps-compact-vla/1"
TEXT_KEY = "__text_embeddings__"


class CheckpointError(ConfigError):
    pass


@dataclass
class Normalizer:
    """Per-dimension mean/std of proprio and of the 6 arm action dims (the gripper is a ±1 class)."""

    proprio_mean: np.ndarray
    proprio_std: np.ndarray
    action_mean: np.ndarray
    action_std: np.ndarray

    def to_json(self) -> dict[str, list[float]]:
        return {
            k: np.asarray(getattr(self, k), dtype=np.float64).tolist()
            for k in ("proprio_mean", "proprio_std", "action_mean", "action_std")
        }

    @classmethod
    def from_json(cls, d: dict[str, list[float]]) -> Normalizer:
        return cls(**{k: np.asarray(v, dtype=np.float32) for k, v in d.items()})


@dataclass
class Checkpoint:
    config: CompactConfig
    normalizer: Normalizer
    instructions: list[str]
    text_embeddings: np.ndarray  # float32[len(instructions), *config.text_shape]
    model: CompactVLA
    record: dict[str, Any] = field(default_factory=dict)
    # Instructions of tasks the bundle was built to be measured on though no demonstration of them exists (libero_90
    # task 6, whose drawer no expert opens): `registry.check_trained_for` lets them run, counted as they come out.
    evaluated_unseen: list[str] = field(default_factory=list)

    def known_texts(self) -> dict[str, np.ndarray]:
        return dict(zip(self.instructions, self.text_embeddings, strict=True))


def _swap_dir(tmp: Path, final: Path) -> None:
    old = final.with_name(final.name + ".old")
    if old.exists():
        shutil.rmtree(old)
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    if old.exists():
        shutil.rmtree(old)


def save_checkpoint(path: str | Path, ckpt: Checkpoint, extra_files: dict[str, Any] | None = None) -> Path:
    """Write the checkpoint directory; ``extra_files`` maps names to JSON-able objects or tensor dicts."""
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}."))
    try:
        tensors = {k: v.detach().contiguous().clone() for k, v in ckpt.model.state_dict().items()}
        tensors[TEXT_KEY] = torch.from_numpy(np.ascontiguousarray(ckpt.text_embeddings, dtype=np.float32))
        save_file(tensors, str(tmp / "model.safetensors"), metadata={"format": FORMAT})
        meta = {
            "format": FORMAT,
            "model": ckpt.config.to_json(),
            "normalizer": ckpt.normalizer.to_json(),
            "instructions": ckpt.instructions,
            "record": ckpt.record,
        }
        if ckpt.evaluated_unseen:
            meta["evaluated_unseen"] = ckpt.evaluated_unseen
        (tmp / "config.json").write_text(json.dumps(meta, indent=2) + "\n")
        for name, obj in (extra_files or {}).items():
            if isinstance(obj, dict) and obj and all(isinstance(v, torch.Tensor) for v in obj.values()):
                save_file({k: v.contiguous() for k, v in obj.items()}, str(tmp / name))
            else:
                (tmp / name).write_text(json.dumps(obj, indent=2) + "\n")
        os.chmod(tmp, 0o755)
        _swap_dir(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Load and validate a checkpoint directory; every failure is one line naming the problem."""
    root = Path(path)
    cfg_path, weights = root / "config.json", root / "model.safetensors"
    if not root.is_dir():
        raise CheckpointError(
            f"no compact-VLA checkpoint at {root}", "train one with `vvlaps train-policy` or pass the shipped one"
        )
    for p in (cfg_path, weights):
        if not p.is_file():
            raise CheckpointError(f"compact-VLA checkpoint {root} is missing {p.name}", "re-run the training")
    try:
        meta = json.loads(cfg_path.read_text())
    except json.JSONDecodeError as exc:
        raise CheckpointError(
            f"{cfg_path} is not valid JSON ({exc.msg} at line {exc.lineno})", "the checkpoint is damaged"
        ) from None
    if meta.get("format") != FORMAT:
        raise CheckpointError(
            f"{root} is not a compact-VLA checkpoint (format {meta.get('format')!r})", f"expected {FORMAT}"
        )
    cfg = CompactConfig.from_json(meta["model"])
    try:
        tensors = load_file(str(weights))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"{weights} is truncated or corrupt ({str(exc)[:80]})", "re-run the training") from None
    text = tensors.pop(TEXT_KEY, None)
    model = CompactVLA(cfg)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    if missing or unexpected:
        raise CheckpointError(
            f"{weights} does not match its config.json (missing {missing[:3]}, unexpected {unexpected[:3]})",
            "config and weights come from different runs",
        )
    for k, v in expected.items():
        if tuple(tensors[k].shape) != tuple(v.shape):
            raise CheckpointError(
                f"{weights}: '{k}' has shape {list(tensors[k].shape)}, config says {list(v.shape)}",
                "config and weights come from different runs",
            )
    model.load_state_dict(tensors)
    model.eval()
    instructions = list(meta.get("instructions", []))
    emb = text.numpy() if text is not None else np.zeros((0, *cfg.text_shape), np.float32)
    if emb.shape != (len(instructions), *cfg.text_shape):
        raise CheckpointError(
            f"{root}: text embeddings of shape {list(emb.shape)} for {len(instructions)} instructions, config says "
            f"{list(cfg.text_shape)} each",
            "the checkpoint is damaged",
        )
    return Checkpoint(
        cfg,
        Normalizer.from_json(meta["normalizer"]),
        instructions,
        emb,
        model,
        record=meta.get("record", {}),
        evaluated_unseen=list(meta.get("evaluated_unseen", [])),
    )


def read_json(path: Path) -> dict[str, Any] | None:
    with contextlib.suppress(FileNotFoundError, json.JSONDecodeError):
        return json.loads(path.read_text())
    return None
