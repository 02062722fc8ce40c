"""How a checkpoint's actions were normalised in training, and the statistics to undo it with (numpy only).

Octo normalises actions either to mean 0 / std 1 (``normal``, the default) or to [-1, 1] between the 1st and
99th percentiles (``bounds``) (octo/data/utils/data_utils.py: NormalizationType, normalize_action_and_proprio);
`OctoModel.sample_actions` undoes either, given the type (octo/model/octo_model.py). The type is a dataset
option, so it is written in the training config, not in the model: Octo's finetune scripts save it in
``finetune_config.json`` next to ``config.json`` (scripts/finetune.py; the montrealrobotics/octo fork's
scripts/finetune_libero.py, whose ``dataset_kwargs_list`` carries one entry per dataset of the mix).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from vvlaps.errors import ConfigError

# Dataset-statistics keys tried per suite, in order. The LIBERO finetunes store one entry per dataset of the
# mix under the OpenVLA "modified_libero_rlds" names (libero_<suite>_no_noops); the older VLAPS agent config and
# the fork's eval use the bare suite name (e.g. "libero_90", which the four-suite mix does not contain).
STATS_KEYS: dict[str, tuple[str, ...]] = {
    suite: (f"{suite}_no_noops", suite)
    for suite in ("libero_spatial", "libero_object", "libero_goal", "libero_10", "libero_90")
}
LIBERO_ACTION_DIM = 7  # OSC delta pose (6) + gripper
NORMALIZATIONS = ("normal", "bounds")
NORM_KEY = "action_proprio_normalization_type"  # Octo's dataset kwarg (octo/data/dataset.py)
# What each type un-normalises with (sample_actions reads exactly these).
NEEDS = {"normal": ("mean", "std"), "bounds": ("p01", "p99")}


def normalization_type(
    folder: str | Path | None, model_config: Mapping[str, Any], stats_key: str, override: str | None = None
) -> tuple[str, str]:
    """(type, where it was read) for the actions of dataset ``stats_key``.

    Read from the checkpoint folder's ``finetune_config.json``, then from the model's own config (its
    ``config.json``): the matching entry of ``dataset_kwargs.dataset_kwargs_list``, else ``dataset_kwargs``
    itself, else ``dataset_kwargs.oxe_kwargs``. A dataset definition without the key means Octo's default,
    ``normal``. ``override`` (``,norm=`` in the spec) wins.
    """
    if override is not None:
        if override not in NORMALIZATIONS:
            raise ConfigError(f"bad Octo normalisation '{override}'", "write norm=normal or norm=bounds")
        return override, "the norm= option"
    sources: list[tuple[str, Any]] = []
    finetune = Path(folder) / "finetune_config.json" if folder is not None and "://" not in str(folder) else None
    if finetune is not None and finetune.is_file():
        try:
            sources.append(("finetune_config.json", json.loads(finetune.read_text())))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cannot read {finetune}: {_first_line(exc)}", "fix or remove that file") from exc
    sources.append(("config.json", model_config))
    for name, config in sources:
        found = _from_dataset_kwargs(config.get("dataset_kwargs") if isinstance(config, Mapping) else None, stats_key)
        if found is not None:
            return found, name
    raise ConfigError(
        "the Octo checkpoint does not say how its actions were normalised (no dataset_kwargs in "
        "finetune_config.json or config.json)",
        f'set dataset_kwargs.{NORM_KEY} ("normal" or "bounds") in its finetune_config.json, '
        "or pass ,norm=normal|bounds",
    )


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _from_dataset_kwargs(kwargs: Any, stats_key: str) -> Any:
    """The type a config's ``dataset_kwargs`` gives dataset ``stats_key``; None if it defines no dataset."""
    if not isinstance(kwargs, Mapping):
        return None
    entries = kwargs.get("dataset_kwargs_list")
    if isinstance(entries, list) and entries:
        named = [e for e in entries if isinstance(e, Mapping) and e.get("name") == stats_key]
        types = {_type_of(e) for e in (named or entries)}
        if len(types) > 1:
            raise ConfigError(
                f"the datasets of this Octo finetune were normalised differently ({', '.join(sorted(types))}) and "
                f"none is named {stats_key}",
                "choose the statistics with ,stats=KEY, or the type with ,norm=normal|bounds",
            )
        return types.pop()
    if "name" in kwargs or NORM_KEY in kwargs:
        return _type_of(kwargs)
    oxe = kwargs.get("oxe_kwargs")
    if isinstance(oxe, Mapping):  # expanded by make_oxe_dataset_kwargs_and_weights, whose default is normal
        return _type_of(oxe)
    return None


def _type_of(entry: Mapping[str, Any]) -> str:
    raw = str(entry.get(NORM_KEY, "normal")).lower()
    value = raw.rsplit(".", 1)[-1]  # an enum written as "NormalizationType.NORMAL" by a best-effort dump
    if value not in NORMALIZATIONS:
        raise ConfigError(f"unknown Octo {NORM_KEY} '{raw}'", "pass ,norm=normal or ,norm=bounds")
    return value


def find_action_stats(
    dataset_statistics: Mapping[str, Any] | None, suite: str, key: str | None = None
) -> tuple[str, Mapping[str, Any]]:
    """(key, the raw ``action`` statistics) to un-normalise with.

    A single-dataset finetune stores ``{"action": ...}`` flat; a multi-dataset one stores one entry per dataset
    (octo/data/dataset.py). Without ``key`` the suite's names in `STATS_KEYS` are tried in order.
    """
    if not dataset_statistics:
        raise ConfigError("the Octo checkpoint has no dataset statistics", "use a checkpoint saved by a finetune")
    flat = "action" in dataset_statistics and isinstance(dataset_statistics["action"], Mapping)
    available = sorted(k for k, v in dataset_statistics.items() if isinstance(v, Mapping) and "action" in v)
    if flat:
        if key is not None:
            raise ConfigError(
                f"stats={key} given, but this checkpoint has single-dataset statistics", "drop the stats option"
            )
        key, action = "action", dataset_statistics["action"]
    else:
        candidates = (key,) if key is not None else STATS_KEYS.get(suite, (suite,))
        found = next((c for c in candidates if c in available), None)
        if found is None:
            what = f"'{key}'" if key is not None else f"{suite} (looked for {', '.join(candidates)})"
            raise ConfigError(
                f"the Octo checkpoint has no action statistics for {what}; it has: {', '.join(available) or 'none'}",
                "choose one with --policy octo:PATH[@STEP],stats=KEY",
            )
        key, action = found, dataset_statistics[found]["action"]
    return key, action


def action_arrays(key: str, action: Mapping[str, Any], normalization: str) -> dict[str, np.ndarray]:
    """What ``normalization`` un-normalises with, as float32 arrays, and the bool ``mask``, checked to be 7-d."""
    needs = NEEDS[normalization]
    if any(n not in action for n in needs):
        raise ConfigError(
            f"the action statistics '{key}' lack {'/'.join(needs)}, which {normalization} un-normalisation needs",
            "use a checkpoint saved by Octo's finetune, or the right ,norm=",
        )
    out = {n: np.asarray(action[n], dtype=np.float32) for n in needs}
    # No mask means training normalised every dim (octo/data/dataset.py writes the mask only when one was used),
    # so un-normalising every dim is right; sample_actions defaults to the same all-True mask.
    out["mask"] = np.asarray(action.get("mask", np.ones_like(out[needs[0]], dtype=bool)), dtype=bool)
    if any(v.shape != (LIBERO_ACTION_DIM,) for v in out.values()):
        dims = out[needs[0]].shape[-1] if out[needs[0]].ndim else 0
        raise ConfigError(
            f"the action statistics '{key}' are {dims}-dimensional",
            f"vvlaps drives LIBERO's {LIBERO_ACTION_DIM}-d OSC action; use a LIBERO-finetuned checkpoint",
        )
    return out
