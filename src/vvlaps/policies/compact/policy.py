"""`CompactPolicy`: the compact VLA behind the `Policy` protocol (batched, deterministic, with a readout)."""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from vvlaps.errors import ConfigError
from vvlaps.policies.base import PolicyOutput
from vvlaps.policies.compact import text as text_encoder
from vvlaps.policies.compact.checkpoint import Checkpoint, load_checkpoint
from vvlaps.sim.types import CameraSpec, Observation


def images_tensor(batch: Sequence[dict[str, np.ndarray]], cameras: Sequence[str]) -> torch.Tensor:
    """uint8 HWC images (policy view) -> float [B, n_cams, 3, H, W] in 0-255."""
    arr = np.stack([np.stack([obs[c] for c in cameras]) for obs in batch])  # [B, C, H, W, 3]
    return torch.from_numpy(arr).permute(0, 1, 4, 2, 3).float()


# The value feature (issue: multi-layer readouts): ``last`` = the readout head's output (readout_dim, the
# paper's choice: the final layer); ``mean`` / ``concat`` = the readout token's state after every transformer
# layer, averaged (d_model) or concatenated (n_layers x d_model).
READOUT_LAYERS = ("last", "mean", "concat")


class CompactPolicy:
    """The built-in VLA. ``act`` maps observations to 4x7 chunks (gripper ±1, or -1/0/+1) and 768-d readouts."""

    privileged = False

    def __init__(
        self,
        ckpt: Checkpoint,
        name: str | None = None,
        threads: int | None = None,
        checkpoint_dir: Path | None = None,
        readout_layers: str = "last",
    ) -> None:
        self.ckpt = ckpt
        self.checkpoint_dir = checkpoint_dir
        self.cfg = ckpt.config
        self.model = ckpt.model.eval()
        self.chunk_len = self.cfg.chunk_len
        if readout_layers not in READOUT_LAYERS:
            raise ConfigError(f"bad readout option '{readout_layers}'", f"choose one of: {', '.join(READOUT_LAYERS)}")
        self.readout_layers = readout_layers
        layers, d = self.cfg.n_layers, self.cfg.d_model
        self.readout_dim = {"last": self.cfg.readout_dim, "mean": d, "concat": layers * d}[readout_layers]
        self._layer_tokens: list[torch.Tensor] = []
        if readout_layers != "last":  # hooks read the readout token after each layer; the forward pass is unchanged
            for layer in self.model.transformer.layers:
                layer.register_forward_hook(lambda _m, _i, out: self._layer_tokens.append(out[:, -1]))
        self.render_mode = self.cfg.render_mode
        self.cameras = tuple(CameraSpec(c, self.cfg.image_size, self.cfg.image_size) for c in self.cfg.cameras)
        digest = hashlib.blake2b(digest_size=4)
        for v in self.model.state_dict().values():
            digest.update(v.numpy().tobytes()[:4096])
        self.name = name or f"compact:{digest.hexdigest()}"
        if readout_layers != "last":  # the same chunks, other readouts: results and value data must say so
            self.name += f",readout={readout_layers}"
            self.settings = {"readout_layers": readout_layers}
        self._known = ckpt.known_texts()
        norm = ckpt.normalizer
        self._p_mean, self._p_std = torch.from_numpy(norm.proprio_mean), torch.from_numpy(norm.proprio_std)
        self._a_mean, self._a_std = torch.from_numpy(norm.action_mean), torch.from_numpy(norm.action_std)
        if threads:
            torch.set_num_threads(threads)

    def worker_factory(self):
        """What a search worker process calls to build this same policy (`search.pool.ProcessPool`): from the
        checkpoint directory, or from the in-memory checkpoint (pickled) when there is none."""
        import functools

        if self.checkpoint_dir is not None:
            return functools.partial(CompactPolicy.load, self.checkpoint_dir, self.readout_layers)
        return functools.partial(
            CompactPolicy, self.ckpt, self.name.split(",readout=")[0], None, None, self.readout_layers
        )

    @classmethod
    def load(cls, path: str | Path, readout_layers: str = "last") -> CompactPolicy:
        path = Path(path)
        return cls(
            load_checkpoint(path), name=f"compact:{path.name}", checkpoint_dir=path, readout_layers=readout_layers
        )

    @property
    def instructions(self) -> list[str]:
        """The instructions it was trained on (`registry.check_trained_for`)."""
        return list(self.ckpt.instructions)

    @property
    def evaluated_unseen(self) -> list[str]:
        """Instructions it never saw but was built to be measured on (`Checkpoint.evaluated_unseen`)."""
        return list(self.ckpt.evaluated_unseen)

    def text_embedding(self, instruction: str) -> np.ndarray:
        return text_encoder.instruction_input([instruction], self.cfg.text_tokens, known=self._known)[0]

    def warmup(self, batch_sizes: Sequence[int] = (1,)) -> float:
        """Nothing to compile: torch runs eagerly."""
        return 0.0

    @torch.no_grad()
    def act(self, observations: Sequence[Observation], instruction: str) -> PolicyOutput:
        if not observations:
            raise ConfigError("act() needs at least one observation")
        for obs in observations:
            missing = [c.name for c in self.cameras if c.name not in obs.images]
            if missing:
                raise ConfigError(f"observation lacks camera(s) {missing}", "observe with the policy's `cameras`")
        images = images_tensor([o.images for o in observations], self.cfg.cameras)
        proprio = torch.from_numpy(np.stack([o.proprio for o in observations]))
        proprio = (proprio - self._p_mean) / self._p_std
        text = torch.from_numpy(self.text_embedding(instruction))
        text = text.expand(len(observations), *text.shape)
        self._layer_tokens.clear()
        arm, grip, readout = self.model(images, proprio, text)
        if self.readout_layers != "last":
            per_layer = torch.stack(self._layer_tokens, dim=1)  # [B, layers, d]: the readout token after each layer
            readout = per_layer.mean(dim=1) if self.readout_layers == "mean" else per_layer.flatten(1)
        arm = (arm * self._a_std + self._a_mean).clamp(-1.0, 1.0)
        if self.cfg.gripper_levels == 2:
            gripper = torch.where(grip > 0, 1.0, -1.0)[..., None]  # LIBERO: +1 closes, -1 opens
        else:
            gripper = (grip.argmax(-1).float() - 1.0)[..., None]  # classes 0, 1, 2: -1 open, 0 half open, +1 closed
        chunks = torch.cat([arm, gripper], dim=-1)
        return PolicyOutput(chunks=chunks.numpy().astype(np.float32), readouts=readout.numpy().astype(np.float32))
