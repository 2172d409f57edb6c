"""The paper's trajectory loss and the UNet's segmentation loss against slow references."""

import numpy as np
import pytest
import torch

from ptpnet_core import se3
from ptpnet_core.errors import ConfigError
from ptpnet_core.losses import TrajectoryLossConfig, segmentation_loss, trajectory_loss

SEEDS = range(10)


def random_trajectories(rng, batch, n=9):
    """(B, 12·N) expert-like trajectories: proper rotations, positions within a metre."""
    R = se3.quaternion_to_matrix(rng.normal(size=(batch, n, 4)))
    t = rng.uniform(-1, 1, size=(batch, n, 3))
    return np.concatenate([t, R.reshape(batch, n, 9)], axis=-1).reshape(batch, 12 * n)


def reference_loss(pred, target, lam, gamma, alpha):
    """Per trajectory, per waypoint, exactly as the paper's equations; then the batch mean."""
    totals, trans, rots = [], [], []
    for p, g in zip(pred, target, strict=True):
        total = tt = rr = 0.0
        for i in range(len(p) // 12):
            wp, wg = p[12 * i:12 * i + 12], g[12 * i:12 * i + 12]
            l_t = sum((wp[k] - wg[k]) ** 2 for k in range(3))
            Rp, Rg = wp[3:].reshape(3, 3), wg[3:].reshape(3, 3)
            l_r = float(np.sum((Rp @ Rg.T - np.eye(3)) ** 2))
            total += alpha[i] * (lam * l_t + gamma * l_r)
            tt += alpha[i] * l_t
            rr += alpha[i] * l_r
        totals.append(total)
        trans.append(tt)
        rots.append(rr)
    return np.mean(totals), np.mean(trans), np.mean(rots)


@pytest.mark.parametrize("seed", SEEDS)
def test_zero_for_identical_trajectories(seed):
    target = torch.from_numpy(random_trajectories(np.random.default_rng(seed), 4))
    parts = trajectory_loss(target.clone(), target)
    assert parts.total.item() < 1e-24
    assert parts.translation.item() == 0.0


@pytest.mark.parametrize("seed", SEEDS)
def test_matches_the_per_waypoint_reference(seed):
    rng = np.random.default_rng(seed)
    batch, n = int(rng.integers(1, 6)), int(rng.integers(1, 10))
    target = random_trajectories(rng, batch, n)
    pred = target + rng.normal(scale=rng.uniform(0.01, 1.0), size=target.shape)  # raw outputs
    lam, gamma = rng.uniform(0, 3, size=2)
    alpha = rng.uniform(0, 2, size=n)
    config = TrajectoryLossConfig(lam, gamma, tuple(alpha))
    parts = trajectory_loss(torch.from_numpy(pred), torch.from_numpy(target), config)
    total, trans, rot = reference_loss(pred, target, lam, gamma, alpha)
    np.testing.assert_allclose(parts.total.item(), total, rtol=1e-10)
    np.testing.assert_allclose(parts.translation.item(), trans, rtol=1e-10)
    np.testing.assert_allclose(parts.rotation.item(), rot, rtol=1e-10)


def test_paper_weights_are_the_default():
    rng = np.random.default_rng(0)
    target = random_trajectories(rng, 3)
    pred = target + rng.normal(scale=0.3, size=target.shape)
    parts = trajectory_loss(torch.from_numpy(pred), torch.from_numpy(target))
    np.testing.assert_allclose(parts.total.item(),
                               reference_loss(pred, target, 1.0, 1.0, np.ones(9))[0], rtol=1e-10)
    np.testing.assert_allclose(parts.total.item(),
                               (parts.translation + parts.rotation).item(), rtol=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_known_values_for_a_shift_and_a_rotation(seed):
    rng = np.random.default_rng(seed)
    target = random_trajectories(rng, 1)
    shift = rng.normal(size=3)
    angle = rng.uniform(0, np.pi)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    half = np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis]
    Q = se3.quaternion_to_matrix(half)
    w = target.reshape(9, 12).copy()
    w[:, :3] += shift
    w[:, 3:] = (Q @ w[:, 3:].reshape(9, 3, 3)).reshape(9, 9)
    parts = trajectory_loss(torch.from_numpy(w.reshape(1, -1)), torch.from_numpy(target))
    # ‖Δt‖² per waypoint; ‖Q − I‖²_F = 4 (1 − cos θ) per waypoint, summed over 9 waypoints.
    np.testing.assert_allclose(parts.translation.item(), 9 * shift @ shift, rtol=1e-10)
    np.testing.assert_allclose(parts.rotation.item(), 9 * 4 * (1 - np.cos(angle)), rtol=1e-9,
                               atol=1e-12)


def test_rotation_term_penalises_non_orthonormal_outputs():
    target = torch.from_numpy(random_trajectories(np.random.default_rng(1), 2))
    scaled = target.clone().reshape(2, 9, 12)
    scaled[..., 3:] *= 1.1  # 1.1·R: right directions, wrong scale
    parts = trajectory_loss(scaled.reshape(2, -1), target)
    np.testing.assert_allclose(parts.rotation.item(), 9 * 3 * 0.1 ** 2, rtol=1e-10)


def test_gradients_flow_and_vanish_at_the_target():
    rng = np.random.default_rng(2)
    target = torch.from_numpy(random_trajectories(rng, 3)).float()
    pred = (target + torch.from_numpy(rng.normal(scale=0.2, size=target.shape)).float())
    pred.requires_grad_(True)
    trajectory_loss(pred, target).total.backward()
    assert torch.isfinite(pred.grad).all() and (pred.grad.abs() > 0).all()
    # A gradient step lowers the loss.
    with torch.no_grad():
        stepped = pred - 0.01 * pred.grad
    assert trajectory_loss(stepped, target).total < trajectory_loss(pred.detach(), target).total
    exact = target.clone().requires_grad_(True)
    trajectory_loss(exact, target).total.backward()
    assert exact.grad.abs().max() < 1e-5


def test_loss_input_errors_name_the_problem():
    a = torch.zeros(2, 108)
    with pytest.raises(ConfigError, match=r"shapes differ: \(2, 108\) vs \(2, 96\)"):
        trajectory_loss(a, torch.zeros(2, 96))
    with pytest.raises(ConfigError, match=r"must be \(B, 12·N\), got shape \(2, 100\)"):
        trajectory_loss(torch.zeros(2, 100), torch.zeros(2, 100))
    with pytest.raises(ConfigError, match="3 waypoint weights for 9 waypoints"):
        trajectory_loss(a, a, TrajectoryLossConfig(waypoint_weights=(1, 1, 1)))
    with pytest.raises(ConfigError, match="rotation_weight"):
        TrajectoryLossConfig(rotation_weight=-1.0)
    with pytest.raises(ConfigError, match="waypoint_weights"):
        TrajectoryLossConfig(waypoint_weights=(1.0, float("nan")))


def reference_segmentation(logits, target, dice_weight, smooth):
    p = 1 / (1 + np.exp(-logits))
    bce = -np.mean(target * np.log(p) + (1 - target) * np.log(1 - p))
    dices = []
    for pb, tb in zip(p, target, strict=True):
        dices.append(1 - (2 * (pb * tb).sum() + smooth) / (pb.sum() + tb.sum() + smooth))
    return bce + dice_weight * np.mean(dices), bce, np.mean(dices)


@pytest.mark.parametrize("seed", range(5))
def test_segmentation_loss_matches_reference(seed):
    rng = np.random.default_rng(seed)
    logits = rng.normal(scale=2, size=(3, 1, 12, 10))
    target = (rng.uniform(size=logits.shape) < 0.4).astype(np.float64)
    weight = rng.uniform(0.1, 2)
    parts = segmentation_loss(torch.from_numpy(logits), torch.from_numpy(target), weight)
    total, bce, dice = reference_segmentation(logits, target, weight, 1.0)
    np.testing.assert_allclose(parts.total.item(), total, rtol=1e-9)
    np.testing.assert_allclose(parts.bce.item(), bce, rtol=1e-9)
    np.testing.assert_allclose(parts.dice.item(), dice, rtol=1e-9)


def test_segmentation_loss_is_small_for_confident_correct_masks_and_flows_gradients():
    target = torch.zeros(2, 1, 16, 16)
    target[0, 0, 4:12, 4:12] = 1  # the second mask is empty: smoothing keeps Dice defined
    good = (target * 2 - 1) * 20
    assert segmentation_loss(good, target).total.item() < 1e-6
    logits = torch.zeros(2, 1, 16, 16, requires_grad=True)
    parts = segmentation_loss(logits, target)
    parts.total.backward()
    assert torch.isfinite(logits.grad).all()
    # Pushes shoe pixels up and background pixels down.
    assert (logits.grad[target > 0.5] < 0).all() and (logits.grad[target < 0.5] > 0).all()
    with pytest.raises(ConfigError, match=r"\(B, 1, H, W\)"):
        segmentation_loss(torch.zeros(2, 1, 4, 4), torch.zeros(2, 1, 4, 5))
