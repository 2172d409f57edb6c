"""A small UNet (Ronneberger et al. 2015) for the shoe mask from grayscale + depth.

Encoder levels of two 3×3 Conv-BN-ReLU each, separated by 2×2 max pooling, with channels
``base_channels · 2^level``; the decoder up-samples bilinearly ×2, concatenates the skip
connection and applies two Conv-BN-ReLU again; a 1×1 convolution gives one logit per pixel at the
input size. Bilinear up-sampling instead of transposed convolutions: fewer parameters and no
checkerboard artefacts on mask edges. The runtime wrapper (``ptpnet_core.predictor``) resizes the
camera image to ``input_size`` and the logits back to full resolution.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from ptpnet_core.errors import ConfigError
from ptpnet_core.models.ptpnet import _positive_float, _positive_int, _size, config_from_dict
from ptpnet_core.preprocess import DEPTH_DIVISOR_M, GRAY_DIVISOR


@dataclass(frozen=True)
class UNetConfig:
    """What rebuilds a UNet.

    :param input_size: (height, width) the grayscale and depth images are resized to; both must
        be divisible by 2^(levels − 1).
    :param base_channels: channels of the first level; level k has ``base_channels · 2^k``.
    :param levels: resolution levels including the bottom one.
    :param gray_divisor: grayscale input = gray_u8 / gray_divisor.
    :param depth_divisor_m: depth input = depth in metres / depth_divisor_m.
    """

    input_size: tuple[int, int] = (240, 320)
    base_channels: int = 16
    levels: int = 4
    gray_divisor: float = GRAY_DIVISOR
    depth_divisor_m: float = DEPTH_DIVISOR_M

    def __post_init__(self) -> None:
        name = type(self).__name__
        size = _size(name, "input_size", self.input_size)
        object.__setattr__(self, "input_size", size)
        _positive_int(name, "base_channels", self.base_channels)
        _positive_int(name, "levels", self.levels)
        if self.levels < 2:
            raise ConfigError(f"{name}.levels must be at least 2, got {self.levels}")
        step = 2 ** (self.levels - 1)
        if size[0] % step or size[1] % step:
            raise ConfigError(f"{name}.input_size {size} must be divisible by 2^(levels-1) = "
                              f"{step} for {self.levels} levels")
        _positive_float(name, "gray_divisor", self.gray_divisor)
        _positive_float(name, "depth_divisor_m", self.depth_divisor_m)

    def to_dict(self) -> dict:
        """Plain data (lists for tuples) that ``from_dict`` turns back into an equal config."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> UNetConfig:
        """:raises ConfigError: on an unknown key or a bad value."""
        return config_from_dict(cls, data)


class DoubleConv(nn.Sequential):
    """Two 3×3 Conv-BN-ReLU: ``(B, C_in, H, W)`` → ``(B, C_out, H, W)``."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__(
            nn.Conv2d(in_channels, out_channels, 3, padding=1, bias=False),
            nn.BatchNorm2d(out_channels), nn.ReLU(inplace=True),
            nn.Conv2d(out_channels, out_channels, 3, padding=1, bias=False),
            nn.BatchNorm2d(out_channels), nn.ReLU(inplace=True),
        )


@torch.no_grad()
def fold_batch_norm(model: UNet) -> UNet:
    """Fold every BatchNorm of ``model`` into the convolution before it, in place, for
    inference: the running statistics and affine become the convolution's weight scale and
    bias, and the BatchNorm an identity (what TensorRT and ``torch.fx``'s fuse do). The logits
    are the unfolded model's in eval mode, up to float rounding; one pass over the activations
    fewer per layer. Training needs the unfolded model.

    :returns: ``model``, put in eval mode. Folding a folded model changes nothing.
    """
    model.eval()
    for block in [m for m in model.modules() if isinstance(m, DoubleConv)]:
        for i in range(len(block) - 1):
            conv, bn = block[i], block[i + 1]
            if not (isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d)):
                continue
            scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
            bias = bn.bias - bn.running_mean * scale
            if conv.bias is not None:
                bias = bias + conv.bias * scale
            conv.weight.mul_(scale.reshape(-1, 1, 1, 1))
            conv.bias = nn.Parameter(bias)
            block[i + 1] = nn.Identity()
    return model


class UNet(nn.Module):
    """Mask logits from the stacked image: ``(B, 2, H, W)`` (gray, depth) → ``(B, 1, H, W)``.

    H and W must be divisible by 2^(levels − 1) (``config.input_size`` is).
    """

    in_channels = 2

    def __init__(self, config: UNetConfig) -> None:
        super().__init__()
        if not isinstance(config, UNetConfig):
            raise ConfigError(f"UNet needs a UNetConfig, got {type(config).__name__}")
        self.config = config
        widths = [config.base_channels * 2 ** k for k in range(config.levels)]
        self.down = nn.ModuleList()
        previous = self.in_channels
        for w in widths:
            self.down.append(DoubleConv(previous, w))
            previous = w
        self.up = nn.ModuleList(DoubleConv(widths[k + 1] + widths[k], widths[k])
                                for k in reversed(range(config.levels - 1)))
        self.out = nn.Conv2d(widths[0], 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, 2, H, W)`` → mask logits ``(B, 1, H, W)``."""
        skips = []
        for k, block in enumerate(self.down):
            if k:
                x = nn.functional.max_pool2d(x, 2)
            x = block(x)
            skips.append(x)
        skips.pop()
        for block in self.up:
            skip = skips.pop()
            x = nn.functional.interpolate(x, size=skip.shape[-2:], mode="bilinear",
                                          align_corners=False)
            x = block(torch.cat([x, skip], dim=1))
        return self.out(x)
