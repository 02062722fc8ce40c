"""Shared fixtures. Tests marked ``sim`` run the real LIBERO simulator (envs built once per module, ~5 s each);
the others, and the search on the fake world of tests/fakes/bandit.py, run without it (`make test-fast`)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import pytest


def pytest_collection_modifyitems(config, items) -> None:
    """`make test-fast` deselects ``sim``: a test that reaches the simulator fixture without the mark is an error."""
    sims = {"object_sim", "fast_object_sim"}
    unmarked = [
        i.nodeid for i in items if sims & set(getattr(i, "fixturenames", ())) and not i.get_closest_marker("sim")
    ]
    if unmarked:
        raise pytest.UsageError(f"mark these tests @pytest.mark.sim (they use object_sim): {', '.join(unmarked)}")


def _libero_object_sim(render: str):
    from vvlaps.sim import make_simulator

    sim = make_simulator("libero_object", 0, render=render)
    yield sim
    sim.close()


@pytest.fixture(scope="module")
def object_sim():
    yield from _libero_object_sim("exact")


@pytest.fixture(scope="module")
def fast_object_sim():
    """libero_object task 0 in the ``fast`` render mode, for tests of the search rather than of LIBERO's look: an
    observation of two 32² cameras costs ~25 ms there against ~380 ms in ``exact`` (MSAA and full visual meshes
    under llvmpipe, measured on 2 cores), and a search observes at every chunk."""
    yield from _libero_object_sim("fast")


@pytest.fixture
def one_torch_thread():
    """Pin torch to one thread in a test that compares two runs: a VLA's float sums, so its actions, depend on
    the thread count (`vvlaps run` of the weak bundle on libero_object task 7: 1 and 2 threads differ from the
    first action on)."""
    import torch

    saved = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(saved)


def make_tiny_policy(instructions, readout_dim: int = 24, image_size: int = 32, seed: int = 0, n_layers: int = 1):
    """A real, untrained compact VLA with a small readout. Its instruction embeddings are random unit vectors,
    stored like a checkpoint's, so no text model is loaded."""
    import numpy as np
    import torch

    from vvlaps.policies.compact import Checkpoint, CompactConfig, CompactPolicy, CompactVLA
    from vvlaps.policies.compact.checkpoint import Normalizer

    cfg = CompactConfig(
        image_size=image_size,
        cnn_channels=(8, 8, 16),
        tokens_per_side=2,
        d_model=32,
        n_layers=n_layers,
        n_heads=2,
        readout_dim=readout_dim,
        head_hidden=32,
    )
    torch.manual_seed(seed)
    model = CompactVLA(cfg).eval()
    rng = np.random.default_rng(seed)
    emb = rng.normal(size=(len(instructions), cfg.text_dim)).astype(np.float32)
    emb /= np.linalg.norm(emb, axis=1, keepdims=True)
    norm = Normalizer(
        np.zeros(8, np.float32), np.ones(8, np.float32), np.zeros(6, np.float32), np.full(6, 0.5, np.float32)
    )
    return CompactPolicy(Checkpoint(cfg, norm, list(instructions), emb, model), name="compact:tiny-untrained")


@pytest.fixture(scope="module")
def public_library():
    from vvlaps.search.library import ChunkLibrary

    return ChunkLibrary.load("vlaps-public")
