"""The compact VLA network (PyTorch): FiLM CNNs → transformer with a readout token → deterministic chunk head."""

from __future__ import annotations

import itertools

import torch
from torch import nn

from vvlaps.policies.compact.config import CompactConfig


class FiLMBlock(nn.Module):
    """conv → GroupNorm → FiLM(instruction) → ReLU: the instruction decides which object the features track.

    ReLU rather than GELU in the CNN: on CPU, GELU's backward pass over the 32² feature maps cost ~12% of a
    training step.
    """

    def __init__(self, c_in: int, c_out: int, stride: int, text_dim: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1)
        self.norm = nn.GroupNorm(8, c_out)
        self.film = nn.Linear(text_dim, 2 * c_out)
        nn.init.zeros_(self.film.weight)
        nn.init.zeros_(self.film.bias)

    def forward(self, x: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        gamma, beta = self.film(text).chunk(2, dim=-1)
        h = self.norm(self.conv(x))
        return nn.functional.relu(h * (1 + gamma[..., None, None]) + beta[..., None, None])


class CameraEncoder(nn.Module):
    """uint8-range image [B, 3, S, S] → tokens [B, tokens_per_side², d_model]."""

    def __init__(self, cfg: CompactConfig) -> None:
        super().__init__()
        ch = cfg.cnn_channels
        self.stem = nn.Conv2d(3, ch[0], 4, stride=4)  # patchify: cheap at 128²
        self.stem_norm = nn.GroupNorm(8, ch[0])
        self.blocks = nn.ModuleList(FiLMBlock(a, b, 2, cfg.text_dim) for a, b in itertools.pairwise(ch))
        self.pool = nn.AdaptiveAvgPool2d(cfg.tokens_per_side)
        self.proj = nn.Linear(ch[-1], cfg.d_model)
        self.pos = nn.Parameter(torch.zeros(cfg.tokens_per_side**2, cfg.d_model))
        nn.init.normal_(self.pos, std=0.02)

    def forward(self, img: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        x = nn.functional.relu(self.stem_norm(self.stem(img.mul(1.0 / 127.5).sub_(1.0))))
        for block in self.blocks:
            x = block(x, text)
        x = self.pool(x).flatten(2).transpose(1, 2)  # [B, T, C]
        return self.proj(x) + self.pos


class CompactVLA(nn.Module):
    """Inputs: images [B, n_cams, 3, S, S] (float, 0-255), proprio [B, P] (normalised), text [B, *cfg.text_shape].

    Outputs: arm actions [B, H, 6] (normalised), gripper logits [B, H] (``gripper_levels`` 2) or [B, H, 3] (3:
    open, half open, closed), readout [B, readout_dim].
    With ``text_norm="whiten"`` the instruction embedding first goes through a fixed affine map (buffers
    ``text_mean``, ``text_whiten``, saved with the weights) that `set_text_whitening` sets from the training
    instructions; until then it is the identity. With ``text_tokens`` the per-token rows after the first become
    tokens of their own (with a position embedding); their all-zero padding rows are masked out of attention.
    """

    def __init__(self, cfg: CompactConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.cams = nn.ModuleList(CameraEncoder(cfg) for _ in cfg.cameras)
        self.text_proj = nn.Linear(cfg.text_dim, d)
        self.proprio_proj = nn.Linear(cfg.proprio_dim, d)
        self.readout_token = nn.Parameter(torch.zeros(1, 1, d))
        self.type_emb = nn.Parameter(torch.zeros(3, d))  # text, proprio, readout
        if cfg.text_tokens:
            self.word_pos = nn.Parameter(torch.zeros(cfg.text_tokens, d))
            nn.init.normal_(self.word_pos, std=0.02)
        nn.init.normal_(self.readout_token, std=0.02)
        nn.init.normal_(self.type_emb, std=0.02)
        layer = nn.TransformerEncoderLayer(
            d, cfg.n_heads, cfg.mlp_ratio * d, cfg.dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.transformer = nn.TransformerEncoder(layer, cfg.n_layers, enable_nested_tensor=False)
        self.final_norm = nn.LayerNorm(d)
        self.readout = nn.Sequential(nn.Linear(d, cfg.readout_dim), nn.LayerNorm(cfg.readout_dim))
        out = cfg.chunk_len * (cfg.action_dim - 1 + cfg.gripper_logits)
        self.head = nn.Sequential(
            nn.Linear(cfg.readout_dim, cfg.head_hidden), nn.GELU(), nn.Linear(cfg.head_hidden, out)
        )
        if cfg.text_norm == "whiten":
            self.register_buffer("text_mean", torch.zeros(cfg.text_dim))
            self.register_buffer("text_whiten", torch.eye(cfg.text_dim))

    def set_text_whitening(self, mean: torch.Tensor, matrix: torch.Tensor) -> None:
        """The instruction map `text.whitening` computed from the training instructions (before training)."""
        if self.cfg.text_norm != "whiten":
            raise ValueError("this model feeds the raw instruction embeddings (text_norm='none')")
        self.text_mean.copy_(mean)
        self.text_whiten.copy_(matrix)

    def forward(self, images: torch.Tensor, proprio: torch.Tensor, text: torch.Tensor):
        b = images.shape[0]
        words = None
        if self.cfg.text_tokens:
            text, words = text[:, 0], text[:, 1:]
        if self.cfg.text_norm == "whiten":
            text = (text - self.text_mean) @ self.text_whiten
        tokens = [
            (self.text_proj(text) + self.type_emb[0])[:, None],
            (self.proprio_proj(proprio) + self.type_emb[1])[:, None],
        ]
        tokens += [enc(images[:, i], text) for i, enc in enumerate(self.cams)]
        mask = None
        if words is not None:
            tokens.append(self.text_proj(words) + self.type_emb[0] + self.word_pos)
            pad = words.abs().sum(-1) == 0  # [B, text_tokens]: True where the instruction has no more tokens
            before = sum(t.shape[1] for t in tokens[:-1])
            mask = torch.cat([torch.zeros(b, before, dtype=torch.bool), pad, torch.zeros(b, 1, dtype=torch.bool)], 1)
        tokens.append(self.readout_token.expand(b, -1, -1) + self.type_emb[2])  # last: policy.py's layer hooks
        h = self.final_norm(self.transformer(torch.cat(tokens, dim=1), src_key_padding_mask=mask))
        readout = self.readout(h[:, -1])
        out = self.head(readout).view(b, self.cfg.chunk_len, -1)
        return out[..., :6], (out[..., 6] if self.cfg.gripper_logits == 1 else out[..., 6:]), readout
