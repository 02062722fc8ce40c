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
from vvlaps.sim.types import AGENTVIEW, WRIST, CameraSpec, Observation

# Octo's observation keys -> LIBERO cameras, as the VLAPS Octo agent feeds them
# (cyrusneary/vlaps:VLAPS/vlaps/environments/libero_utils.py:construct_policy_input). Order = feeding order.
OCTO_CAMERAS: dict[str, str] = {"image_primary": AGENTVIEW, "image_wrist": WRIST}

# Dataset-statistics keys tried per suite, in order. The LIBERO finetunes store one entry per dataset of the
# mix under the OpenVLA "modified_libero_rlds" names (libero_<suite>_no_noops); the older VLAPS agent config and
# the fork's eval use the bare suite name (e.g. "libero_90").
STATS_KEYS: dict[str, tuple[str, ...]] = {
    suite: (f"{suite}_no_noops", suite)
    for suite in ("libero_spatial", "libero_object", "libero_goal", "libero_10", "libero_90")
}
LIBERO_ACTION_DIM = 7  # OSC delta pose (6) + gripper


@dataclass(frozen=True)
class InputSpec:
    """What a checkpoint's ``example_batch["observation"]`` says the model was trained to see.

    Attributes:
        images: (Octo key, camera at the model's input resolution), primary first.
        window: W, the history window; vvlaps feeds the current frame at the last step and pads the rest.
        pad_mask_dict: whether the example batch carries per-key pad masks (then we supply them too).
    """

    images: tuple[tuple[str, CameraSpec], ...]
    window: int
    pad_mask_dict: bool

    @property
    def cameras(self) -> tuple[CameraSpec, ...]:
        return tuple(c for _, c in self.images)


def input_spec(example_batch: Mapping[str, Any]) -> InputSpec:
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
    window = int(obs["timestep_pad_mask"].shape[1])
    return InputSpec(images=tuple(images), window=window, pad_mask_dict="pad_mask_dict" in obs)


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


def fit_image(image: np.ndarray, camera: CameraSpec) -> np.ndarray:
    """uint8[h, w, 3] at the model's input size; the input is already rotated 180° (`Observation.images`).

    No rotation here: `LiberoSimulator.observe` has done it once, as the training data expect. Resizing (only
    when the simulator rendered another size) uses PIL's antialiased Lanczos-3, the nearest CPU match to the
    TF Lanczos-3 with antialiasing that Octo's training loader applies (dlimp `resize_image`,
    octo/data/obs_transforms.py); data collection and planning both go through this one function.
    """
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[-1] != 3:
        raise ConfigError(
            f"camera {camera.name} gave {image.dtype}{list(image.shape)}, Octo needs uint8[H, W, 3]",
            "pass images as 0-255 RGB (Octo normalises them itself; floats in [0, 1] would be silently wrong)",
        )
    if image.shape[:2] == (camera.height, camera.width):
        return image
    from PIL import Image  # Pillow comes with imageio and robosuite

    resized = Image.fromarray(image).resize((camera.width, camera.height), Image.Resampling.LANCZOS)
    return np.asarray(resized, dtype=np.uint8)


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
            frames.append(fit_image(obs.images[camera.name], camera))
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


def select_action_stats(
    dataset_statistics: Mapping[str, Any] | None, suite: str, key: str | None = None
) -> tuple[str, dict[str, np.ndarray]]:
    """The action statistics to un-normalise with, and the key they came from.

    A single-dataset finetune stores ``{"action": ...}`` flat; a multi-dataset one stores one entry per dataset
    (octo/data/dataset.py). Without ``key`` the suite's names in `STATS_KEYS` are tried in order.
    """
    if not dataset_statistics:
        raise ConfigError("the Octo checkpoint has no dataset statistics", "use a checkpoint saved by a finetune")
    flat = "action" in dataset_statistics and isinstance(dataset_statistics["action"], Mapping)
    available = sorted(k for k, v in dataset_statistics.items() if isinstance(v, Mapping) and "action" in v)
    if flat:
        if key is not None:
            raise ConfigError(
                f"stats={key} given, but this checkpoint has single-dataset statistics", "drop the stats option"
            )
        key, action = "action", dataset_statistics["action"]
    else:
        candidates = (key,) if key is not None else STATS_KEYS.get(suite, (suite,))
        found = next((c for c in candidates if c in available), None)
        if found is None:
            what = f"'{key}'" if key is not None else f"{suite} (looked for {', '.join(candidates)})"
            raise ConfigError(
                f"the Octo checkpoint has no action statistics for {what}; it has: {', '.join(available) or 'none'}",
                "choose one with --policy octo:PATH[@STEP],stats=KEY",
            )
        key, action = found, dataset_statistics[found]["action"]
    if "mean" not in action or "std" not in action:
        raise ConfigError(f"the action statistics '{key}' lack mean/std", "use a checkpoint saved by Octo's finetune")
    mean = np.asarray(action["mean"], dtype=np.float32)
    std = np.asarray(action["std"], dtype=np.float32)
    # No mask means training normalised every dim (octo/data/dataset.py writes the mask only when one was used),
    # so un-normalising every dim is right; sample_actions defaults to the same all-True mask.
    mask = np.asarray(action.get("mask", np.ones_like(mean, dtype=bool)), dtype=bool)
    if not mean.shape == std.shape == mask.shape == (LIBERO_ACTION_DIM,):
        raise ConfigError(
            f"the action statistics '{key}' are {mean.shape[-1] if mean.ndim else 0}-dimensional",
            f"vvlaps drives LIBERO's {LIBERO_ACTION_DIM}-d OSC action; use a LIBERO-finetuned checkpoint",
        )
    return key, {"mean": mean, "std": std, "mask": mask}


def libero_gripper(gripper: np.ndarray) -> np.ndarray:
    """Octo-LIBERO gripper (1 = open … 0 = closed, the RLDS convention) -> LIBERO's (-1 = open, +1 = close).

    The fork's `normalize_gripper_action(binarize=True)` (g -> sign(2g - 1)) followed by `invert_gripper_action`
    (g -> -g) (montrealrobotics/octo:octo/libero/libero_utils.py; vlaps/agents/octo_agent.py): g > 0.5 -> -1,
    g < 0.5 -> +1, and exactly 0.5 -> 0 as there.
    """
    return -np.sign(2.0 * np.asarray(gripper) - 1.0)
