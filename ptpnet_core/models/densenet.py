"""DenseNet (Huang et al. 2017) written from scratch, as torchvision's ``densenet169``, with a
configurable number of input channels, plus the compact variant that PtPNet uses on a CPU.

A dense layer is BN-ReLU-Conv1×1 (to ``bn_size·growth`` channels) then BN-ReLU-Conv3×3 (to
``growth`` channels), and its output is concatenated onto its input. A transition halves the
channels (compression 0.5) with BN-ReLU-Conv1×1 and halves the resolution with 2×2 average
pooling. After the last block: BN, ReLU, global average pooling and one linear layer to
``out_features`` (1000 in the paper). The module layout and names follow torchvision's, so a
``densenet169(3, 1000)`` has exactly its 14,149,480 parameters.

Beyond the paper, ``readout="moments"`` also gives the linear layer, for every channel of the
last map, the mean of the map weighted by each pixel's x and by its y coordinate (in [-1, 1]
across the map): where a feature fires, which global average pooling throws away. A network
that must place a hook relative to a shoe's opening needs it (``ptpnet_core.probe``).
``expand_readout`` turns an average-pooled layer's weights into a moments layer that computes
the same function, so a trained network can be continued with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ptpnet_core.errors import ConfigError


@dataclass(frozen=True)
class DenseNetSpec:
    """The shape of one DenseNet.

    :param growth_rate: channels each dense layer adds.
    :param block_config: dense layers in each block.
    :param num_init_features: channels out of the stem.
    :param bn_size: bottleneck width as a multiple of ``growth_rate``.
    :param stem_kernel: kernel of the stem convolution (stride 2).
    :param stem_pool: follow the stem convolution by a 3×3 stride-2 max pool, so that the stem
        reduces the resolution 4× in all.
    :param compression: channel reduction of each transition.
    """

    growth_rate: int
    block_config: tuple[int, ...]
    num_init_features: int
    bn_size: int = 4
    stem_kernel: int = 7
    stem_pool: bool = True
    compression: float = 0.5

    def __post_init__(self) -> None:
        for name in ("growth_rate", "num_init_features", "bn_size", "stem_kernel"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"DenseNetSpec.{name} must be a positive integer, got {value!r}")
        if self.stem_kernel % 2 == 0:
            raise ConfigError(f"DenseNetSpec.stem_kernel must be odd, got {self.stem_kernel}")
        blocks = tuple(self.block_config)
        if not blocks or any(not isinstance(n, int) or n < 1 for n in blocks):
            raise ConfigError("DenseNetSpec.block_config must be a non-empty tuple of positive "
                              f"integers, got {self.block_config!r}")
        object.__setattr__(self, "block_config", blocks)
        if not 0.0 < self.compression <= 1.0:
            raise ConfigError(f"DenseNetSpec.compression must be in (0, 1], got "
                              f"{self.compression}")

    @property
    def reduction(self) -> int:
        """Total spatial down-sampling factor from the input to the last block."""
        return (4 if self.stem_pool else 2) * 2 ** (len(self.block_config) - 1)


#: torchvision's densenet169: growth 32, blocks (6, 12, 32, 32), 64 initial features.
DENSENET169 = DenseNetSpec(growth_rate=32, block_config=(6, 12, 32, 32), num_init_features=64)

#: The compact backbone, chosen by measuring two streams at batch 1 on a 2-core CPU (see
#: ``ptpnet_core.models.ptpnet`` for the figures). Same building blocks as DenseNet-169, but a
#: 5×5 stride-2 stem with max pool (stride 4 in all, as DenseNet-169), growth 16 and three short
#: blocks: on 96×128 inputs the blocks run at 24×32, 12×16 and 6×8. Latency at this size is
#: dominated by the number of layers (each is a few small kernels plus a concatenation), not by
#: the arithmetic, so few wide-enough layers beat many thin ones.
COMPACT = DenseNetSpec(growth_rate=16, block_config=(3, 4, 4), num_init_features=32,
                       bn_size=4, stem_kernel=5)


class DenseLayer(nn.Module):
    """BN-ReLU-Conv1×1-BN-ReLU-Conv3×3: ``(B, C, H, W)`` → the ``(B, growth, H, W)`` new maps."""

    def __init__(self, in_channels: int, growth_rate: int, bn_size: int) -> None:
        super().__init__()
        self.norm1 = nn.BatchNorm2d(in_channels)
        self.relu1 = nn.ReLU(inplace=True)
        self.conv1 = nn.Conv2d(in_channels, bn_size * growth_rate, 1, bias=False)
        self.norm2 = nn.BatchNorm2d(bn_size * growth_rate)
        self.relu2 = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(bn_size * growth_rate, growth_rate, 3, padding=1, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv1(self.relu1(self.norm1(x)))
        return self.conv2(self.relu2(self.norm2(x)))


class DenseBlock(nn.ModuleDict):
    """``n_layers`` dense layers: ``(B, C, H, W)`` → ``(B, C + n_layers·growth, H, W)``."""

    def __init__(self, n_layers: int, in_channels: int, growth_rate: int, bn_size: int) -> None:
        super().__init__()
        for i in range(n_layers):
            self.add_module(f"denselayer{i + 1}",
                            DenseLayer(in_channels + i * growth_rate, growth_rate, bn_size))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        features = [x]
        for layer in self.values():
            features.append(layer(torch.cat(features, 1)))
        return torch.cat(features, 1)


class Transition(nn.Sequential):
    """BN-ReLU-Conv1×1-AvgPool2: ``(B, C, H, W)`` → ``(B, C_out, H/2, W/2)``."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.norm = nn.BatchNorm2d(in_channels)
        self.relu = nn.ReLU(inplace=True)
        self.conv = nn.Conv2d(in_channels, out_channels, 1, bias=False)
        self.pool = nn.AvgPool2d(2, stride=2)


READOUTS = ("avg", "moments")
"""How the last feature map becomes the linear layer's input: global average pooling (C numbers),
or that and the x- and y-weighted means (3C numbers, see the module docstring)."""


def spatial_moments(x: torch.Tensor) -> torch.Tensor:
    """``(B, C, H, W)`` → ``(B, 3C)``: per channel the mean, and the means weighted by the
    pixel centres' x and y, each running from -1 to 1 across the map (0 for a single pixel)."""
    _, _, h, w = x.shape
    ys = torch.linspace(-1.0, 1.0, h, dtype=x.dtype, device=x.device) if h > 1 else \
        torch.zeros(1, dtype=x.dtype, device=x.device)
    xs = torch.linspace(-1.0, 1.0, w, dtype=x.dtype, device=x.device) if w > 1 else \
        torch.zeros(1, dtype=x.dtype, device=x.device)
    mean = x.mean(dim=(2, 3))
    mx = (x.mean(dim=2) * xs).mean(dim=2)
    my = (x.mean(dim=3) * ys).mean(dim=2)
    return torch.cat([mean, mx, my], dim=1)


def expand_readout(state_dict: dict, prefix: str) -> dict:
    """A copy of ``state_dict`` whose ``{prefix}classifier.weight`` (out, C), trained on average
    pooling, is widened to (out, 3C) for ``readout="moments"`` with zeros on the moments: the
    network computes exactly what it did, and training can then use where features fire."""
    out = dict(state_dict)
    key = f"{prefix}classifier.weight"
    weight = out[key]
    out[key] = torch.cat([weight, torch.zeros_like(weight), torch.zeros_like(weight)], dim=1)
    return out


class DenseNet(nn.Module):
    """A DenseNet classifier/feature extractor.

    Input ``(B, in_channels, H, W)`` → output ``(B, out_features)``; any H, W at least
    ``spec.reduction`` work (global average pooling at the end, or ``spatial_moments`` with
    ``readout="moments"``).
    """

    def __init__(self, spec: DenseNetSpec, in_channels: int = 3,
                 out_features: int = 1000, readout: str = "avg") -> None:
        super().__init__()
        if readout not in READOUTS:
            raise ConfigError(f"readout must be one of {list(READOUTS)}, got {readout!r}")
        self.readout = readout
        if not isinstance(in_channels, int) or in_channels < 1:
            raise ConfigError(f"in_channels must be a positive integer, got {in_channels!r}")
        if not isinstance(out_features, int) or out_features < 1:
            raise ConfigError(f"out_features must be a positive integer, got {out_features!r}")
        self.spec = spec
        self.features = nn.Sequential()
        self.features.add_module("conv0", nn.Conv2d(
            in_channels, spec.num_init_features, spec.stem_kernel, stride=2,
            padding=spec.stem_kernel // 2, bias=False))
        self.features.add_module("norm0", nn.BatchNorm2d(spec.num_init_features))
        self.features.add_module("relu0", nn.ReLU(inplace=True))
        if spec.stem_pool:
            self.features.add_module("pool0", nn.MaxPool2d(3, stride=2, padding=1))
        channels = spec.num_init_features
        for i, n_layers in enumerate(spec.block_config):
            self.features.add_module(f"denseblock{i + 1}",
                                     DenseBlock(n_layers, channels, spec.growth_rate,
                                                spec.bn_size))
            channels += n_layers * spec.growth_rate
            if i != len(spec.block_config) - 1:
                out = int(channels * spec.compression)
                self.features.add_module(f"transition{i + 1}", Transition(channels, out))
                channels = out
        self.features.add_module("norm5", nn.BatchNorm2d(channels))
        self.num_features = channels
        self.classifier = nn.Linear(channels * (3 if readout == "moments" else 1), out_features)
        self._init_weights()

    def _init_weights(self) -> None:
        # torchvision's initialisation, so training from scratch behaves as the reference does.
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.constant_(m.weight, 1)
                nn.init.constant_(m.bias, 0)
            elif isinstance(m, nn.Linear):
                nn.init.constant_(m.bias, 0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, in_channels, H, W)`` → ``(B, out_features)``."""
        x = nn.functional.relu(self.features(x), inplace=True)
        if self.readout == "moments":
            return self.classifier(spatial_moments(x))
        x = torch.flatten(nn.functional.adaptive_avg_pool2d(x, 1), 1)
        return self.classifier(x)


def densenet169(in_channels: int = 3, out_features: int = 1000) -> DenseNet:
    """DenseNet-169 exactly as torchvision's (14,149,480 parameters at 3 channels, 1000 out)."""
    return DenseNet(DENSENET169, in_channels, out_features)


def compact_densenet(in_channels: int = 1, out_features: int = 256) -> DenseNet:
    """The compact CPU backbone (``COMPACT``)."""
    return DenseNet(COMPACT, in_channels, out_features)
