"""Demonstrations in LIBERO's own hdf5 layout, so the same training command reads the official datasets.

    data/                      attrs: env_name, problem_info (JSON), env_args (JSON), bddl_file_name,
                                      bddl_file_content, macros_image_convention, num_demos, total
      demo_<i>/                attrs: num_samples, init_state, (ours) suite, task_id, seed, problem_info
        actions                float64[T, 7]
        obs/agentview_rgb      uint8[T, H, W, 3]  as the env renders it (OpenGL convention, upside down)
        obs/eye_in_hand_rgb    uint8[T, H, W, 3]
        obs/ee_states          float64[T, 6]      ee position + axis-angle
        obs/gripper_states     float64[T, 2]
        obs/joint_states       float64[T, 7]
        states                 float64[T, 1 + nq + nv]  (time, qpos, qvel), as env.get_sim_state()
        rewards, dones         uint8[T]

Official LIBERO files hold one task each (instruction in ``data.attrs["problem_info"]``); ours may hold several
tasks, so each demo also carries its own ``problem_info``. Policies see images rotated 180° from the stored
(OpenGL) orientation, exactly as from the simulator.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from vvlaps.errors import ConfigError
from vvlaps.io import atomic_path
from vvlaps.policies.compact.config import GRIPPER_CLASS_BOUNDS

OBS_KEYS = ("agentview_rgb", "eye_in_hand_rgb", "ee_states", "gripper_states", "joint_states")


@dataclass
class Demo:
    """One demonstration, in memory."""

    suite: str
    task_id: int
    instruction: str
    seed: int
    actions: np.ndarray
    obs: dict[str, np.ndarray]
    states: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    attrs: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.actions)


def first_motion(actions: np.ndarray) -> int:
    """The index of a demonstration's first frame that moves the arm (0 if none does)."""
    moving = np.abs(actions[:, :6]).max(1) > 0
    return int(np.argmax(moving)) if moving.any() else 0


def half_open_frames(actions: np.ndarray) -> int:
    """Frames whose gripper command is nearer 0 (half open) than -1 or +1: what a binary gripper class reads as
    open and `train-policy --gripper-levels 3` keeps apart."""
    low, high = GRIPPER_CLASS_BOUNDS
    g = actions[:, 6]
    return int(((g > low) & (g <= high)).sum())


def _json_attr(value: Any) -> dict[str, Any]:
    if isinstance(value, bytes):
        value = value.decode("utf-8")
    try:
        return json.loads(value) if isinstance(value, str) else {}
    except json.JSONDecodeError:
        return {}


def write_demos(path: str | Path, demos: Iterable[Demo], data_attrs: dict[str, Any]) -> int:
    """Stream ``demos`` into ``path`` atomically (a temp file renamed on success); returns the demo count.

    Images are gzip-compressed, one frame per chunk.
    """
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        grp = f.create_group("data")
        for k, v in data_attrs.items():
            grp.attrs[k] = json.dumps(v) if isinstance(v, dict | list) else v
        grp.attrs["macros_image_convention"] = "opengl"
        total, i = 0, -1
        for i, d in enumerate(demos):
            g = grp.create_group(f"demo_{i}")
            g.create_dataset("actions", data=np.asarray(d.actions, dtype=np.float64))
            og = g.create_group("obs")
            for key in OBS_KEYS:
                arr = np.asarray(d.obs[key])
                if arr.dtype == np.uint8:
                    og.create_dataset(key, data=arr, chunks=(1, *arr.shape[1:]), compression="gzip", compression_opts=4)
                else:
                    og.create_dataset(key, data=arr.astype(np.float64))
            g.create_dataset("states", data=np.asarray(d.states, dtype=np.float64))
            g.create_dataset("rewards", data=np.asarray(d.rewards, dtype=np.uint8))
            g.create_dataset("dones", data=np.asarray(d.dones, dtype=np.uint8))
            g.attrs["num_samples"] = len(d)
            g.attrs["init_state"] = np.asarray(d.states[0])
            g.attrs["suite"] = d.suite
            g.attrs["task_id"] = d.task_id
            g.attrs["seed"] = d.seed
            g.attrs["problem_info"] = json.dumps({"language_instruction": d.instruction})
            for k, v in d.attrs.items():
                g.attrs[k] = v
            total += len(d)
        grp.attrs["num_demos"] = i + 1 if total else 0
        grp.attrs["total"] = total
    return i + 1 if total else 0


@dataclass(frozen=True)
class DemoRef:
    """Where a demo lives and what it is, without loading its arrays."""

    path: Path
    key: str
    suite: str
    task_id: int
    instruction: str
    length: int


class DemoFile:
    """Reads our files and the official LIBERO ones (`demo_<i>` groups under `data`)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise ConfigError(f"no demonstration file at {self.path}", "generate one with `vvlaps demos generate`")
        try:
            self._f = h5py.File(self.path, "r")
        except OSError as exc:
            raise ConfigError(f"{self.path} is not a readable hdf5 file ({exc})", "regenerate it") from None
        if "data" not in self._f:
            raise ConfigError(f"{self.path} has no 'data' group", "is it a LIBERO-layout demonstration file?")
        self.data = self._f["data"]
        info = _json_attr(self.data.attrs.get("problem_info", ""))
        self._default_instruction = str(info.get("language_instruction", "")).strip().strip('"')

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> DemoFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def attrs(self) -> dict[str, Any]:
        return {k: self.data.attrs[k] for k in self.data.attrs}

    def keys(self) -> list[str]:
        names = [k for k in self.data if k.startswith("demo_")]
        return sorted(names, key=lambda k: int(k.split("_")[1]) if k.split("_")[1].isdigit() else 1 << 30)

    def refs(self) -> list[DemoRef]:
        out = []
        for k in self.keys():
            g = self.data[k]
            info = _json_attr(g.attrs.get("problem_info", ""))
            instruction = str(info.get("language_instruction", self._default_instruction)).strip().strip('"')
            if not instruction:
                raise ConfigError(f"{self.path}:{k} has no language instruction", "set data.attrs['problem_info']")
            suite = g.attrs.get("suite", self.data.attrs.get("suite", ""))
            out.append(
                DemoRef(
                    self.path, k, str(suite), int(g.attrs.get("task_id", -1)), instruction, int(g["actions"].shape[0])
                )
            )
        return out

    def demo_group(self, key: str) -> h5py.Group:
        return self.data[key]

    def load(self, key: str) -> Demo:
        g = self.data[key]
        ref = next(r for r in self.refs() if r.key == key)
        return Demo(
            suite=ref.suite,
            task_id=ref.task_id,
            instruction=ref.instruction,
            seed=int(g.attrs.get("seed", -1)),
            actions=g["actions"][()],
            obs={k: g["obs"][k][()] for k in OBS_KEYS if k in g["obs"]},
            states=g["states"][()],
            rewards=g["rewards"][()],
            dones=g["dones"][()],
        )

    def __iter__(self) -> Iterator[Demo]:
        for k in self.keys():
            yield self.load(k)


def policy_view(raw: np.ndarray) -> np.ndarray:
    """Stored (OpenGL-convention) frames -> what policies see: rotated 180°, like `Observation.images`."""
    return np.ascontiguousarray(raw[..., ::-1, ::-1, :])
