"""How much a compact VLA's actions depend on its instruction: on the frames of one task's demonstrations, the mean
|Δ| of the normalised arm action when another task's instruction replaces the task's own.

    python scripts/instruction_sensitivity.py CHECKPOINT DEMOS.hdf5 4:9 0:2 [--demos 3]

Each PAIR is ``A:B`` (task ids of the demos' suite): A's first ``--demos`` demonstrations, A's instruction against
B's. A policy that cannot tell A's instruction from B's moves little (libero_spatial_s20k, pooled instructions:
0.02-0.04 for 4:9, where 0:2, a pair the sentence model tells apart, gave 0.09-0.17; docs/design.md).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from vvlaps.data.hdf5 import DemoFile
from vvlaps.policies.compact import load_checkpoint
from vvlaps.policies.compact import text as text_encoder
from vvlaps.policies.compact.dataset import IMAGE_KEYS, camera_frames, demo_proprio
from vvlaps.sim.suites import suite_instructions


def demo_frames(path: str, instruction: str, n: int, size: int) -> list[tuple[torch.Tensor, np.ndarray]]:
    """(images uint8[T, 2, 3, S, S], proprio float32[T, 8]) of the first ``n`` demos of ``instruction``."""
    out = []
    with DemoFile(path) as f:
        for ref in f.refs():
            if ref.instruction != instruction or len(out) == n:
                continue
            obs = f.demo_group(ref.key)["obs"]
            out.append((torch.stack([camera_frames(obs, k, size) for k in IMAGE_KEYS], 1), demo_proprio(obs)))
    return out


@torch.no_grad()
def arm_actions(ckpt, images: torch.Tensor, proprio: np.ndarray, instruction: str) -> torch.Tensor:
    norm = ckpt.normalizer
    p = torch.from_numpy((proprio - norm.proprio_mean) / norm.proprio_std)
    t = text_encoder.instruction_input([instruction], ckpt.config.text_tokens, ckpt.known_texts())[0]
    text = torch.from_numpy(t).expand(len(images), *t.shape)
    return ckpt.model(images.float(), p, text)[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("demos")
    ap.add_argument("pairs", nargs="+", help="A:B task ids")
    ap.add_argument("--demos", type=int, default=3, dest="n")
    args = ap.parse_args()
    ckpt = load_checkpoint(args.checkpoint)
    with DemoFile(args.demos) as f:
        suite = next(iter(f.refs())).suite
    instructions = suite_instructions(suite)
    rows = []
    for pair in args.pairs:
        a, b = (int(x) for x in pair.split(":"))
        deltas = []
        for images, proprio in demo_frames(args.demos, instructions[a], args.n, ckpt.config.image_size):
            own = arm_actions(ckpt, images, proprio, instructions[a])
            other = arm_actions(ckpt, images, proprio, instructions[b])
            deltas.append(round(float((own - other).abs().mean()), 3))
        rows.append({"pair": pair, "own": instructions[a], "other": instructions[b], "mean_abs_delta": deltas})
        print(f"{pair}: {deltas}  ({instructions[a]!r} vs {instructions[b]!r})")
    print(json.dumps({"checkpoint": args.checkpoint, "rows": rows}))


if __name__ == "__main__":
    main()
