"""The value-head recipe's constants (`vvlaps train-value`): torch-free, so the CLI's flags read their defaults here."""

from __future__ import annotations

from dataclasses import dataclass, field

# The paper's preparation (`vvlaps.value.dataset.prepare`): the bottom bin's downsampling and the 90/10 split.
SPLIT_SEED = 42
BALANCE_SEED = 0
# `vvlaps refine-value --target`: which observed return of a search node its row learns (`value.search_rows`).
REFINE_TARGETS = ("outcome", "rollout", "backup")


@dataclass(frozen=True)
class ValueTrainConfig:
    """The paper's value-head recipe, every constant a field (and a `vvlaps train-value` flag).

    Attributes:
        hidden: width of the MLP's hidden layer (d -> hidden (ReLU) -> 1).
        lr: Adam's learning rate, decayed by a cosine to min_lr_ratio of it.
        min_lr_ratio: the final learning rate as a fraction of lr.
        batch_size: rows per gradient step.
        epochs: passes over the training rows; 0 gives an untrained (random) head: an ablation.
        seed: initialisation and batch order.
        shuffle_targets: ablation: permute the targets over the training rows (the head can only learn the mean).
        balance_seed: seed of the bottom-bin downsampling (recorded, and passed to `prepare` by the CLI).
        split_seed: seed of the 90/10 train/val split.
        loss: ``mse`` (the paper's regression) or ``hl-gauss`` (cross-entropy over bins on [0, 1] against
            Gaussian-smoothed targets; Farebrother et al. 2024).
        bins: HL-Gauss bins on [0, 1].
        sigma_ratio: HL-Gauss σ as a multiple of the bin width (0.75: the HL-Gauss paper's recommendation).
        balance: the 90 %-zero imbalance: ``rebalance`` (the paper's bottom-bin downsampling), ``weights``
            (keep every row, weight each by the inverse frequency of its tenth of [0, 1]) or ``none``.
    """

    hidden: int = field(default=3072, metadata={"range": "positive"})
    lr: float = field(default=1e-4, metadata={"range": "positive"})
    min_lr_ratio: float = field(default=0.1, metadata={"range": "fraction"})
    batch_size: int = field(default=64, metadata={"range": "positive"})
    epochs: int = field(default=100, metadata={"range": "nonneg"})
    seed: int = field(default=0, metadata={"range": "nonneg"})
    shuffle_targets: bool = False
    balance_seed: int = field(default=BALANCE_SEED, metadata={"range": "nonneg"})
    split_seed: int = field(default=SPLIT_SEED, metadata={"range": "nonneg"})
    loss: str = field(default="mse", metadata={"choices": ("mse", "hl-gauss")})
    bins: int = field(default=51, metadata={"range": "positive"})
    sigma_ratio: float = field(default=0.75, metadata={"range": "positive"})
    balance: str = field(default="rebalance", metadata={"choices": ("rebalance", "weights", "none")})
