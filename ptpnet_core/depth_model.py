"""Intel RealSense D435 depth error model, applied to a noise-free rendered depth image.

Why σ grows as z² and shrinks with image width: a stereo camera measures disparity
``d = f_px · B / z`` and its matcher resolves disparity to a fixed sub-pixel step ``s``
(≈ 0.08 px for the D435), so the depth RMS error is ``σ(z) = z² · s / (f_px · B)``. The focal
length in pixels is proportional to the image width (``f_px = width / (2 tan(HFOV/2))``), hence
at a fixed field of view ``σ ∝ z² / width``. Intel's figure for the D435 at 848 px (HFOV 87°,
f_px ≈ 447, B = 50 mm) is ``1 m² · 0.08 / (447 px · 0.05 m) ≈ 3.6 mm`` at 1 m; at 640 px the
disparity grid is 848/640 times coarser, ≈ 4.8 mm. The model adds Gaussian noise of that σ in
depth (the first-order image of disparity noise), then rounds to the Z16 unit of 1 mm.

Pixels the D435 reports as 0 (no reading): outside ``[min_range_m, max_range_m]``; where the
surface is seen at more than ``max_incidence_deg`` from its normal (too little texture survives
the foreshortening for the matcher); at depth discontinuities, where one imager sees a surface
the other cannot (a band ``edge_width_px`` wide either side of the jump); and a small fraction
of random dropouts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

import numba
import numpy as np
import yaml

from ptpnet_core.errors import CameraError, ConfigError


@dataclass(frozen=True)
class DepthNoiseModel:
    """The D435 depth error model; defaults live in the ``depth_noise`` block of
    ``config/camera.yaml``.

    :param sigma_1m_m: depth RMS error at 1 m for an image ``reference_width_px`` wide, metres.
    :param reference_width_px: image width for which ``sigma_1m_m`` holds (848 for the D435).
    :param quantisation_m: depth unit of the output (Z16 millimetres: 0.001 m); 0 = none.
    :param min_range_m: nearest depth reported (closer pixels read 0), metres.
    :param max_range_m: farthest depth reported, metres.
    :param max_incidence_deg: largest angle between the viewing ray and the surface normal that
        still gives a reading, degrees.
    :param edge_jump_fraction: neighbouring depths that differ by more than this fraction of the
        nearer one form a discontinuity.
    :param edge_width_px: pixels invalidated either side of a discontinuity (>= 1).
    :param dropout_prob: probability that any other valid pixel reads 0.
    :raises ConfigError: naming the field that is out of range.
    """

    sigma_1m_m: float = 0.0036
    reference_width_px: int = 848
    quantisation_m: float = 0.001
    min_range_m: float = 0.11
    max_range_m: float = 3.0
    max_incidence_deg: float = 80.0
    edge_jump_fraction: float = 0.03
    edge_width_px: int = 1
    dropout_prob: float = 0.002

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"depth_noise.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ConfigError(f"depth_noise.{f.name} must be finite, got {value!r}")
        checks = [
            ("sigma_1m_m", self.sigma_1m_m >= 0, ">= 0"),
            ("reference_width_px", self.reference_width_px >= 1
             and int(self.reference_width_px) == self.reference_width_px, "a positive integer"),
            ("quantisation_m", 0 <= self.quantisation_m <= 0.1, "in [0, 0.1]"),
            ("min_range_m", self.min_range_m >= 0, ">= 0"),
            ("max_range_m", self.max_range_m > self.min_range_m, "> min_range_m"),
            ("max_incidence_deg", 0 < self.max_incidence_deg <= 90, "in (0, 90]"),
            ("edge_jump_fraction", self.edge_jump_fraction > 0, "> 0"),
            ("edge_width_px", self.edge_width_px >= 1
             and int(self.edge_width_px) == self.edge_width_px, "an integer >= 1"),
            ("dropout_prob", 0 <= self.dropout_prob < 1, "in [0, 1)"),
        ]
        for name, ok, expected in checks:
            if not ok:
                raise ConfigError(f"depth_noise.{name} must be {expected}, got "
                                  f"{getattr(self, name)!r}")
        object.__setattr__(self, "reference_width_px", int(self.reference_width_px))
        object.__setattr__(self, "edge_width_px", int(self.edge_width_px))

    @classmethod
    def from_dict(cls, data: dict) -> DepthNoiseModel:
        """Build from a mapping of field names (missing fields keep their defaults).

        :raises ConfigError: on unknown keys or bad values.
        """
        if not isinstance(data, dict):
            raise ConfigError(f"depth_noise must be a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"depth_noise has unknown keys {unknown}; expected some of "
                              f"{sorted(known)}")
        return cls(**data)

    @classmethod
    def from_yaml(cls, path: str | Path | None = None) -> DepthNoiseModel:
        """Load the ``depth_noise`` block of ``path`` (default ``config/camera.yaml``).

        :raises ConfigError: if the file or the block is missing or a value is bad.
        """
        if path is None:
            from ptpnet_core.paths import config_dir

            path = config_dir() / "camera.yaml"
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"camera file {path} does not exist")
        with path.open() as f:
            data = yaml.safe_load(f) or {}
        if "depth_noise" not in data:
            raise ConfigError(f"{path} has no depth_noise block")
        return cls.from_dict(data["depth_noise"])

    def sigma(self, z_m: np.ndarray | float, width_px: int) -> np.ndarray | float:
        """Depth RMS error in metres at depth ``z_m`` (metres) for an image ``width_px`` wide."""
        return self.sigma_1m_m * (self.reference_width_px / width_px) * np.square(z_m)

    def apply(self, depth_clean_m: np.ndarray, cos_incidence: np.ndarray,
              rng: np.random.Generator) -> np.ndarray:
        """The D435 reading of a noise-free depth image.

        :param depth_clean_m: (H, W) float depth in metres along the optical axis, 0 = nothing.
        :param cos_incidence: (H, W) float |cos| of the angle between each pixel's viewing ray
            and the surface normal there (1 = seen head-on).
        :param rng: source of the noise and dropouts.
        :returns: (H, W) float32 metres, quantised, 0 where the sensor gives no reading.
        :raises CameraError: if the two images are not the same (H, W).
        """
        depth = np.ascontiguousarray(depth_clean_m, dtype=np.float32)
        cosi = np.ascontiguousarray(cos_incidence, dtype=np.float32)
        if depth.ndim != 2 or cosi.shape != depth.shape:
            raise CameraError(f"depth ({np.shape(depth_clean_m)}) and cos_incidence "
                              f"({np.shape(cos_incidence)}) must be the same (H, W)")
        width = depth.shape[1]
        gauss = rng.standard_normal(depth.shape, dtype=np.float32)
        if self.dropout_prob > 0:
            uniform = rng.random(depth.shape, dtype=np.float32)
        else:
            uniform = np.ones((1, 1), dtype=np.float32)
        out = np.empty_like(depth)
        _apply_kernel(depth, cosi, gauss, uniform,
                      self.sigma_1m_m * self.reference_width_px / width,
                      self.quantisation_m, self.min_range_m, self.max_range_m,
                      math.cos(math.radians(self.max_incidence_deg)), self.edge_jump_fraction,
                      self.edge_width_px, self.dropout_prob, out)
        return out


def depth_edges(depth_m: np.ndarray, jump_fraction: float) -> np.ndarray:
    """(H, W) bool: pixels with a 4-neighbour whose depth differs by more than ``jump_fraction``
    of the nearer of the two, or where exactly one of the two has no depth (0).

    :param depth_m: (H, W) depth in metres, 0 = nothing.
    """
    depth = np.ascontiguousarray(depth_m, dtype=np.float32)
    edges = np.zeros(depth.shape, dtype=np.bool_)
    _edge_kernel(depth, np.float32(jump_fraction), edges)
    return edges


@numba.njit(cache=True, nogil=True)
def _is_jump(a: float, b: float, frac: float) -> bool:
    if a <= 0.0 and b <= 0.0:
        return False
    if a <= 0.0 or b <= 0.0:
        return True
    return abs(a - b) > frac * min(a, b)


@numba.njit(cache=True, nogil=True)
def _edge_kernel(depth, frac, edges):
    height, width = depth.shape
    for r in range(height):
        for c in range(width):
            a = depth[r, c]
            if c + 1 < width and _is_jump(a, depth[r, c + 1], frac):
                edges[r, c] = True
                edges[r, c + 1] = True
            if r + 1 < height and _is_jump(a, depth[r + 1, c], frac):
                edges[r, c] = True
                edges[r + 1, c] = True


@numba.njit(cache=True, nogil=True)
def _apply_kernel(depth, cosi, gauss, uniform, sigma_1m, quant, zmin, zmax, cos_min, frac,
                  edge_width, dropout, out):
    height, width = depth.shape
    edges = np.zeros((height, width), dtype=np.bool_)
    _edge_kernel(depth, frac, edges)
    # Widen the flagged pixels into a band: a pixel within edge_width - 1 of a flagged pixel
    # (Chebyshev distance) is invalid too.
    grow = edge_width - 1
    band = edges
    if grow > 0:
        band = np.zeros((height, width), dtype=np.bool_)
        for r in range(height):
            for c in range(width):
                if edges[r, c]:
                    for rr in range(max(0, r - grow), min(height, r + grow + 1)):
                        for cc in range(max(0, c - grow), min(width, c + grow + 1)):
                            band[rr, cc] = True
    use_dropout = dropout > 0.0
    for r in range(height):
        for c in range(width):
            z = depth[r, c]
            if (z <= 0.0 or z < zmin or z > zmax or cosi[r, c] < cos_min or band[r, c]
                    or (use_dropout and uniform[r, c] < dropout)):
                out[r, c] = 0.0
                continue
            noisy = z + sigma_1m * z * z * gauss[r, c]
            if quant > 0.0:
                noisy = np.floor(noisy / quant + 0.5) * quant
            # Noise can carry a reading across a range limit; the sensor would not report it.
            out[r, c] = noisy if zmin <= noisy <= zmax else 0.0
