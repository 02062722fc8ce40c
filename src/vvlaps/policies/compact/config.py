"""Configuration of the built-in compact VLA (one dataclass, saved as JSON beside the weights)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

from vvlaps.errors import ConfigError


@dataclass(frozen=True)
class CompactConfig:
    """Architecture of the compact VLA.

    Two cameras (agentview + wrist, as policies see them: rotated 180°) go through small FiLM-conditioned CNNs
    into 16 tokens each; with one instruction token (a frozen sentence embedding), one proprio token and one
    readout token they pass a transformer. The readout token's final embedding, projected to `readout_dim`, is
    the policy's readout (the value head's input) and the only input of the action head, as in Octo.
    """

    image_size: int = 128
    cameras: tuple[str, ...] = ("agentview", "robot0_eye_in_hand")
    render_mode: str = "fast"  # the render mode of the training images: run the policy in the same mode
    chunk_len: int = 4
    action_dim: int = 7
    proprio_dim: int = 8
    text_encoder: str = "all-MiniLM-L6-v2"
    text_dim: int = 384
    cnn_channels: tuple[int, ...] = (32, 32, 64)
    tokens_per_side: int = 4  # 4 x 4 tokens per camera
    d_model: int = 128
    n_layers: int = 2
    n_heads: int = 4
    mlp_ratio: int = 4
    dropout: float = 0.0
    readout_dim: int = 768  # as the paper's value head (Octo-base)
    head_hidden: int = 256

    def __post_init__(self) -> None:
        if self.image_size % (4 * 2 ** (len(self.cnn_channels) - 1)) != 0:
            raise ConfigError(f"image_size {self.image_size} must be divisible by the CNN's total stride")
        if self.d_model % self.n_heads:
            raise ConfigError(f"d_model {self.d_model} must be divisible by n_heads {self.n_heads}")
        if self.readout_dim < 1:
            raise ConfigError("readout_dim must be positive")

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> CompactConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"unknown compact-VLA config fields {sorted(unknown)}", "is the checkpoint newer?")
        d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**d)


@dataclass(frozen=True)
class TrainConfig:
    """Behaviour-cloning hyperparameters (`vvlaps train-policy`)."""

    steps: int = 20_000
    batch_size: int = 64
    lr: float = 3e-4
    weight_decay: float = 1e-4
    warmup_steps: int = 500
    min_lr_ratio: float = 0.05
    shift_pixels: int = 8  # random-shift augmentation (pad + random crop), as in DrQ
    grad_clip: float = 1.0
    gripper_loss_weight: float = 0.5
    seed: int = 0
    max_demos_per_task: int | None = None
    checkpoint_every: int = 1000
    threads: int = 0  # torch threads; 0 = torch's default
    extra: dict[str, Any] = field(default_factory=dict)
