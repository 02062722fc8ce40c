"""Fake of octo/model/octo_model.py: `OctoModel` with Octo's inference interface (see ``octo/__init__.py``).

On disk a checkpoint has Octo's layout: ``config.json``, ``example_batch.msgpack``, ``dataset_statistics.json``
and ``<step>/default/checkpoint``. Real Octo writes the example batch as flax msgpack and the parameters with
orbax; msgpack, flax and orbax are not installed here, so the fake stores both trees with safetensors under the
same names (no pickle anywhere).
"""

from __future__ import annotations

import json
import logging
from functools import partial
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from safetensors.numpy import load_file, save_file

from octo.data.utils.text_processing import HFTokenizer
from octo.model.octo_module import OctoModule


def _flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}/"))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _unflatten(flat: dict[str, Any]) -> dict:
    tree: dict = {}
    for path, v in flat.items():
        *parents, leaf = path.split("/")
        node = tree
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = v
    return tree


def _verify_shapes(pytree: dict, name: str, example: dict, starting_dim: int = 0) -> None:
    """As Octo's: missing or extra keys only warn; a shape mismatch raises AssertionError."""
    flat, ref = _flatten(pytree), _flatten(example)
    if set(flat) != set(ref):
        logging.warning(
            "'%s' keys differ from example_batch: extra %s, missing %s",
            name,
            sorted(set(flat) - set(ref)),
            sorted(set(ref) - set(flat)),
        )
    bad = {
        k: (flat[k].shape, ref[k].shape)
        for k in flat
        if k in ref and tuple(flat[k].shape[starting_dim:]) != tuple(ref[k].shape[starting_dim:])
    }
    if bad:
        logging.error("'%s' contains mismatched shapes compared to example_batch: %s", name, bad)
        raise AssertionError(f"{name} does not match example batch.")


class OctoModel:
    """A pytree: ``params``, ``example_batch``, ``dataset_statistics`` are leaves; the rest is static."""

    def __init__(
        self,
        module: OctoModule,
        text_processor: Any,
        config: dict,
        params: dict,
        example_batch: dict,
        dataset_statistics: dict | None,
    ) -> None:
        self.module, self.text_processor, self.config = module, text_processor, config
        self.params, self.example_batch, self.dataset_statistics = params, example_batch, dataset_statistics

    def create_tasks(self, goals: dict | None = None, texts: list[str] | None = None) -> dict:
        if texts is None:
            raise NotImplementedError("fake octo: only language tasks")
        batch = len(texts)
        tasks: dict[str, Any] = {
            k: np.zeros((batch, *v.shape[1:]), dtype=v.dtype)
            for k, v in self.example_batch["task"].items()
            if k not in ("pad_mask_dict", "language_instruction")
        }
        tasks["pad_mask_dict"] = {k: np.zeros(batch, dtype=bool) for k in tasks}
        tasks["language_instruction"] = texts
        tasks["pad_mask_dict"]["language_instruction"] = np.ones(batch, dtype=bool)
        if self.text_processor is not None:
            tasks["language_instruction"] = self.text_processor.encode(texts)
        else:
            del tasks["language_instruction"]
        _verify_shapes(tasks, "tasks", self.example_batch["task"], starting_dim=1)
        return tasks

    @partial(jax.jit, static_argnames=("train",))
    def run_transformer(self, observations: dict, tasks: dict, timestep_pad_mask: Any, train: bool = False) -> dict:
        _verify_shapes(observations, "observations", self.example_batch["observation"], starting_dim=2)
        _verify_shapes(tasks, "tasks", self.example_batch["task"], starting_dim=1)
        return self.module.apply({"params": self.params}, observations, tasks, timestep_pad_mask, train=train)

    @classmethod
    def from_config(
        cls,
        config: dict,
        example_batch: dict,
        text_processor: Any = None,
        verbose: bool = False,
        rng: jax.Array | None = None,
        dataset_statistics: dict | None = None,
    ) -> OctoModel:
        module = OctoModule.create(**config["model"])
        example_batch = jax.tree_util.tree_map(lambda x: np.asarray(x)[:1], example_batch)
        obs = example_batch["observation"]
        rng = rng if rng is not None else jax.random.PRNGKey(0)
        params = module.init(rng, obs, example_batch["task"], obs["timestep_pad_mask"], train=False)["params"]
        return cls(module, text_processor, config, params, example_batch, dataset_statistics)

    def save_pretrained(self, step: int, checkpoint_path: str) -> None:
        root = Path(checkpoint_path)
        (root / str(step) / "default").mkdir(parents=True, exist_ok=True)
        save_file(
            {k: np.asarray(v) for k, v in _flatten(self.params).items()},
            str(root / str(step) / "default" / "checkpoint"),
        )
        if not (root / "config.json").exists():  # like Octo: metadata is written once
            (root / "config.json").write_text(json.dumps(self.config))
            save_file(_flatten(self.example_batch), str(root / "example_batch.msgpack"))
            stats = jax.tree_util.tree_map(lambda x: np.asarray(x).tolist(), self.dataset_statistics)
            (root / "dataset_statistics.json").write_text(json.dumps(stats))

    @classmethod
    def load_pretrained(cls, checkpoint_path: str, step: int | None = None) -> OctoModel:
        if checkpoint_path.startswith("hf://"):
            if step:
                raise ValueError("You can't set config['pretrained_step'] when loading from HuggingFace.")
            raise OSError(f"fake octo: cannot reach the Hugging Face hub for {checkpoint_path}")
        root = Path(checkpoint_path)
        config = json.loads((root / "config.json").read_text())  # real Octo: tf.io.gfile (NotFoundError)
        head = config["model"]["heads"]["action"]["kwargs"]
        if "pred_horizon" in head:  # the same shim as Octo's for 1.0 configs
            head["action_horizon"] = head.pop("pred_horizon")
        example_batch = _unflatten(load_file(str(root / "example_batch.msgpack")))
        stats = json.loads((root / "dataset_statistics.json").read_text())
        stats = jax.tree_util.tree_map(np.array, stats, is_leaf=lambda x: not isinstance(x, dict))
        module = OctoModule.create(**config["model"])
        steps = sorted(int(d.name) for d in root.iterdir() if d.name.isdigit())
        step = step if step is not None else steps[-1]  # orbax's latest_step
        params = _unflatten(
            {k: jnp.asarray(v) for k, v in load_file(str(root / str(step) / "default" / "checkpoint")).items()}
        )
        text_processor = None
        if config.get("text_processor") is not None:
            text_processor = HFTokenizer(**config["text_processor"].get("kwargs", {}))
        return cls(module, text_processor, config, params, example_batch, stats)


jax.tree_util.register_pytree_node(
    OctoModel,
    lambda m: ((m.params, m.example_batch, m.dataset_statistics), (m.module, m.text_processor, m.config)),
    lambda aux, children: OctoModel(*aux, *children),
)
