"""Pre- and post-processing between vvlaps' LIBERO observations and Octo's inputs and outputs (numpy only).

Everything LIBERO-specific about Octo lives here; sources: the public VLAPS code
(VLAPS/vlaps/environments/libero_utils.py, agents/octo_agent.py) and Octo's data pipeline (octo/data/); docs/octo.md.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vvlaps.errors import ConfigError
from vvlaps.policies.octo.images import DATASET_IMAGE_SIZE, check_jpeg_quality, jpeg_round_trip, resize_lanczos3
from vvlaps.sim.types import AGENTVIEW, WRIST, CameraSpec, Observation

# Octo's observation keys -> LIBERO cameras, as the VLAPS Octo agent feeds them
# (cyrusneary/vlaps:VLAPS/vlaps/environments/libero_utils.py:construct_policy_input). Order = feeding order.
OCTO_CAMERAS: dict[str, str] = {"image_primary": AGENTVIEW, "image_wrist": WRIST}


@dataclass(frozen=True)
class InputSpec:
    """What a checkpoint's ``example_batch["observation"]`` says the model was trained to see.

    Attributes:
        images: (Octo key, camera at the model's input resolution), primary first.
        window: W, the history window; vvlaps feeds the current frame at the last step and pads the rest.
        pad_mask_dict: whether the example batch carries per-key pad masks (then we supply them too).
        render_size: the square size every camera is rendered at before resizing to the model's input: the
            size the fine-tuning data stored (`images.DATASET_IMAGE_SIZE`); None renders at the input size.
        jpeg_quality: JPEG round trip of each rendered image at this quality, as the stored data were
            encoded; None: off.
    """

    images: tuple[tuple[str, CameraSpec], ...]
    window: int
    pad_mask_dict: bool
    render_size: int | None = DATASET_IMAGE_SIZE
    jpeg_quality: int | None = None

    @property
    def cameras(self) -> tuple[CameraSpec, ...]:
        """What the simulator renders: every camera at ``render_size`` (None: at the model's input size)."""
        s = self.render_size
        return tuple(c if s is None else CameraSpec(c.name, height=s, width=s) for _, c in self.images)

    def settings(self) -> dict[str, Any]:
        """The image pipeline as results record it."""
        return {
            "render": {c.name: [c.height, c.width] for c in self.cameras},
            "model_input": {key: [c.height, c.width] for key, c in self.images},
            "jpeg_quality": self.jpeg_quality,
            "resize": "lanczos3, antialiased (TF scale_and_translate)",
        }


def input_spec(
    example_batch: Mapping[str, Any],
    model_config: Mapping[str, Any] | None = None,
    render_size: int | None = DATASET_IMAGE_SIZE,
    jpeg_quality: int | None = None,
) -> InputSpec:
    """Read the cameras (and their sizes) and the window from a checkpoint's example batch.

    A checkpoint trained without the wrist camera has no wrist tokenizer (Octo's `from_config` builds only the
    tokenizers whose keys are in the example batch), so the example batch, not a fixed list, decides what to feed.
    """
    obs = example_batch["observation"]
    keys = [k for k in obs if k.startswith("image_")]
    unknown = sorted(set(keys) - set(OCTO_CAMERAS))
    if unknown:
        raise ConfigError(
            f"the Octo checkpoint expects camera(s) {unknown}, which have no LIBERO camera in vvlaps",
            f"vvlaps feeds {', '.join(f'{k} <- {c}' for k, c in OCTO_CAMERAS.items())}",
        )
    if not keys:
        raise ConfigError("the Octo checkpoint's example batch has no image_* observation", "use an image checkpoint")
    images = []
    for key in OCTO_CAMERAS:
        if key in keys:
            shape = tuple(obs[key].shape)  # (1, W, H, W, 3)
            if len(shape) != 5 or shape[-1] != 3:
                raise ConfigError(f"the Octo example batch's {key} has shape {list(shape)}, expected [1, W, H, W, 3]")
            images.append((key, CameraSpec(OCTO_CAMERAS[key], height=int(shape[2]), width=int(shape[3]))))
    window = _window(obs, model_config or {})
    if render_size is not None and render_size < 1:
        raise ConfigError(f"bad Octo render size {render_size}", "write render=N with N >= 1 (pixels)")
    return InputSpec(
        images=tuple(images),
        window=window,
        pad_mask_dict="pad_mask_dict" in obs,
        render_size=render_size,
        jpeg_quality=check_jpeg_quality(jpeg_quality),
    )


def _window(obs: Mapping[str, Any], config: Mapping[str, Any]) -> int:
    """The example batch's window W, if the adapter can honour it: 1 <= W <= max_horizon, and the same W as the
    finetune's top-level ``window_size`` (which Octo's finetune scripts write for evaluation)."""
    shape = tuple(np.shape(obs.get("timestep_pad_mask", ())))
    if len(shape) != 2 or shape[1] < 1:
        raise ConfigError(
            f"the Octo example batch's timestep_pad_mask has shape {list(shape)}, expected [1, W]",
            "use a checkpoint written by Octo's save_pretrained",
        )
    window = int(shape[1])
    horizon = (config.get("model") or {}).get("max_horizon")
    if horizon is not None and window > int(horizon):
        raise ConfigError(
            f"the Octo checkpoint's window {window} exceeds its max_horizon {horizon}",
            "use a checkpoint whose example batch window is <= model.max_horizon",
        )
    declared = config.get("window_size")
    if declared is not None and int(declared) != window:
        raise ConfigError(
            f"the Octo checkpoint says window_size {declared} but its example batch has window {window}",
            "fix window_size in its config.json to the example batch's window",
        )
    return window


def check_tokenizers(model_config: Mapping[str, Any]) -> None:
    """Refuse checkpoints that tokenize inputs vvlaps does not feed (proprio, other low-dim keys).

    Octo skips a tokenizer whose input is missing with only a log line, which would run such a model out of
    distribution without a word. The LIBERO finetunes read images and language only (Octo's
    finetune configs; docs/octo.md).
    """
    for name, spec in model_config.get("observation_tokenizers", {}).items():
        kwargs = spec.get("kwargs", {}) if isinstance(spec, Mapping) else {}
        keys = list(kwargs.get("obs_keys", [])) + list(kwargs.get("obs_stack_keys", []))
        unfed = [k for k in keys if not str(k).startswith("image_")]
        if unfed:
            raise ConfigError(
                f"the Octo checkpoint's tokenizer '{name}' reads {unfed}, which vvlaps does not feed",
                "use a checkpoint that sees images and language only (as the LIBERO finetunes do)",
            )


def fit_image(image: np.ndarray, camera: CameraSpec, jpeg_quality: int | None = None) -> np.ndarray:
    """uint8[h, w, 3] at the model's input size; the input is already rotated 180° (`Observation.images`).

    No rotation here: `LiberoSimulator.observe` has done it once, as the training data expect. Then, as Octo's
    loader saw the stored data: an optional JPEG round trip, and TF's antialiased Lanczos-3 resize to the
    model's size (`images.resize_lanczos3`); data collection and planning both go through this one function.
    """
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[-1] != 3:
        raise ConfigError(
            f"camera {camera.name} gave {image.dtype}{list(image.shape)}, Octo needs uint8[H, W, 3]",
            "pass images as 0-255 RGB (Octo normalises them itself; floats in [0, 1] would be silently wrong)",
        )
    if jpeg_quality is not None:
        image = jpeg_round_trip(image, jpeg_quality)
    return resize_lanczos3(image, camera.height, camera.width)


def stack_images(observations: Sequence[Observation], spec: InputSpec) -> dict[str, np.ndarray]:
    """Octo key -> uint8[B, h, w, 3] for a batch of observations."""
    out = {}
    for key, camera in spec.images:
        frames = []
        for obs in observations:
            if camera.name not in obs.images:
                raise ConfigError(
                    f"the observation has no {camera.name} image, which this Octo checkpoint needs",
                    "observe with the policy's cameras: sim.observe(policy.cameras)",
                )
            frames.append(fit_image(obs.images[camera.name], camera, spec.jpeg_quality))
        out[key] = np.stack(frames)
    return out


def observation_batch(images: Mapping[str, np.ndarray], spec: InputSpec) -> dict[str, Any]:
    """Octo's observation dict: every image (B, W, h, w, 3), ``timestep_pad_mask`` (B, W) bool.

    The current frame goes to the last window step; earlier steps repeat it and are masked out, as Octo's own
    HistoryWrapper does at an episode start (octo/utils/gym_wrappers.py). Search queries arbitrary tree nodes,
    whose history an `Observation` does not carry, so every query looks like an episode start to a W > 1 model.
    """
    batch = next(iter(images.values())).shape[0]
    obs: dict[str, Any] = {k: np.repeat(v[:, None], spec.window, axis=1) for k, v in images.items()}
    mask = np.zeros((batch, spec.window), dtype=bool)
    mask[:, -1] = True
    obs["timestep_pad_mask"] = mask
    if spec.pad_mask_dict:
        obs["pad_mask_dict"] = {k: np.ones((batch, spec.window), dtype=bool) for k in images}
    return obs


def row_digests(images: Mapping[str, np.ndarray], instruction: str) -> np.ndarray:
    """uint32[B, 2]: a digest of exactly what each row feeds the model (its images and the instruction)."""
    batch = next(iter(images.values())).shape[0]
    out = np.empty((batch, 2), dtype=np.uint32)
    for i in range(batch):
        h = hashlib.blake2b(instruction.encode(), digest_size=8)
        for key in sorted(images):
            h.update(key.encode())
            h.update(np.ascontiguousarray(images[key][i]).tobytes())
        out[i] = np.frombuffer(h.digest(), dtype="<u4")
    return out


def libero_gripper(gripper: np.ndarray) -> np.ndarray:
    """Octo-LIBERO gripper (1 = open … 0 = closed, the RLDS convention) -> LIBERO's (-1 = open, +1 = close).

    The fork's `normalize_gripper_action(binarize=True)` (g -> sign(2g - 1)) followed by `invert_gripper_action`
    (g -> -g) (montrealrobotics/octo:octo/libero/libero_utils.py; vlaps/agents/octo_agent.py): g > 0.5 -> -1,
    g < 0.5 -> +1, and exactly 0.5 -> 0 as there.
    """
    return -np.sign(2.0 * np.asarray(gripper) - 1.0)
