"""Self-check of vvlaps' Octo adapter against the real Octo code: run it in the venv where you installed Octo.

    python scripts/octo_selfcheck.py [--size small|base] [--t5 t5-base] [--tokenizer t5-base] [--out DIR]
    make octo-selfcheck                      # the same, with OCTO_SELFCHECK_ARGS passed through

It builds a randomly initialised octo-small (or base) with Octo's own `OctoModel.from_config` and
`save_pretrained`, loads it through ``--policy octo:DIR``, and checks that the adapter's chunks and readouts
equal Octo's own ``sample_actions`` / ``run_transformer(...)["readout_action"]`` on a real LIBERO observation
(same row key, same statistics). Then it runs one short reactive episode and one short V-VLAPS episode (2
iterations per search, a random value head) and prints a pass/fail table with latencies. Exit status 0 when
everything passed, 1 when a check failed, 2 when Octo is not installed.

Offline (no Hugging Face hub), point ``--t5`` at a local T5 config folder (its name must contain "t5": Octo
picks the Flax T5 encoder by name) and ``--tokenizer`` at a local tokenizer folder; random weights do not care
which tokenizer. docs/octo.md says how to install Octo and what the numbers mean.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")

import numpy as np

SUITES = ("libero_spatial_no_noops", "libero_object_no_noops", "libero_goal_no_noops", "libero_10_no_noops")
SIZES = {"small": "vit_s", "base": "vit_b"}


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", choices=sorted(SIZES), default="small", help="octo-small (27M) or octo-base (93M)")
    p.add_argument("--t5", default="t5-base", help="the language encoder's config: hub name or local folder")
    p.add_argument("--tokenizer", default=None, help="the tokenizer: hub name or local folder (default: --t5)")
    p.add_argument("--out", default=None, help="where the random checkpoint is written (default: a temp folder)")
    p.add_argument("--suite", default="libero_spatial")
    p.add_argument("--task", type=int, default=0)
    p.add_argument("--steps", type=int, default=16, help="control steps of each short episode")
    return p.parse_args(argv)


def model_config(size: str, t5: str, tokenizer: str) -> dict:
    """An octo-1.5-style config, from Octo's own components (as scripts/configs/octo_pretrain_config.py has it)."""
    from octo.data.utils.text_processing import HFTokenizer
    from octo.model.components.action_heads import DiffusionActionHead
    from octo.model.components.tokenizers import ImageTokenizer, LanguageTokenizer
    from octo.model.components.transformer import common_transformer_sizes
    from octo.model.components.vit_encoders import SmallStem16
    from octo.utils.spec import ModuleSpec

    width, transformer = common_transformer_sizes(SIZES[size])
    cameras = {
        name: ModuleSpec.create(
            ImageTokenizer,
            obs_stack_keys=[f"image_{name}"],
            task_stack_keys=[f"image_{name}"],
            encoder=ModuleSpec.create(SmallStem16),
        )
        for name in ("primary", "wrist")
    }
    head = ModuleSpec.create(
        DiffusionActionHead,
        readout_key="readout_action",
        use_map=False,
        action_horizon=4,
        action_dim=7,
        n_diffusion_samples=1,
        dropout_rate=0.0,
    )
    return {
        "model": {
            "observation_tokenizers": cameras,
            "task_tokenizers": {"language": ModuleSpec.create(LanguageTokenizer, encoder=t5, finetune_encoder=False)},
            "heads": {"action": head},
            "readouts": {"action": 1},
            "token_embedding_size": width,
            "transformer_kwargs": transformer,
            "max_horizon": 10,
            "repeat_task_tokens": True,
            "use_correct_attention": True,
        },
        "text_processor": ModuleSpec.create(
            HFTokenizer,
            tokenizer_name=tokenizer,
            encode_with_model=False,
            tokenizer_kwargs={"max_length": 16, "padding": "max_length", "truncation": True, "return_tensors": "np"},
        ),
        "window_size": 1,
        "dataset_kwargs": {
            "dataset_kwargs_list": [{"name": k, "action_proprio_normalization_type": "normal"} for k in SUITES]
        },
    }


def example_batch(text_processor) -> dict:
    lang = {k: np.asarray(v) for k, v in text_processor.encode(["pick up the black bowl"]).items()}
    ones = {k: np.ones((1, 1), bool) for k in ("image_primary", "image_wrist", "timestep")}
    observation = {
        "image_primary": np.zeros((1, 1, 256, 256, 3), np.uint8),
        "image_wrist": np.zeros((1, 1, 128, 128, 3), np.uint8),
        "timestep": np.zeros((1, 1), np.int32),
        "timestep_pad_mask": np.ones((1, 1), bool),
        "pad_mask_dict": ones,
    }
    task = {
        "image_primary": np.zeros((1, 256, 256, 3), np.uint8),
        "image_wrist": np.zeros((1, 128, 128, 3), np.uint8),
        "language_instruction": lang,
        "pad_mask_dict": {
            "image_primary": np.zeros(1, bool),
            "image_wrist": np.zeros(1, bool),
            "language_instruction": np.ones(1, bool),
        },
    }
    return {"observation": observation, "task": task, "action": np.zeros((1, 1, 4, 7), np.float32)}


def statistics() -> dict:
    out = {}
    for i, name in enumerate(SUITES):
        rng = np.random.default_rng(i)
        mean = np.r_[rng.normal(0, 0.05, 6), 0.5]
        std = np.r_[rng.uniform(0.25, 0.35, 3), rng.uniform(0.03, 0.08, 3), 0.5]
        action = {
            "mean": mean,
            "std": std,
            "max": mean + 3 * std,
            "min": mean - 3 * std,
            "p99": mean + 2.5 * std,
            "p01": mean - 2.5 * std,
            "mask": [True] * 6 + [False],
        }
        # numpy leaves, as Octo's own statistics (save_pretrained calls .tolist() on every leaf)
        out[name] = {
            "action": {k: np.asarray(v) for k, v in action.items()},
            "num_transitions": np.asarray(50000),
            "num_trajectories": np.asarray(430),
        }
    return out


def build_checkpoint(args: argparse.Namespace, out: Path) -> float:
    import jax
    from octo.model.octo_model import OctoModel
    from octo.utils.spec import ModuleSpec

    t0 = time.perf_counter()
    config = model_config(args.size, args.t5, args.tokenizer or args.t5)
    text = ModuleSpec.instantiate(config["text_processor"])()
    model = OctoModel.from_config(
        config, example_batch(text), text, rng=jax.random.PRNGKey(0), dataset_statistics=statistics()
    )
    partial = out.with_name(out.name + ".partial")  # a crash leaves no folder that looks finished
    shutil.rmtree(partial, ignore_errors=True)
    model.save_pretrained(step=0, checkpoint_path=str(partial))
    partial.rename(out)
    return time.perf_counter() - t0


def octo_reference(policy, obs, instruction: str) -> tuple[np.ndarray, np.ndarray]:
    """Octo's own API on what the adapter feeds: sample_actions with the adapter's row key, and the readout."""
    import jax

    from vvlaps.policies.octo import processing
    from vvlaps.policies.octo.forward import row_keys

    images = processing.stack_images([obs], policy.spec)
    batch = processing.observation_batch(images, policy.spec)
    tasks = policy.model.create_tasks(texts=[instruction])
    key = row_keys(policy._base_key, processing.row_digests(images, instruction))[0]
    stats = policy.model.dataset_statistics[policy.stats_key]["action"]
    # normalization_type is not a static argument of Octo's jitted sample_actions, so only its default (NORMAL)
    # can be used through it; the checkpoint this script builds says "normal".
    assert policy.normalization == "normal", policy.normalization
    actions = policy.model.sample_actions(batch, tasks, unnormalization_statistics=stats, rng=key, train=False)
    actions = np.array(jax.device_get(actions))
    actions[..., -1] = processing.libero_gripper(actions[..., -1])
    outs = policy.model.run_transformer(batch, tasks, batch["timestep_pad_mask"], train=False)
    readout = np.asarray(outs[policy.readout_key].tokens[:, -1].mean(axis=-2))
    return actions.astype(np.float32), readout.astype(np.float32)


def timed(fn, repeat: int = 3) -> tuple[float, object]:
    out, t0 = None, time.perf_counter()
    for _ in range(repeat):
        out = fn()
    return (time.perf_counter() - t0) / repeat, out


def run_checks(args: argparse.Namespace, folder: Path) -> list[tuple[str, bool, str]]:
    from vvlaps.eval.planning import run_planned_episode
    from vvlaps.eval.runner import run_episode
    from vvlaps.policies.octo import make_octo_policy
    from vvlaps.search.config import SearchConfig
    from vvlaps.search.library import ChunkLibrary, named_library_path
    from vvlaps.sim import make_simulator
    from vvlaps.value.model import ValueHead

    rows: list[tuple[str, bool, str]] = []
    sim = make_simulator(args.suite, args.task)
    t0 = time.perf_counter()
    policy = make_octo_policy(str(folder), sim.task)
    rows.append(("load through --policy octo:DIR", True, f"{time.perf_counter() - t0:.1f} s, {policy.name}"))
    spent = policy.warmup((1, 2, 3, 4))
    compiled = ", ".join(f"B{b} {s:.1f} s" for b, s in sorted(policy.compile_seconds.items()))
    rows.append(
        ("warm-up (compile buckets 1, 2, 4)", sorted(policy.compile_seconds) == [1, 2, 4], f"{spent:.1f} s: {compiled}")
    )
    sim.reset(0)
    obs = sim.observe(policy.cameras)
    ours = policy.act([obs], sim.task.instruction)
    ref_chunks, ref_readout = octo_reference(policy, obs, sim.task.instruction)
    d_chunk = float(np.abs(ours.chunks - ref_chunks).max())
    d_read = float(np.abs(ours.readouts - ref_readout).max())
    rows.append(("chunks == Octo sample_actions", d_chunk == 0.0, f"max |diff| {d_chunk:.3g}"))
    rows.append(
        ("readout == run_transformer readout_action", d_read == 0.0, f"max |diff| {d_read:.3g}, D={policy.readout_dim}")
    )
    one, _ = timed(lambda: policy.act([obs], sim.task.instruction))
    four, batch = timed(lambda: policy.act([obs] * 4, sim.task.instruction))
    d_batch = float(np.abs(batch.chunks - ours.chunks).max())
    d_batch_read = float(np.abs(batch.readouts - ours.readouts).max())
    rows.append(("act latency B=1 / B=4", True, f"{one:.2f} s / {four:.2f} s ({four / 4:.2f} s per row)"))
    # Another bucket is another XLA program: sums may be reassociated, and 20 denoising steps carry that on.
    # Far below the 1e-2 that would move a LIBERO arm action visibly; what matters is that it is reported.
    rows.append(
        (
            "bucket 4 rows == bucket 1 call (to float error)",
            d_batch < 1e-3,
            f"max |diff| chunks {d_batch:.2g}, readouts {d_batch_read:.2g}",
        )
    )

    saved = sim.task
    sim.task = dataclasses.replace(saved, protocol=dataclasses.replace(saved.protocol, max_steps=args.steps))
    try:
        t0 = time.perf_counter()
        res = run_episode(sim, policy, 0, seed=0)
        rows.append(
            (
                "reactive episode",
                res.steps == args.steps,
                f"{res.steps} steps, {res.decisions} decisions, "
                f"{res.wall_time_s / max(1, res.decisions):.2f} s per decision",
            )
        )
        head = ValueHead(policy.readout_dim, hidden=64)
        cfg = SearchConfig(iterations=2)
        library = ChunkLibrary.load(named_library_path("vlaps-public"))
        res = run_planned_episode(sim, policy, library, 0, budget_s=600.0, cfg=cfg, value_fn=head, seed=0)
        its = [d.search.iterations for d in res.decision_stats]
        rows.append(
            (
                "V-VLAPS episode, 2 iterations per search",
                res.steps == args.steps and all(i == 2 for i in its),
                f"{len(its)} searches, {res.wall_time_s:.1f} s, warm-up {res.warmup_s:.1f} s",
            )
        )
    finally:
        sim.task = saved
        sim.close()
    return rows


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        from vvlaps.policies.octo.loading import import_octo

        import_octo()
        from octo.model.components.vit_encoders import SmallStem16  # noqa: F401  (the fake has no encoders)
    except ImportError as exc:
        print(
            f"octo-selfcheck: Octo is not installed here ({str(exc).splitlines()[0]}); see docs/octo.md",
            file=sys.stderr,
        )
        return 2
    from vvlaps.provenance import octo_stack

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.out or Path(tmp) / f"octo_{args.size}_random")
        built = "reused" if (folder / "config.json").exists() else f"{build_checkpoint(args, folder):.1f} s"
        rows = [("build + save_pretrained (Octo's own code)", (folder / "config.json").exists(), built)]
        rows += run_checks(args, folder)
    width = max(len(r[0]) for r in rows)
    print(f"\n{'check'.ljust(width)}  result  detail")
    for name, ok, detail in rows:
        print(f"{name.ljust(width)}  {'pass' if ok else 'FAIL'}    {detail}")
    print("\n" + json.dumps({"octo_stack": octo_stack()}, indent=None))
    return 0 if all(ok for _, ok, _ in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
