"""HL-Gauss: value regression as classification over bins on [0, 1] (Farebrother et al., 2024, "Stop Regressing:
Training Value Functions via Classification for Scalable Deep RL", §3).

A scalar target y becomes the probabilities a Gaussian N(y, σ²), truncated to the support [0, 1], puts on each
bin; the head is trained with cross-entropy against them and predicts the expectation over the bin centres. The
paper's recommendation is σ = 0.75 × the bin width (its §4.2), the default here.
"""

from __future__ import annotations

import math

import numpy as np
import torch

V_MIN, V_MAX = 0.0, 1.0  # Monte Carlo returns γ^(T-t) on success, else 0
SIGMA_RATIO = 0.75


def edges(bins: int) -> torch.Tensor:
    return torch.linspace(V_MIN, V_MAX, bins + 1, dtype=torch.float32)


def centers(bins: int) -> torch.Tensor:
    e = edges(bins)
    return (e[:-1] + e[1:]) / 2


def sigma_for(bins: int, ratio: float = SIGMA_RATIO) -> float:
    return ratio * (V_MAX - V_MIN) / bins


def targets(y: torch.Tensor, bins: int, sigma: float) -> torch.Tensor:
    """float32[B, bins]: each row sums to 1 (the truncated Gaussian's mass per bin)."""
    e = edges(bins).to(y.device)
    cdf = 0.5 * (1 + torch.special.erf((e[None, :] - y[:, None]) / (sigma * math.sqrt(2))))
    mass = cdf[:, 1:] - cdf[:, :-1]
    return mass / (cdf[:, -1:] - cdf[:, :1]).clamp_min(1e-12)


def expectation(logits: torch.Tensor) -> torch.Tensor:
    return torch.softmax(logits, dim=-1) @ centers(logits.shape[-1]).to(logits.device)


def bin_weights(y: np.ndarray, n_bins: int = 10) -> np.ndarray:
    """Per-row weights, inversely proportional to how many rows share the row's tenth of [0, 1], mean 1: the
    class-weight answer to the 90 %-zero imbalance (instead of dropping zeros, as the paper's rebalancing does)."""
    b = np.clip((np.asarray(y) * n_bins).astype(int), 0, n_bins - 1)
    counts = np.bincount(b, minlength=n_bins).astype(np.float64)
    w = 1.0 / counts[b]
    return (w / w.mean()).astype(np.float32)
