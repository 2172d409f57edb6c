"""Networks: PtPNet (two DenseNet streams → trajectory), its DenseNet backbones and the UNet shoe
segmenter. Pure ``nn.Module``s; preprocessing and SO(3) projection live in
``ptpnet_core.preprocess`` and ``ptpnet_core.predictor``."""

from ptpnet_core.models.densenet import (
    COMPACT,
    DENSENET169,
    DenseNet,
    DenseNetSpec,
    compact_densenet,
    densenet169,
)
from ptpnet_core.models.ptpnet import PtPNet, PtPNetConfig
from ptpnet_core.models.unet import UNet, UNetConfig

__all__ = [
    "COMPACT",
    "DENSENET169",
    "DenseNet",
    "DenseNetSpec",
    "PtPNet",
    "PtPNetConfig",
    "UNet",
    "UNetConfig",
    "compact_densenet",
    "densenet169",
]
