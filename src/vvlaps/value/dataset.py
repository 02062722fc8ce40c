"""Value-head data, prepared exactly as the paper (§3.2): 10 equal-width bins of G on [0, 1]; the bottom bin
downsampled (seeded) to the size of the other nine together; a 90/10 train/val split with seed 42."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from vvlaps.data.rollouts import FORMAT
from vvlaps.errors import ConfigError
from vvlaps.value.config import BALANCE_SEED, SPLIT_SEED

N_BINS = 10
VAL_FRACTION = 0.1


@dataclass
class ValueData:
    readouts: np.ndarray  # float32[N, D]
    targets: np.ndarray  # float64[N]
    step: np.ndarray
    steps_to_end: np.ndarray
    task: np.ndarray
    init_state: np.ndarray
    episode: np.ndarray
    success: np.ndarray
    attrs: dict[str, Any]
    fingerprint: str

    def __len__(self) -> int:
        return len(self.targets)

    def subset(self, idx: np.ndarray) -> ValueData:
        fields = ("readouts", "targets", "step", "steps_to_end", "task", "init_state", "episode", "success")
        return ValueData(**{k: getattr(self, k)[idx] for k in fields}, attrs=self.attrs, fingerprint=self.fingerprint)


def load_value_data(path: str | Path) -> ValueData:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"no rollout file at {path}", "collect one with `vvlaps collect`")
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise ConfigError(f"{path} is not an hdf5 file", "collect one with `vvlaps collect`") from None
    with f:
        if f.attrs.get("format") != FORMAT:
            raise ConfigError(f"{path} is not a `vvlaps collect` file (format {f.attrs.get('format')!r})")
        attrs = {k: _decode(v) for k, v in f.attrs.items()}
        d = {k: f[k][()] for k in ("readouts", "G", "step", "steps_to_end", "task", "init_state", "episode", "success")}
    h = hashlib.blake2b(digest_size=8)
    h.update(d["readouts"].tobytes())
    h.update(d["G"].tobytes())
    return ValueData(
        d["readouts"].astype(np.float32),
        d["G"].astype(np.float64),
        d["step"],
        d["steps_to_end"],
        d["task"],
        d["init_state"],
        d["episode"],
        d["success"].astype(bool),
        attrs,
        h.hexdigest(),
    )


def _decode(v: Any) -> Any:
    if isinstance(v, bytes):
        v = v.decode()
    if isinstance(v, str) and v[:1] in "[{":
        try:
            return json.loads(v)
        except json.JSONDecodeError:
            return v
    return v.item() if isinstance(v, np.generic) else v


def bin_index(targets: np.ndarray, n_bins: int = N_BINS) -> np.ndarray:
    """Equal-width bins on [0, 1]; G = 1 falls in the top bin."""
    return np.clip((np.asarray(targets) * n_bins).astype(int), 0, n_bins - 1)


def rebalance(targets: np.ndarray, seed: int = 0, n_bins: int = N_BINS) -> np.ndarray:
    """Indices kept: all of bins 1-9, and as many of bin 0 (seeded choice) as bins 1-9 hold together."""
    bins = bin_index(targets, n_bins)
    low, rest = np.flatnonzero(bins == 0), np.flatnonzero(bins > 0)
    if len(low) > len(rest):
        low = np.sort(np.random.default_rng(seed).choice(low, size=len(rest), replace=False))
    return np.sort(np.concatenate([low, rest]))


def split(n: int, val_fraction: float = VAL_FRACTION, seed: int = SPLIT_SEED) -> tuple[np.ndarray, np.ndarray]:
    perm = np.random.default_rng(seed).permutation(n)
    n_val = round(n * val_fraction)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


@dataclass
class PreparedValueData:
    raw: ValueData
    train: ValueData
    val: ValueData
    balanced: int

    def table(self) -> dict[str, Any]:
        """The paper's dataset table: raw, % zero, balanced, train, val."""
        raw = self.raw
        return {
            "raw": len(raw),
            "pct_zero": 100.0 * float(np.mean(raw.targets == 0)) if len(raw) else 0.0,
            "balanced": self.balanced,
            "train": len(self.train),
            "val": len(self.val),
        }


def prepare(
    data: ValueData, balance_seed: int = BALANCE_SEED, split_seed: int = SPLIT_SEED, rebalanced: bool = True
) -> PreparedValueData:
    """The paper's preparation: rebalance (unless ``rebalanced`` is False: every row kept), then split 90/10."""
    keep = rebalance(data.targets, balance_seed) if rebalanced else np.arange(len(data))
    balanced = data.subset(keep)
    tr, va = split(len(balanced), seed=split_seed)
    return PreparedValueData(data, balanced.subset(tr), balanced.subset(va), len(balanced))
