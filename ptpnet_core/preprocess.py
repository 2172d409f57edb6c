"""The one preprocessing of network inputs, shared by training, evaluation and the ROS nodes.

PtPNet input (``preprocess`` / ``preprocess_batch``): the grayscale and depth images are
foreground-masked (non-shoe pixels and depth set to 0, as the paper requires), resized to the
network's input size and normalised (gray / 255, depth in metres / ``DEPTH_DIVISOR_M``).

Resizing is a *masked area average*: each output pixel is the mean of the valid input pixels it
covers (valid = inside the mask; for depth also a reading > 0), i.e. ``area(v·m) / area(m)``.
A plain area or bilinear resize would average shoe pixels with the zeros around them and invent
depths between the table-free background (0) and the shoe at every edge, which the network would
then read as geometry; nearest-neighbour keeps values honest but aliases. An output pixel belongs
to the shoe when at least half of the area it covers does (``MASK_COVERAGE``); elsewhere both
images are 0, so the resized images are exactly as masked as the input. Missing depth (0, NaN or
inf) inside the mask stays "no reading" (0) unless some valid reading shares the output pixel.

The numpy ``preprocess`` calls the torch ``preprocess_batch``, so the single image a node sees
and the batches training sees go through the same arithmetic.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ptpnet_core.errors import CameraError, PtpnetError

GRAY_DIVISOR = 255.0
#: Depth normaliser in metres: about the far end of the paper's working range (0.4–1.0 m).
DEPTH_DIVISOR_M = 1.0
#: Fraction of an output pixel's area that must be shoe for the pixel to count as shoe.
MASK_COVERAGE = 0.5


def check_images(gray_u8: np.ndarray, depth_m: np.ndarray | None, mask: np.ndarray | None,
                 error: type[PtpnetError] = CameraError) -> None:
    """Validate one camera frame: ``gray_u8 (H,W) uint8``, ``depth_m (H,W)`` float metres,
    ``mask (H,W) bool`` (the last two may be None to skip them).

    :param error: the ``PtpnetError`` subclass to raise (callers name their own failure).
    :raises error: naming the array and what was expected.
    """
    if not isinstance(gray_u8, np.ndarray) or gray_u8.ndim != 2 or gray_u8.dtype != np.uint8:
        raise error(f"gray image must be a 2-D uint8 array (H, W), got {_describe(gray_u8)}")
    shape = gray_u8.shape
    if min(shape) < 1:
        raise error(f"gray image is empty: shape {shape}")
    if depth_m is not None:
        if not isinstance(depth_m, np.ndarray) or depth_m.ndim != 2:
            raise error(f"depth image must be a 2-D float array (H, W) in metres, got "
                        f"{_describe(depth_m)}")
        if not np.issubdtype(depth_m.dtype, np.floating):
            raise error(f"depth image must be float metres, got dtype {depth_m.dtype} (convert "
                        "16UC1 millimetres to metres with the camera's depth scale first)")
        if depth_m.shape != shape:
            raise error(f"depth image shape {depth_m.shape} differs from gray image shape "
                        f"{shape}; depth must be aligned to colour")
        if (depth_m < 0).any():
            raise error(f"depth image has negative values (min {np.nanmin(depth_m):.3g} m); "
                        "expected metres >= 0 with 0 for no reading")
    if mask is not None:
        if not isinstance(mask, np.ndarray) or mask.ndim != 2 or mask.dtype != np.bool_:
            raise error(f"mask must be a 2-D bool array (H, W), got {_describe(mask)}")
        if mask.shape != shape:
            raise error(f"mask shape {mask.shape} differs from gray image shape {shape}")


def _describe(a) -> str:
    if isinstance(a, np.ndarray):
        return f"shape {a.shape} dtype {a.dtype}"
    return type(a).__name__


def _check_size(size) -> tuple[int, int]:
    try:
        h, w = (int(s) for s in size)
    except (TypeError, ValueError):
        raise CameraError(f"size must be (height, width), got {size!r}") from None
    if h < 1 or w < 1:
        raise CameraError(f"size must be positive (height, width), got {size!r}")
    return h, w


def _area(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    return nn.functional.interpolate(x, size=size, mode="area")


def masked_area_resize(values: torch.Tensor, valid: torch.Tensor,
                       size: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean of the valid input pixels under each output pixel.

    :param values: ``(B, C, H, W)`` float.
    :param valid: ``(B, 1 or C, H, W)`` bool or 0/1.
    :param size: output (h, w).
    :returns: ``(B, C, h, w)`` means (0 where nothing under a pixel is valid) and the
        ``(B, 1 or C, h, w)`` valid fraction of each output pixel.
    """
    valid = valid.to(values.dtype)
    weight = _area(valid, size)
    total = _area(values * valid, size)
    mean = torch.where(weight > 0, total / weight.clamp_min(1e-12), torch.zeros_like(total))
    return mean, weight


def _as_batch(x: torch.Tensor, what: str) -> torch.Tensor:
    if x.ndim == 3:
        return x[:, None]
    if x.ndim == 4 and x.shape[1] == 1:
        return x
    raise CameraError(f"{what} batch must be (B, H, W) or (B, 1, H, W), got {tuple(x.shape)}")


def _clean_depth(depth: torch.Tensor) -> torch.Tensor:
    depth = depth.float()
    return torch.where(torch.isfinite(depth), depth, torch.zeros_like(depth))


def preprocess_batch(gray: torch.Tensor, depth_m: torch.Tensor, mask: torch.Tensor,
                     size: tuple[int, int], gray_divisor: float = GRAY_DIVISOR,
                     depth_divisor_m: float = DEPTH_DIVISOR_M) -> dict[str, torch.Tensor]:
    """PtPNet inputs for a batch, on whatever device the tensors are.

    :param gray: ``(B, H, W)`` or ``(B, 1, H, W)``, values 0–255 (uint8 or float).
    :param depth_m: same shape, metres, 0/NaN/inf = no reading.
    :param mask: same shape, bool (True = shoe).
    :param size: network input (h, w).
    :returns: ``gray (B,1,h,w)`` and ``depth (B,1,h,w)`` float32, masked and normalised.
    :raises CameraError: on mismatched shapes or a bad size.
    """
    size = _check_size(size)
    gray, depth, mask = (_as_batch(gray, "gray"), _as_batch(depth_m, "depth"),
                         _as_batch(mask, "mask"))
    if not gray.shape == depth.shape == mask.shape:
        raise CameraError(f"gray, depth and mask batches differ in shape: {tuple(gray.shape)}, "
                          f"{tuple(depth.shape)}, {tuple(mask.shape)}")
    mask = mask.bool()
    depth = _clean_depth(depth)
    gray_r, coverage = masked_area_resize(gray.float(), mask, size)
    depth_r, _ = masked_area_resize(depth, mask & (depth > 0), size)
    keep = (coverage >= MASK_COVERAGE).float()
    return {"gray": gray_r * keep / gray_divisor, "depth": depth_r * keep / depth_divisor_m}


def preprocess(gray_u8: np.ndarray, depth_m: np.ndarray, mask: np.ndarray,
               size: tuple[int, int], gray_divisor: float = GRAY_DIVISOR,
               depth_divisor_m: float = DEPTH_DIVISOR_M) -> dict[str, np.ndarray]:
    """PtPNet inputs for one camera frame.

    :param gray_u8: ``(H, W)`` uint8.
    :param depth_m: ``(H, W)`` float metres aligned to ``gray_u8``; 0/NaN/inf = no reading.
    :param mask: ``(H, W)`` bool, True = shoe.
    :param size: network input (h, w).
    :returns: ``gray (1,h,w)`` and ``depth (1,h,w)`` float32, masked and normalised.
    :raises CameraError: on a bad array (shape, dtype, negative depth) or size.
    """
    check_images(gray_u8, depth_m, mask)
    batch = preprocess_batch(torch.from_numpy(gray_u8)[None],
                             torch.from_numpy(np.asarray(depth_m, dtype=np.float32))[None],
                             torch.from_numpy(mask)[None], size, gray_divisor, depth_divisor_m)
    return {k: v[0].numpy() for k, v in batch.items()}


def preprocess_unet_batch(gray: torch.Tensor, depth_m: torch.Tensor, size: tuple[int, int],
                          mask: torch.Tensor | None = None, gray_divisor: float = GRAY_DIVISOR,
                          depth_divisor_m: float = DEPTH_DIVISOR_M) -> dict[str, torch.Tensor]:
    """UNet inputs (and optionally its target) for a batch: the unmasked images resized.

    Gray is area-averaged; depth is averaged over valid readings only, so holes do not pull
    edges towards 0.

    :param gray: ``(B, H, W)`` or ``(B, 1, H, W)``, values 0–255.
    :param depth_m: same shape, metres, 0/NaN/inf = no reading.
    :param size: UNet input (h, w).
    :param mask: optional same-shape bool ground truth.
    :returns: ``image (B,2,h,w)`` float32 (gray, depth) and, with ``mask``, ``mask (B,1,h,w)``
        float32 0/1 (1 where at least ``MASK_COVERAGE`` of the pixel is shoe).
    :raises CameraError: on mismatched shapes or a bad size.
    """
    size = _check_size(size)
    gray, depth = _as_batch(gray, "gray"), _as_batch(depth_m, "depth")
    if gray.shape != depth.shape:
        raise CameraError(f"gray and depth batches differ in shape: {tuple(gray.shape)}, "
                          f"{tuple(depth.shape)}")
    depth = _clean_depth(depth)
    depth_r, _ = masked_area_resize(depth, depth > 0, size)
    gray_r = _area(gray.float(), size)
    out = {"image": torch.cat([gray_r / gray_divisor, depth_r / depth_divisor_m], dim=1)}
    if mask is not None:
        mask = _as_batch(mask, "mask")
        if mask.shape != gray.shape:
            raise CameraError(f"mask batch shape {tuple(mask.shape)} differs from the images' "
                              f"{tuple(gray.shape)}")
        out["mask"] = (_area(mask.float(), size) >= MASK_COVERAGE).float()
    return out


def preprocess_unet(gray_u8: np.ndarray, depth_m: np.ndarray, size: tuple[int, int],
                    mask: np.ndarray | None = None, gray_divisor: float = GRAY_DIVISOR,
                    depth_divisor_m: float = DEPTH_DIVISOR_M) -> dict[str, np.ndarray]:
    """UNet input for one camera frame: ``image (2,h,w)`` float32 (and ``mask (1,h,w)`` when a
    ground-truth mask is given). Arguments as ``preprocess``.

    :raises CameraError: on a bad array or size.
    """
    check_images(gray_u8, depth_m, mask)
    batch = preprocess_unet_batch(
        torch.from_numpy(gray_u8)[None],
        torch.from_numpy(np.asarray(depth_m, dtype=np.float32))[None], size,
        None if mask is None else torch.from_numpy(mask)[None], gray_divisor, depth_divisor_m)
    return {k: v[0].numpy() for k, v in batch.items()}
