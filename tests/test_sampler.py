"""The β sampler and the ψ prior, checked statistically against their definitions (no simulator)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from vvlaps.errors import ConfigError
from vvlaps.search.library import ChunkLibrary, build_library, chunks_from_actions
from vvlaps.search.sampler import beta_probabilities, chunk_distances, psi_prior, sample_candidates


@pytest.fixture(scope="module")
def library(public_library) -> ChunkLibrary:
    return public_library


def test_public_library_loads(library):
    assert library.chunks.shape == (2000, 4, 7) and library.chunk_len == 4
    assert library.flat.shape == (2000, 28)


def test_candidates_include_the_vla_chunk_without_duplicates(library):
    rng = np.random.default_rng(0)
    vla = library.chunks[17] + 0.01
    for _ in range(50):
        cands, idx = sample_candidates(library.flat, vla, rng)
        assert cands.shape == (10, 4, 7)
        np.testing.assert_array_equal(cands[0], vla.astype(np.float32))
        assert idx[0] == -1 and len(set(idx[1:].tolist())) == 9
        np.testing.assert_array_equal(cands[1:], library.chunks[idx[1:]])


def test_first_draw_follows_the_beta_mixture(library):
    """Chi-square test of the first draw's frequencies against ε·uniform + (1-ε)·softmax(-α·d)."""
    sub = library.flat[:40]
    vla = sub[:4].mean(0).reshape(4, 7)  # several chunks at comparable distances
    d = chunk_distances(sub, vla)
    p = beta_probabilities(d, np.ones(len(sub), bool), alpha=10.0, epsilon=0.1)
    expected_p = 0.1 / len(sub) + 0.9 * np.exp(-10 * (d - d.min())) / np.exp(-10 * (d - d.min())).sum()
    np.testing.assert_allclose(p, expected_p, rtol=1e-9)
    rng = np.random.default_rng(1)
    n = 20000
    first = [sample_candidates(sub, vla, rng, num_candidates=2)[1][1] for _ in range(n)]
    counts = np.bincount(first, minlength=len(sub))
    keep = p * n >= 5  # chi-square needs enough expected counts; pool the rest
    obs, exp = counts[keep], p[keep] * n
    if (~keep).any():
        obs, exp = np.append(obs, counts[~keep].sum()), np.append(exp, p[~keep].sum() * n)
    assert stats.chisquare(obs, exp).pvalue > 1e-3


def test_epsilon_one_is_uniform_and_large_alpha_is_nearest(library):
    sub = library.flat[:30]
    vla = sub[0].reshape(4, 7)
    rng = np.random.default_rng(2)
    firsts = np.array([sample_candidates(sub, vla, rng, num_candidates=2, epsilon=1.0)[1][1] for _ in range(6000)])
    assert stats.chisquare(np.bincount(firsts, minlength=30)).pvalue > 1e-3
    order = np.argsort(chunk_distances(sub, vla))
    _, idx = sample_candidates(sub, vla, rng, num_candidates=6, alpha=1e4, epsilon=0.0)
    assert sorted(idx[1:].tolist()) == sorted(order[:5].tolist()), "α → ∞ picks the 5 nearest chunks"


def test_without_replacement_renormalises(library):
    sub = library.flat[:5]
    vla = sub[0].reshape(4, 7)
    _, idx = sample_candidates(sub, vla, np.random.default_rng(3), num_candidates=6)
    assert sorted(idx[1:].tolist()) == [0, 1, 2, 3, 4], "all five drawn once when K-1 equals the library size"


def test_psi_prior_is_the_softmax_of_distances(library):
    rng = np.random.default_rng(4)
    vla = library.chunks[5]
    cands, _ = sample_candidates(library.flat, vla, rng)
    psi = psi_prior(cands, vla, alpha=5.0)
    d = np.linalg.norm(cands.reshape(10, -1) - vla.reshape(1, -1), axis=1)
    ref = np.exp(-5 * d) / np.exp(-5 * d).sum()
    np.testing.assert_allclose(psi, ref, rtol=1e-6)
    assert np.argmax(psi) == 0 and psi.sum() == pytest.approx(1.0)


def test_same_seed_same_candidates(library):
    vla = library.chunks[9]
    a = sample_candidates(library.flat, vla, np.random.default_rng([7, 1, 3]))[1]
    b = sample_candidates(library.flat, vla, np.random.default_rng([7, 1, 3]))[1]
    np.testing.assert_array_equal(a, b)


def test_build_library_with_fasterpam(tmp_path):
    rng = np.random.default_rng(5)
    centres = rng.uniform(-1, 1, size=(6, 4, 7))
    chunks = np.concatenate([c + rng.normal(0, 0.01, size=(50, 4, 7)) for c in centres]).astype(np.float32)
    lib = build_library(chunks, k=6, seed=0)
    assert lib.chunks.shape == (6, 4, 7) and lib.meta["method"].startswith("kmedoids.fasterpam")
    # each medoid is a real chunk, one from each cluster
    nearest = np.argmin(np.linalg.norm(lib.flat[:, None] - centres.reshape(1, 6, -1), axis=2), axis=1)
    assert sorted(nearest.tolist()) == list(range(6))
    assert all(any(np.array_equal(m, c) for c in chunks) for m in lib.chunks)
    path = lib.save(tmp_path / "lib")
    again = ChunkLibrary.load(path)
    np.testing.assert_array_equal(again.chunks, lib.chunks)
    assert again.meta["k"] == 6
    assert chunks_from_actions(np.zeros((10, 7)), 4).shape == (2, 4, 7)


def test_bad_libraries(tmp_path):
    with pytest.raises(ConfigError, match="shape"):
        ChunkLibrary(np.zeros((5, 4, 6)))
    with pytest.raises(ConfigError, match="no action-chunk library"):
        ChunkLibrary.load(tmp_path / "missing.npy")
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object))
    with pytest.raises(ConfigError, match="never pickles"):
        ChunkLibrary.load(tmp_path / "obj.npy")
