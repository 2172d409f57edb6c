"""The paper's data augmentation (Methods, "Data Augmentation"), plus two options beyond it.

A sample is a dict with ``gray (H, W) uint8``, ``depth_m (H, W) float32`` metres (0 = no
reading), ``mask (H, W) bool``, ``trajectory (N, 4, 4)`` poses of the hook E in the camera frame
C and ``T_camera_shoe (4, 4)``. Augmenting it means re-capturing it from a new camera C' related
to C by the paper's transform

    T_C'C = [[Ry(φ) Rx(θ), (0, 0, Δz)ᵀ], [0, 1]]      (p_C' = R p_C + t)

which applies exactly to the trajectory (``T_C'C · W``), to the shoe pose (``T_C'C · T_C_S``)
and to the depth image (every reading is back-projected through K⁻¹, moved by T_C'C and
re-projected with K into a z-buffer, nearest wins).

The grayscale image is approximated by a scale and a shift, as the paper does. Derived from the
transform above, and where this reads the paper's text:

- Scale. Points at depth z_r after the rotation reach z_r + Δz, so the image of the shoe scales
  by ``s = z_r / (z_r + Δz)`` about the principal point (exactly, for points at that depth);
  z_r is the z of the shoe origin ``R · t_C_S``. The paper writes ``z0 / (z0 − Δz)``, which is
  the same factor for a camera *moved* by Δz toward the shoe; with its matrix (which moves the
  points away by Δz) the consistent sign is the one used here. "About the image centre" is
  read as the principal point (they differ by under a pixel for the D435).
- Shift. ``Rx(θ)`` turns the optical axis (0, 0, 1) to (0, −sin θ, cos θ): the image moves
  *up* by ``i = θ / fov_v · h`` rows. ``Ry(φ)`` turns it to (sin φ, 0, cos φ): the image moves
  *right* by ``j = φ / fov_u · w`` columns. The shift happens at the rotated depth z_r, before
  the translation scales everything about the principal point, so it is scaled too:
  ``u' = cx + s (u − cx + j)``, ``v' = cy + s (v − cy − i)``. (Shifting by the unscaled (i, j)
  after scaling, a literal reading of the text, puts the image up to tens of pixels away from
  where the re-projected depth lands at the larger |Δz|.)
- Crop or pad symmetrically: the map is resampled onto the original H × W grid; pixels with
  no source become 0 (black gray, no depth, not shoe).
- ``image_model: homography`` (an option; ``paper`` is the default) replaces the shift by the
  rotation's exact image ``K R K⁻¹`` before the same scale. Against rendering the shoe from C'
  directly (320×240, default ranges), the paper's map reaches a median mask IoU of about
  0.80–0.88, the homography 0.91–0.95: the residual of both is the z-translation's
  foreshortening of a deep shoe, which no image-plane map can reproduce.

Depth: the forward warp splats every reading as a 3 × 3 grid of sub-pixel samples at its depth
(``SPLAT_SUBSAMPLES``), so magnification opens no holes and the identity is exact; holes the
sensor left stay holes. Against a direct render from C' the median depth error on the shoe is
under 2 mm from a noise-free input, about 2–2.5 mm with the D435 noise in the input.

The mask follows the depth re-projection, not the gray map: it is the part of the geometry the
labels are exact for, and masking the depth with it keeps table depth out of the shoe. Mask
pixels without a reading are carried at the depth of the nearest mask pixel that has one, and
enclosed holes that open where the shoe's own surfaces part (their pixels map back onto the
source mask) are filled. What no single view can give is parallax: shoe sides the new camera
would newly see are missing, so against the silhouette of the shoe's point cloud the mask's IoU
is typically 0.96–0.98 and falls to about 0.91 for the largest off-axis Δz (320×240, five
families, 32 draws each).

Bounds: θ, φ and Δz are drawn uniformly from the configured ranges; a draw is rejected and
redrawn (at most ``max_attempts`` times) unless the gray-mapped corners of the mask's bounding
box and every re-projected shoe depth point stay ``margin_px`` inside the image and the shoe
origin's depth stays in ``[z_min_m, z_max_m]`` (the paper's working band, about 0.4–1.0 m).
When no draw is accepted the sample is returned unchanged (``AugmentInfo.accepted`` says so).

Beyond the paper (off by default): segmentation noise on the mask (random erosion or dilation,
smooth boundary jitter, missing blobs: the paper's named failure mode of its UNet), and rolled
shoes, which need re-rendering and are therefore made by dataset generation with
``rolled_pose`` and ``roll_trajectory`` below.

All functions are pure: they never modify their input arrays.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numba
import numpy as np
import yaml

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.errors import ConfigError, GeometryError
from ptpnet_core.se3 import make_transform, rot_x, rot_y

IMAGE_MODELS = ("paper", "homography")
SAMPLE_KEYS = ("gray", "depth_m", "mask", "trajectory", "T_camera_shoe")
# Samples per pixel side when a depth reading is forward-warped: at 3 the samples lie 1/3 px
# apart, so no gap opens below a local magnification of 3 (the bounds keep it under about 2),
# and at the identity every sample rounds back into its own pixel.
SPLAT_SUBSAMPLES = 3
# Warped samples within this fraction of a pixel's nearest depth count as the same surface
# (6 mm at 0.6 m, above the D435's noise there, below the gaps between surfaces it resolves).
_SAME_SURFACE = 0.01


def _number(section: str, name: str, value, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or not low <= value <= high:
        raise ConfigError(f"augment.{section}.{name} must be a number in [{low}, {high}], "
                          f"got {value!r}")
    return float(value)


def _integer(section: str, name: str, value, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ConfigError(f"augment.{section}.{name} must be an integer in [{low}, {high}], "
                          f"got {value!r}")
    return int(value)


def _flag(section: str, value) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"augment.{section}.enabled must be true or false, got {value!r}")
    return value


def _from_mapping(cls, section: str, data):
    if data is None:
        return cls()
    if not isinstance(data, dict):
        raise ConfigError(f"augment.{section} must be a mapping, got {type(data).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"augment.{section} has unknown keys {unknown}; expected some of "
                          f"{sorted(known)}")
    return cls(**data)


@dataclass(frozen=True)
class ViewAugmentConfig:
    """The paper's camera re-capture: ranges of θ (about the camera's x), φ (about its y), Δz.

    :param enabled: apply it.
    :param max_theta_deg: θ is drawn uniformly in ±this, degrees.
    :param max_phi_deg: φ is drawn uniformly in ±this, degrees.
    :param dz_min_m: smallest Δz (negative: the shoe comes closer), metres.
    :param dz_max_m: largest Δz, metres.
    :param z_min_m: nearest accepted depth of the shoe origin after augmenting, metres.
    :param z_max_m: farthest accepted depth of the shoe origin, metres.
    :param margin_px: the shoe must stay this many pixels inside the image border; negative
        lets it leave the image by up to that much (for the segmenter, which meets shoes cut
        by the border in the cell; PtPNet's paper-faithful runs keep it positive).
    :param max_attempts: draws tried before giving up and returning the sample unchanged.
    :param image_model: how the gray image and mask follow: ``paper`` (scale and shift) or
        ``homography`` (the rotation's exact image, then the scale).
    :raises ConfigError: naming the field that is out of range.
    """

    enabled: bool = True
    max_theta_deg: float = 15.0
    max_phi_deg: float = 20.0
    dz_min_m: float = -0.2
    dz_max_m: float = 0.4
    z_min_m: float = 0.4
    z_max_m: float = 1.0
    margin_px: float = 2.0
    max_attempts: int = 20
    image_model: str = "paper"

    def __post_init__(self) -> None:
        s = "view"
        if self.image_model not in IMAGE_MODELS:
            raise ConfigError(f"augment.view.image_model must be one of {IMAGE_MODELS}, got "
                              f"{self.image_model!r}")
        object.__setattr__(self, "enabled", _flag(s, self.enabled))
        for name in ("max_theta_deg", "max_phi_deg"):
            object.__setattr__(self, name, _number(s, name, getattr(self, name), 0.0, 45.0))
        object.__setattr__(self, "dz_min_m", _number(s, "dz_min_m", self.dz_min_m, -1.0, 0.0))
        object.__setattr__(self, "dz_max_m", _number(s, "dz_max_m", self.dz_max_m, 0.0, 2.0))
        object.__setattr__(self, "z_min_m", _number(s, "z_min_m", self.z_min_m, 0.05, 5.0))
        object.__setattr__(self, "z_max_m", _number(s, "z_max_m", self.z_max_m, 0.05, 5.0))
        if self.z_max_m <= self.z_min_m:
            raise ConfigError(f"augment.view.z_max_m ({self.z_max_m}) must exceed z_min_m "
                              f"({self.z_min_m})")
        object.__setattr__(self, "margin_px",
                           _number(s, "margin_px", self.margin_px, -100.0, 100.0))
        object.__setattr__(self, "max_attempts",
                           _integer(s, "max_attempts", self.max_attempts, 1, 10_000))


@dataclass(frozen=True)
class SegmentationNoiseConfig:
    """Mask corruption imitating a segmenter's errors (not in the paper; off by default).

    :param enabled: apply it.
    :param morph_prob: probability of one random erosion or dilation.
    :param max_morph_px: its radius is drawn from 1 … this, pixels.
    :param jitter_prob: probability of smooth boundary jitter.
    :param jitter_px: largest boundary displacement of the jitter, pixels.
    :param jitter_scale_px: spatial wavelength of the jitter along the boundary, pixels.
    :param blob_prob: probability of cutting missing blobs out of the mask.
    :param max_blobs: 1 … this many blobs are cut.
    :param blob_radius_px: (min, max) radius of a blob, pixels.
    :raises ConfigError: naming the field that is out of range.
    """

    enabled: bool = False
    morph_prob: float = 0.5
    max_morph_px: int = 3
    jitter_prob: float = 0.5
    jitter_px: float = 3.0
    jitter_scale_px: float = 12.0
    blob_prob: float = 0.3
    max_blobs: int = 3
    blob_radius_px: tuple[float, float] = (2.0, 8.0)

    def __post_init__(self) -> None:
        s = "segmentation"
        object.__setattr__(self, "enabled", _flag(s, self.enabled))
        for name in ("morph_prob", "jitter_prob", "blob_prob"):
            object.__setattr__(self, name, _number(s, name, getattr(self, name), 0.0, 1.0))
        object.__setattr__(self, "max_morph_px",
                           _integer(s, "max_morph_px", self.max_morph_px, 1, 50))
        object.__setattr__(self, "jitter_px", _number(s, "jitter_px", self.jitter_px, 0.0, 50.0))
        object.__setattr__(self, "jitter_scale_px",
                           _number(s, "jitter_scale_px", self.jitter_scale_px, 1.0, 500.0))
        object.__setattr__(self, "max_blobs", _integer(s, "max_blobs", self.max_blobs, 1, 100))
        radius = tuple(self.blob_radius_px) if isinstance(self.blob_radius_px, (list, tuple)) \
            else ()
        if len(radius) != 2:
            raise ConfigError(f"augment.segmentation.blob_radius_px must be [min, max], got "
                              f"{self.blob_radius_px!r}")
        low = _number(s, "blob_radius_px[0]", radius[0], 0.5, 200.0)
        high = _number(s, "blob_radius_px[1]", radius[1], low, 200.0)
        object.__setattr__(self, "blob_radius_px", (low, high))


@dataclass(frozen=True)
class AugmentConfig:
    """What ``augment_sample`` does (defaults in ``config/augment.yaml``).

    :param view: the paper's camera re-capture.
    :param segmentation: mask corruption (beyond the paper).
    """

    view: ViewAugmentConfig = ViewAugmentConfig()
    segmentation: SegmentationNoiseConfig = SegmentationNoiseConfig()

    @property
    def enabled(self) -> bool:
        return self.view.enabled or self.segmentation.enabled

    @classmethod
    def disabled(cls) -> AugmentConfig:
        """No augmentation at all."""
        return cls(ViewAugmentConfig(enabled=False), SegmentationNoiseConfig(enabled=False))

    @classmethod
    def from_dict(cls, data: dict) -> AugmentConfig:
        """:raises ConfigError: on unknown sections or keys, or bad values."""
        if not isinstance(data, dict):
            raise ConfigError(f"augment config must be a mapping, got {type(data).__name__}")
        unknown = sorted(set(data) - {"view", "segmentation"})
        if unknown:
            raise ConfigError(f"augment config has unknown sections {unknown}; expected view, "
                              "segmentation")
        return cls(_from_mapping(ViewAugmentConfig, "view", data.get("view")),
                   _from_mapping(SegmentationNoiseConfig, "segmentation",
                                 data.get("segmentation")))

    @classmethod
    def from_yaml(cls, path: str | Path | None = None) -> AugmentConfig:
        """Load ``path`` (default ``config/augment.yaml``).

        :raises ConfigError: if the file is missing, not YAML, or holds a bad value.
        """
        if path is None:
            from ptpnet_core.paths import config_dir

            path = config_dir() / "augment.yaml"
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text())
        except OSError as exc:
            raise ConfigError(f"cannot read augment config {path}: {exc}") from exc
        except yaml.YAMLError as exc:
            raise ConfigError(f"augment config {path} is not valid YAML: {exc}") from exc
        return cls.from_dict(data or {})

    def to_dict(self) -> dict:
        data = asdict(self)
        data["segmentation"]["blob_radius_px"] = list(self.segmentation.blob_radius_px)
        return data


@dataclass(frozen=True)
class ViewParams:
    """One draw of the paper's re-capture: θ about C's x, φ about C's y (radians), Δz metres."""

    theta: float = 0.0
    phi: float = 0.0
    dz: float = 0.0

    @property
    def T_cprime_camera(self) -> np.ndarray:
        """(4, 4) T_C'C = [Ry(φ)·Rx(θ), (0, 0, Δz)]."""
        return make_transform(rot_y(self.phi) @ rot_x(self.theta), [0.0, 0.0, self.dz])


@dataclass(frozen=True)
class AugmentInfo:
    """What ``augment_sample`` did.

    :param params: the re-capture applied (zeros when none).
    :param accepted: False when the view augmentation was on but no draw kept the shoe in view.
    :param attempts: draws tried.
    :param mask_noise: whether segmentation noise was applied.
    """

    params: ViewParams
    accepted: bool
    attempts: int
    mask_noise: bool


# ---------------------------------------------------------------------------------------------
# The re-capture


def image_map(camera: PinholeCamera, params: ViewParams, T_camera_shoe: np.ndarray,
              model: str = "paper") -> np.ndarray:
    """(3, 3) pixel map of the gray image and mask, ``[u', v', 1] ~ M · [u, v, 1]`` (module
    docstring): ``paper`` is the scale-and-shift (an affine map), ``homography`` replaces the
    shift by the rotation's exact image ``K R K⁻¹``, then scales the same way.

    :raises GeometryError: if the shoe origin ends up at or behind the new camera plane.
    :raises ConfigError: for an unknown model.
    """
    if model not in IMAGE_MODELS:
        raise ConfigError(f"image model must be one of {IMAGE_MODELS}, got {model!r}")
    R = params.T_cprime_camera[:3, :3]
    z_rotated = float(R[2] @ np.asarray(T_camera_shoe, dtype=np.float64)[:3, 3])
    z_new = z_rotated + params.dz
    if z_rotated <= 0 or z_new <= 0:
        raise GeometryError(f"the shoe origin would sit at depth {z_new:.3f} m (rotated "
                            f"{z_rotated:.3f} m); the augmentation needs it in front of the "
                            "camera")
    s = z_rotated / z_new
    scale = np.array([[s, 0.0, camera.cx * (1 - s)], [0.0, s, camera.cy * (1 - s)],
                      [0.0, 0.0, 1.0]])
    if model == "paper":
        i = params.theta / camera.fov_v * camera.height
        j = params.phi / camera.fov_u * camera.width
        rotation = np.array([[1.0, 0.0, j], [0.0, 1.0, -i], [0.0, 0.0, 1.0]])
    else:
        K = camera.K
        rotation = K @ R @ np.linalg.inv(K)
        rotation /= rotation[2, 2]
    return scale @ rotation


def _apply_map(M: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w = M[2, 0] * u + M[2, 1] * v + M[2, 2]
    return ((M[0, 0] * u + M[0, 1] * v + M[0, 2]) / w, (M[1, 0] * u + M[1, 1] * v + M[1, 2]) / w)


def warp_image(image: np.ndarray, pixel_map: np.ndarray, nearest: bool = False) -> np.ndarray:
    """``image`` resampled through the (3, 3) ``pixel_map`` onto the same H × W grid (crop or
    pad symmetrically about the principal point), 0 where nothing maps.

    :param nearest: nearest-neighbour (masks) instead of bilinear (gray) interpolation.
    """
    import cv2

    image = np.asarray(image)
    height, width = image.shape[:2]
    src = image.astype(np.uint8) if image.dtype == bool else image
    M = np.asarray(pixel_map, dtype=np.float64)
    flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    if np.allclose(M[2], [0.0, 0.0, 1.0], rtol=0.0, atol=1e-15):
        out = cv2.warpAffine(src, M[:2], (width, height), flags=flags,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    else:
        out = cv2.warpPerspective(src, M, (width, height), flags=flags,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.astype(bool) if image.dtype == bool else out


@numba.njit(cache=True, nogil=True)
def _splat(depth, R, t, fx, fy, cx, cy, sub, same_surface, zbuf):
    """Forward-warp every pixel with depth > 0 as a ``sub × sub`` grid of samples at its depth,
    moved by (R, t) and re-projected, into ``zbuf`` (inf = nothing). First pass: the nearest
    depth per pixel. Second pass: among the samples within ``same_surface`` (a fraction) of it,
    the one landing closest to the pixel centre wins, so that a surface is read where the pixel
    centre sees it rather than at its nearest sample (which would bias slanted surfaces)."""
    height, width = depth.shape
    out_h, out_w = zbuf.shape
    best = np.full((out_h, out_w), np.inf)
    nearest = np.full((out_h, out_w), np.inf)
    for stage in range(2):
        for r in range(height):
            for c in range(width):
                z = depth[r, c]
                if z <= 0.0:
                    continue
                for i in range(sub):
                    y = (r + (i + 0.5) / sub - 0.5 - cy) / fy * z
                    for j in range(sub):
                        x = (c + (j + 0.5) / sub - 0.5 - cx) / fx * z
                        zn = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]
                        if zn <= 0.0:
                            continue
                        un = fx * (R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]) / zn + cx
                        vn = fy * (R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]) / zn + cy
                        cn = math.floor(un + 0.5)
                        rn = math.floor(vn + 0.5)
                        if not (0 <= rn < out_h and 0 <= cn < out_w):
                            continue
                        if stage == 0:
                            nearest[rn, cn] = min(nearest[rn, cn], zn)
                        elif zn <= nearest[rn, cn] * (1.0 + same_surface):
                            d2 = (un - cn) ** 2 + (vn - rn) ** 2
                            if d2 < best[rn, cn]:
                                best[rn, cn] = d2
                                zbuf[rn, cn] = zn


def _forward_warp(depth: np.ndarray, camera: PinholeCamera, T: np.ndarray) -> np.ndarray:
    zbuf = np.full((camera.height, camera.width), np.inf)
    _splat(np.ascontiguousarray(depth, dtype=np.float64),
           np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]),
           camera.fx, camera.fy, camera.cx, camera.cy, SPLAT_SUBSAMPLES, _SAME_SURFACE, zbuf)
    return zbuf


def reproject_depth(depth_m: np.ndarray, camera: PinholeCamera,
                    T_cprime_camera: np.ndarray) -> np.ndarray:
    """The depth image seen from C': every reading back-projected (K⁻¹), moved by T_C'C and
    re-projected (K) into a z-buffer, each reading splatted as a ``SPLAT_SUBSAMPLES``² grid of
    sub-pixel samples so that magnification leaves no holes; the nearest surface wins, and on
    it the sample nearest the pixel centre.

    :param depth_m: (H, W) float metres in C, 0 = no reading.
    :returns: (H, W) float32 metres in C', 0 = no reading.
    :raises CameraError: if the image does not fit the camera.
    """
    camera.check_image(depth_m, "depth image")
    depth = np.asarray(depth_m, dtype=np.float64)
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0)
    zbuf = _forward_warp(depth, camera, np.asarray(T_cprime_camera, dtype=np.float64))
    return np.where(np.isfinite(zbuf), zbuf, 0.0).astype(np.float32)


def reproject_mask(mask: np.ndarray, depth_m: np.ndarray, camera: PinholeCamera,
                   T_cprime_camera: np.ndarray) -> np.ndarray | None:
    """The mask seen from C', carried through the depth re-projection: every mask pixel, at its
    depth reading or, without one, at the reading of the nearest mask pixel that has one, is
    splatted like ``reproject_depth``. A pixel of the result is True where a shoe sample lands.

    :returns: (H, W) bool, or None when no mask pixel has a reading (nothing to carry it).
    """
    import scipy.ndimage

    mask = np.asarray(mask, dtype=bool)
    depth = np.asarray(depth_m, dtype=np.float64)
    readings = mask & np.isfinite(depth) & (depth > 0)
    if not readings.any():
        return None
    _, (near_r, near_c) = scipy.ndimage.distance_transform_edt(~readings, return_indices=True)
    carried = np.where(mask, depth[near_r, near_c], 0.0)
    zbuf = _forward_warp(carried, camera, np.asarray(T_cprime_camera, dtype=np.float64))
    return np.isfinite(zbuf)


def _fill_new_holes(mask: np.ndarray, source_mask: np.ndarray,
                    pixel_map: np.ndarray) -> np.ndarray:
    """``mask`` with every enclosed hole filled that the source mask did not have: a hole whose
    pixels map back (through the inverse gray map) mostly onto source mask pixels opened where
    the shoe's own surfaces parted (depth readings missing at the rim of an opening, carried at
    one side's depth), not where the table shows through the shoe."""
    import scipy.ndimage

    holes = scipy.ndimage.binary_fill_holes(mask) & ~mask
    if not holes.any():
        return mask
    labels, count = scipy.ndimage.label(holes)
    rows, cols = np.nonzero(holes)
    u, v = _apply_map(np.linalg.inv(pixel_map), cols.astype(np.float64), rows.astype(np.float64))
    height, width = mask.shape
    src_u = np.clip(np.rint(u).astype(np.int64), 0, width - 1)
    src_v = np.clip(np.rint(v).astype(np.int64), 0, height - 1)
    ids = labels[rows, cols]
    on_shoe = np.bincount(ids, weights=source_mask[src_v, src_u], minlength=count + 1)
    size = np.bincount(ids, minlength=count + 1)
    fill = on_shoe >= 0.5 * np.maximum(size, 1)
    fill[0] = False
    return mask | fill[labels]


def apply_view(sample: dict, camera: PinholeCamera, params: ViewParams,
               model: str = "paper") -> dict:
    """``sample`` re-captured from C' (module docstring) with the gray image mapped by
    ``model``; keys other than ``SAMPLE_KEYS`` are copied unchanged. The identity
    ``ViewParams()`` returns equal arrays.

    :raises GeometryError: if the shoe origin would end up behind the camera.
    """
    T = params.T_cprime_camera
    T_camera_shoe = np.asarray(sample["T_camera_shoe"])
    pixel_map = image_map(camera, params, T_camera_shoe, model)
    trajectory = np.asarray(sample["trajectory"])
    out = dict(sample)
    out["gray"] = warp_image(sample["gray"], pixel_map)
    source_mask = np.asarray(sample["mask"], dtype=bool)
    mask = reproject_mask(source_mask, sample["depth_m"], camera, T)
    out["mask"] = (warp_image(source_mask, pixel_map, nearest=True) if mask is None
                   else _fill_new_holes(mask, source_mask, pixel_map))
    out["depth_m"] = reproject_depth(sample["depth_m"], camera, T)
    out["trajectory"] = (T @ trajectory.astype(np.float64)).astype(trajectory.dtype)
    out["T_camera_shoe"] = (T @ T_camera_shoe.astype(np.float64)).astype(T_camera_shoe.dtype)
    return out


def view_in_bounds(sample: dict, camera: PinholeCamera, params: ViewParams,
                   config: ViewAugmentConfig) -> bool:
    """Whether ``params`` keeps the shoe in view: the shoe origin's new depth within
    ``[z_min_m, z_max_m]``, and the mapped corners of the mask's bounding box and every
    re-projected shoe depth point ``margin_px`` inside the image."""
    T = params.T_cprime_camera
    T_camera_shoe = np.asarray(sample["T_camera_shoe"], dtype=np.float64)
    z_new = float(T[2, :3] @ T_camera_shoe[:3, 3] + T[2, 3])
    if not config.z_min_m <= z_new <= config.z_max_m:
        return False
    try:
        pixel_map = image_map(camera, params, T_camera_shoe, config.image_model)
    except GeometryError:
        return False
    lo = config.margin_px
    hi_u, hi_v = camera.width - 1 - config.margin_px, camera.height - 1 - config.margin_px
    rows, cols = np.nonzero(np.asarray(sample["mask"], dtype=bool))
    if not len(rows):
        return True
    # Pixel footprints, so that the box covers the whole of each edge pixel.
    box_u = np.array([cols.min() - 0.5, cols.max() + 0.5, cols.max() + 0.5, cols.min() - 0.5])
    box_v = np.array([rows.min() - 0.5, rows.min() - 0.5, rows.max() + 0.5, rows.max() + 0.5])
    if np.linalg.det(pixel_map) <= 0 or (pixel_map[2, :2] @ np.stack([box_u, box_v])
                                         + pixel_map[2, 2] <= 0).any():
        return False
    u, v = _apply_map(pixel_map, box_u, box_v)
    if u.min() < lo or u.max() > hi_u or v.min() < lo or v.max() > hi_v:
        return False
    depth = np.asarray(sample["depth_m"], dtype=np.float64)[rows, cols]
    ok = depth > 0
    if ok.any():
        points = camera.backproject(np.stack([cols[ok], rows[ok]], axis=1), depth[ok])
        uv, z = camera.project(points @ T[:3, :3].T + T[:3, 3])
        if (z <= 0).any() or uv[:, 0].min() < lo or uv[:, 0].max() > hi_u \
                or uv[:, 1].min() < lo or uv[:, 1].max() > hi_v:
            return False
    return True


def draw_view_params(rng: np.random.Generator, config: ViewAugmentConfig) -> ViewParams:
    """One uniform draw of (θ, φ, Δz) from the configured ranges."""
    return ViewParams(theta=float(rng.uniform(-1, 1) * math.radians(config.max_theta_deg)),
                      phi=float(rng.uniform(-1, 1) * math.radians(config.max_phi_deg)),
                      dz=float(rng.uniform(config.dz_min_m, config.dz_max_m)))


# ---------------------------------------------------------------------------------------------
# Segmentation noise


def _disc(radius: int) -> np.ndarray:
    import cv2

    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def segmentation_noise(mask: np.ndarray, config: SegmentationNoiseConfig,
                       rng: np.random.Generator) -> np.ndarray:
    """A corrupted copy of ``mask (H, W) bool``: with their probabilities, one erosion or
    dilation by a disc of 1 … ``max_morph_px``; the boundary moved by a smooth random field of
    up to ±``jitter_px`` (the signed distance to the boundary plus a band-limited noise is
    re-thresholded); 1 … ``max_blobs`` discs cut out around random mask pixels."""
    import cv2

    out = np.asarray(mask, dtype=bool).copy()
    height, width = out.shape
    if rng.random() < config.morph_prob:
        kernel = _disc(int(rng.integers(1, config.max_morph_px + 1)))
        op = cv2.erode if rng.random() < 0.5 else cv2.dilate
        out = op(out.astype(np.uint8), kernel).astype(bool)
    if rng.random() < config.jitter_prob and out.any() and config.jitter_px > 0:
        inside = cv2.distanceTransform(out.astype(np.uint8), cv2.DIST_L2, 3)
        outside = cv2.distanceTransform((~out).astype(np.uint8), cv2.DIST_L2, 3)
        signed = inside - outside
        coarse = (max(2, round(height / config.jitter_scale_px) + 1),
                  max(2, round(width / config.jitter_scale_px) + 1))
        field = rng.uniform(-1.0, 1.0, coarse).astype(np.float32)
        field = cv2.resize(field, (width, height), interpolation=cv2.INTER_CUBIC)
        field = np.clip(field, -1.0, 1.0) * config.jitter_px
        out = signed + field > 0.5
    if rng.random() < config.blob_prob and out.any():
        rows, cols = np.nonzero(out)
        canvas = out.astype(np.uint8)
        for _ in range(int(rng.integers(1, config.max_blobs + 1))):
            k = int(rng.integers(len(rows)))
            radius = round(rng.uniform(*config.blob_radius_px))
            cv2.circle(canvas, (int(cols[k]), int(rows[k])), radius, 0, thickness=-1)
        out = canvas.astype(bool)
    return out


# ---------------------------------------------------------------------------------------------
# The whole augmentation


def _check_sample(sample: dict, camera: PinholeCamera) -> None:
    missing = [k for k in SAMPLE_KEYS if k not in sample]
    if missing:
        raise GeometryError(f"sample lacks {', '.join(missing)}; expected keys {SAMPLE_KEYS}")
    for key in ("gray", "depth_m", "mask"):
        camera.check_image(sample[key], key)
    trajectory = np.asarray(sample["trajectory"])
    if trajectory.ndim != 3 or trajectory.shape[1:] != (4, 4):
        raise GeometryError(f"sample trajectory must be (N, 4, 4), got {trajectory.shape}")
    if np.shape(sample["T_camera_shoe"]) != (4, 4):
        raise GeometryError(f"sample T_camera_shoe must be (4, 4), got "
                            f"{np.shape(sample['T_camera_shoe'])}")


def augment_sample(sample: dict, camera: PinholeCamera, config: AugmentConfig,
                   rng: np.random.Generator) -> tuple[dict, AugmentInfo]:
    """Augment one sample (module docstring): the paper's re-capture with bounded rejection,
    then segmentation noise on the mask, each as configured.

    :param sample: the ``SAMPLE_KEYS`` arrays (other keys are copied through).
    :param camera: the intrinsics of the sample's images.
    :returns: a new sample (the input is not modified) and what was done.
    :raises CameraError: if an image does not fit the camera.
    :raises GeometryError: if a key is missing or a pose has the wrong shape.
    """
    _check_sample(sample, camera)
    out = dict(sample)
    params, accepted, attempts = ViewParams(), True, 0
    if config.view.enabled:
        accepted = False
        for attempts in range(1, config.view.max_attempts + 1):  # noqa: B007 (reported)
            candidate = draw_view_params(rng, config.view)
            if view_in_bounds(sample, camera, candidate, config.view):
                params, accepted = candidate, True
                break
        if accepted:
            out = apply_view(sample, camera, params, config.view.image_model)
    noisy = config.segmentation.enabled
    if noisy:
        out["mask"] = segmentation_noise(out["mask"], config.segmentation, rng)
    return out, AugmentInfo(params, accepted, attempts, noisy)


# ---------------------------------------------------------------------------------------------
# Rolled shoes (used by dataset generation, which re-renders them)


def rolled_pose(points_S: np.ndarray, roll: float) -> np.ndarray:
    """(4, 4) T_table_shoe of the shoe rolled by ``roll`` radians about its heel→toe axis (S's
    x) and lowered or raised so that its lowest point touches the table plane z = 0.

    :param points_S: (N, 3) points of the shoe's surface in S (mesh vertices or its cloud).
    :raises GeometryError: on an empty or malformed point set.
    """
    points = np.asarray(points_S, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise GeometryError(f"rolled_pose needs (N, 3) points with N > 0, got {points.shape}")
    R = rot_x(float(roll))
    return make_transform(R, [0.0, 0.0, -float((points @ R[2]).min())])


def roll_trajectory(waypoints_S: np.ndarray, T_table_shoe: np.ndarray,
                    lift_height_m: float) -> np.ndarray:
    """(N, 4, 4) waypoints in the table frame for a shoe at ``T_table_shoe``: the approach
    (waypoints 1 … N−1, the last of them the goal) rotated with the shoe, the lift (waypoint N)
    the goal pose moved ``lift_height_m`` straight up in the table frame (not along S's z).

    :raises GeometryError: on fewer than 2 waypoints or a bad shape.
    """
    W = np.asarray(waypoints_S, dtype=np.float64)
    if W.ndim != 3 or W.shape[1:] != (4, 4) or len(W) < 2:
        raise GeometryError(f"waypoints_S must be (N >= 2, 4, 4), got {W.shape}")
    out = np.asarray(T_table_shoe, dtype=np.float64) @ W
    out[-1] = out[-2]
    out[-1, 2, 3] += lift_height_m
    return out
