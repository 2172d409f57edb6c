"""PtPNet: two DenseNet streams (grayscale, depth) → fully connected layers → a trajectory.

As in the paper (Methods → Architecture): each foreground-masked image goes through its own
DenseNet (weights not shared) to ``features`` numbers (1000 in the paper); the two feature vectors
are concatenated and pass through hidden fully connected layers with ReLU, and a last linear layer
regresses the raw trajectory vector of 12 numbers a waypoint (``[x, y, z, r11 … r33]``, camera
frame, metres, rotation row-major and not yet projected onto SO(3)).

Two backbones:

* ``"densenet169"``: the paper's, at 224×224.
* ``"compact"``: ``densenet.COMPACT`` at 96×128, for the CPU.

Choosing the compact backbone (batch 1, both streams, ``torch.inference_mode``, channels_last,
this project's 2-core CPU while otherwise idle): two DenseNet-169 streams at 224×224 take
≈ 155 ms at 2 threads (≈ 230–260 ms at 1 thread or without channels_last). Compact candidates at
96×128: growth 16 / blocks (3, 4, 4) ≈ 4.7 ms (chosen), growth 12 / (4, 6, 6) ≈ 6.8 ms,
growth 16 / (4, 8, 8) ≈ 8.7 ms, growth 24 / (3, 6, 6) ≈ 10 ms; the chosen one at 120×160
≈ 6.1 ms. It leaves a 3× margin under the 15 ms budget and is ≈ 30× faster than DenseNet-169.
What helped: channels_last (25–35 %). One or two threads are equal on an idle machine, but when
other processes share the two cores two threads wait for each other (medians 10× worse, p95 over
a second) while one thread stays at 7–14 ms. ``ptpnet bench inference`` measures both.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import torch
from torch import nn

from ptpnet_core.errors import ConfigError
from ptpnet_core.models.densenet import (
    COMPACT,
    DENSENET169,
    READOUTS,
    DenseNet,
    DenseNetSpec,
)
from ptpnet_core.preprocess import (
    DEPTH_DIVISOR_M,
    GRAY_DIVISOR,
    preprocess_batch,
    preprocess_crop_batch,
)
from ptpnet_core.se3 import WAYPOINT_SIZE

BACKBONES: dict[str, DenseNetSpec] = {"densenet169": DENSENET169, "compact": COMPACT}
#: ``"full"``: the paper's whole masked frame, camera-frame positions regressed outright.
#: ``"shoe_crop"``: beyond the paper, the shoe-centred crop of ``preprocess_crop_batch`` with the
#: anchor fed to the head and positions regressed relative to it.
INPUT_MODES = ("full", "shoe_crop")


def _positive_int(owner: str, name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{owner}.{name} must be a positive integer, got {value!r}")


def _positive_float(owner: str, name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0 \
            or value == float("inf"):
        raise ConfigError(f"{owner}.{name} must be a positive finite number, got {value!r}")


def _size(owner: str, name: str, value) -> tuple[int, int]:
    try:
        h, w = value
    except (TypeError, ValueError):
        raise ConfigError(f"{owner}.{name} must be (height, width), got {value!r}") from None
    _positive_int(owner, f"{name}[0]", h)
    _positive_int(owner, f"{name}[1]", w)
    return int(h), int(w)


def config_from_dict(cls, data: dict):
    """Rebuild a frozen config dataclass from ``to_dict()`` output; lists become tuples.

    :raises ConfigError: on a key the class does not have, or a non-dict.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{cls.__name__} must be built from a dict, got {type(data).__name__}")
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{cls.__name__} has no field(s) {unknown}; expected some of "
                          f"{sorted(names)}")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


@dataclass(frozen=True)
class PtPNetConfig:
    """What rebuilds a PtPNet. Defaults are the paper's; ``PtPNetConfig.compact()`` is the CPU one.

    :param backbone: ``"densenet169"`` or ``"compact"``.
    :param input_size: (height, width) in pixels that both images are resized to.
    :param features: outputs of each stream (1000 in the paper).
    :param hidden: widths of the hidden fully connected layers (the paper has two).
    :param n_waypoints: N; the network outputs 12·N numbers.
    :param gray_divisor: grayscale input = gray_u8 / gray_divisor.
    :param depth_divisor_m: depth input = depth in metres / depth_divisor_m (default 1 m, about
        the far end of the paper's working range of 0.4–1.0 m); ``"full"`` mode only.
    :param input_mode: one of ``INPUT_MODES``; ``"full"`` is the paper's.
    :param crop_m: ``"shoe_crop"``: side of the crop square, metres at the anchor's depth.
    :param depth_range_m: ``"shoe_crop"``: depth offset from the anchor that moves the depth
        input by 1.
    :param readout: how each stream's last feature map is read, ``densenet.READOUTS``:
        ``"avg"`` (global average pooling, the paper's) or ``"moments"`` (beyond the paper:
        also where each feature fires).
    """

    backbone: str = "densenet169"
    input_size: tuple[int, int] = (224, 224)
    features: int = 1000
    hidden: tuple[int, ...] = (1024, 512)
    n_waypoints: int = 9
    gray_divisor: float = GRAY_DIVISOR
    depth_divisor_m: float = DEPTH_DIVISOR_M
    input_mode: str = "full"
    crop_m: float = 0.4
    depth_range_m: float = 0.25
    readout: str = "avg"

    def __post_init__(self) -> None:
        name = type(self).__name__
        if self.backbone not in BACKBONES:
            raise ConfigError(f"{name}.backbone must be one of {sorted(BACKBONES)}, got "
                              f"{self.backbone!r}")
        size = _size(name, "input_size", self.input_size)
        object.__setattr__(self, "input_size", size)
        reduction = BACKBONES[self.backbone].reduction
        if min(size) < reduction:
            raise ConfigError(f"{name}.input_size {size} is too small for the {self.backbone} "
                              f"backbone, which down-samples {reduction}x; expected both sides "
                              f">= {reduction}")
        _positive_int(name, "features", self.features)
        _positive_int(name, "n_waypoints", self.n_waypoints)
        try:
            hidden = tuple(self.hidden)
        except TypeError:
            raise ConfigError(f"{name}.hidden must be a tuple of widths, got "
                              f"{self.hidden!r}") from None
        if not hidden:
            raise ConfigError(f"{name}.hidden must name at least one hidden layer, got ()")
        for i, width in enumerate(hidden):
            _positive_int(name, f"hidden[{i}]", width)
        object.__setattr__(self, "hidden", hidden)
        _positive_float(name, "gray_divisor", self.gray_divisor)
        _positive_float(name, "depth_divisor_m", self.depth_divisor_m)
        if self.input_mode not in INPUT_MODES:
            raise ConfigError(f"{name}.input_mode must be one of {list(INPUT_MODES)}, got "
                              f"{self.input_mode!r}")
        _positive_float(name, "crop_m", self.crop_m)
        _positive_float(name, "depth_range_m", self.depth_range_m)
        if self.readout not in READOUTS:
            raise ConfigError(f"{name}.readout must be one of {list(READOUTS)}, got "
                              f"{self.readout!r}")

    @classmethod
    def compact(cls, **overrides) -> PtPNetConfig:
        """The CPU configuration: compact backbone at 96×128, 256 features, hidden (256, 256)."""
        values = {"backbone": "compact", "input_size": (96, 128), "features": 256,
                  "hidden": (256, 256)}
        values.update(overrides)
        return cls(**values)

    @classmethod
    def compact_crop(cls, **overrides) -> PtPNetConfig:
        """The compact backbone on the shoe-centred 96×96 crop of 0.36 m (``"shoe_crop"``):
        3.75 mm a pixel, against 5.7 mm for the whole frame at 96×128 and 0.7 m."""
        values = {"input_mode": "shoe_crop", "input_size": (96, 96), "crop_m": 0.36}
        values.update(overrides)
        return cls.compact(**values)

    @property
    def anchored(self) -> bool:
        """True when the network takes an anchor and regresses positions relative to it."""
        return self.input_mode == "shoe_crop"

    @property
    def output_size(self) -> int:
        """12·N."""
        return WAYPOINT_SIZE * self.n_waypoints

    def to_dict(self) -> dict:
        """Plain data (lists for tuples) that ``from_dict`` turns back into an equal config."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> PtPNetConfig:
        """:raises ConfigError: on an unknown key or a bad value."""
        return config_from_dict(cls, data)


class PtPNet(nn.Module):
    """The trajectory network: ``gray (B,1,H,W)``, ``depth (B,1,H,W)`` → ``(B, 12·N)``.

    Inputs are the preprocessed, foreground-masked images (``ptpnet_core.preprocess``) at
    ``config.input_size``; the output is the raw trajectory vector (camera frame, metres,
    rotations not projected).
    """

    def __init__(self, config: PtPNetConfig) -> None:
        super().__init__()
        if not isinstance(config, PtPNetConfig):
            raise ConfigError(f"PtPNet needs a PtPNetConfig, got {type(config).__name__}")
        self.config = config
        spec = BACKBONES[config.backbone]
        # Two instances, not one used twice: the paper's streams do not share weights.
        self.gray_stream = DenseNet(spec, in_channels=1, out_features=config.features,
                                    readout=config.readout)
        self.depth_stream = DenseNet(spec, in_channels=1, out_features=config.features,
                                     readout=config.readout)
        layers: list[nn.Module] = []
        width = 2 * config.features + (3 if config.anchored else 0)
        for h in config.hidden:
            layers += [nn.Linear(width, h), nn.ReLU(inplace=True)]
            width = h
        layers.append(nn.Linear(width, config.output_size))
        self.head = nn.Sequential(*layers)

    def forward(self, gray: torch.Tensor, depth: torch.Tensor,
                anchor: torch.Tensor | None = None) -> torch.Tensor:
        """``gray (B,1,H,W)``, ``depth (B,1,H,W)`` float (and, when ``config.anchored``, the
        ``anchor (B,3)`` metres) → ``(B, 12·N)`` camera-frame trajectory vector."""
        features = torch.cat([self.gray_stream(gray), self.depth_stream(depth)], dim=1)
        if not self.config.anchored:
            return self.head(features)
        if anchor is None or tuple(anchor.shape) != (gray.shape[0], 3):
            raise ConfigError(f"this PtPNet (input_mode {self.config.input_mode!r}) needs an "
                              f"anchor of shape ({gray.shape[0]}, 3), got "
                              f"{None if anchor is None else tuple(anchor.shape)}")
        anchor = anchor.to(features.dtype)
        out = self.head(torch.cat([features, anchor], dim=1))
        out = out.view(out.shape[0], self.config.n_waypoints, WAYPOINT_SIZE)
        out = torch.cat([out[..., :3] + anchor[:, None, :], out[..., 3:]], dim=-1)
        return out.reshape(out.shape[0], -1)


def prepare_inputs(config: PtPNetConfig, gray: torch.Tensor, depth_m: torch.Tensor,
                   mask: torch.Tensor, K: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """The network inputs of ``config`` for a raw batch (the one seam training, evaluation and
    the nodes share): ``gray``, ``depth`` and, for anchored configs, ``anchor``.

    :param gray, depth_m, mask: as ``preprocess.preprocess_batch``.
    :param K: the images' intrinsics, ``(3, 3)`` or ``(B, 3, 3)``; needed by ``"shoe_crop"``.
    :raises CameraError: on bad images; ``ConfigError`` when K is needed and missing.
    """
    if config.input_mode == "full":
        return preprocess_batch(gray, depth_m, mask, config.input_size, config.gray_divisor,
                                config.depth_divisor_m)
    if K is None:
        raise ConfigError(f"input_mode {config.input_mode!r} needs the camera intrinsics K")
    return preprocess_crop_batch(gray, depth_m, mask, K, config.input_size, config.crop_m,
                                 config.depth_range_m, config.gray_divisor)
