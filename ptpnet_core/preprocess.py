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


def frame_tensor(array, dtype=None) -> torch.Tensor:
    """A torch tensor of one frame's array, sharing its memory where it can. A read-only array
    (a ROS message's buffer, as ``msg_to_image`` returns it without copying) is copied first:
    torch cannot view those, and warns that writing would be undefined at the first frame of
    every node."""
    array = np.asarray(array, dtype=dtype)
    if not array.flags.writeable:
        array = array.copy()
    return torch.from_numpy(array)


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


def _batches(gray: torch.Tensor, depth_m: torch.Tensor, mask: torch.Tensor
             ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(B, 1, H, W)`` gray, depth as given and bool mask of one shape.

    :raises CameraError: on a wrong rank or mismatched shapes.
    """
    gray, depth, mask = (_as_batch(gray, "gray"), _as_batch(depth_m, "depth"),
                         _as_batch(mask, "mask"))
    if not gray.shape == depth.shape == mask.shape:
        raise CameraError(f"gray, depth and mask batches differ in shape: {tuple(gray.shape)}, "
                          f"{tuple(depth.shape)}, {tuple(mask.shape)}")
    return gray, depth, mask.bool()


def _masked_batches(gray: torch.Tensor, depth_m: torch.Tensor, mask: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`_batches` with the depth cleaned (NaN / inf: no reading)."""
    gray, depth, mask = _batches(gray, depth_m, mask)
    return gray, _clean_depth(depth), mask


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
    gray, depth, mask = _masked_batches(gray, depth_m, mask)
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
    batch = preprocess_batch(frame_tensor(gray_u8)[None],
                             frame_tensor(depth_m, np.float32)[None],
                             frame_tensor(mask)[None], size, gray_divisor, depth_divisor_m)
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
        frame_tensor(gray_u8)[None],
        frame_tensor(depth_m, np.float32)[None], size,
        None if mask is None else frame_tensor(mask)[None], gray_divisor, depth_divisor_m)
    return {k: v[0].numpy() for k, v in batch.items()}


# ---------------------------------------------------------------------------------------------
# Shoe-centred input (``PtPNetConfig.input_mode = "shoe_crop"``; beyond the paper)
#
# The paper feeds the whole masked frame and regresses camera-frame positions outright, so the
# network must read where the shoe is from where its pixels are. Here the depth image itself
# gives that: the *anchor* a is the per-axis median of the shoe's back-projected depth points
# (camera frame, metres; the median shrugs off mask pixels that bled onto the table). The
# images are cropped to a square of ``crop_m`` metres at the anchor's depth centred on its
# projection, so a shoe looks the same size wherever it stands; depth is given relative to a_z;
# the network also gets a itself (so it still knows the viewing direction) and regresses
# positions relative to a. What is left to learn is the shoe's shape and orientation.


def shoe_anchor(depth_m: torch.Tensor, mask: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Per-axis median of the shoe's back-projected depth points, ``(B, 3)`` metres.

    :param depth_m: ``(B, 1, H, W)`` float metres (0 = no reading; NaN/inf cleaned already).
    :param mask: ``(B, 1, H, W)`` bool.
    :param K: ``(B, 3, 3)`` intrinsics of these images (pixel centres at integer coordinates).
    :raises CameraError: when a sample's mask holds no pixel with a depth reading.
    """
    return torch.stack([_anchor(depth_m[b, 0], mask[b, 0], K[b], 0, 0, b)
                        for b in range(depth_m.shape[0])]).float()


def _anchor(depth_m: torch.Tensor, mask: torch.Tensor, k: torch.Tensor, v0: int, u0: int,
            sample: int) -> torch.Tensor:
    """The ``(3,)`` float64 anchor of one sample from its ``(h, w)`` depth and mask, cut from
    the image at row ``v0``, column ``u0`` (the pixels' coordinates are taken in the image)."""
    v, u = torch.nonzero(mask & (depth_m > 0), as_tuple=True)
    if v.numel() == 0:
        raise CameraError(f"sample {sample}: the shoe mask has no pixel with a depth reading, "
                          "so the shoe cannot be located")
    z = depth_m[v, u].double()
    k = k.double()
    x = ((u + u0).double() - k[0, 2]) / k[0, 0] * z
    y = ((v + v0).double() - k[1, 2]) / k[1, 1] * z
    return torch.stack([x.median(), y.median(), z.median()])


def _mask_window(mask: torch.Tensor) -> tuple[int, int, int, int] | None:
    """``(v0, v1, u0, u1)``: the rows and columns of an ``(H, W)`` bool mask's bounding box
    (ends exclusive), or None when it is empty."""
    rows = torch.nonzero(mask.any(dim=1))
    if rows.numel() == 0:
        return None
    cols = torch.nonzero(mask.any(dim=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def _crop_box(anchor: torch.Tensor, k: torch.Tensor, crop_m: float) -> tuple[int, int, int, int]:
    """Integer (u0, v0, width, height) of the ``crop_m`` square at the anchor."""
    x, y, z = (float(c) for c in anchor)
    fx, fy, cx, cy = float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])
    w = max(1, round(crop_m * fx / z))
    h = max(1, round(crop_m * fy / z))
    u0 = round(fx * x / z + cx - (w - 1) / 2)
    v0 = round(fy * y / z + cy - (h - 1) / 2)
    return u0, v0, w, h


def _crop(x: torch.Tensor, u0: int, v0: int, w: int, h: int) -> torch.Tensor:
    """``x (C, H, W)`` cut to ``(C, h, w)`` from (u0, v0); outside the image is 0."""
    out = torch.zeros((x.shape[0], h, w), dtype=x.dtype, device=x.device)
    H, W = x.shape[-2:]
    su0, sv0, su1, sv1 = max(u0, 0), max(v0, 0), min(u0 + w, W), min(v0 + h, H)
    if su1 > su0 and sv1 > sv0:
        out[:, sv0 - v0:sv1 - v0, su0 - u0:su1 - u0] = x[:, sv0:sv1, su0:su1]
    return out


def preprocess_crop_batch(gray: torch.Tensor, depth_m: torch.Tensor, mask: torch.Tensor,
                          K: torch.Tensor, size: tuple[int, int], crop_m: float,
                          depth_range_m: float, gray_divisor: float = GRAY_DIVISOR
                          ) -> dict[str, torch.Tensor]:
    """Shoe-centred PtPNet inputs for a batch (see the section comment above).

    Each crop is resized with the same masked area average as ``preprocess_batch``; shoe
    pixels' depth becomes ``1 + (z − a_z) / depth_range_m`` (0 stays "not shoe / no reading").

    :param gray, depth_m, mask: as ``preprocess_batch``.
    :param K: ``(3, 3)`` or ``(B, 3, 3)`` intrinsics of the images as given.
    :param size: network input (h, w).
    :param crop_m: side of the crop square in metres at the anchor's depth.
    :param depth_range_m: depth offset from the anchor that moves the input by 1.
    :returns: ``gray (B,1,h,w)``, ``depth (B,1,h,w)`` float32 and ``anchor (B,3)`` metres.
    :raises CameraError: on mismatched shapes, a bad K or size, or a mask without depth.
    """
    size = _check_size(size)
    gray, depth, mask = _batches(gray, depth_m, mask)
    B = gray.shape[0]
    K = torch.as_tensor(K, dtype=torch.float64, device=gray.device)
    if K.shape == (3, 3):
        K = K.expand(B, 3, 3)
    if K.shape != (B, 3, 3) or not torch.isfinite(K).all() or (K[:, 0, 0] <= 0).any() \
            or (K[:, 1, 1] <= 0).any():
        raise CameraError(f"K must be (3, 3) or ({B}, 3, 3) intrinsics with positive focal "
                          f"lengths, got shape {tuple(K.shape)}")
    # Only the mask's bounding box (for the anchor) and the crop are read, cleaned and
    # converted: the same numbers as cleaning the whole frame first (cleaning is per pixel and
    # leaves the crop's zero padding 0), at a fraction of the cost on a 640x480 frame.
    anchors, grays, depths = [], [], []
    for b in range(B):
        window = _mask_window(mask[b, 0])
        if window is None:
            raise CameraError(f"sample {b}: the shoe mask has no pixel with a depth reading, "
                              "so the shoe cannot be located")
        v0, v1, u0, u1 = window
        anchors.append(_anchor(_clean_depth(depth[b, 0, v0:v1, u0:u1]),
                               mask[b, 0, v0:v1, u0:u1], K[b], v0, u0, b))
        a = anchors[-1].float()
        box = _crop_box(a, K[b], crop_m)
        g = _crop(gray[b], *box).float()
        d = _clean_depth(_crop(depth[b], *box))
        m = _crop(mask[b], *box)
        g_r, coverage = masked_area_resize(g[None], m[None], size)
        valid = m & (d > 0)
        rel = torch.where(valid, 1.0 + (d - a[2]) / depth_range_m, torch.zeros_like(d))
        d_r, _ = masked_area_resize(rel[None], valid[None], size)
        keep = (coverage >= MASK_COVERAGE).float()
        grays.append(g_r[0] * keep[0] / gray_divisor)
        depths.append(d_r[0] * keep[0])
    anchor = torch.stack(anchors).float()
    return {"gray": torch.stack(grays), "depth": torch.stack(depths), "anchor": anchor}


def preprocess_crop(gray_u8: np.ndarray, depth_m: np.ndarray, mask: np.ndarray, K: np.ndarray,
                    size: tuple[int, int], crop_m: float, depth_range_m: float,
                    gray_divisor: float = GRAY_DIVISOR) -> dict[str, np.ndarray]:
    """Shoe-centred PtPNet inputs for one frame: ``gray (1,h,w)``, ``depth (1,h,w)``,
    ``anchor (3,)``.

    :raises CameraError: on a bad array, K or size, or a mask without depth.
    """
    check_images(gray_u8, depth_m, mask)
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise CameraError(f"K must be a (3, 3) intrinsic matrix, got shape {K.shape}")
    batch = preprocess_crop_batch(frame_tensor(gray_u8)[None],
                                  frame_tensor(depth_m, np.float32)[None],
                                  frame_tensor(mask)[None], frame_tensor(K), size,
                                  crop_m, depth_range_m, gray_divisor)
    return {k: v[0].numpy() for k, v in batch.items()}
