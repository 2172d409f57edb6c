"""Depth-guided mask completion: the UNet picks the shoe, the depth draws its outline.

Beyond the paper (which feeds its UNet's mask to PtPNet as it comes). The shipped UNet is small
(122 k parameters at 120×160) and loses shoes far from the camera: on 100 held-out scenes its
IoU is 0.948 with the shoe nearer than 0.70 m but 0.666 beyond 0.85 m, where a shoe is a few
hundred pixels near the top of the image and the mask misses most of it. The depth of the same
frame shows that shoe plainly: a blob standing out of the table plane. :func:`complete_mask`
lets the UNet choose which blob is the shoe and takes the blob's outline where the UNet lost
it, the way a tabletop pipeline (PCL's plane segmentation and Euclidean clustering, or the
Isaac ROS / MoveIt perception demos) isolates objects on a table.

How (all on the frame's pixels; nothing here knows the shoe's model):

1. The table: a RANSAC plane through up to ``plane_points`` back-projected depth readings
   (``plane_iterations`` hypotheses, inliers within ``plane_threshold_m``), refitted by least
   squares to its inliers and oriented toward the camera. Fewer than ``min_table_fraction`` of
   the points on it: no table in view, the UNet's mask is returned unchanged.
2. The height of every pixel above that plane, from the depth box-filtered over
   ``smooth_px`` × ``smooth_px`` readings (the D435's noise is ~8 mm at 0.9 m on a 320-pixel
   image; the filter divides it by the box width). Pixels between ``min_height_m`` and
   ``max_height_m`` above the table, opened once against speckle, split into 8-connected
   components: the shoe, the distractors, the odd table edge.
3. The shoe's components: those holding at least ``min_unet_px`` of the UNet's mask pixels
   and ``component_fraction`` of the count of the component holding most. None: the UNet
   sees no shoe, its mask is returned unchanged (an empty mask stays empty). The components
   are closed by ``close_px``, their holes filled, and the pixels without a depth reading
   within ``invalid_grow_px`` of them (the D435's band at depth jumps) joined to them: the
   blob. A hole is filled unless ``table_hole_fraction`` of its pixels read the table (less
   than ``min_height_m`` above it). Such a hole is the table seen through the shoe's opening,
   where the hook goes (a boot's shaft: 2–7 % of its blob). The inside of a shoe, which the
   D435 mostly does not read (a high heel's footbed), is filled. A blob over
   ``max_blob_fraction`` of the image is no shoe (the plane found was a floor under the table,
   say): the UNet's mask is returned unchanged.
4. The mask: where the UNet kept less than ``lost_fraction`` of the blob's area it lost the
   shoe, and the mask is the blob plus the UNet's pixels within ``near_px`` of it; otherwise
   the UNet's own outline is kept, its pixels farther than ``near_px`` from the blob are
   dropped (a distractor it took for shoe) and the blob eroded by ``erode_px`` is added (what
   it missed inside the shoe; the erosion keeps the filter's blur of the outline out).

On 200 held-out scenes (``ptpnet eval … --n 100 --seed 0`` and ``--seed 1``) the UNet's own
mask has IoU 0.902 on the mean (16 scenes under 0.8), the completed one 0.945 (1 under 0.8),
and PtPNet picks 157 of the 200 instead of 148.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.errors import ConfigError, GeometryError
from ptpnet_core.fieldcheck import check_ranged_fields, from_mapping

#: 8-connectivity for the components.
_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class CompletionConfig:
    """Settings of :func:`complete_mask` (the cell's in ``config/segmentation.yaml``, the
    evaluation's in ``config/eval.yaml``; metres and pixels).

    :raises ConfigError: naming the field.
    """

    enabled: bool = field(default=True, metadata={
        "description": "complete the UNet's mask from the depth's blobs above the table "
                       "(false: the UNet's mask as it comes, as the paper)"})
    min_height_m: float = field(default=0.012, metadata={
        "description": "a pixel this far above the table plane or more can be shoe, metres",
        "range": (0.001, 0.2)})
    max_height_m: float = field(default=0.5, metadata={
        "description": "... and at most this far, metres", "range": (0.01, 3.0)})
    smooth_px: int = field(default=5, metadata={
        "description": "box filter width over the depth readings before the heights, pixels",
        "range": (1, 31)})
    min_valid_fraction: float = field(default=0.2, metadata={
        "description": "a pixel gets a height where at least this fraction of its box has a "
                       "depth reading", "range": (0.01, 1.0)})
    plane_points: int = field(default=1000, metadata={
        "description": "depth readings the table plane is fitted to (a seeded random sample)",
        "range": (10, 10**6)})
    plane_iterations: int = field(default=100, metadata={
        "description": "RANSAC hypotheses for the table plane", "range": (1, 10000)})
    plane_threshold_m: float = field(default=0.01, metadata={
        "description": "a reading within this distance of a plane is its inlier, metres",
        "range": (0.0005, 0.1)})
    min_table_fraction: float = field(default=0.3, metadata={
        "description": "fewer of the readings than this on the plane: no table in view, no "
                       "completion", "range": (0.0, 1.0)})
    min_unet_px: int = field(default=5, metadata={
        "description": "a component needs this many of the UNet's mask pixels to be shoe",
        "range": (1, 10**6)})
    component_fraction: float = field(default=1.0, metadata={
        "description": "... and this fraction of the count of the component holding most "
                       "(1: that component only)", "range": (0.0, 1.0)})
    close_px: int = field(default=2, metadata={
        "description": "morphological closing of the shoe's components, pixels",
        "range": (0, 20)})
    table_hole_fraction: float = field(default=0.5, metadata={
        "description": "a hole in the shoe's components is filled unless this fraction of its "
                       "pixels read the table (the table seen through the shoe's opening); "
                       "above 1: every hole is filled", "range": (0.0, 1.01)})
    invalid_grow_px: int = field(default=2, metadata={
        "description": "pixels without a depth reading this close to the shoe join it, pixels",
        "range": (0, 20)})
    lost_fraction: float = field(default=0.6, metadata={
        "description": "a UNet mask smaller than this fraction of the blob lost the shoe: the "
                       "blob's outline replaces it", "range": (0.0, 1.0)})
    max_blob_fraction: float = field(default=0.3, metadata={
        "description": "a shoe blob covering more of the image than this is not a shoe (the "
                       "plane found was not the table): no completion", "range": (0.01, 1.0)})
    near_px: int = field(default=4, metadata={
        "description": "UNet pixels farther than this from the blob are dropped, pixels",
        "range": (0, 50)})
    erode_px: int = field(default=1, metadata={
        "description": "the blob eroded by this much is added to a UNet mask that kept the "
                       "shoe, pixels", "range": (0, 20)})
    seed: int = field(default=0, metadata={
        "description": "seed of the plane fit's sampling (the same frame gives the same mask)",
        "range": (0, 2**31 - 1)})

    def __post_init__(self) -> None:
        check_ranged_fields(self, "completion")
        if self.max_height_m <= self.min_height_m:
            raise ConfigError(f"completion.max_height_m ({self.max_height_m}) must exceed "
                              f"min_height_m ({self.min_height_m})")

    @classmethod
    def from_dict(cls, data: dict | None) -> CompletionConfig:
        """:raises ConfigError: on an unknown key or a bad value."""
        return from_mapping(cls, data, "completion")


@dataclass(frozen=True, eq=False)
class Completion:
    """What :func:`complete_mask` did.

    :param mask: (H, W) bool, the mask to use (the UNet's when not ``applied``).
    :param unet_mask: (H, W) bool, the UNet's own.
    :param applied: whether the depth changed the mask's construction (a blob was found).
    :param replaced: the UNet had lost the shoe and the blob's outline replaced its mask.
    :param plane: (4,) the table plane (n, d) in the camera frame, n·p + d = height; None when
        none was found.
    :param reason: a sentence for the log.
    """

    mask: np.ndarray
    unet_mask: np.ndarray
    applied: bool
    replaced: bool
    plane: np.ndarray | None
    reason: str


def _check_inputs(logits: np.ndarray, depth_m: np.ndarray, K: np.ndarray) -> None:
    if depth_m.ndim != 2 or logits.shape != depth_m.shape:
        raise GeometryError(f"logits {logits.shape} and depth {depth_m.shape} must be one "
                            "(H, W) size")
    if not np.isfinite(logits).all():
        raise GeometryError("mask logits hold NaN or inf")
    _check_K(K)


def _check_K(K: np.ndarray) -> None:
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise GeometryError(f"K must be a finite (3, 3) intrinsic matrix with positive focal "
                            f"lengths, got {K.tolist()}")


def fit_table_plane(points: np.ndarray, config: CompletionConfig,
                    rng: np.random.Generator) -> tuple[np.ndarray, float] | None:
    """RANSAC plane through (P, 3) camera-frame points, refitted to its inliers.

    :returns: ``(n (4,), inlier fraction)`` with n·[p, 1] the signed distance, positive on the
        camera's side; None with fewer than 3 points or no non-degenerate hypothesis.
    """
    if len(points) < 3:
        return None
    triples = points[rng.integers(0, len(points), size=(config.plane_iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    good = norm > 1e-12
    if not good.any():
        return None
    normals = normals[good] / norm[good, None]
    offsets = -np.einsum("ij,ij->i", normals, triples[good, 0])
    inliers = np.abs(points @ normals.T + offsets) < config.plane_threshold_m
    best = int(np.argmax(inliers.sum(axis=0)))
    on_plane = points[inliers[:, best]]
    if len(on_plane) >= 3:
        centre = on_plane.mean(axis=0)
        normal = np.linalg.svd(on_plane - centre, full_matrices=False)[2][2]
        offset = -float(normal @ centre)
    else:
        normal, offset = normals[best], float(offsets[best])
    if offset < 0:  # the camera (the origin) on the positive side: heights grow toward it
        normal, offset = -normal, -offset
    plane = np.append(normal, offset)
    fraction = float(np.mean(np.abs(points @ normal + offset) < config.plane_threshold_m))
    return plane, fraction


# The morphology uses the 8-neighbourhood only, so ``px`` rounds of it are one pass of a
# (2·px + 1)-pixel square, which splits into a row pass and a column pass of ORed shifts: the
# same pixels as scipy's ``binary_dilation`` / ``binary_erosion`` with ``_EIGHT`` and
# ``iterations=px`` (``test_mask_completion`` checks), in a tenth of the time on a frame.

def _any_within(mask: np.ndarray, px: int, axis: int) -> np.ndarray:
    """True where any pixel within ``px`` along ``axis`` is (outside the image: False)."""
    out = mask.copy()
    src, dst = np.moveaxis(mask, axis, 0), np.moveaxis(out, axis, 0)
    for k in range(1, min(px, mask.shape[axis] - 1) + 1):
        dst[k:] |= src[:-k]
        dst[:-k] |= src[k:]
    return out


def _dilate(mask: np.ndarray, px: int) -> np.ndarray:
    mask = np.asarray(mask, dtype=bool)
    return _any_within(_any_within(mask, px, 0), px, 1) if px > 0 else mask


def _erode(mask: np.ndarray, px: int, border_value: bool = True) -> np.ndarray:
    """Erosion by ``px`` rounds; ``border_value`` True: the image border is not an edge of
    the shoe (outside counts as mask)."""
    mask = np.asarray(mask, dtype=bool)
    if px <= 0:
        return mask
    if border_value:
        return ~_dilate(~mask, px)
    outside = np.pad(~mask, px, constant_values=True)
    return ~_dilate(outside, px)[px:-px, px:-px]


def _open(mask: np.ndarray) -> np.ndarray:
    """scipy's ``binary_opening(mask, _EIGHT)``: erosion with the outside empty, dilation."""
    return _dilate(_erode(mask, 1, border_value=False), 1)


def _fill_holes_but_the_table(blob: np.ndarray, height: np.ndarray, valid: np.ndarray,
                              config: CompletionConfig) -> np.ndarray:
    """``blob`` with its holes filled, except those where ``table_hole_fraction`` of the pixels
    read the table (a reading less than ``min_height_m`` above it; ``height`` of the raw
    depth, ``valid`` where there is a reading, all three one crop)."""
    holes = ndimage.binary_fill_holes(blob) & ~blob
    labels, count = ndimage.label(holes, _EIGHT)
    if count == 0:
        return blob
    table = valid & (height < config.min_height_m)
    on_table = ndimage.sum_labels(table, labels, np.arange(count + 1))
    size = np.bincount(labels.ravel(), minlength=count + 1)
    fill = on_table < config.table_hole_fraction * np.maximum(size, 1)
    fill[0] = False
    return blob | fill[labels]


@dataclass(frozen=True, eq=False)
class TableObjects:
    """What stands out of the table in one frame (steps 1–2 of :func:`complete_mask`).

    :param plane: (4,) the table plane (n, d), n·p + d = height; None when none was found.
    :param labels: (H, W) int, 0 = not above the table, k = the k-th 8-connected component.
    :param count: the number of components.
    :param valid: (H, W) bool, the pixels with a depth reading.
    :param reason: why there is no plane (empty when there is one).
    :param slope: (H, W) n·ray of each pixel's ray (z = 1): a depth z there stands
        ``z·slope + d`` above the plane; None without a plane.
    """

    plane: np.ndarray | None
    labels: np.ndarray
    count: int
    valid: np.ndarray
    reason: str = ""
    slope: np.ndarray | None = None


def find_table_objects(depth_m: np.ndarray, K: np.ndarray,
                       config: CompletionConfig) -> TableObjects:
    """The table plane and the components between ``min_height_m`` and ``max_height_m`` above
    it (module docstring, steps 1–2). ``depth_m`` and ``K`` as :func:`complete_mask` takes
    them.

    :raises GeometryError: on a bad K or a depth image that is not (H, W).
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    if depth.ndim != 2:
        raise GeometryError(f"depth must be an (H, W) image, got shape {depth.shape}")
    _check_K(K)
    valid = np.isfinite(depth) & (depth > 0)
    none = np.zeros(depth.shape, dtype=np.int32)
    readings = np.flatnonzero(valid)
    if len(readings) < 3:
        return TableObjects(None, none, 0, valid, "no depth readings")
    height, width = depth.shape
    camera = PinholeCamera.from_K(K, width, height)
    rng = np.random.default_rng(config.seed)
    pick = readings[rng.choice(len(readings), size=min(config.plane_points, len(readings)),
                               replace=False)]
    rows, cols = np.divmod(pick, width)
    points = camera.backproject(np.stack([cols, rows], axis=1), depth.ravel()[pick])
    fitted = fit_table_plane(points, config, rng)
    if fitted is None or fitted[1] < config.min_table_fraction:
        share = 0.0 if fitted is None else fitted[1]
        return TableObjects(None, none, 0, valid,
                            f"no table plane in view ({share:.0%} of the readings on the best "
                            f"plane, {config.min_table_fraction:.0%} needed)")
    plane = fitted[0]

    # Heights above the table from the box-filtered depth.
    box = config.smooth_px
    weight = ndimage.uniform_filter(valid.astype(np.float32), box, mode="constant")
    summed = ndimage.uniform_filter(np.where(valid, depth, 0.0).astype(np.float32), box,
                                    mode="constant")
    known = weight >= config.min_valid_fraction
    z = np.where(known, summed / np.maximum(weight, np.float32(1e-6)), np.float32(0.0))
    u = np.arange(width, dtype=np.float32)
    v = np.arange(height, dtype=np.float32)
    # n·(z·ray) + d with ray = ((u − cx)/fx, (v − cy)/fy, 1).
    slope = (plane[0] * (u[None, :] - camera.cx) / camera.fx
             + plane[1] * (v[:, None] - camera.cy) / camera.fy + plane[2])
    above = z * slope + plane[3]
    candidates = known & (above >= config.min_height_m) & (above <= config.max_height_m)
    candidates = _open(candidates)
    labels, count = ndimage.label(candidates, _EIGHT)
    return TableObjects(plane, labels, int(count), valid, slope=slope)


def complete_mask(logits: np.ndarray, depth_m: np.ndarray, K: np.ndarray,
                  config: CompletionConfig, logit_threshold: float = 0.0,
                  table: TableObjects | None = None) -> Completion:
    """Complete the UNet's mask from the depth (module docstring).

    :param logits: (H, W) the UNet's mask logits at the depth's resolution.
    :param depth_m: (H, W) depth in metres aligned to it; 0, NaN or inf = no reading.
    :param K: (3, 3) intrinsics of the depth image.
    :param logit_threshold: the UNet's mask is ``logits > logit_threshold``.
    :param table: :func:`find_table_objects` of this frame and config when the caller has it
        already (``segment.segment_frame``); None: found here.
    :raises GeometryError: on mismatched sizes, non-finite logits or a bad K.
    """
    logits = np.asarray(logits, dtype=np.float32)
    depth = np.asarray(depth_m, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    _check_inputs(logits, depth, K)
    unet = logits > logit_threshold

    def unchanged(reason: str, plane=None) -> Completion:
        return Completion(unet, unet, False, False, plane, reason)

    if not config.enabled:
        return unchanged("completion disabled")
    if table is None:
        table = find_table_objects(depth, K, config)
    elif table.labels.shape != depth.shape:
        raise GeometryError(f"table objects {table.labels.shape} and depth {depth.shape} must "
                            "be one (H, W) size")
    if table.plane is None:
        return unchanged(table.reason)
    plane, labels, count, valid = table.plane, table.labels, table.count, table.valid
    height, width = depth.shape
    if count == 0:
        return unchanged("nothing stands out of the table", plane)
    votes = np.bincount(labels[unet], minlength=count + 1)[1:]
    top = int(votes.max())
    if top < config.min_unet_px:
        return unchanged(f"the UNet sees no shoe on any of the {count} objects above the "
                         "table", plane)
    keep = np.flatnonzero(votes >= max(config.min_unet_px, config.component_fraction * top)) + 1
    # The morphology runs on the kept components' bounding box, padded by how far it reaches.
    pad = (config.close_px + config.invalid_grow_px + config.near_px + config.erode_px + 2)
    extents = ndimage.find_objects(labels)
    boxes = [extents[k - 1] for k in keep]
    r0 = max(0, min(b[0].start for b in boxes) - pad)
    r1 = min(height, max(b[0].stop for b in boxes) + pad)
    c0 = max(0, min(b[1].start for b in boxes) - pad)
    c1 = min(width, max(b[1].stop for b in boxes) + pad)
    crop = (slice(r0, r1), slice(c0, c1))
    blob = np.isin(labels[crop], keep)
    if config.close_px > 0:
        blob = _erode(_dilate(blob, config.close_px), config.close_px)
    raw_height = depth[crop] * table.slope[crop] + plane[3]
    blob = _fill_holes_but_the_table(blob, raw_height, valid[crop], config)
    blob |= _dilate(blob, config.invalid_grow_px) & ~valid[crop]
    if blob.sum() > config.max_blob_fraction * unet.size:
        return unchanged(f"the object the UNet points at covers {blob.sum() / unet.size:.0%} "
                         f"of the image (more than {config.max_blob_fraction:.0%}): not a shoe "
                         "on the table", plane)
    unet_crop = unet[crop]
    near = _dilate(blob, config.near_px)
    lost = unet.sum() < config.lost_fraction * blob.sum()
    mask = np.zeros_like(unet)
    if lost:
        mask[crop] = blob | (unet_crop & near)
        reason = (f"the UNet kept {unet.sum()} of the shoe's {blob.sum()} pixels above the "
                  "table: the depth's outline used")
    else:
        mask[crop] = (unet_crop & near) | _erode(blob, config.erode_px)
        reason = (f"{int((mask & ~unet).sum())} pixels added, {int((unet & ~mask).sum())} "
                  "dropped by the depth")
    return Completion(mask, unet, True, bool(lost), plane, reason)
