"""Configuration of the built-in compact VLA (one dataclass, saved as JSON beside the weights)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

from vvlaps.errors import ConfigError

# The 3-level gripper's class bounds: a command g is open below the first, closed above the second, half open
# between (the levels are -1, 0, +1; a bound halfway between two). `train.gripper_class` (torch) and
# `data.hdf5.half_open_frames` (numpy, for `demos info`) both read these; this module does not import torch.
GRIPPER_CLASS_BOUNDS = (-0.5, 0.5)


@dataclass(frozen=True)
class CompactConfig:
    """Architecture of the compact VLA.

    Two cameras (agentview + wrist, as policies see them: rotated 180°) go through small FiLM-conditioned CNNs
    into 16 tokens each; with one instruction token (a frozen sentence embedding), one proprio token and one
    readout token they pass a transformer. The readout token's final embedding, projected to `readout_dim`, is
    the policy's readout (the value head's input) and the only input of the action head, as in Octo.

    Attributes:
        image_size: side in pixels of the square camera images (divisible by the CNN's total stride).
        render_mode: the render mode of the training images: run the policy in the same mode.
        tokens_per_side: a camera gives tokens_per_side x tokens_per_side tokens.
        d_model: width of the transformer.
        n_layers: transformer layers.
        readout_dim: size of the readout (the value head's input; 768 as Octo-base's, the paper's).
        text_norm: ``none``: the instruction embeddings as encoded; ``whiten``: centred and whitened within the
            span of the training instructions first (`text.whitening`). MiniLM puts libero_spatial's "on the
            ramekin" and "next to the ramekin" at cosine 0.995; whitened, the policy tells such instructions apart,
            but on libero_spatial it validated ~10 points lower than on the raw embeddings (docs/design.md).
        text_tokens: 0: one instruction token, the pooled sentence embedding; N: that token plus up to N more, the
            sentence model's per-token embeddings (`text.encode_tokens`), as Octo reads its text model's tokens.
            The pooled one still drives the CNNs' FiLM (and is the one `text_norm` whitens). LIBERO's longest
            instruction is 21 tokens.
        gripper_levels: 2: the gripper as open / closed (-1 / +1), one binary class as Octo's; 3: open, half open
            (0), closed, one 3-way class. The experts descend half open where the open hand has no room (a bowl in
            libero_spatial's drawer: the open outer finger ≤ 2 mm from the drawer's wall); a binary head reads that
            as open and comes down on the wall (docs/design.md).
    """

    image_size: int = field(default=128, metadata={"range": "positive"})
    cameras: tuple[str, ...] = ("agentview", "robot0_eye_in_hand")
    render_mode: str = "fast"
    chunk_len: int = 4
    action_dim: int = 7
    proprio_dim: int = 8
    text_encoder: str = "all-MiniLM-L6-v2"
    text_dim: int = 384
    cnn_channels: tuple[int, ...] = (32, 32, 64)
    tokens_per_side: int = 4
    d_model: int = field(default=128, metadata={"range": "positive"})
    n_layers: int = field(default=2, metadata={"range": "positive", "flag": "--layers"})
    n_heads: int = 4
    mlp_ratio: int = 4
    dropout: float = 0.0
    readout_dim: int = field(default=768, metadata={"range": "positive"})
    head_hidden: int = 256
    text_norm: str = field(default="none", metadata={"choices": ("none", "whiten")})
    text_tokens: int = field(default=0, metadata={"range": "nonneg"})
    gripper_levels: int = field(default=2, metadata={"choices": (2, 3)})

    def __post_init__(self) -> None:
        if self.image_size % (4 * 2 ** (len(self.cnn_channels) - 1)) != 0:
            raise ConfigError(f"image_size {self.image_size} must be divisible by the CNN's total stride")
        if self.d_model % self.n_heads:
            raise ConfigError(f"d_model {self.d_model} must be divisible by n_heads {self.n_heads}")
        if self.readout_dim < 1:
            raise ConfigError("readout_dim must be positive")
        if self.gripper_levels not in (2, 3):
            raise ConfigError(f"gripper_levels {self.gripper_levels} is not 2 or 3", "choose 2 (open/closed) or 3")
        if self.text_norm not in ("whiten", "none"):
            raise ConfigError(f"unknown text_norm '{self.text_norm}'", "choose whiten or none")

    @property
    def gripper_logits(self) -> int:
        """Gripper outputs per chunk step: one binary logit (2 levels), or one logit per level."""
        return 1 if self.gripper_levels == 2 else self.gripper_levels

    @property
    def text_shape(self) -> tuple[int, ...]:
        """The shape of one instruction's input (`text.instruction_input`)."""
        return (1 + self.text_tokens, self.text_dim) if self.text_tokens else (self.text_dim,)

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
    """Behaviour-cloning hyperparameters (`vvlaps train-policy`).

    Attributes:
        steps: gradient steps in all (a resumed run goes on up to this count).
        batch_size: frames per step.
        lr: AdamW's peak learning rate, after a linear warm-up and before a cosine decay to min_lr_ratio of it.
        warmup_steps: steps of the linear warm-up (`vvlaps train-policy`: min(500, steps / 10)).
        shift_pixels: random-shift augmentation (pad + random crop), as in DrQ.
        seed: initialisation, batch order and augmentation.
        max_demos_per_task: use at most this many demos per instruction; unset (None): every demo.
        move_from_start: the frames before a demonstration's first arm motion (the expert holding still until a
            reset's objects settle, `experts.basic.Settle`) take the chunk that starts at that motion as their
            target. libero_spatial task 5's demonstrations hold still for 12 steps (3 chunks; the other tasks 4);
            trained on them as they are, the policy held still at the reset for all 220 steps (docs/design.md).
        checkpoint_every: steps between checkpoints (a stopped run resumes from the last one).
        threads: torch CPU threads (0: torch's default).
    """

    steps: int = field(default=20_000, metadata={"range": "positive"})
    batch_size: int = field(default=64, metadata={"range": "positive"})
    lr: float = field(default=3e-4, metadata={"range": "positive"})
    weight_decay: float = 1e-4
    warmup_steps: int = 500
    min_lr_ratio: float = 0.05
    shift_pixels: int = 8
    grad_clip: float = 1.0
    gripper_loss_weight: float = 0.5
    seed: int = field(default=0, metadata={"range": "nonneg"})
    max_demos_per_task: int | None = field(default=None, metadata={"range": "positive"})
    move_from_start: bool = False
    checkpoint_every: int = field(default=1000, metadata={"range": "positive"})
    threads: int = field(default=0, metadata={"range": "nonneg"})
    extra: dict[str, Any] = field(default_factory=dict)
