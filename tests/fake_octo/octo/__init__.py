"""A FAKE of the official `octo` package (octo-models/octo), for vvlaps' adapter tests only. It is not Octo.

Octo cannot be installed on this project's machines (it is not on PyPI), so this package reproduces the part of
its inference interface that `vvlaps.policies.octo` uses, with the same names, call signatures, shapes, dtypes
and failure modes, over a tiny made-up network computed with jax.numpy:

- `octo.model.octo_model.OctoModel`: a pytree with static ``module``/``text_processor``/``config`` and array
  ``params``/``example_batch``/``dataset_statistics``; `load_pretrained`, `from_config`, `save_pretrained`,
  `create_tasks`, a jitted `run_transformer` that shape-checks its inputs against the example batch.
- `OctoModule.bind({"params": ...}).heads["action"].predict_action(...)`: a diffusion-style sampler that draws
  its noise from one key with shape (*sample_shape, B, W, H*A), as Octo's DiffusionActionHead does.
- `octo.model.components.base.TokenGroup` and the transformer's output groups (``task_language``, ``task``,
  ``obs_<name>``, ``obs``, ``readout_<name>`` with tokens (B, W, n_readout, D)).

Tests put ``tests/fake_octo`` on ``sys.path``; nothing in ``src/`` imports it.
"""
