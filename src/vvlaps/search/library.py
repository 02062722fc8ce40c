"""The action-chunk library: k-medoids of the chunks of successful rollouts (.npy + JSON metadata).

The library is what MCTS branches over: at every node the β sampler draws candidates from it around the VLA's
own chunk. `build_library` clusters with the `kmedoids` package's FasterPAM on exact L2 distances between
flattened chunks; FasterPAM needs the full distance matrix, so at most ``max_points`` chunks (a seeded subsample)
enter the clustering.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vvlaps.errors import ConfigError
from vvlaps.io import atomic_path, write_json

# Libraries shipped inside the package, by name (`--library NAME`); each .npy has its provenance in the .json
# beside it. ``vlaps-public``: the public VLAPS code's 2000 k-medoids of successful Octo chunks over all five
# suites (github.com/cyrusneary/vlaps, MIT; LICENSE.vlaps beside it), the paper-faithful branching.
NAMED_LIBRARIES = {"vlaps-public": "vlaps_public.npy"}


def named_library_path(name: str) -> Path:
    return Path(__file__).resolve().parent.parent / "assets" / "libraries" / NAMED_LIBRARIES[name]


@dataclass(frozen=True)
class ChunkLibrary:
    """chunks: float32[N, H, 7]. Any N x H x 7 array in this format loads (e.g. the public VLAPS library)."""

    chunks: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        c = np.asarray(self.chunks, dtype=np.float32)
        if c.ndim != 3 or c.shape[-1] != 7 or len(c) == 0:
            raise ConfigError(f"an action-chunk library must have shape [N, H, 7], got {list(c.shape)}")
        if not np.all(np.isfinite(c)):
            raise ConfigError("the action-chunk library contains NaN or inf")
        c.flags.writeable = False
        object.__setattr__(self, "chunks", c)
        object.__setattr__(self, "flat", c.reshape(len(c), -1))

    @property
    def chunk_len(self) -> int:
        return int(self.chunks.shape[1])

    def __len__(self) -> int:
        return len(self.chunks)

    @classmethod
    def load(cls, path: str | Path) -> ChunkLibrary:
        """A .npy file (its .json metadata beside it), or the name of a shipped library (`NAMED_LIBRARIES`)."""
        if str(path) in NAMED_LIBRARIES and not Path(path).exists():
            path = named_library_path(str(path))
        path = Path(path)
        if path.suffix != ".npy":
            path = path.with_suffix(".npy")
        if not path.is_file():
            raise ConfigError(
                f"no action-chunk library at {path}",
                f"build one with `vvlaps build-library` or name a shipped one: {', '.join(NAMED_LIBRARIES)}",
            )
        try:
            chunks = np.load(path, allow_pickle=False)
        except ValueError as exc:
            raise ConfigError(
                f"{path} is not a plain numeric .npy array ({exc})", "libraries are never pickles"
            ) from None
        meta_path = path.with_suffix(".json")
        try:
            meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {"source": str(path)}
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise ConfigError(f"{meta_path} (the library's metadata) is not JSON", "rebuild the library") from None
        return cls(chunks, meta)

    def save(self, path: str | Path) -> Path:
        path = Path(path).with_suffix(".npy")
        with atomic_path(path) as tmp:
            np.save(tmp, self.chunks)
        write_json(path.with_suffix(".json"), {**self.meta, "shape": list(self.chunks.shape)})
        return path


def build_library(
    chunks: np.ndarray, k: int = 2000, max_points: int = 10_000, seed: int = 0, meta: dict[str, Any] | None = None
) -> ChunkLibrary:
    """k medoids (FasterPAM) of ``chunks`` [M, H, 7]; ``k`` is capped at the number of distinct chunks."""
    import kmedoids

    chunks = np.asarray(chunks, dtype=np.float32)
    if chunks.ndim != 3 or chunks.shape[-1] != 7:
        raise ConfigError(f"chunks must have shape [M, H, 7], got {list(chunks.shape)}")
    rng = np.random.default_rng(seed)
    points = np.unique(chunks.reshape(len(chunks), -1), axis=0)
    if len(points) > max_points:
        points = points[np.sort(rng.choice(len(points), max_points, replace=False))]
    k_eff = min(k, len(points))
    if k_eff < 1:
        raise ConfigError("no chunks to cluster", "give rollouts with at least one successful episode")
    if k_eff == len(points):
        medoids = np.arange(len(points))
        loss = 0.0
    else:
        sq = (points**2).sum(1)
        dist = np.sqrt(np.maximum(sq[:, None] + sq[None] - 2 * points @ points.T, 0.0)).astype(np.float64)
        np.fill_diagonal(dist, 0.0)
        result = kmedoids.fasterpam(dist, k_eff, random_state=seed, n_cpu=1)
        medoids, loss = np.sort(np.asarray(result.medoids)), float(result.loss)
    lib = points[medoids].reshape(k_eff, chunks.shape[1], 7)
    info = {
        "k": int(k_eff),
        "requested_k": int(k),
        "num_chunks": len(chunks),
        "num_clustered": len(points),
        "loss": loss,
        "seed": seed,
        "method": "kmedoids.fasterpam (L2 on flattened chunks)",
        **(meta or {}),
    }
    return ChunkLibrary(lib, info)


def chunks_from_actions(actions: np.ndarray, chunk_len: int) -> np.ndarray:
    """Consecutive, non-overlapping chunks of an episode's actions (the decision steps); a partial tail is dropped."""
    actions = np.asarray(actions, dtype=np.float32)
    n = len(actions) // chunk_len
    return actions[: n * chunk_len].reshape(n, chunk_len, actions.shape[-1])


def _is_rollout_file(path: Path) -> bool:
    import h5py

    from vvlaps.data.rollouts import FORMAT

    try:
        with h5py.File(path, "r") as f:
            return f.attrs.get("format") == FORMAT
    except OSError:
        return False


def load_rollout_chunks(paths: Sequence[str | Path], chunk_len: int) -> tuple[np.ndarray, dict[str, Any]]:
    """Chunks of the successful episodes in ``paths``: LIBERO-layout hdf5 demos or `vvlaps run --out` JSON."""
    from vvlaps.data.hdf5 import DemoFile

    out, episodes = [], 0
    for p in map(Path, paths):
        if p.suffix in (".hdf5", ".h5") and _is_rollout_file(p):  # `vvlaps collect` output
            import h5py

            with h5py.File(p, "r") as f:
                for ep in f["episodes"].values():
                    if bool(ep.attrs["success"]):
                        out.append(chunks_from_actions(ep["actions"][()], chunk_len))
                        episodes += 1
        elif p.suffix in (".hdf5", ".h5"):
            with DemoFile(p) as f:
                for ref in f.refs():
                    g = f.demo_group(ref.key)
                    if "rewards" in g and not np.any(g["rewards"][()]):
                        continue  # a failed rollout
                    out.append(chunks_from_actions(g["actions"][()], chunk_len))
                    episodes += 1
        elif p.suffix == ".json":
            rec = json.loads(p.read_text())
            for r in rec if isinstance(rec, list) else rec.get("episodes", [rec]):
                if r.get("success") and r.get("actions"):
                    out.append(chunks_from_actions(np.asarray(r["actions"]), chunk_len))
                    episodes += 1
        else:
            raise ConfigError(
                f"cannot read rollouts from {p}", "give .hdf5 demo/rollout files or .json episode records"
            )
    if not out:
        raise ConfigError("no successful episodes in the given rollouts", "record some successes first")
    return np.concatenate(out), {"sources": [str(p) for p in paths], "episodes": episodes}
