"""`vvlaps train-policy`: behaviour cloning of the compact VLA, seeded and resumable.

Every `checkpoint_every` steps the model and the optimizer state are written to ``OUT`` (safetensors + JSON);
rerunning the same command continues from there. Batches are drawn from a generator seeded by (seed, step),
so a resumed run draws exactly the batches the uninterrupted run would have.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vvlaps.errors import ConfigError
from vvlaps.policies.compact import text as text_encoder
from vvlaps.policies.compact.checkpoint import Checkpoint, load_checkpoint, read_json, save_checkpoint
from vvlaps.policies.compact.config import GRIPPER_CLASS_BOUNDS, CompactConfig, TrainConfig
from vvlaps.policies.compact.dataset import BCData, load_bc_data, random_shift
from vvlaps.policies.compact.model import CompactVLA
from vvlaps.progress import JobProgress

STATE_FILE, OPTIM_FILE = "train_state.json", "optimizer.safetensors"


def lr_at(step: int, cfg: TrainConfig) -> float:
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    frac = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    return cfg.lr * (cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * min(frac, 1.0))))


def _optim_tensors(opt: torch.optim.Optimizer) -> dict[str, torch.Tensor]:
    out = {}
    for idx, st in opt.state_dict()["state"].items():
        for k, v in st.items():
            out[f"{idx}.{k}"] = v if isinstance(v, torch.Tensor) else torch.tensor(v)
    return out


def _load_optim(opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor]) -> None:
    sd = opt.state_dict()
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, v in tensors.items():
        idx, k = key.split(".", 1)
        state.setdefault(int(idx), {})[k] = v
    sd["state"] = state
    opt.load_state_dict(sd)


def gripper_class(g: torch.Tensor) -> torch.Tensor:
    """A 3-level gripper command's class: 0 open (-1), 1 half open (0), 2 closed (+1); between, the nearest."""
    low, high = GRIPPER_CLASS_BOUNDS
    return (g > low).long() + (g > high).long()


def batch_loss(
    model: CompactVLA,
    data: BCData,
    texts: torch.Tensor,
    norm,
    idx: np.ndarray,
    cfg: TrainConfig,
    gen: torch.Generator | None,
) -> tuple[torch.Tensor, dict[str, float]]:
    images = data.images[torch.from_numpy(idx)]
    if gen is not None:
        images = random_shift(images, cfg.shift_pixels, gen)
    images = images.float()
    proprio = torch.from_numpy((data.proprio[idx] - norm.proprio_mean) / norm.proprio_std)
    text = texts[torch.from_numpy(data.text_index[idx])]
    target = torch.from_numpy(data.actions[data.chunk_index[idx]])  # [B, H, 7]
    mask = torch.from_numpy(data.chunk_mask[idx]).float()
    arm_t = (target[..., :6] - torch.from_numpy(norm.action_mean)) / torch.from_numpy(norm.action_std)
    arm, grip, _ = model(images, proprio, text)
    denom = mask.sum().clamp(min=1.0)
    l_arm = ((arm - arm_t).abs().mean(-1) * mask).sum() / denom
    if model.cfg.gripper_levels == 2:
        per = torch.nn.functional.binary_cross_entropy_with_logits(grip, (target[..., 6] > 0).float(), reduction="none")
    else:
        per = torch.nn.functional.cross_entropy(
            grip.flatten(0, 1), gripper_class(target[..., 6]).flatten(), reduction="none"
        )
        per = per.view(mask.shape)
    l_grip = (per * mask).sum() / denom
    loss = l_arm + cfg.gripper_loss_weight * l_grip
    return loss, {"loss": loss.item(), "arm_l1": l_arm.item(), "grip_bce": l_grip.item()}


def train_policy(
    data_paths: list[str],
    out: str | Path,
    model_cfg: CompactConfig,
    cfg: TrainConfig,
    progress: bool = True,
    log_every: int = 50,
    stop_after: int | None = None,
) -> dict[str, Any]:
    """Train (or resume) a compact VLA on LIBERO-layout demonstrations; returns the training record.

    ``stop_after`` ends this invocation after that many steps (with a checkpoint), e.g. to fit a time slot;
    running again continues exactly where it stopped.
    """
    from vvlaps.provenance import provenance

    out = Path(out)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    data = load_bc_data(
        data_paths, model_cfg.image_size, model_cfg.chunk_len, cfg.max_demos_per_task, cfg.move_from_start
    )
    state = read_json(out / STATE_FILE)
    if state is not None and state.get("data_fingerprint") != data.fingerprint:
        raise ConfigError(f"{out} holds a run trained on other data", "choose a new --out or the same --data")
    if state is not None:
        ckpt = load_checkpoint(out)
        if ckpt.config != model_cfg:
            raise ConfigError(f"{out} holds a run with another architecture", "choose a new --out")
        model, norm = ckpt.model.train(), ckpt.normalizer
        start = int(state["step"])
    else:  # built before the text encoder runs: loading it (on a cache miss) draws from torch's generator
        model, norm, start = CompactVLA(model_cfg).train(), data.normalizer(), 0
    emb = text_encoder.instruction_input(data.instructions, model_cfg.text_tokens)
    texts = torch.from_numpy(emb)
    if state is None and model_cfg.text_norm == "whiten":
        model.set_text_whitening(*map(torch.from_numpy, text_encoder.whitening(emb)))
    decay = [p for n, p in model.named_parameters() if p.ndim >= 2 and "pos" not in n]
    no_decay = [p for n, p in model.named_parameters() if p.ndim < 2 or "pos" in n]
    opt = torch.optim.AdamW(
        [{"params": decay, "weight_decay": cfg.weight_decay}, {"params": no_decay, "weight_decay": 0.0}], lr=cfg.lr
    )
    if state is not None and (out / OPTIM_FILE).is_file():
        from safetensors.torch import load_file

        _load_optim(opt, load_file(str(out / OPTIM_FILE)))
    history: list[dict[str, float]] = list(state.get("history", [])) if state else []
    elapsed0 = float(state.get("train_seconds", 0.0)) if state else 0.0
    t0 = time.perf_counter()

    def save(step: int) -> None:
        record = {
            "train_config": asdict(cfg),
            "data": [str(p) for p in data_paths],
            "data_fingerprint": data.fingerprint,
            "num_demos": data.num_demos,
            "num_frames": len(data),
            "steps_done": step,
            "train_seconds": round(elapsed0 + time.perf_counter() - t0, 1),
            "history": history[-200:],
            "provenance": provenance(),
        }
        ckpt = Checkpoint(model_cfg, norm, data.instructions, emb, model, record)
        st = {
            "step": step,
            "data_fingerprint": data.fingerprint,
            "history": history,
            "train_seconds": record["train_seconds"],
        }
        save_checkpoint(out, ckpt, extra_files={OPTIM_FILE: _optim_tensors(opt), STATE_FILE: st})

    with JobProgress("train-policy", cfg.steps, completed=start, enabled=progress) as bar:
        running: dict[str, float] = {}
        count = 0
        end = cfg.steps if stop_after is None else min(cfg.steps, start + stop_after)
        for step in range(start, end):
            rng = np.random.default_rng([cfg.seed, step])
            gen = torch.Generator().manual_seed(int(rng.integers(1 << 62)))
            idx = rng.integers(0, len(data), size=cfg.batch_size)
            for g in opt.param_groups:
                g["lr"] = lr_at(step, cfg)
            loss, parts = batch_loss(model, data, texts, norm, idx, cfg, gen)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            for k, v in parts.items():
                running[k] = running.get(k, 0.0) + v
            count += 1
            if (step + 1) % log_every == 0 or step + 1 == cfg.steps:
                row = {"step": step + 1, "lr": lr_at(step, cfg), **{k: v / count for k, v in running.items()}}
                history.append(row)
                running, count = {}, 0
                bar.note(f"loss {row['loss']:.4f} arm {row['arm_l1']:.4f} grip {row['grip_bce']:.4f}")
            bar.advance()
            if (step + 1) % cfg.checkpoint_every == 0 and step + 1 < end:
                save(step + 1)
    save(end)
    return load_checkpoint(out).record
