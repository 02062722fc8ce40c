"""Octo checkpoints written by the fake `octo` package (tests/fake_octo), and the fixtures the Octo tests share.

The fake reproduces Octo's inference interface over a tiny jax network (it is not Octo), so these helpers write
real checkpoint folders in Octo's layout with the fake's own ``from_config`` + ``save_pretrained``.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from vvlaps.sim.suites import get_task
from vvlaps.sim.types import AGENTVIEW, WRIST

FAKE = Path(__file__).resolve().parent / "fake_octo"
INSTRUCTION = "pick up the alphabet soup and place it in the basket"
ARM_MEAN = [0.05, 0.1, -0.1, 0.0, 0.01, -0.02]
ARM_STD = [0.3, 0.35, 0.4, 0.05, 0.06, 0.08]
LIBERO_MASK = [True] * 6 + [False]  # octo/data/oxe: EEF datasets leave the gripper un-normalised


def action_stats(mean, std, mask=LIBERO_MASK):
    return {
        "action": {"mean": mean, "std": std, "mask": mask, "max": [1.0] * 7, "min": [-1.0] * 7},
        "proprio": {"mean": [0.0] * 8, "std": [1.0] * 8},
        "num_transitions": 1000,
        "num_trajectories": 50,
    }


STATS = {
    "libero_object_no_noops": action_stats([*ARM_MEAN, 0.5], [*ARM_STD, 0.49]),
    "libero_spatial_no_noops": action_stats([0.0] * 7, [0.5] * 7),
    # Identity statistics (same mask), to see the head's normalised output through the same model.
    "identity": action_stats([0.0] * 7, [1.0] * 7),
    # Un-normalises the gripper too (mask all True), as g -> 1 - g.
    "flip_gripper": action_stats([0.0] * 6 + [1.0], [1.0] * 6 + [-1.0], [True] * 7),
}


@pytest.fixture(scope="module", autouse=True)
def fake_octo():
    """Put the fake `octo` on sys.path for this module only."""
    sys.path.insert(0, str(FAKE))
    import octo.model.octo_model

    yield octo.model.octo_model
    sys.path.remove(str(FAKE))
    for name in [m for m in sys.modules if m == "octo" or m.startswith("octo.")]:
        del sys.modules[name]


def octo_config(sizes: dict[str, int], window: int, readouts: int) -> dict:
    """An Octo 1.5-style finetune config.json (the fields the fake and the adapter read)."""
    tokenizers = {
        name: {
            "module": "octo.model.components.tokenizers",
            "name": "ImageTokenizer",
            "args": [],
            "kwargs": {"obs_stack_keys": [f"image_{name}"], "task_stack_keys": []},
        }
        for name in sizes
    }
    return {
        "model": {
            "observation_tokenizers": tokenizers,
            "task_tokenizers": {
                "language": {
                    "module": "octo.model.components.tokenizers",
                    "name": "LanguageTokenizer",
                    "args": [],
                    "kwargs": {"encoder": "t5-base"},
                }
            },
            "heads": {
                "action": {
                    "module": "octo.model.components.action_heads",
                    "name": "DiffusionActionHead",
                    "args": [],
                    "kwargs": {
                        "readout_key": "readout_action",
                        "use_map": False,
                        "action_horizon": 4,
                        "action_dim": 7,
                        "diffusion_steps": 5,
                    },
                }
            },
            "readouts": {"action": readouts},
            "token_embedding_size": 32,
            "max_horizon": 10,
            "transformer_kwargs": {},
            "repeat_task_tokens": True,
        },
        "text_processor": {
            "module": "octo.data.utils.text_processing",
            "name": "HFTokenizer",
            "args": [],
            "kwargs": {
                "tokenizer_name": "t5-base",
                "encode_with_model": False,
                "tokenizer_kwargs": {"max_length": 16, "padding": "max_length"},
            },
        },
        "window_size": window,
        # What Octo's own config.json carries from its training run; the fork's LIBERO finetune defines its
        # datasets with oxe_kwargs and leaves the normalisation at Octo's default (normal).
        "dataset_kwargs": {
            "oxe_kwargs": {"data_mix": "libero_spatial_goal_object_10", "load_camera_views": ["primary"]}
        },
    }


def write_checkpoint(path: Path, *, sizes=None, window=1, readouts=2, stats=None, steps=(100, 200)) -> Path:
    """A checkpoint folder in Octo's layout, written by the fake's own from_config + save_pretrained."""
    from octo.data.utils.text_processing import HFTokenizer
    from octo.model.octo_model import OctoModel

    sizes = sizes or {"primary": 256, "wrist": 128}
    config = octo_config(sizes, window, readouts)
    text = HFTokenizer(**config["text_processor"]["kwargs"])
    obs = {f"image_{k}": np.zeros((1, window, s, s, 3), np.uint8) for k, s in sizes.items()}
    obs["timestep"] = np.zeros((1, window), np.int32)
    obs["pad_mask_dict"] = {k: np.ones((1, window), bool) for k in [*obs]}
    obs["timestep_pad_mask"] = np.ones((1, window), bool)
    example = {
        "observation": obs,
        "task": {
            "language_instruction": text.encode([""]),
            "pad_mask_dict": {"language_instruction": np.ones(1, bool)},
        },
    }
    for step in steps:
        model = OctoModel.from_config(
            config, example, text, rng=jax.random.PRNGKey(step), dataset_statistics=STATS if stats is None else stats
        )
        model.save_pretrained(step, str(path))
    return path


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory) -> Path:
    return write_checkpoint(tmp_path_factory.mktemp("octo") / "libero_finetune")


@pytest.fixture(scope="module")
def object_task():
    return get_task("libero_object", 0)


@pytest.fixture(scope="module")
def policy(ckpt, object_task):
    from vvlaps.policies.octo import make_octo_policy

    return make_octo_policy(str(ckpt), object_task, seed=0)


@pytest.fixture(scope="module")
def base_obs(object_sim, policy):
    """A real observation from the real simulator, rendered at the sizes the policy declares."""
    object_sim.reset(0)
    return object_sim.observe(policy.cameras)


def random_obs(base, seed: int, sizes=None):
    rng = np.random.default_rng(seed)
    sizes = sizes or {AGENTVIEW: (256, 256), WRIST: (128, 128)}
    images = {cam: rng.integers(0, 256, (*hw, 3), dtype=np.uint8) for cam, hw in sizes.items()}
    return dataclasses.replace(base, images=images)


def direct_outputs(model, images: dict[str, np.ndarray], window: int = 1) -> dict:
    """Run the (fake) Octo transformer ourselves on Octo-keyed uint8[B, h, w, 3] images: the reference."""
    batch = next(iter(images.values())).shape[0]
    obs = {k: np.repeat(v[:, None], window, axis=1) for k, v in images.items()}
    obs["timestep_pad_mask"] = np.tile([False] * (window - 1) + [True], (batch, 1))
    obs["pad_mask_dict"] = {k: np.ones((batch, window), bool) for k in images}
    tasks = model.create_tasks(texts=[INSTRUCTION] * batch)
    return model.run_transformer(obs, tasks, obs["timestep_pad_mask"], train=False)


def direct_readout(model, images, window=1) -> np.ndarray:
    return np.asarray(direct_outputs(model, images, window)["readout_action"].tokens[:, -1].mean(axis=-2))
