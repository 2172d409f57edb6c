"""Training (``ptpnet train ptpnet|unet``): PtPNet on the paper's trajectory loss, the UNet
shoe segmenter on BCE + Dice, both from the ``RigDataset`` through the one shared preprocessing.

The paper (Methods → Training): Adam, learning rate 1e-4, weight decay 1e-4 (L2, as torch's
``Adam``), batch 64, 1000 epochs, 4 GPUs; the UNet on about 15 % of the trajectory dataset.
All of it is configurable (:class:`TrainConfig`, ``config/train_ptpnet.yaml`` and
``config/train_unet.yaml``).

The loop, in order for each step: a batch of raw rig views (``gray``, ``depth_m``, ``mask``,
``trajectory``; augmented by the dataset when configured) → ``preprocess_batch`` (PtPNet:
masked, resized, normalised) or ``preprocess_unet_batch`` (UNet: unmasked images in, the mask
as target) on the training device → the network → the loss → one Adam step. Every
``val_every_steps`` and at the end it validates on the held-out splits (loss, and for PtPNet the
translation error in mm and rotation error in degrees of the SO(3)-projected prediction per
waypoint; for the UNet the mean mask IoU) and writes ``latest.pt`` (everything needed to resume)
and, when the validation loss improved, ``best.pt`` (and, with ``snapshot_every_steps``, the
weights of that step as ``step_NNNNNN.pt``). At the end ``model.pt`` (the best
checkpoint, or the latest without validation data), ``card.md`` (data, figures, how to
reproduce) and ``train_config.yaml`` are written. ``metrics.csv`` gets a row every
``log_every_steps`` and at every validation.

Stopping: after ``epochs`` epochs, at ``max_steps`` steps in all, or once ``max_minutes`` of
wall-clock time of this invocation have passed, whichever comes first; each ends with a
validation and a checkpoint.

Resuming (``resume=True``) restores the model, the optimiser state, the step, the position in
the epoch and torch's random state from ``latest.pt``. The data order needs no saved state:
the sampler's permutation is a function of (seed, epoch) and each view's augmentation of
(seed, epoch, index), so a resumed run sees exactly the batches an uninterrupted one would.

Several GPUs: run under ``torchrun`` (``torchrun --nproc_per_node 4 $(which ptpnet) train ptpnet
...``). With ``ddp: auto`` a process group is initialised when ``WORLD_SIZE`` > 1 (NCCL
on CUDA, gloo on the CPU); the model is wrapped in ``DistributedDataParallel``, each rank reads
its shard of every epoch (``DistributedSampler``) with ``batch_size / world_size`` samples a
step, and rank 0 alone validates and writes files. A single process uses the same sampler with
one replica, so one process and a world of one see identical batches.
"""

from __future__ import annotations

import csv
import math
import os
import random
import shutil
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import torch
import torch.utils.data
import yaml

from ptpnet_core.errors import ConfigError, PtpnetError
from ptpnet_core.evaluate import mask_iou, pose_errors
from ptpnet_core.losses import TrajectoryLossConfig, segmentation_loss, trajectory_loss
from ptpnet_core.models.ptpnet import PtPNet, PtPNetConfig, prepare_inputs
from ptpnet_core.models.unet import UNet, UNetConfig
from ptpnet_core.preprocess import preprocess_unet_batch

KINDS = ("ptpnet", "unet")
DEVICES = ("auto", "cpu", "cuda")
DDP_MODES = ("auto", "on", "off")
LATEST, BEST, MODEL = "latest.pt", "best.pt", "model.pt"
#: The weights kept at a step (``snapshot_every_steps``): ``SNAPSHOT.format(step)``.
SNAPSHOT, SNAPSHOT_GLOB = "step_{:06d}.pt", "step_*.pt"
STOP_REASONS = ("epochs", "max_steps", "max_minutes")
METRICS_CSV = "metrics.csv"
#: Columns of ``metrics.csv`` per kind. ``loss*`` are means over the training steps since the
#: previous row; ``val_*`` are filled on validation rows only; ``epoch`` is the epochs of data
#: trained on (fractional); ``seconds`` is training wall-clock time since the run first started
#: (resumes add up).
CSV_COLUMNS = {
    "ptpnet": ("step", "epoch", "lr", "loss", "loss_translation", "loss_rotation", "val_loss",
               "val_loss_translation", "val_loss_rotation", "val_translation_error_mm",
               "val_rotation_error_deg", "seconds"),
    "unet": ("step", "epoch", "lr", "loss", "loss_bce", "loss_dice", "val_loss", "val_loss_bce",
             "val_loss_dice", "val_iou", "seconds"),
}


# ---------------------------------------------------------------------------------------------
# Configuration


@dataclass(frozen=True)
class SegmentationLossConfig:
    """Weights of the UNet's loss: ``bce + dice_weight · (1 − soft Dice)``."""

    dice_weight: float = 1.0

    def __post_init__(self) -> None:
        _number("loss.dice_weight", self.dice_weight, 0.0, 1e6)


def _number(name: str, value, low: float, high: float, low_open: bool = False) -> float:
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value) \
        and (value > low if low_open else value >= low) and value <= high
    if not ok:
        bound = f"({low}, {high}]" if low_open else f"[{low}, {high}]"
        raise ConfigError(f"train.{name} must be a number in {bound}, got {value!r}")
    return float(value)


def _integer(name: str, value, low: int, high: int = 2**62, optional: bool = False) -> None:
    if optional and value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        what = " or null" if optional else ""
        raise ConfigError(f"train.{name} must be an integer in [{low}, {high}]{what}, got "
                          f"{value!r}")


def _choice(name: str, value, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ConfigError(f"train.{name} must be one of {list(choices)}, got {value!r}")


@dataclass(frozen=True)
class TrainConfig:
    """One training run (see the module docstring; defaults are the paper's where it has one).

    :param kind: ``"ptpnet"`` or ``"unet"``.
    :param model: the ``PtPNetConfig`` or ``UNetConfig`` of the network to train.
    :param dataset: folder of a dataset made by ``ptpnet dataset make`` (relative paths are
        relative to the current directory).
    :param train_split: the split trained on.
    :param val_splits: the splits validated on (held-out instances and the held-out family).
    :param augment: the dataset's augmentation of training views (``augment.AugmentConfig``),
        or None for none. The UNet must not get segmentation noise: it would corrupt its targets.
    :param loss: ``TrajectoryLossConfig`` (PtPNet) or ``SegmentationLossConfig`` (UNet).
    :param subset_fraction: fraction of the training views used, a seeded random subset fixed
        for the run (the paper's UNet: about 0.15).
    :param family_repeat: ``{family: k}``: each training view of that family (after the subset)
        is seen k times an epoch, to weight a family the network fits worst (None: once each).
    :param init_from: a checkpoint file, or a model folder holding ``model.pt``, whose weights
        start the run (fine-tuning; optimiser and step start afresh); its network must have
        the same layers as ``model`` (for the fully convolutional UNet the input size may
        differ). Ignored when resuming. None: random initialisation.
    :param lr: Adam learning rate.
    :param lr_milestones: optimiser steps at which the learning rate is multiplied by
        ``lr_gamma`` (a step schedule that depends on the step count only, so resumes are
        exact); empty for a constant rate (the paper's).
    :param lr_gamma: the factor applied at each milestone.
    :param weight_decay: Adam's L2 weight decay.
    :param batch_size: samples per optimiser step over all processes (divisible by the world
        size).
    :param epochs: epochs to train, or None for no epoch limit.
    :param max_steps: optimiser steps in all (resumes included), or None.
    :param max_minutes: wall-clock budget of one invocation, minutes, or None.
    :param seed: seeds model initialisation, data order, augmentation and the UNet subset.
    :param workers: data-loader worker processes per training process (0: load in-process).
    :param device: ``"auto"`` (CUDA when present), ``"cpu"`` or ``"cuda"``.
    :param threads: ``torch.set_num_threads`` for this process, or None to leave torch's choice.
    :param ddp: ``"auto"`` (DistributedDataParallel when ``WORLD_SIZE`` > 1), ``"on"`` (always
        initialise a process group from torchrun's environment, even for a world of one) or
        ``"off"``.
    :param val_every_steps: validate and write ``latest.pt`` every this many steps.
    :param snapshot_every_steps: also keep the weights of every this many steps as
        ``step_NNNNNN.pt`` (a multiple of ``val_every_steps``), to choose a step afterwards by
        something the validation loss does not measure (picks on validation shoes); None: none.
    :param val_max_samples: validate on at most this many views (evenly spaced over the
        validation splits), or None for all.
    :param log_every_steps: write a ``metrics.csv`` row every this many steps.
    :param progress: show a tqdm progress bar (rank 0 only).
    :raises ConfigError: naming the bad field.
    """

    kind: str
    model: PtPNetConfig | UNetConfig
    dataset: str = "data/ptpnet"
    train_split: str = "train"
    val_splits: tuple[str, ...] = ("held_out_instances", "held_out_family")
    augment: object | None = None
    loss: TrajectoryLossConfig | SegmentationLossConfig | None = None
    subset_fraction: float = 1.0
    family_repeat: dict | None = None
    init_from: str | None = None
    lr: float = 1e-4
    lr_milestones: tuple[int, ...] = ()
    lr_gamma: float = 0.1
    weight_decay: float = 1e-4
    batch_size: int = 64
    epochs: int | None = 1000
    max_steps: int | None = None
    max_minutes: float | None = None
    seed: int = 0
    workers: int = 2
    device: str = "auto"
    threads: int | None = None
    ddp: str = "auto"
    val_every_steps: int = 500
    snapshot_every_steps: int | None = None
    val_max_samples: int | None = 1024
    log_every_steps: int = 10
    progress: bool = True

    def __post_init__(self) -> None:
        from ptpnet_core.augment import AugmentConfig
        from ptpnet_core.splits import SPLIT_NAMES

        _choice("kind", self.kind, KINDS)
        model_cls = PtPNetConfig if self.kind == "ptpnet" else UNetConfig
        if not isinstance(self.model, model_cls):
            raise ConfigError(f"train.model must be a {model_cls.__name__} for kind "
                              f"{self.kind!r}, got {type(self.model).__name__}")
        if not isinstance(self.dataset, (str, os.PathLike)) or not str(self.dataset):
            raise ConfigError(f"train.dataset must be a dataset folder, got {self.dataset!r}")
        object.__setattr__(self, "dataset", str(self.dataset))
        _choice("train_split", self.train_split, SPLIT_NAMES)
        if isinstance(self.val_splits, str) or not isinstance(self.val_splits, (list, tuple)):
            raise ConfigError(f"train.val_splits must be a list of splits, got "
                              f"{self.val_splits!r}")
        for split in self.val_splits:
            _choice("val_splits[]", split, SPLIT_NAMES)
        if self.train_split in self.val_splits:
            raise ConfigError(f"train.val_splits {list(self.val_splits)} includes the training "
                              f"split {self.train_split!r}; validation must be on held-out data")
        object.__setattr__(self, "val_splits", tuple(self.val_splits))
        if self.augment is not None and not isinstance(self.augment, AugmentConfig):
            raise ConfigError(f"train.augment must be an AugmentConfig or None, got "
                              f"{type(self.augment).__name__}")
        if self.kind == "unet" and self.augment is not None and self.augment.segmentation.enabled:
            raise ConfigError("train.augment.segmentation.enabled must be false for the UNet: "
                              "segmentation noise would corrupt the masks it learns")
        loss_cls = TrajectoryLossConfig if self.kind == "ptpnet" else SegmentationLossConfig
        if self.loss is None:
            object.__setattr__(self, "loss", loss_cls())
        elif not isinstance(self.loss, loss_cls):
            raise ConfigError(f"train.loss must be a {loss_cls.__name__} for kind {self.kind!r}, "
                              f"got {type(self.loss).__name__}")
        _number("subset_fraction", self.subset_fraction, 0.0, 1.0, low_open=True)
        if self.family_repeat is not None:
            if not isinstance(self.family_repeat, dict):
                raise ConfigError(f"train.family_repeat must map families to repeat counts, "
                                  f"got {self.family_repeat!r}")
            for family, times in self.family_repeat.items():
                if not isinstance(family, str):
                    raise ConfigError(f"train.family_repeat keys must be family names, got "
                                      f"{family!r}")
                _integer(f"family_repeat[{family}]", times, 1)
            object.__setattr__(self, "family_repeat", dict(self.family_repeat))
        if self.init_from is not None:
            if not isinstance(self.init_from, (str, os.PathLike)) or not str(self.init_from):
                raise ConfigError(f"train.init_from must be a checkpoint path or null, got "
                                  f"{self.init_from!r}")
            object.__setattr__(self, "init_from", str(self.init_from))
        _number("lr", self.lr, 0.0, 10.0, low_open=True)
        if isinstance(self.lr_milestones, (str, bytes)) or not isinstance(
                self.lr_milestones, (list, tuple)):
            raise ConfigError(f"train.lr_milestones must be a list of step counts, got "
                              f"{self.lr_milestones!r}")
        for m in self.lr_milestones:
            _integer("lr_milestones[]", m, 1)
        if list(self.lr_milestones) != sorted(set(self.lr_milestones)):
            raise ConfigError(f"train.lr_milestones must increase strictly, got "
                              f"{list(self.lr_milestones)}")
        object.__setattr__(self, "lr_milestones", tuple(self.lr_milestones))
        _number("lr_gamma", self.lr_gamma, 0.0, 1.0, low_open=True)
        _number("weight_decay", self.weight_decay, 0.0, 1.0)
        _integer("batch_size", self.batch_size, 1, 1 << 20)
        _integer("epochs", self.epochs, 1, optional=True)
        _integer("max_steps", self.max_steps, 1, optional=True)
        if self.epochs is None and self.max_steps is None:
            raise ConfigError("train.epochs and train.max_steps are both null; set at least one "
                              "so that training ends")
        if self.max_minutes is not None:
            _number("max_minutes", self.max_minutes, 0.0, 1e7, low_open=True)
        _integer("seed", self.seed, 0, 2**32 - 1)
        _integer("workers", self.workers, 0, 256)
        _choice("device", self.device, DEVICES)
        _integer("threads", self.threads, 1, 1024, optional=True)
        _choice("ddp", self.ddp, DDP_MODES)
        _integer("val_every_steps", self.val_every_steps, 1)
        _integer("snapshot_every_steps", self.snapshot_every_steps, 1, optional=True)
        if self.snapshot_every_steps is not None \
                and self.snapshot_every_steps % self.val_every_steps != 0:
            raise ConfigError(f"train.snapshot_every_steps ({self.snapshot_every_steps}) must "
                              f"be a multiple of val_every_steps ({self.val_every_steps}): "
                              "snapshots are written when the run validates")
        _integer("val_max_samples", self.val_max_samples, 1, optional=True)
        _integer("log_every_steps", self.log_every_steps, 1)
        if not isinstance(self.progress, bool):
            raise ConfigError(f"train.progress must be true or false, got {self.progress!r}")

    def to_dict(self) -> dict:
        """Plain data (YAML/JSON-ready) that :meth:`from_dict` reads back to an equal config."""
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        data["model"] = self.model.to_dict()
        data["val_splits"] = list(self.val_splits)
        data["lr_milestones"] = list(self.lr_milestones)
        data["augment"] = None if self.augment is None else self.augment.to_dict()
        loss = asdict(self.loss)
        if loss.get("waypoint_weights") is not None:
            loss["waypoint_weights"] = list(loss["waypoint_weights"])
        data["loss"] = loss
        return data

    @classmethod
    def from_dict(cls, data: dict, base_dir: str | Path | None = None,
                  kind: str | None = None) -> TrainConfig:
        """Build from a mapping (a parsed ``config/train_*.yaml``).

        ``model`` is a mapping of the model config's fields (``preset: compact`` starts from
        ``PtPNetConfig.compact()``); ``augment`` a file name relative to ``base_dir`` (default
        the config directory), a mapping of ``AugmentConfig`` sections, or null; ``loss`` a
        mapping of the loss config's fields.

        :param kind: the kind the caller wants; the mapping's ``kind`` must agree if it has one.
        :raises ConfigError: on an unknown key, a bad value or a kind mismatch, naming the field.
        """
        if not isinstance(data, dict):
            raise ConfigError(f"train config must be a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"train config has unknown keys {unknown}; expected some of "
                              f"{sorted(known)}")
        data = dict(data)
        if kind is not None:
            _choice("kind", kind, KINDS)
            if data.setdefault("kind", kind) != kind:
                raise ConfigError(f"train.kind is {data['kind']!r} in the config but {kind!r} "
                                  "was asked for")
        if "kind" not in data:
            raise ConfigError("train.kind is missing; expected one of ['ptpnet', 'unet']")
        _choice("kind", data["kind"], KINDS)
        data["model"] = _model_config(data["kind"], data.get("model"))
        data["augment"] = _augment_config(data.get("augment"), base_dir)
        data["loss"] = _loss_config(data["kind"], data.get("loss"))
        if isinstance(data.get("val_splits"), list):
            data["val_splits"] = tuple(data["val_splits"])
        return cls(**data)


def _model_config(kind: str, data) -> PtPNetConfig | UNetConfig:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"train.model must be a mapping of model fields, got "
                          f"{type(data).__name__}")
    data = dict(data)
    preset = data.pop("preset", None)
    try:
        if kind == "ptpnet":
            presets = {None: {}, "paper": {}, "compact": PtPNetConfig.compact().to_dict(),
                       "compact_crop": PtPNetConfig.compact_crop().to_dict()}
            if preset not in presets:
                raise ConfigError(f"train.model.preset must be 'paper', 'compact' or "
                                  f"'compact_crop', got {preset!r}")
            base = presets[preset]
            return PtPNetConfig.from_dict({**base, **data})
        if preset is not None:
            raise ConfigError(f"train.model.preset is only for PtPNet, got {preset!r}")
        return UNetConfig.from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"train.model: {exc}") from None
    except TypeError as exc:
        raise ConfigError(f"train.model: {exc}") from None


def _augment_config(value, base_dir):
    from ptpnet_core.augment import AugmentConfig

    if value is None:
        return None
    if isinstance(value, str):
        if base_dir is None:
            from ptpnet_core.paths import config_dir

            base_dir = config_dir()
        return AugmentConfig.from_yaml(Path(base_dir) / value)
    if isinstance(value, dict):
        try:
            return AugmentConfig.from_dict(value)
        except ConfigError as exc:
            raise ConfigError(f"train.augment: {exc}") from None
    raise ConfigError(f"train.augment must be a file name, a mapping or null, got "
                      f"{type(value).__name__}")


def _loss_config(kind: str, value):
    cls = TrajectoryLossConfig if kind == "ptpnet" else SegmentationLossConfig
    if value is None:
        return cls()
    if not isinstance(value, dict):
        raise ConfigError(f"train.loss must be a mapping, got {type(value).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(value) - known)
    if unknown:
        raise ConfigError(f"train.loss has unknown keys {unknown} for kind {kind!r}; expected "
                          f"some of {sorted(known)}")
    try:
        return cls(**value)
    except ConfigError as exc:
        raise ConfigError(f"train.loss: {exc}") from None


def load_train_config(path: str | Path | None = None, kind: str = "ptpnet",
                      **overrides) -> TrainConfig:
    """Read a training config (default ``config/train_<kind>.yaml``); file names inside it are
    relative to its folder.

    :param overrides: fields to replace after loading (e.g. ``max_minutes``, ``device``), each
        validated like the file's.
    :raises ConfigError: if the file is missing, not YAML, of another kind or holds a bad value.
    """
    if path is None:
        from ptpnet_core.paths import config_dir

        path = config_dir() / f"train_{kind}.yaml"
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read train config {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"train config {path} is not valid YAML: {exc}") from exc
    config = TrainConfig.from_dict(data or {}, base_dir=path.parent, kind=kind)
    unknown = sorted(set(overrides) - {f.name for f in fields(TrainConfig)})
    if unknown:
        raise ConfigError(f"unknown train config override(s) {unknown}")
    return replace(config, **overrides) if overrides else config


# ---------------------------------------------------------------------------------------------
# Batches, metrics


def trajectory_vector(T: torch.Tensor) -> torch.Tensor:
    """``(B, N, 4, 4)`` poses → ``(B, 12·N)`` network targets, each waypoint
    ``[x, y, z, r11, r12, r13, r21, r22, r23, r31, r32, r33]`` (DESIGN.md's layout)."""
    if T.ndim != 4 or T.shape[-2:] != (4, 4):
        raise ConfigError(f"trajectories must be (B, N, 4, 4), got {tuple(T.shape)}")
    b, n = T.shape[:2]
    return torch.cat([T[..., :3, 3], T[..., :3, :3].reshape(b, n, 9)], dim=-1).reshape(b, 12 * n)


def _loss_parts(kind: str, model, batch: dict, config: TrainConfig, device: torch.device
                ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
    """The loss parts of one batch (named as the CSV's ``loss_*``), the raw network output and
    its target (PtPNet: ``(B, 12·N)`` trajectories; UNet: ``(B, 1, h, w)`` masks)."""
    gray = batch["gray"].to(device, non_blocking=True)
    depth = batch["depth_m"].to(device, non_blocking=True)
    mask = batch["mask"].to(device, non_blocking=True)
    c = config.model
    if kind == "ptpnet":
        x = prepare_inputs(c, gray, depth, mask, batch["K"])
        pred = model(x["gray"], x["depth"], x.get("anchor"))
        target = trajectory_vector(batch["trajectory"].to(device, non_blocking=True).float())
        parts = trajectory_loss(pred, target, config.loss)
        return {"loss": parts.total, "loss_translation": parts.translation,
                "loss_rotation": parts.rotation}, pred, target
    x = preprocess_unet_batch(gray, depth, c.input_size, mask, c.gray_divisor,
                              c.depth_divisor_m)
    logits = model(x["image"])
    parts = segmentation_loss(logits, x["mask"], config.loss.dice_weight)
    return {"loss": parts.total, "loss_bce": parts.bce, "loss_dice": parts.dice}, logits, \
        x["mask"]


@torch.no_grad()
def validate(model, loader, config: TrainConfig, device: torch.device) -> dict[str, float]:
    """Validation figures over ``loader`` (model in eval mode; restored to train mode after).

    PtPNet: ``val_loss*`` (the training loss parts, per-sample means),
    ``val_translation_error_mm`` and ``val_rotation_error_deg`` (mean over waypoints and samples
    of ``‖t̂ − t‖`` and of the angle of ``R̂ᵀR``, R̂ projected onto SO(3)). UNet: ``val_loss*`` and
    ``val_iou`` (mean per-image IoU of ``logit > 0`` against the target at the network's size).
    """
    from ptpnet_core import se3

    was_training = model.training
    model.eval()
    sums: dict[str, float] = {}
    count = 0
    try:
        for batch in loader:
            parts, out, target = _loss_parts(config.kind, model, batch, config, device)
            b = int(out.shape[0])
            figures = {f"val_{k}": float(v) * b for k, v in parts.items()}
            if config.kind == "ptpnet":
                n = config.model.n_waypoints
                raw = out.double().cpu().numpy().reshape(b, n, se3.WAYPOINT_SIZE)
                pred = se3.waypoints_to_matrices(raw, project=True)
                dt, dr = pose_errors(pred, batch["trajectory"].double().numpy())
                figures["val_translation_error_mm"] = 1000.0 * float(dt.mean(axis=1).sum())
                figures["val_rotation_error_deg"] = math.degrees(float(dr.mean(axis=1).sum()))
            else:
                figures["val_iou"] = float(mask_iou(out.cpu().numpy()[:, 0] > 0,
                                                    target.cpu().numpy()[:, 0] > 0.5).sum())
            for k, v in figures.items():
                sums[k] = sums.get(k, 0.0) + v
            count += b
    finally:
        model.train(was_training)
    return {k: v / count for k, v in sums.items()} if count else {}


# ---------------------------------------------------------------------------------------------
# Data


class _EpochView(torch.utils.data.Dataset):
    """Items addressed as ``(epoch, index)``, so that the epoch reaches the dataset's
    augmentation even inside persistent loader workers (each holds its own dataset copy)."""

    def __init__(self, dataset, rig_datasets) -> None:
        self.dataset = dataset
        self.rig_datasets = rig_datasets

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, key: tuple[int, int]) -> dict:
        epoch, index = key
        for rig in self.rig_datasets:
            rig.set_epoch(epoch)
        return self.dataset[index]


class _EpochSampler(torch.utils.data.Sampler):
    """This rank's ``DistributedSampler`` shard of an epoch as ``(epoch, index)`` keys, from an
    offset (the samples of the epoch already trained on, for resuming mid-epoch)."""

    def __init__(self, n: int, world_size: int, rank: int, seed: int) -> None:
        self.inner = torch.utils.data.DistributedSampler(range(n), num_replicas=world_size,
                                                         rank=rank, shuffle=True, seed=seed)
        self.epoch = 0
        self.offset = 0

    def set_position(self, epoch: int, offset: int) -> None:
        self.epoch, self.offset = epoch, offset
        self.inner.set_epoch(epoch)

    def __len__(self) -> int:
        return len(self.inner) - self.offset

    def __iter__(self):
        indices = list(self.inner)[self.offset:]
        return iter([(self.epoch, i) for i in indices])


def _seed_worker(worker_id: int) -> None:
    # torch seeds each worker from the loader's generator; numpy and random follow it so that
    # any library code drawing from their global state is reproducible too.
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)
    random.seed(seed)


def _datasets(config: TrainConfig):
    """``(train dataset, the RigDatasets inside it, validation dataset or None)``."""
    from ptpnet_core.dataset import RigDataset

    rig = RigDataset(config.dataset, config.train_split, config.augment, config.seed,
                     mask_depth=config.kind == "ptpnet")
    train_set = rig
    if config.subset_fraction < 1.0:
        k = max(1, round(config.subset_fraction * len(rig)))
        picked = np.random.default_rng([config.seed, 1]).choice(len(rig), k, replace=False)
        train_set = torch.utils.data.Subset(rig, sorted(int(i) for i in picked))
    if config.family_repeat:
        indices = (train_set.indices if isinstance(train_set, torch.utils.data.Subset)
                   else range(len(rig)))
        families = rig.families()
        unknown = sorted(set(config.family_repeat) - set(families))
        if unknown:
            raise ConfigError(f"train.family_repeat names {unknown}, which the "
                              f"{config.train_split!r} split of {config.dataset} does not hold")
        repeated = [int(i) for i in indices
                    for _ in range(config.family_repeat.get(families[i], 1))]
        train_set = torch.utils.data.Subset(rig, repeated)
    if len(train_set) == 0:
        raise ConfigError(f"train.train_split {config.train_split!r} of {config.dataset} has no "
                          "views")
    vals = [RigDataset(config.dataset, split) for split in config.val_splits]
    vals = [v for v in vals if len(v)]
    val_set = torch.utils.data.ConcatDataset(vals) if vals else None
    if val_set is not None and config.val_max_samples is not None \
            and len(val_set) > config.val_max_samples:
        picked = np.linspace(0, len(val_set) - 1, config.val_max_samples).round().astype(int)
        val_set = torch.utils.data.Subset(val_set, sorted(set(picked.tolist())))
    return train_set, [rig], val_set


# ---------------------------------------------------------------------------------------------
# Processes and devices


@dataclass(frozen=True)
class _Dist:
    """Where this process stands: rank, world size, device, whether it trains under DDP and
    whether it made the process group (and so must destroy it)."""

    rank: int
    world_size: int
    device: torch.device
    ddp: bool
    owns_group: bool

    @property
    def main(self) -> bool:
        return self.rank == 0


def _setup(config: TrainConfig) -> _Dist:
    import torch.distributed as dist

    world = int(os.environ.get("WORLD_SIZE", "1"))
    use_ddp = config.ddp == "on" or (config.ddp == "auto" and world > 1)
    if config.device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("train.device is 'cuda' but CUDA is not available here")
    cuda = config.device == "cuda" or (config.device == "auto" and torch.cuda.is_available())
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    if not use_ddp:
        return _Dist(0, 1, torch.device("cuda" if cuda else "cpu"), False, False)
    missing = [k for k in ("RANK", "WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT")
               if k not in os.environ]
    if missing:
        raise ConfigError(f"train.ddp needs torchrun's environment; {missing} not set (run under "
                          "`torchrun --nproc_per_node N $(which ptpnet) train ...`)")
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if cuda:
        torch.cuda.set_device(local_rank)
        device = torch.device("cuda", local_rank)
    else:
        device = torch.device("cpu")
    owns_group = not dist.is_initialized()
    if owns_group:
        dist.init_process_group(backend="nccl" if cuda else "gloo")
    return _Dist(dist.get_rank(), dist.get_world_size(), device, True, owns_group)


# ---------------------------------------------------------------------------------------------
# Checkpoints


def _plain_optimizer_state(state: dict) -> dict:
    """An optimiser ``state_dict`` as checkpoint-plain data: per-parameter state keyed by
    strings (``weights_only`` loading and ``save_checkpoint`` accept only string keys)."""
    def plain(v):
        return v.detach().cpu().clone() if isinstance(v, torch.Tensor) else v

    return {"state": {str(k): {n: plain(v) for n, v in s.items()}
                      for k, s in state["state"].items()},
            "param_groups": [dict(g) for g in state["param_groups"]]}


def _optimizer_state(plain: dict) -> dict:
    return {"state": {int(k): v for k, v in plain["state"].items()},
            "param_groups": plain["param_groups"]}


def _rng_state() -> dict:
    state = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = list(torch.cuda.get_rng_state_all())
    return state


def _set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available() \
            and len(state["cuda"]) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(state["cuda"])


def _read_csv_rows(path: Path, max_step: int) -> list[dict]:
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        return [row for row in csv.DictReader(f) if int(row["step"]) <= max_step]


# ---------------------------------------------------------------------------------------------
# The loop


class _Run:
    """State of one training invocation (one process)."""

    def __init__(self, config: TrainConfig, out_dir: Path, dist_info: _Dist) -> None:
        self.config = config
        self.out = out_dir
        self.dist = dist_info
        self.device = dist_info.device
        if config.batch_size % dist_info.world_size:
            raise ConfigError(f"train.batch_size {config.batch_size} is not divisible by the "
                              f"world size {dist_info.world_size}")
        self.rank_batch = config.batch_size // dist_info.world_size
        self.step = 0
        self.epoch = 0
        self.offset = 0
        self.seconds_before = 0.0
        self.best_val_loss: float | None = None
        self.last_val: dict[str, float] = {}
        self.last_train: dict[str, float] = {}
        self.pending: dict[str, float] = {}
        self.pending_steps = 0

    # -- set-up ---------------------------------------------------------------------------

    def build(self, resume: bool) -> None:
        config = self.config
        torch.manual_seed(config.seed)
        np.random.seed(config.seed)
        random.seed(config.seed)
        self.train_set, rigs, self.val_set = _datasets(config)
        self.sampler = _EpochSampler(len(self.train_set), self.dist.world_size, self.dist.rank,
                                     config.seed)
        cuda = self.device.type == "cuda"
        self.loader = torch.utils.data.DataLoader(
            _EpochView(self.train_set, rigs), batch_size=self.rank_batch, sampler=self.sampler,
            num_workers=config.workers, persistent_workers=config.workers > 0,
            pin_memory=cuda, worker_init_fn=_seed_worker,
            generator=torch.Generator().manual_seed(config.seed + self.dist.rank))
        self.val_loader = None
        if self.val_set is not None and self.dist.main:
            self.val_loader = torch.utils.data.DataLoader(
                self.val_set, batch_size=self.rank_batch, shuffle=False,
                num_workers=min(config.workers, 2), pin_memory=cuda)
        self.batches_per_epoch = math.ceil(len(self.sampler.inner) / self.rank_batch)
        net = PtPNet(config.model) if config.kind == "ptpnet" else UNet(config.model)
        self.model = net.to(self.device)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=config.lr,
                                          weight_decay=config.weight_decay)
        if resume:
            self._restore()
        elif config.init_from is not None:
            self._initialise(config.init_from)
        self.train_model = self.model
        if self.dist.ddp:
            from torch.nn.parallel import DistributedDataParallel

            self.train_model = DistributedDataParallel(
                self.model, device_ids=[self.device.index] if self.device.type == "cuda"
                else None)

    def _initialise(self, path: str) -> None:
        from ptpnet_core.checkpoint import load_checkpoint
        from ptpnet_core.evaluate import model_path

        ckpt = load_checkpoint(model_path(path, self.config.kind), kind=self.config.kind)
        state = ckpt["state_dict"]
        if self.config.kind == "ptpnet" and self.config.model.readout == "moments" \
                and getattr(ckpt["config"], "readout", None) == "avg":
            # Continued with the moments readout: the same function to start from.
            from ptpnet_core.models.densenet import expand_readout

            for prefix in ("gray_stream.", "depth_stream."):
                state = expand_readout(state, prefix)
        try:
            self.model.load_state_dict(state)
        except RuntimeError as exc:
            first = str(exc).strip().splitlines()[:2]
            raise ConfigError(f"train.init_from {path}: its weights do not fit the model "
                              f"{self.config.model}: {' '.join(first)}") from None

    def _restore(self) -> None:
        from ptpnet_core.checkpoint import load_checkpoint

        ckpt = load_checkpoint(self.out / LATEST, kind=self.config.kind)
        extra = ckpt["extra"] or {}
        if ckpt["config"] != self.config.model:
            raise ConfigError(f"cannot resume {self.out / LATEST}: it holds a model "
                              f"{ckpt['config']} but the config asks for {self.config.model}")
        # The position in the epoch is a count of this rank's samples: it means the same only
        # with the same shards and batches.
        for name, before, now in (
                ("batch_size", extra.get("train_config", {}).get("batch_size"),
                 self.config.batch_size),
                ("world_size", extra.get("world_size"), self.dist.world_size)):
            if before != now:
                raise ConfigError(f"cannot resume {self.out / LATEST}: it was trained with "
                                  f"{name} {before}, this run has {now}")
        self.model.load_state_dict(ckpt["state_dict"])
        self.optimizer.load_state_dict(_optimizer_state(extra["optimizer"]))
        self.step = ckpt["step"]
        self.epoch, self.offset = extra["epoch"], extra["offset"]
        self.seconds_before = float(extra["seconds"])
        self.best_val_loss = extra.get("best_val_loss")
        _set_rng_state(extra["rng"])

    # -- files ----------------------------------------------------------------------------

    def _extra(self, full: bool) -> dict:
        extra = {"train_config": self.config.to_dict(), "epoch": self.epoch,
                 "offset": self.offset, "seconds": self.seconds(),
                 "best_val_loss": self.best_val_loss, "world_size": self.dist.world_size,
                 "dataset": str(Path(self.config.dataset).resolve())}
        if full:
            extra["optimizer"] = _plain_optimizer_state(self.optimizer.state_dict())
            extra["rng"] = _rng_state()
        return extra

    def _metrics(self) -> dict[str, float]:
        return {**{f"train_{k}": v for k, v in self.last_train.items()}, **self.last_val}

    def save(self, improved: bool) -> None:
        from ptpnet_core.checkpoint import save_checkpoint

        save_checkpoint(self.out / LATEST, self.model, self.config.model, self.step,
                        self._metrics(), self._extra(full=True))
        if improved:
            save_checkpoint(self.out / BEST, self.model, self.config.model, self.step,
                            self._metrics(), self._extra(full=False))
        every = self.config.snapshot_every_steps
        if every is not None and self.step % every == 0:
            save_checkpoint(self.out / SNAPSHOT.format(self.step), self.model, self.config.model,
                            self.step, self._metrics(), self._extra(full=False))

    def write_row(self, val: dict[str, float]) -> None:
        columns = CSV_COLUMNS[self.config.kind]
        path = self.out / METRICS_CSV
        new = not path.is_file()
        row = {"step": self.step, "epoch": f"{self.epochs_done():.4f}",
               "lr": self.optimizer.param_groups[0]["lr"], "seconds": f"{self.seconds():.3f}"}
        if self.pending_steps:
            row.update({k: f"{v / self.pending_steps:.6g}" for k, v in self.pending.items()})
        row.update({k: f"{v:.6g}" for k, v in val.items()})
        with path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
            if new:
                writer.writeheader()
            writer.writerow(row)
        self.pending, self.pending_steps = {}, 0

    def epochs_done(self) -> float:
        """Epochs of data trained on, fractional."""
        return self.epoch + self.offset / len(self.sampler.inner)

    def seconds(self) -> float:
        return self.seconds_before + (time.monotonic() - self.started)

    # -- the loop -------------------------------------------------------------------------

    def total_steps(self) -> int:
        limits = [self.config.max_steps] if self.config.max_steps is not None else []
        if self.config.epochs is not None:
            limits.append(self.config.epochs * self.batches_per_epoch)
        return min(limits)

    def validate_and_save(self) -> None:
        if not self.dist.main:
            return
        val = validate(self.model, self.val_loader, self.config, self.device) \
            if self.val_loader is not None else {}
        improved = False
        if val:
            self.last_val = val
            if self.best_val_loss is None or val["val_loss"] < self.best_val_loss:
                self.best_val_loss = val["val_loss"]
                improved = True
        self.write_row(val)
        self.save(improved)

    def _should_stop(self, total: int, clock: bool = True) -> str | None:
        """Why to stop now (``STOP_REASONS``), or None; the wall clock only with ``clock``."""
        reason = None
        if self.step >= total:
            reason = "max_steps" if self.config.max_steps == total else "epochs"
        elif clock and self.config.max_minutes is not None \
                and time.monotonic() - self.started >= 60.0 * self.config.max_minutes:
            reason = "max_minutes"
        if self.dist.ddp:
            # Every rank must leave the loop at the same step, or the others would wait in the
            # next all-reduce forever; rank 0's clock decides.
            code = torch.tensor([0 if reason is None else 1 + STOP_REASONS.index(reason)],
                                device=self.device)
            torch.distributed.broadcast(code, src=0)
            reason = None if int(code) == 0 else STOP_REASONS[int(code) - 1]
        return reason

    def learning_rate(self) -> float:
        """The rate of the step about to be taken (``lr`` after the milestones passed)."""
        passed = sum(self.step >= m for m in self.config.lr_milestones)
        return self.config.lr * self.config.lr_gamma ** passed

    def run(self) -> dict:
        from tqdm import tqdm

        config = self.config
        self.started = time.monotonic()
        total = self.total_steps()
        bar = tqdm(total=total, initial=min(self.step, total), desc=f"train {config.kind}",
                   unit="step", disable=not (config.progress and self.dist.main))
        self.train_model.train()
        # A resumed run may have nothing left to do; the clock is checked after each step, so
        # that any budget trains at least one.
        stopped = self._should_stop(total, clock=False)
        while stopped is None:
            self.sampler.set_position(self.epoch, self.offset)
            for batch in self.loader:
                parts, _, _ = _loss_parts(config.kind, self.train_model, batch, config,
                                          self.device)
                self.optimizer.zero_grad(set_to_none=True)
                parts["loss"].backward()
                for group in self.optimizer.param_groups:
                    group["lr"] = self.learning_rate()
                self.optimizer.step()
                self.step += 1
                self.offset += int(batch["gray"].shape[0])
                self.last_train = {k: float(v.detach()) for k, v in parts.items()}
                for k, v in self.last_train.items():
                    self.pending[k] = self.pending.get(k, 0.0) + v
                self.pending_steps += 1
                if self.offset >= len(self.sampler.inner):
                    self.epoch, self.offset = self.epoch + 1, 0
                bar.update()
                bar.set_postfix(loss=f"{self.last_train['loss']:.4g}", epoch=self.epoch)
                stopped = self._should_stop(total)
                if stopped is not None:
                    break
                if self.step % config.val_every_steps == 0:
                    self.validate_and_save()
                elif self.step % config.log_every_steps == 0 and self.dist.main:
                    self.write_row({})
        bar.close()
        self.validate_and_save()
        return self.finish(stopped)

    def finish(self, stopped: str) -> dict:
        summary = {
            "kind": self.config.kind, "out_dir": str(self.out), "stopped": stopped,
            "steps": self.step, "epochs": self.epochs_done(),
            "seconds": self.seconds(), "device": str(self.device),
            "world_size": self.dist.world_size, "rank": self.dist.rank,
            "train_samples": len(self.train_set),
            "val_samples": 0 if self.val_set is None else len(self.val_set),
            "train": self.last_train, "val": self.last_val, "best_val_loss": self.best_val_loss,
        }
        if self.dist.main:
            from ptpnet_core.checkpoint import save_checkpoint

            if (self.out / BEST).is_file():
                shutil.copyfile(self.out / BEST, self.out / MODEL)
            else:
                save_checkpoint(self.out / MODEL, self.model, self.config.model, self.step,
                                self._metrics(), self._extra(full=False))
            (self.out / "train_config.yaml").write_text(
                yaml.safe_dump(self.config.to_dict(), sort_keys=False))
            (self.out / "card.md").write_text(model_card(self.config, summary))
        summary["checkpoints"] = {name: str(self.out / name) for name in (LATEST, BEST, MODEL)
                                  if (self.out / name).is_file()}
        summary["snapshots"] = sorted(str(p) for p in self.out.glob(SNAPSHOT_GLOB))
        return summary


def model_card(config: TrainConfig, summary: dict) -> str:
    """``card.md`` of a trained model: what it is, the data, the figures, how to reproduce."""
    from ptpnet_core.checkpoint import load_checkpoint
    from ptpnet_core.dataset import load_manifest

    manifest = load_manifest(config.dataset)
    counts = manifest.counts["per_split"]
    model_ckpt = load_checkpoint(Path(summary["out_dir"]) / MODEL)
    lines = [
        f"# {config.kind} model", "",
        f"Trained by `ptpnet train {config.kind}` ({summary['steps']} steps, "
        f"{summary['epochs']:.2f} epochs, {summary['seconds'] / 60:.1f} min on "
        f"{summary['world_size']} × {summary['device']}; stopped by {summary['stopped']}).",
        "", "## Data", "",
        f"- dataset: `{Path(config.dataset).resolve()}` (format "
        f"{manifest.config.get('width')}×{manifest.config.get('height')}, seed "
        f"{manifest.config.get('seed')})",
        f"- training split `{config.train_split}`: {counts[config.train_split]['shoes']} shoes, "
        f"{summary['train_samples']} views used (subset fraction {config.subset_fraction})",
        "- validation splits " + ", ".join(
            f"`{s}` ({counts[s]['shoes']} shoes, {counts[s]['views']} views)"
            for s in config.val_splits) + f"; {summary['val_samples']} views validated on",
        f"- augmentation: {'none' if config.augment is None else 'see train_config.yaml'}",
        "", "## Figures", "",
        f"Checkpoint `model.pt` is step {model_ckpt['step']} "
        "(lowest validation loss, or the last step without validation data).", "",
        "| metric | value |", "|---|---|",
        *(f"| {k} | {v:.6g} |" for k, v in sorted(model_ckpt["metrics"].items())),
        "", "## Reproduce", "",
        "```",
        f"ptpnet train {config.kind} --config train_config.yaml --out <DIR>",
        "```", "",
        "`train_config.yaml` (beside this card) holds every setting of the run, the model's "
        "included.", "",
    ]
    return "\n".join(lines)


def _from_worker(exc: PtpnetError) -> PtpnetError:
    """The error a DataLoader worker raised, as it was raised there.

    torch re-raises a worker's exception in the main process as the same class, but with a
    message of its own: ``Caught ShoeFormatError in DataLoader worker process 0.`` then the
    worker's whole traceback, whose last part is ``<module>.<Class>: <the message>``. That
    message is cut back to the worker's; any other error is returned as it is.
    """
    text = str(exc)
    first = text.split("\n", 1)[0]
    if not (first.startswith("Caught ") and " in DataLoader worker process " in first
            and "\nOriginal Traceback" in text):
        return exc
    cls = type(exc)
    marker = f"\n{cls.__module__}.{cls.__qualname__}: "
    at = text.rfind(marker)
    message = (text[at + len(marker):] if at >= 0 else text.rstrip().splitlines()[-1]).strip()
    try:
        return cls(message)
    except Exception:  # a class that cannot be built from a message alone
        return exc


def train(config: TrainConfig, out_dir: str | Path, resume: bool = False) -> dict:
    """Train the network of ``config`` into ``out_dir`` (see the module docstring).

    :param out_dir: where ``latest.pt``, ``best.pt``, ``model.pt``, ``metrics.csv``,
        ``card.md`` and ``train_config.yaml`` go.
    :param resume: continue from ``out_dir/latest.pt``.
    :returns: a summary: ``kind``, ``out_dir``, ``stopped`` (``epochs``, ``max_steps`` or
        ``max_minutes``), ``steps``, ``epochs`` (fractional), ``seconds``, ``device``,
        ``world_size``, ``rank``, ``train_samples``, ``val_samples``, ``train`` (the last step's
        loss parts), ``val`` (the last validation), ``best_val_loss``, ``checkpoints``,
        ``snapshots`` (the ``step_NNNNNN.pt`` paths in the out folder).
    :raises ConfigError: if ``out_dir`` holds a run and ``resume`` is off, or ``resume`` is on
        and it holds none (or one of another model, batch size or world size); on a bad
        environment for DDP or CUDA.
    :raises ShoeFormatError: if the dataset is missing or malformed.
    """
    out = Path(out_dir)
    if resume and not (out / LATEST).is_file():
        raise ConfigError(f"cannot resume: {out / LATEST} does not exist")
    if not resume and (out / LATEST).is_file():
        raise ConfigError(f"{out} already holds a training run ({LATEST}); pass --resume to "
                          "continue it or choose another --out")
    dist_info = _setup(config)
    try:
        run = _Run(config, out, dist_info)
        if dist_info.main:
            out.mkdir(parents=True, exist_ok=True)
            if not resume:
                # A run that stopped before its first checkpoint leaves only rows behind.
                (out / METRICS_CSV).unlink(missing_ok=True)
            else:
                # Rows logged after the checkpoint would be repeated by the resumed steps.
                from ptpnet_core.checkpoint import load_checkpoint

                step = load_checkpoint(out / LATEST)["step"]
                rows = _read_csv_rows(out / METRICS_CSV, step)
                with (out / METRICS_CSV).open("w", newline="") as f:
                    writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS[config.kind])
                    writer.writeheader()
                    writer.writerows(rows)
        run.build(resume)
        return run.run()
    except PtpnetError as exc:
        # A bad dataset file read in a loader worker: report the worker's one-line message,
        # not torch's wrapping of it in the worker's traceback.
        unwrapped = _from_worker(exc)
        if unwrapped is exc:
            raise
        raise unwrapped from None
    finally:
        if dist_info.owns_group:
            torch.distributed.destroy_process_group()
