"""One frame → the shoe mask PtPNet gets: the UNet, a zoomed second pass, the depth's completion.

What the ``segmentation`` node and ``ptpnet eval`` both run (:func:`segment_frame`):

1. The UNet on the whole frame (``MaskPredictor.logits``; the shipped one sees it at 120×160).
2. **The zoomed second pass** (beyond the paper; :func:`zoom_logits`). The UNet was trained on
   the rig's views, the shoe 0.65 m from the camera and 0.45–1.05 m after the re-capture
   augmentation, and it loses shoes far from the camera: at 120×160 a shoe 0.9 m away is a few
   hundred pixels. So where the first pass's mask stands farther than ``min_depth_m`` (the
   median depth of its pixels), the UNet runs again on a window of the frame around it, sized
   so that the shoe fills the network's input as it would at ``reference_depth_m``: a window of
   ``reference_depth_m / z`` of the frame's width and height (at most the whole frame), resized
   to the same input. Its logits replace the first pass's inside the window. Where the first
   pass finds no shoe at all (fewer than ``min_px`` pixels), the windows are put on the largest
   ``max_objects`` objects standing out of the table (``mask_completion.find_table_objects``)
   instead, and the highest logit of any pass is kept: the network still decides what is shoe,
   now at a scale it was trained on. Like a detector's second, cropped stage, or a tiled
   inference, it costs one more UNet pass on the frames that need it, none on the others.
3. The depth-guided completion of that mask (``mask_completion.complete_mask``).

The settings were chosen on scenes that are not the reported ones: 100 each of the training
shoes (``ptpnet eval``'s trials, seeds 11–13) and of the held-out shoes (seeds 7, 8; the reported
figures use seeds 0 and 1), sweeping ``reference_depth_m`` over 0.4–0.6 m and ``min_depth_m``
over 0.55–0.75 m. With 0.5 and 0.65 (the rig's distance) the completed mask's mean IoU went from
0.954 and 0.929 to 0.957 and 0.943 (training shoes, seeds 12, 13) and from 0.940 to 0.954
(held-out, seed 8). ``models/unet/card.md`` has the reported figures.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ptpnet_core.fieldcheck import check_ranged_fields, from_mapping
from ptpnet_core.mask_completion import (
    Completion,
    CompletionConfig,
    TableObjects,
    complete_mask,
    find_table_objects,
)


@dataclass(frozen=True)
class ZoomConfig:
    """Settings of :func:`zoom_logits` (the cell's in ``config/segmentation.yaml``, the
    evaluation's in ``config/eval.yaml``; keep them equal).

    :raises ConfigError: naming the field.
    """

    enabled: bool = field(default=True, metadata={
        "description": "run the UNet a second time on a window around a far shoe (false: one "
                       "pass over the whole frame, as the paper)"})
    reference_depth_m: float = field(default=0.5, metadata={
        "description": "the window makes the shoe look as large as it would this far from the "
                       "camera, metres", "range": (0.1, 5.0)})
    min_depth_m: float = field(default=0.65, metadata={
        "description": "a mask nearer than this (median depth of its pixels) gets no second "
                       "pass, metres", "range": (0.1, 10.0)})
    min_px: int = field(default=5, metadata={
        "description": "a first-pass mask smaller than this found no shoe: the windows go on "
                       "the objects above the table instead, pixels", "range": (1, 10**6)})
    max_objects: int = field(default=3, metadata={
        "description": "at most this many of the largest objects above the table are looked at "
                       "again when the first pass found no shoe (0: none)", "range": (0, 20)})
    min_object_px: int = field(default=20, metadata={
        "description": "an object above the table smaller than this is not looked at, pixels",
        "range": (1, 10**6)})

    def __post_init__(self) -> None:
        check_ranged_fields(self, "zoom")

    @classmethod
    def from_dict(cls, data: dict | None) -> ZoomConfig:
        """:raises ConfigError: on an unknown key or a bad value."""
        return from_mapping(cls, data, "zoom")


@dataclass(frozen=True)
class Window:
    """A window of the frame, rows ``row:row + height``, columns ``col:col + width``."""

    row: int
    col: int
    height: int
    width: int

    @property
    def slices(self) -> tuple[slice, slice]:
        return slice(self.row, self.row + self.height), slice(self.col, self.col + self.width)


def zoom_window(shape: tuple[int, int], depth_m: float, centre_rc: tuple[float, float],
                config: ZoomConfig) -> Window | None:
    """The window around ``centre_rc`` (row, column) that shows an object ``depth_m`` away as
    large as at ``config.reference_depth_m``, shifted to lie inside the frame.

    :returns: None when the window would be the whole frame (nothing to zoom).
    """
    height, width = shape
    scale = config.reference_depth_m / max(depth_m, config.min_depth_m)
    if scale >= 1.0:
        return None
    h, w = max(8, round(height * scale)), max(8, round(width * scale))
    if h >= height and w >= width:
        return None
    h, w = min(h, height), min(w, width)
    row = int(np.clip(round(centre_rc[0] - h / 2), 0, height - h))
    col = int(np.clip(round(centre_rc[1] - w / 2), 0, width - w))
    return Window(row, col, h, w)


def _median_depth(depth_m: np.ndarray, pixels: np.ndarray) -> float | None:
    values = depth_m[pixels]
    values = values[np.isfinite(values) & (values > 0)]
    return float(np.median(values)) if len(values) else None


def _box_centre(pixels: np.ndarray) -> tuple[float, float]:
    rows, cols = np.nonzero(pixels)
    return (rows.min() + rows.max() + 1) / 2, (cols.min() + cols.max() + 1) / 2


@dataclass(frozen=True, eq=False)
class Zoom:
    """What :func:`zoom_logits` did.

    :param logits: (H, W) the logits after the second pass (the first pass's where none ran).
    :param windows: the windows the UNet ran on again.
    :param on_objects: the windows were put on the table's objects (the first pass found no
        shoe).
    :param reason: a sentence for the log.
    """

    logits: np.ndarray
    windows: tuple[Window, ...]
    on_objects: bool
    reason: str


def zoom_logits(predictor, gray_u8: np.ndarray, depth_m: np.ndarray, logits: np.ndarray,
                config: ZoomConfig, table: TableObjects | None = None) -> Zoom:
    """The zoomed second pass (module docstring, step 2).

    :param predictor: a ``predictor.MaskPredictor`` (its ``logits`` and ``logit_threshold``).
    :param logits: (H, W) its first pass over the whole frame.
    :param table: the frame's objects above the table, for a first pass that found no shoe
        (None: no second pass then).
    """
    logits = np.asarray(logits, dtype=np.float32)
    if not config.enabled:
        return Zoom(logits, (), False, "zoom disabled")
    depth = np.asarray(depth_m, dtype=np.float32)
    mask = logits > predictor.logit_threshold

    def run(window: Window) -> np.ndarray:
        rows, cols = window.slices
        return predictor.logits(np.ascontiguousarray(gray_u8[rows, cols]),
                                np.ascontiguousarray(depth[rows, cols])).numpy()

    if mask.sum() >= config.min_px:
        z = _median_depth(depth, mask)
        if z is None:
            return Zoom(logits, (), False, "the mask has no depth reading: no second pass")
        if z < config.min_depth_m:
            return Zoom(logits, (), False, "the mask is near enough: no second pass")
        window = zoom_window(depth.shape, z, _box_centre(mask), config)
        if window is None:
            return Zoom(logits, (), False, "the window would be the whole frame")
        out = logits.copy()
        out[window.slices] = run(window)
        return Zoom(out, (window,), False, f"second pass on a {window.width}x{window.height} "
                                           f"window, the mask {z:.2f} m away")
    if table is None or table.count == 0 or config.max_objects == 0:
        return Zoom(logits, (), False, "no shoe in the first pass and no object on the table")
    sizes = np.bincount(table.labels.ravel(), minlength=table.count + 1)[1:]
    windows = []
    out = logits.copy()
    for k in np.argsort(-sizes, kind="stable")[:config.max_objects]:
        if sizes[k] < config.min_object_px:
            break
        pixels = table.labels == k + 1
        z = _median_depth(depth, pixels)
        if z is None:
            continue
        window = zoom_window(depth.shape, z, _box_centre(pixels), config)
        if window is None:
            continue
        rows, cols = window.slices
        out[rows, cols] = np.maximum(out[rows, cols], run(window))
        windows.append(window)
    if not windows:
        return Zoom(logits, (), True, "no shoe in the first pass, no object to look at again")
    return Zoom(out, tuple(windows), True,
                f"no shoe in the first pass: {len(windows)} object(s) above the table looked "
                "at again")


@dataclass(frozen=True, eq=False)
class Segmentation:
    """What :func:`segment_frame` did.

    :param mask: (H, W) bool, the mask PtPNet gets.
    :param first_pass: (H, W) bool, the UNet's mask over the whole frame.
    :param unet_mask: (H, W) bool, the UNet's mask after the second pass, before the
        completion (``first_pass`` without one).
    :param zoom: the second pass.
    :param completion: the depth's completion of ``unet_mask``; None when it is disabled.
    """

    mask: np.ndarray
    first_pass: np.ndarray
    unet_mask: np.ndarray
    zoom: Zoom
    completion: Completion | None


def segment_frame(predictor, gray_u8: np.ndarray, depth_m: np.ndarray, K: np.ndarray,
                  zoom: ZoomConfig, completion: CompletionConfig) -> Segmentation:
    """The module docstring's three steps for one frame.

    :param predictor: a ``predictor.MaskPredictor``.
    :raises InferenceError: on bad images (from the predictor).
    :raises GeometryError: on a bad K or non-finite logits (from the table fit, the completion).
    """
    logits = predictor.logits(gray_u8, depth_m).numpy()
    first = logits > predictor.logit_threshold
    table = None
    if completion.enabled or (zoom.enabled and first.sum() < zoom.min_px):
        table = find_table_objects(depth_m, K, completion)
    zoomed = zoom_logits(predictor, gray_u8, depth_m, logits, zoom, table)
    unet = zoomed.logits > predictor.logit_threshold
    if not completion.enabled:
        return Segmentation(unet, first, unet, zoomed, None)
    completed = complete_mask(zoomed.logits, depth_m, K, completion, predictor.logit_threshold,
                              table=table)
    return Segmentation(completed.mask, first, unet, zoomed, completed)
