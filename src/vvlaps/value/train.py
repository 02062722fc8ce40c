"""`vvlaps train-value`: the paper's value-head recipe (`ValueTrainConfig`, in `vvlaps.value.config`).

MLP d -> 3072 (ReLU) -> 1; Adam, lr 1e-4 with cosine decay to 0.1x; batch 64; 100 epochs; MSE on G_t. Beyond the
paper: ``loss=hl-gauss`` (a categorical head, `vvlaps.value.hlgauss`) and ``balance=weights`` (class weights).
Ablations: ``shuffle_targets`` (permute G over the training rows: the head can only learn the mean) and
``epochs=0`` (an untrained, randomly initialised head).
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
from vvlaps.progress import JobProgress
from vvlaps.value.config import ValueTrainConfig
from vvlaps.value.dataset import PreparedValueData
from vvlaps.value.model import ValueHead, save_value_head


def _mse(head: ValueHead, x: np.ndarray, y: np.ndarray) -> float:
    if len(y) == 0:
        return float("nan")
    with torch.no_grad():
        pred = head(torch.from_numpy(x)).numpy()
    return float(np.mean((pred - y) ** 2))


def _loss(cfg: ValueTrainConfig, y_train: np.ndarray):
    """(head, x, y, row indices) -> the batch's loss: MSE, or HL-Gauss cross-entropy; with ``balance=weights``
    each row weighted by the inverse frequency of its tenth of [0, 1]."""
    from vvlaps.value import hlgauss

    weights = torch.from_numpy(hlgauss.bin_weights(y_train)) if cfg.balance == "weights" else None
    sigma = hlgauss.sigma_for(cfg.bins, cfg.sigma_ratio)

    def loss(head: ValueHead, x: torch.Tensor, y: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        if cfg.loss == "mse":
            per_row = (head(x) - y) ** 2
        else:
            logp = torch.log_softmax(head.logits(x), dim=-1)
            per_row = -(hlgauss.targets(y, cfg.bins, sigma) * logp).sum(dim=-1)
        return (per_row * weights[idx]).mean() if weights is not None else per_row.mean()

    return loss


def train_value_head(
    prep: PreparedValueData, cfg: ValueTrainConfig, out: str | Path | None = None, progress: bool = True
) -> tuple[ValueHead, dict[str, Any]]:
    """Train on ``prep.train``, report on ``prep.val``; saved to ``out`` when given."""
    if len(prep.train) == 0:
        raise ConfigError("the value dataset has no training rows", "collect more rollouts")
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    x_tr, y_tr = prep.train.readouts, prep.train.targets.astype(np.float32)
    if cfg.shuffle_targets:
        y_tr = y_tr[rng.permutation(len(y_tr))]
    x_va, y_va = prep.val.readouts, prep.val.targets.astype(np.float32)
    d = x_tr.shape[1]
    head = ValueHead(d, cfg.hidden, bins=cfg.bins if cfg.loss == "hl-gauss" else 1)
    loss_fn = _loss(cfg, y_tr)
    opt = torch.optim.Adam(head.parameters(), lr=cfg.lr)
    steps_per_epoch = math.ceil(len(y_tr) / cfg.batch_size)
    total = max(1, cfg.epochs * steps_per_epoch)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * min(s / total, 1)))
    )
    xt, yt = torch.from_numpy(x_tr), torch.from_numpy(y_tr)
    history = []
    t0 = time.perf_counter()
    head.train()
    with JobProgress("train-value", cfg.epochs, enabled=progress) as bar:
        for epoch in range(cfg.epochs):
            perm = torch.from_numpy(rng.permutation(len(yt)))
            total_loss = 0.0
            for b in range(steps_per_epoch):
                idx = perm[b * cfg.batch_size : (b + 1) * cfg.batch_size]
                loss = loss_fn(head, xt[idx], yt[idx], idx)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                sched.step()
                total_loss += loss.item() * len(idx)
            head.eval()
            row = {"epoch": epoch + 1, "train_loss": total_loss / len(yt), "val_mse": _mse(head, x_va, y_va)}
            head.train()
            history.append(row)
            bar.advance(info=f"train {cfg.loss} {row['train_loss']:.4f} val MSE {row['val_mse']:.4f}")
    head.eval()
    const = float(np.mean(y_tr))  # the constant predictor: the training mean
    record = {
        "train_config": asdict(cfg),
        "dataset": prep.table(),
        "dataset_fingerprint": prep.raw.fingerprint,
        "val_mse": _mse(head, x_va, y_va),
        "val_mse_constant": float(np.mean((y_va - const) ** 2)) if len(y_va) else float("nan"),
        "constant": const,
        "train_seconds": round(time.perf_counter() - t0, 1),
        "history": history,
    }
    record["val_mse_ratio"] = record["val_mse"] / record["val_mse_constant"] if record["val_mse_constant"] else None
    attrs = prep.raw.attrs
    head.meta = {
        "policy": attrs.get("policy"),
        "policy_spec": attrs.get("policy_spec"),
        "suite": attrs.get("suite"),
        "gamma": attrs.get("gamma"),
        # Search checks that the policy emits the same features (`search.mcts.check_fit`).
        "readout_layers": attrs.get("readout_layers", "last"),
        "training": record,
    }
    if out is not None:
        save_value_head(out, head)
    return head, record
