"""Behaviour-cloning data: frames of LIBERO-layout hdf5 files, with the next H actions as the target chunk."""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from vvlaps.data.hdf5 import DemoFile, first_motion, policy_view
from vvlaps.errors import ConfigError
from vvlaps.policies.compact.checkpoint import Normalizer

IMAGE_KEYS = ("agentview_rgb", "eye_in_hand_rgb")  # -> agentview, robot0_eye_in_hand


@dataclass
class BCData:
    """All frames in memory. images: uint8[N, 2, 3, S, S] (policy view); targets index frames of one demo."""

    images: torch.Tensor
    proprio: np.ndarray  # float32[N, 8]
    actions: np.ndarray  # float32[N, 7]
    text_index: np.ndarray  # int64[N] into instructions
    chunk_index: np.ndarray  # int64[N, H]: frames whose actions form the target chunk (clipped at the demo end)
    chunk_mask: np.ndarray  # bool[N, H]: False past the demo end
    instructions: list[str]
    num_demos: int
    fingerprint: str

    def __len__(self) -> int:
        return len(self.actions)

    def normalizer(self) -> Normalizer:
        return Normalizer(
            proprio_mean=self.proprio.mean(0),
            proprio_std=np.maximum(self.proprio.std(0), 1e-3),
            action_mean=self.actions[:, :6].mean(0),
            action_std=np.maximum(self.actions[:, :6].std(0), 1e-2),
        )


def _resize(frames: np.ndarray, size: int) -> np.ndarray:
    if frames.shape[1] == size and frames.shape[2] == size:
        return frames
    t = torch.from_numpy(frames).permute(0, 3, 1, 2).float()
    t = torch.nn.functional.interpolate(t, size=(size, size), mode="bilinear", antialias=True, align_corners=False)
    return t.round().clamp(0, 255).byte().permute(0, 2, 3, 1).numpy()


def camera_frames(obs, key: str, size: int) -> torch.Tensor:
    """uint8[T, 3, S, S]: camera ``key`` of a demo's ``obs`` group at ``size``², as policies see it."""
    return torch.from_numpy(policy_view(_resize(obs[key][()], size))).permute(0, 3, 1, 2)


def demo_proprio(obs) -> np.ndarray:
    """float32[T, 8]: end-effector state and gripper state, the policy's proprio input."""
    return np.concatenate([obs["ee_states"][()], obs["gripper_states"][()]], 1).astype(np.float32)


def load_bc_data(
    paths: Sequence[str | Path],
    image_size: int,
    chunk_len: int,
    max_demos_per_task: int | None = None,
    move_from_start: bool = False,
) -> BCData:
    """Read every demo of every file (official LIBERO files too); at most ``max_demos_per_task`` per instruction.

    Frames go straight into one preallocated uint8 tensor: the images are most of the memory (~100 KB a frame
    at 128²), so no intermediate copy of the whole set is ever made.
    """
    per_text: dict[str, int] = {}
    chosen = []  # (path, ref) of every demo used, in order
    for path in paths:
        with DemoFile(path) as f:
            for ref in f.refs():
                if ref.length == 0:
                    continue
                if max_demos_per_task is not None and per_text.get(ref.instruction, 0) >= max_demos_per_task:
                    continue
                per_text[ref.instruction] = per_text.get(ref.instruction, 0) + 1
                chosen.append((path, ref))
    if not chosen:
        raise ConfigError(f"no demonstrations found in {', '.join(map(str, paths))}", "check the --data files")
    total = sum(ref.length for _, ref in chosen)
    images = torch.empty((total, len(IMAGE_KEYS), 3, image_size, image_size), dtype=torch.uint8)
    prop, acts, tidx, cidx, cmask = [], [], [], [], []
    instructions: list[str] = []
    offset = 0
    fp = hashlib.blake2b(digest_size=8)
    for path in dict.fromkeys(p for p, _ in chosen):
        with DemoFile(path) as f:
            for _, ref in (c for c in chosen if c[0] == path):
                g = f.demo_group(ref.key)
                obs = g["obs"]
                missing = [k for k in (*IMAGE_KEYS, "ee_states", "gripper_states") if k not in obs]
                if missing:
                    raise ConfigError(f"{path}:{ref.key} lacks obs/{missing[0]}", "a LIBERO-layout file has it")
                t = ref.length
                for c, key in enumerate(IMAGE_KEYS):
                    images[offset : offset + t, c] = camera_frames(obs, key, image_size)
                a = g["actions"][()].astype(np.float32)
                if ref.instruction not in instructions:
                    instructions.append(ref.instruction)
                prop.append(demo_proprio(obs))
                acts.append(a)
                tidx.append(np.full(t, instructions.index(ref.instruction)))
                fp.update(a.tobytes())
                k = np.arange(t)[:, None] + np.arange(chunk_len)[None]
                if move_from_start:  # (`TrainConfig.move_from_start`; a run trained without it refuses to resume)
                    start = first_motion(a)
                    k[:start] = start + np.arange(chunk_len)[None]
                    fp.update(b"move_from_start")
                cidx.append(offset + np.minimum(k, t - 1))
                cmask.append(k < t)
                offset += t
    return BCData(
        images=images,
        proprio=np.concatenate(prop),
        actions=np.concatenate(acts),
        text_index=np.concatenate(tidx),
        chunk_index=np.concatenate(cidx),
        chunk_mask=np.concatenate(cmask),
        instructions=instructions,
        num_demos=len(chosen),
        fingerprint=fp.hexdigest(),
    )


def random_shift(images: torch.Tensor, pad: int, gen: torch.Generator) -> torch.Tensor:
    """DrQ-style augmentation: shift each image by up to ``pad`` pixels, replicating its edges.

    The same as replicate-padding by ``pad`` and cropping back at a random offset, done as two gathers with
    clamped indices, on uint8 (a Python loop over the crops cost ~0.2 s a training step on CPU).
    """
    if pad <= 0:
        return images
    b, c, ch, h, w = images.shape
    n = b * c
    flat = images.reshape(n, ch, h, w)
    dy = torch.randint(0, 2 * pad + 1, (n,), generator=gen) - pad
    dx = torch.randint(0, 2 * pad + 1, (n,), generator=gen) - pad
    ys = (torch.arange(h)[None] + dy[:, None]).clamp_(0, h - 1)
    xs = (torch.arange(w)[None] + dx[:, None]).clamp_(0, w - 1)
    rows = torch.gather(flat, 2, ys[:, None, :, None].expand(n, ch, h, w))
    return torch.gather(rows, 3, xs[:, None, None, :].expand(n, ch, h, w)).reshape(b, c, ch, h, w)
