"""The β candidate sampler and the ψ PUCT prior of VLAPS, as pure functions.

Sources: the paper's §3.3 and appendix B, and the public VLAPS agent (VLAPS/vlaps/agents/vlaps_agent.py).

At a node, the VLA proposes its chunk c_vla. The node's candidates are c_vla itself plus ``num_candidates - 1``
library chunks drawn without replacement; each draw is, with probability ε, uniform over the chunks not yet
drawn, and otherwise proportional to exp(-α_β · ‖chunk - c_vla‖₂) over them (flattened chunks). The prior over
the candidates is ψ = softmax(-α_ψ · ‖candidate - c_vla‖₂).
"""

from __future__ import annotations

import numpy as np

ALPHA_BETA = 10.0  # paper, Table "MCTS hyperparameters": β softmax over chunk distances, α = 10
EPSILON = 0.1  # paper: ε = 0.1
ALPHA_PSI = 5.0  # paper: ψ softmax over sampled chunks, α = 5
NUM_CANDIDATES = 10  # paper: expansions per node


def chunk_distances(library_flat: np.ndarray, chunk: np.ndarray) -> np.ndarray:
    """float64[N]: L2 distance of every flattened library chunk to ``chunk``."""
    diff = library_flat.astype(np.float64) - np.asarray(chunk, dtype=np.float64).reshape(1, -1)
    return np.sqrt((diff * diff).sum(1))


def beta_probabilities(
    distances: np.ndarray, available: np.ndarray, alpha: float = ALPHA_BETA, epsilon: float = EPSILON
) -> np.ndarray:
    """The distribution of one β draw over the library, restricted to ``available`` (bool[N])."""
    logits = np.where(available, -alpha * distances, -np.inf)
    w = np.exp(logits - logits[available].max())
    p = (1.0 - epsilon) * w / w.sum() + epsilon * available / available.sum()
    return p / p.sum()


def sample_candidates(
    library_flat: np.ndarray,
    vla_chunk: np.ndarray,
    rng: np.random.Generator,
    num_candidates: int = NUM_CANDIDATES,
    alpha: float = ALPHA_BETA,
    epsilon: float = EPSILON,
    include_vla_chunk: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """(candidates float32[K, H, 7], library indices int64[K], -1 for the VLA's own chunk)."""
    h7 = np.asarray(vla_chunk, dtype=np.float32).shape
    n_lib = len(library_flat)
    n_draw = min(num_candidates - int(include_vla_chunk), n_lib)
    dist = chunk_distances(library_flat, vla_chunk)
    available = np.ones(n_lib, dtype=bool)
    picks = []
    for _ in range(n_draw):
        i = int(rng.choice(n_lib, p=beta_probabilities(dist, available, alpha, epsilon)))
        picks.append(i)
        available[i] = False
    drawn = library_flat[picks].reshape(len(picks), *h7) if picks else np.zeros((0, *h7), np.float32)
    if include_vla_chunk:
        cands = np.concatenate([np.asarray(vla_chunk, dtype=np.float32)[None], drawn])
        idx = np.array([-1, *picks], dtype=np.int64)
    else:
        cands, idx = drawn, np.array(picks, dtype=np.int64)
    return cands.astype(np.float32), idx


def psi_prior(candidates: np.ndarray, vla_chunk: np.ndarray, alpha: float = ALPHA_PSI) -> np.ndarray:
    """float64[K]: softmax(-α · ‖candidate - c_vla‖₂) — the VLA's own chunk gets the largest prior."""
    d = chunk_distances(candidates.reshape(len(candidates), -1), vla_chunk)
    z = -alpha * d
    e = np.exp(z - z.max())
    return e / e.sum()
