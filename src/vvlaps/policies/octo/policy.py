"""`OctoPolicy`: the `Policy` protocol over a loaded `OctoModel` (batched, bucketed, deterministic)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from vvlaps.errors import ConfigError
from vvlaps.policies.base import PolicyOutput
from vvlaps.policies.octo import normalization as normalization_lib
from vvlaps.policies.octo import processing
from vvlaps.policies.octo.images import DATASET_IMAGE_SIZE
from vvlaps.sim.types import CameraSpec, Observation

# Every new batch shape recompiles (~10 s on CPU, measured; docs/octo.md), so batches are padded up to one of a
# few sizes.
# Powers of two waste at most half a bucket; 32 covers one batched call across a worker pool; bigger batches
# are split into 32s.
DEFAULT_BUCKETS: tuple[int, ...] = (1, 2, 4, 8, 16, 32)


class OctoPolicy:
    """An Octo checkpoint behind the `Policy` protocol, for LIBERO.

    One jitted call per bucket returns the chunks and the readouts from a single transformer pass
    (`forward.chunks_and_readouts`). Chunks are a function of (seed, what the row shows, instruction) only.

    Args:
        model: a loaded `octo.model.octo_model.OctoModel`.
        suite: the LIBERO suite, which picks the action statistics (`normalization.STATS_KEYS`).
        stats_key: use these dataset statistics instead of the suite's.
        seed: seeds the diffusion noise; `reset(seed)` changes it.
        buckets: batch sizes to pad to (each compiles once, on first use or in `warmup`).
        name: the id recorded with results.
        folder: the checkpoint folder, where ``finetune_config.json`` says how actions were normalised.
        normalization: ``normal`` | ``bounds``, overriding what the configs say.
        render_size: the square size cameras are rendered at (the fine-tuning data's 256); None = the model's.
        jpeg_quality: JPEG round trip of every rendered image (the stored data were JPEGs); None = off.
    """

    privileged = False
    # Octo's LIBERO training images are LIBERO's standard renders (OpenVLA's re-rendered "modified_libero_rlds").
    render_mode = "exact"

    def __init__(
        self,
        model: Any,
        suite: str,
        *,
        stats_key: str | None = None,
        seed: int = 0,
        buckets: Sequence[int] = DEFAULT_BUCKETS,
        name: str = "octo",
        folder: str | None = None,
        normalization: str | None = None,
        render_size: int | None = DATASET_IMAGE_SIZE,
        jpeg_quality: int | None = None,
    ) -> None:
        import jax  # present: Octo depends on it

        from vvlaps.policies.octo import forward

        self._jax, self._forward = jax, forward
        if not buckets or any(int(b) < 1 for b in buckets):
            raise ConfigError(f"bad Octo batch buckets {list(buckets)}", "give positive batch sizes, e.g. 1,4,16")
        self.buckets = tuple(sorted({int(b) for b in buckets}))
        self.model = model
        self.name = name
        processing.check_tokenizers(model.config["model"])
        self.spec = processing.input_spec(model.example_batch, model.config, render_size, jpeg_quality)
        # The key first (the normalisation type may depend on which dataset it is), then the arrays that type needs.
        self.stats_key, action = normalization_lib.find_action_stats(model.dataset_statistics, suite, stats_key)
        self.normalization, self.normalization_source = normalization_lib.normalization_type(
            folder, model.config, self.stats_key, normalization
        )
        stats = normalization_lib.action_arrays(self.stats_key, action, self.normalization)
        self._stats = {k: jax.numpy.asarray(v) for k, v in stats.items()}
        head = model.config["model"]["heads"]["action"]["kwargs"]
        # 1.0 configs say pred_horizon; Octo's load_pretrained renames it, the fallback covers loaders that don't.
        self.chunk_len = int(head.get("action_horizon", head.get("pred_horizon", 4)))
        self.readout_key = str(head.get("readout_key", "readout_action"))
        self.readout_dim = int(model.config["model"]["token_embedding_size"])
        self.cameras: tuple[CameraSpec, ...] = self.spec.cameras  # what the simulator renders
        self.compile_seconds: dict[int, float] = {}  # bucket -> seconds of its first (compiling) call
        self.settings: dict[str, object] = {
            **self.spec.settings(),
            "stats_key": self.stats_key,
            "normalization": self.normalization,
            "normalization_from": self.normalization_source,
            "buckets": list(self.buckets),
        }
        self._tasks: dict[str, dict[str, Any]] = {}
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Set the noise seed (the runner calls this at each episode start; None keeps the current seed)."""
        if seed is not None:
            self.seed = int(seed)
            self._base_key = self._jax.random.PRNGKey(self.seed)

    def bucket_for(self, n: int) -> int:
        """The smallest bucket holding ``n`` rows (callers split batches above the largest bucket)."""
        return next(b for b in self.buckets if b >= n)

    def warmup(self, batch_sizes: Sequence[int] = (1,)) -> float:
        """Compile every bucket that calls of these batch sizes use, now, before any budget clock starts.

        Returns the seconds this call took (0 when every bucket was compiled before).
        """
        t0 = time.perf_counter()
        top = self.buckets[-1]
        needed = {self.bucket_for(min(int(n), top)) for n in batch_sizes if int(n) >= 1}
        if any(int(n) > top for n in batch_sizes):
            needed.add(top)
        for b in sorted(needed - set(self.compile_seconds)):
            images = {k: np.zeros((b, c.height, c.width, 3), np.uint8) for k, c in self.spec.images}
            self._run(images, "")
        return time.perf_counter() - t0

    def act(self, observations: Sequence[Observation], instruction: str) -> PolicyOutput:
        if not observations:
            raise ConfigError("the Octo policy got no observations", "call act() with at least one")
        images = processing.stack_images(observations, self.spec)
        chunks, readouts = [], []
        top = self.buckets[-1]
        for start in range(0, len(observations), top):
            part = {k: v[start : start + top] for k, v in images.items()}
            c, r = self._run(part, instruction)
            chunks.append(c)
            readouts.append(r)
        actions = np.concatenate(chunks)
        actions[..., -1] = processing.libero_gripper(actions[..., -1])
        return PolicyOutput(chunks=actions.astype(np.float32), readouts=np.concatenate(readouts).astype(np.float32))

    def _run(self, images: dict[str, np.ndarray], instruction: str) -> tuple[np.ndarray, np.ndarray]:
        """One jitted call on ≤ max-bucket rows: pad to the bucket by repeating the last row, slice back."""
        n = next(iter(images.values())).shape[0]
        bucket = self.bucket_for(n)
        if bucket > n:
            images = {k: np.concatenate([v, np.repeat(v[-1:], bucket - n, axis=0)]) for k, v in images.items()}
        digests = processing.row_digests(images, instruction)
        obs = processing.observation_batch(images, self.spec)
        tasks = self._jax.tree_util.tree_map(lambda x: np.repeat(x, bucket, axis=0), self._task(instruction))
        t0 = time.perf_counter()
        actions, readouts = self._forward.chunks_and_readouts(
            self.model,
            obs,
            tasks,
            self._stats,
            self._base_key,
            digests,
            readout_key=self.readout_key,
            normalization=self.normalization,
        )
        actions, readouts = self._jax.device_get((actions, readouts))
        if bucket not in self.compile_seconds:
            self.compile_seconds[bucket] = time.perf_counter() - t0
            self._check_shapes(actions, readouts)
        return np.array(actions[:n]), np.array(readouts[:n])

    def _task(self, instruction: str) -> dict[str, Any]:
        """`create_tasks` for one row, cached per instruction (it runs the T5 tokenizer); tiled per call."""
        if instruction not in self._tasks:
            self._tasks[instruction] = self.model.create_tasks(texts=[instruction])
        return self._tasks[instruction]

    def _check_shapes(self, actions: np.ndarray, readouts: np.ndarray) -> None:
        if actions.shape[1:] != (self.chunk_len, normalization_lib.LIBERO_ACTION_DIM):
            raise ConfigError(
                f"the Octo head returned chunks of shape {list(actions.shape[1:])}, its config says "
                f"[{self.chunk_len}, {normalization_lib.LIBERO_ACTION_DIM}]",
                "check the checkpoint's heads.action config",
            )
        if readouts.shape[1:] != (self.readout_dim,):
            raise ConfigError(
                f"the Octo readout has shape {list(readouts.shape[1:])}, expected [{self.readout_dim}]",
                "check the checkpoint's token_embedding_size",
            )
