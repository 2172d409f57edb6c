"""Checkpoints as plain data: weights, the config that rebuilds the model, step and metrics.

A checkpoint file is a ``torch.save``'d dict::

    {"format": "ptpnet-checkpoint", "version": 1, "kind": "ptpnet" | "unet",
     "config": {...}, "state_dict": {name: tensor}, "step": int, "metrics": {name: float},
     "extra": {...} | None}

and loads with ``torch.load(..., weights_only=True)``: no pickled classes, so a file from
anywhere cannot run code, and ``config`` is rebuilt by the config dataclass, which validates it.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import nn

from ptpnet_core.errors import ConfigError, PtpnetError, describe_exception
from ptpnet_core.models.ptpnet import PtPNet, PtPNetConfig
from ptpnet_core.models.unet import UNet, UNetConfig

FORMAT = "ptpnet-checkpoint"
VERSION = 1
KINDS: dict[str, tuple[type, type[nn.Module]]] = {
    "ptpnet": (PtPNetConfig, PtPNet),
    "unet": (UNetConfig, UNet),
}
REQUIRED_KEYS = ("format", "version", "kind", "config", "state_dict", "step", "metrics")


class CheckpointError(PtpnetError, ValueError):
    """A checkpoint file is missing, not a checkpoint, of the wrong kind or version, or does not
    match the model its config describes."""


def _kind_of(config) -> str:
    for kind, (config_cls, _) in KINDS.items():
        if isinstance(config, config_cls):
            return kind
    raise CheckpointError(f"cannot checkpoint a model with config {type(config).__name__}; "
                          f"expected one of {[c.__name__ for c, _ in KINDS.values()]}")


def _check_plain(value, where: str) -> None:
    # Only what weights_only loading accepts, so that a saved file always loads back.
    if value is None or isinstance(value, (bool, int, float, str)):
        return
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_plain(v, f"{where}[{i}]")
        return
    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, str):
                raise CheckpointError(f"{where} has a non-string key {k!r}")
            _check_plain(v, f"{where}[{k!r}]")
        return
    if isinstance(value, torch.Tensor):
        return
    raise CheckpointError(f"{where} holds a {type(value).__name__}; a checkpoint holds only "
                          "None, bool, int, float, str, lists, dicts and tensors")


def save_checkpoint(path: str | os.PathLike, model: nn.Module, config, step: int,
                    metrics: dict[str, float], extra: dict | None = None) -> Path:
    """Write ``model``'s weights with the config that rebuilds it.

    The file is written next to ``path`` and renamed into place, so a crash mid-write never
    leaves a truncated checkpoint under the final name.

    :param model: a ``PtPNet`` or ``UNet`` built from ``config``.
    :param config: its ``PtPNetConfig`` or ``UNetConfig`` (decides ``kind``).
    :param step: training step (>= 0).
    :param metrics: name → number (converted to float).
    :param extra: optional plain data (e.g. the training config, dataset name).
    :returns: the path written.
    :raises CheckpointError: on a config of no known kind, a model of another kind, a negative
        step, a non-numeric metric or non-plain ``extra``.
    """
    kind = _kind_of(config)
    model_cls = KINDS[kind][1]
    if not isinstance(model, model_cls):
        raise CheckpointError(f"a {kind} checkpoint needs a {model_cls.__name__}, got "
                              f"{type(model).__name__}")
    if isinstance(step, bool) or not isinstance(step, int) or step < 0:
        raise CheckpointError(f"step must be an integer >= 0, got {step!r}")
    clean_metrics = {}
    for name, value in dict(metrics).items():
        try:
            clean_metrics[str(name)] = float(value)
        except (TypeError, ValueError):
            raise CheckpointError(f"metric {name!r} must be a number, got {value!r}") from None
    if extra is not None:
        if not isinstance(extra, dict):
            raise CheckpointError(f"extra must be a dict or None, got {type(extra).__name__}")
        _check_plain(extra, "extra")
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "kind": kind,
        "config": config.to_dict(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "step": step,
        "metrics": clean_metrics,
        "extra": extra,
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(path: str | os.PathLike, kind: str | None = None) -> dict:
    """Read and validate a checkpoint (on the CPU, ``weights_only=True``).

    :param kind: when given, the kind the caller needs (``"ptpnet"`` or ``"unet"``).
    :returns: the checkpoint dict described in the module docstring, with ``config`` rebuilt
        as a ``PtPNetConfig`` or ``UNetConfig`` and ``path`` added.
    :raises CheckpointError: when the file is missing or not a checkpoint, or its format,
        version, kind, keys or config are wrong.
    """
    path = Path(path)
    if kind is not None and kind not in KINDS:
        raise CheckpointError(f"unknown checkpoint kind {kind!r}; expected one of "
                              f"{sorted(KINDS)}")
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    if path.stat().st_size == 0:
        raise CheckpointError(f"checkpoint {path} is empty (0 bytes): not a ptpnet checkpoint")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        # Arbitrary bytes fail inside the unpickler with almost any exception type (IndexError,
        # KeyError, UnpicklingError, BadZipFile …), some with no message at all (EOFError());
        # every one means "not a checkpoint".
        raise CheckpointError(f"{path} is not a readable ptpnet checkpoint: "
                              f"{describe_exception(exc)}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a ptpnet checkpoint (no format={FORMAT!r} entry)")
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise CheckpointError(f"checkpoint {path} lacks key(s) {missing}")
    if data["version"] != VERSION:
        raise CheckpointError(f"checkpoint {path} has format version {data['version']!r}; this "
                              f"ptpnet reads version {VERSION}")
    if data["kind"] not in KINDS:
        raise CheckpointError(f"checkpoint {path} has unknown kind {data['kind']!r}; expected "
                              f"one of {sorted(KINDS)}")
    if kind is not None and data["kind"] != kind:
        raise CheckpointError(f"checkpoint {path} holds a {data['kind']!r} model, expected a "
                              f"{kind!r} model")
    if not isinstance(data["state_dict"], dict) or not all(
            isinstance(v, torch.Tensor) for v in data["state_dict"].values()):
        raise CheckpointError(f"checkpoint {path} has a state_dict that is not name → tensor")
    if not isinstance(data["metrics"], dict) or not all(
            isinstance(v, float) for v in data["metrics"].values()):
        raise CheckpointError(f"checkpoint {path} has metrics that are not name → float")
    try:
        data["config"] = KINDS[data["kind"]][0].from_dict(data["config"])
    except ConfigError as exc:
        raise CheckpointError(f"checkpoint {path} has a bad config: {exc}") from None
    data["path"] = str(path)
    return data


def build_model(checkpoint: dict) -> nn.Module:
    """The model a loaded checkpoint describes, with its weights, in eval mode on the CPU.

    :param checkpoint: ``load_checkpoint``'s result.
    :raises CheckpointError: when the weights do not fit the model the config builds.
    """
    config_cls, model_cls = KINDS[checkpoint["kind"]]
    config = checkpoint["config"]
    if not isinstance(config, config_cls):
        config = config_cls.from_dict(config)
    model = model_cls(config)
    try:
        model.load_state_dict(checkpoint["state_dict"])
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint {checkpoint.get('path', '')} weights do not fit its "
                              f"config: {str(exc).splitlines()[0][:300]}") from None
    return model.eval()
