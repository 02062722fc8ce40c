"""From ``--policy octo:PATH[@STEP][,stats=KEY]`` to a loaded `OctoModel`, with one-line errors.

The checks run in the order a user can act on: the spec's syntax, then whether Octo can be imported (a user
without Octo learns how to install it, whatever the path), then the checkpoint folder, then Octo's own loading.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vvlaps.errors import ConfigError, VvlapsError
from vvlaps.policies.octo.images import DATASET_IMAGE_SIZE

INSTALL_HINT = (
    "Octo is not on PyPI (PyPI's 'octo' is an unrelated project): install it from its git source with the pinned "
    "jax/flax/tensorflow set, as docs/octo.md describes"
)
CHECKPOINT_FILES = ("config.json", "example_batch.msgpack", "dataset_statistics.json")
OPTIONS = ("stats", "norm", "render", "jpeg")
SPEC_FORM = "octo:PATH[@STEP][,stats=KEY][,norm=normal|bounds][,render=N|model][,jpeg=Q]"


class OctoUnavailableError(VvlapsError, ImportError):
    """The official `octo` package (or one of its dependencies) cannot be imported."""


@dataclass(frozen=True)
class OctoSpec:
    """A parsed ``octo:`` policy spec.

    Attributes:
        path: a local checkpoint folder, or a ``gs://`` / ``hf://`` location Octo loads itself.
        step: the orbax step to load; None = the latest.
        stats_key: the dataset-statistics key to un-normalise with; None = chosen by suite.
        normalization: ``normal`` | ``bounds``; None = read from the checkpoint's configs.
        render_size: the square size cameras are rendered at (default: the fine-tuning data's 256);
            None (``render=model``) renders at the model's input size.
        jpeg_quality: JPEG round trip of every rendered image at this quality; None = off.
    """

    path: str
    step: int | None = None
    stats_key: str | None = None
    normalization: str | None = None
    render_size: int | None = DATASET_IMAGE_SIZE
    jpeg_quality: int | None = None


def parse_spec(rest: str) -> OctoSpec:
    """``PATH[@STEP][,OPTION=VALUE...]`` -> `OctoSpec` (see `SPEC_FORM`).

    A path is read literally: a final ``@`` followed by digits is the step, unless the whole text names an
    existing folder (``/ckpts/run@2025``); ``@`` followed by anything else is part of the path
    (``/ckpts/run@2025-06-21``).
    """
    head, *opts = rest.split(",")
    options = {}
    for item in opts:
        k, eq, v = item.partition("=")
        if not eq or k.strip() not in OPTIONS:
            raise ConfigError(f"bad octo policy option '{item}'", f"write {SPEC_FORM}")
        options[k.strip()] = v.strip()
    path, step = head.strip(), None
    m = re.fullmatch(r"(.+)@(\d+)", path)
    literal = "://" not in path and Path(path).expanduser().is_dir()
    if m and not literal:
        path, step = m.group(1), int(m.group(2))
    if not path:
        raise ConfigError("the octo policy needs a checkpoint", "write --policy octo:PATH[@STEP]")
    return OctoSpec(
        path=path,
        step=step,
        stats_key=options.get("stats") or None,
        normalization=options.get("norm") or None,
        render_size=_render_option(options.get("render")),
        jpeg_quality=_int_option("jpeg", options.get("jpeg"), "jpeg=Q with 1 <= Q <= 100"),
    )


def _render_option(value: str | None) -> int | None:
    if value is None:
        return DATASET_IMAGE_SIZE
    if value == "model":
        return None
    return _int_option("render", value, "render=N (pixels, e.g. 256) or render=model")


def _int_option(name: str, value: str | None, form: str) -> int | None:
    if value is None:
        return None
    if not value.isdigit() or int(value) < 1:
        raise ConfigError(f"bad octo policy option {name}={value}", f"write {form}")
    return int(value)


def import_octo() -> Any:
    """The `OctoModel` class, or an `OctoUnavailableError` that says how to install Octo."""
    try:
        from octo.model.octo_model import OctoModel
    except ModuleNotFoundError as exc:
        if exc.name == "octo":
            raise OctoUnavailableError(
                "the octo policy needs the Octo package, which is not installed", INSTALL_HINT
            ) from None
        if exc.name and exc.name.startswith("octo."):
            raise OctoUnavailableError(
                f"the installed 'octo' package is not Octo (it has no {exc.name})",
                f"pip uninstall octo; {INSTALL_HINT}",
            ) from None
        raise OctoUnavailableError(
            f"Octo is installed but importing it failed: {_first_line(exc)}",
            "install Octo's pinned dependencies as docs/octo.md lists them",
        ) from exc
    except (ImportError, AttributeError) as exc:  # e.g. a jax/flax version mix (octo-models/octo#162)
        raise OctoUnavailableError(
            f"Octo is installed but importing it failed: {_first_line(exc)}",
            "use the exact version set in docs/octo.md",
        ) from exc
    return OctoModel


def resolve_checkpoint(spec: OctoSpec) -> tuple[str, int | None]:
    """Check a local checkpoint folder and pin the step it will load (the latest when none is given).

    Remote locations are passed to Octo as they are; Octo itself refuses a step with ``hf://``.
    """
    if "://" in spec.path:
        if spec.path.startswith("hf://") and spec.step is not None:
            raise ConfigError("Octo cannot load a chosen step from hf://", "drop @STEP, or download the checkpoint")
        return spec.path, spec.step
    root = Path(spec.path).expanduser()
    if not root.exists():
        step_hint = "; a step is written @STEP with an integer" if "@" in spec.path else ""
        raise ConfigError(
            f"Octo checkpoint {spec.path} does not exist",
            f"pass the folder that holds config.json, dataset_statistics.json and the numbered step folders{step_hint}",
        )
    if not root.is_dir():
        raise ConfigError(f"Octo checkpoint {spec.path} is not a folder", "pass the checkpoint folder")
    missing = [f for f in CHECKPOINT_FILES if not (root / f).is_file()]
    if missing:
        raise ConfigError(
            f"{spec.path} is not an Octo checkpoint: it has no {', '.join(missing)}",
            "pass the folder written by Octo's save_pretrained (finetune output)",
        )
    # orbax names step folders by the bare step number; unfinished saves carry a suffix and are skipped.
    steps = sorted(int(d.name) for d in root.iterdir() if d.is_dir() and d.name.isdigit())
    if not steps:
        raise ConfigError(f"Octo checkpoint {spec.path} has no step folders", "it holds no saved parameters")
    if spec.step is None:
        return str(root), steps[-1]
    if spec.step not in steps:
        raise ConfigError(
            f"Octo checkpoint {spec.path} has no step {spec.step}",
            f"available steps: {', '.join(map(str, steps))}",
        )
    return str(root), spec.step


def load_model(octo_model_cls: Any, path: str, step: int | None) -> Any:
    """`OctoModel.load_pretrained`, with the usual offline failure turned into a one-line error."""
    try:
        return octo_model_cls.load_pretrained(path, step=step)
    except OSError as exc:  # transformers' "couldn't connect to huggingface.co … t5-base", a broken download
        raise ConfigError(
            f"loading the Octo checkpoint {path} failed: {_first_line(exc)}",
            "offline, Octo needs t5-base's config and tokenizer locally and HF_HUB_OFFLINE=1 (docs/octo.md)",
        ) from exc


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
