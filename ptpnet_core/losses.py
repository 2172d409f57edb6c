"""Losses: the paper's trajectory loss for PtPNet and BCE + soft Dice for the UNet.

Trajectory loss (Methods → Training), per trajectory::

    L = Σ_i α_i (λ ‖t̂_i − t_i‖² + γ ‖R̂_i R_iᵀ − I‖²_F)

on the raw network output (rotations not projected onto SO(3), so the rotation term also pulls
the output towards orthonormality) against the expert trajectory, both ``(B, 12·N)`` with the
waypoint layout ``[x, y, z, r11, r12, r13, r21, r22, r23, r31, r32, r33]`` (row-major, metres).
The paper uses λ = γ = 1 and α_i = 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ptpnet_core.errors import ConfigError
from ptpnet_core.se3 import WAYPOINT_SIZE


@dataclass(frozen=True)
class TrajectoryLossConfig:
    """Weights of the trajectory loss.

    :param translation_weight: λ (per square metre).
    :param rotation_weight: γ.
    :param waypoint_weights: α_1 … α_N, or None for all ones.
    """

    translation_weight: float = 1.0
    rotation_weight: float = 1.0
    waypoint_weights: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        for name in ("translation_weight", "rotation_weight"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not 0 <= value < float("inf"):
                raise ConfigError(f"TrajectoryLossConfig.{name} must be a finite number >= 0, "
                                  f"got {value!r}")
        if self.waypoint_weights is not None:
            weights = tuple(float(a) for a in self.waypoint_weights)
            if not weights or any(not 0 <= a < float("inf") for a in weights):
                raise ConfigError("TrajectoryLossConfig.waypoint_weights must be non-empty, "
                                  f"finite and >= 0, got {self.waypoint_weights!r}")
            object.__setattr__(self, "waypoint_weights", weights)


@dataclass(frozen=True)
class LossParts:
    """A loss and its parts, each a scalar tensor averaged over the batch.

    ``total = λ·translation + γ·rotation``; ``translation`` = Σ_i α_i ‖t̂_i − t_i‖² and
    ``rotation`` = Σ_i α_i ‖R̂_i R_iᵀ − I‖²_F, unweighted by λ, γ so that logs compare across
    weightings.
    """

    total: torch.Tensor
    translation: torch.Tensor
    rotation: torch.Tensor


@dataclass(frozen=True)
class SegmentationLossParts:
    """Segmentation loss and its parts (scalar tensors, batch means): ``total = bce +
    dice_weight · dice`` where ``dice`` is ``1 − soft Dice``."""

    total: torch.Tensor
    bce: torch.Tensor
    dice: torch.Tensor


def _split(x: torch.Tensor, what: str) -> tuple[torch.Tensor, torch.Tensor]:
    if x.ndim != 2 or x.shape[1] % WAYPOINT_SIZE or x.shape[1] == 0:
        raise ConfigError(f"{what} must be (B, 12·N), got shape {tuple(x.shape)}")
    w = x.reshape(x.shape[0], -1, WAYPOINT_SIZE)
    return w[..., :3], w[..., 3:].reshape(*w.shape[:2], 3, 3)


def trajectory_loss(pred: torch.Tensor, target: torch.Tensor,
                    config: TrajectoryLossConfig | None = None) -> LossParts:
    """The paper's loss between raw predictions and expert trajectories.

    :param pred: ``(B, 12·N)`` network output.
    :param target: ``(B, 12·N)`` expert trajectories (proper rotations).
    :param config: weights; the paper's (all ones) when None.
    :raises ConfigError: on mismatched shapes or a waypoint-weight count that is not N.
    """
    config = config or TrajectoryLossConfig()
    if pred.shape != target.shape:
        raise ConfigError(f"prediction and target shapes differ: {tuple(pred.shape)} vs "
                          f"{tuple(target.shape)}")
    t_hat, R_hat = _split(pred, "prediction")
    t, R = _split(target.to(pred.dtype), "target")
    n = t.shape[1]
    if config.waypoint_weights is None:
        alpha = pred.new_ones(n)
    elif len(config.waypoint_weights) == n:
        alpha = pred.new_tensor(config.waypoint_weights)
    else:
        raise ConfigError(f"{len(config.waypoint_weights)} waypoint weights for {n} waypoints")
    eye = torch.eye(3, dtype=pred.dtype, device=pred.device)
    translation = ((t_hat - t) ** 2).sum(-1)                          # (B, N)
    rotation = ((R_hat @ R.transpose(-1, -2) - eye) ** 2).sum((-1, -2))  # (B, N)
    translation = (translation * alpha).sum(-1).mean()
    rotation = (rotation * alpha).sum(-1).mean()
    total = config.translation_weight * translation + config.rotation_weight * rotation
    return LossParts(total=total, translation=translation, rotation=rotation)


def segmentation_loss(logits: torch.Tensor, target: torch.Tensor, dice_weight: float = 1.0,
                      smooth: float = 1.0) -> SegmentationLossParts:
    """BCE on logits plus soft Dice, for the UNet.

    :param logits: ``(B, 1, H, W)`` mask logits.
    :param target: ``(B, 1, H, W)`` in [0, 1] (1 = shoe).
    :param dice_weight: weight of ``1 − Dice`` against the mean BCE.
    :param smooth: additive smoothing of the Dice ratio, so an empty mask predicted empty has
        loss 0 rather than 0/0.
    :returns: the total and its two parts.
    :raises ConfigError: on mismatched shapes.
    """
    if logits.shape != target.shape or logits.ndim != 4:
        raise ConfigError(f"logits and target must both be (B, 1, H, W), got "
                          f"{tuple(logits.shape)} and {tuple(target.shape)}")
    target = target.to(logits.dtype)
    bce = nn.functional.binary_cross_entropy_with_logits(logits, target)
    prob = torch.sigmoid(logits)
    inter = (prob * target).sum((1, 2, 3))
    denom = prob.sum((1, 2, 3)) + target.sum((1, 2, 3))
    dice = (1 - (2 * inter + smooth) / (denom + smooth)).mean()
    return SegmentationLossParts(total=bce + dice_weight * dice, bce=bce, dice=dice)
