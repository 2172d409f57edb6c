"""Pinhole camera model in the optical frame (x right, y down, z forward), metres and pixels.

Pixel coordinates follow OpenCV: integer (u, v) is the centre of pixel column u, row v.
Depth images are float32 metres with 0 meaning "no reading".
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml

from ptpnet_core.errors import CameraError, ConfigError


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics of an undistorted pinhole camera.

    :raises CameraError: on a non-positive size or focal length, or non-finite values.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if int(value) != value or value <= 0:
                raise CameraError(f"camera {name} must be a positive integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        for name in ("fx", "fy", "cx", "cy"):
            value = float(getattr(self, name))
            if not np.isfinite(value):
                raise CameraError(f"camera {name} must be finite, got {value!r}")
            object.__setattr__(self, name, value)
        if self.fx <= 0 or self.fy <= 0:
            raise CameraError(f"focal lengths must be > 0, got fx={self.fx}, fy={self.fy}")

    @classmethod
    def from_dict(cls, data: dict) -> PinholeCamera:
        """Build from a mapping with ``width, height, fx, fy, cx, cy``.

        :raises ConfigError: naming the missing key.
        """
        if not isinstance(data, dict):
            raise ConfigError(f"camera intrinsics must be a mapping, got {type(data).__name__}")
        missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy") if k not in data]
        if missing:
            raise ConfigError(f"camera intrinsics lack {', '.join(missing)}")
        return cls(*(data[k] for k in ("width", "height", "fx", "fy", "cx", "cy")))

    @classmethod
    def from_yaml(cls, path: str | Path) -> PinholeCamera:
        """Load intrinsics from a YAML file such as ``config/camera.yaml``."""
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"camera file {path} does not exist")
        with path.open() as f:
            return cls.from_dict(yaml.safe_load(f))

    @classmethod
    def from_K(cls, K: np.ndarray, width: int, height: int) -> PinholeCamera:
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise CameraError(f"K must be 3x3, got {K.shape}")
        return cls(width, height, K[0, 0], K[1, 1], K[0, 2], K[1, 2])

    @property
    def K(self) -> np.ndarray:
        """3×3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def fov_u(self) -> float:
        """Horizontal field of view in radians."""
        return 2 * np.arctan(self.width / (2 * self.fx))

    @property
    def fov_v(self) -> float:
        """Vertical field of view in radians."""
        return 2 * np.arctan(self.height / (2 * self.fy))

    def project(self, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project (N, 3) optical-frame points to (N, 2) pixel coordinates (u, v) and (N,) depths.

        Points with z <= 0 get NaN pixel coordinates.
        """
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(z > 0, self.fx * p[:, 0] / z + self.cx, np.nan)
            v = np.where(z > 0, self.fy * p[:, 1] / z + self.cy, np.nan)
        return np.stack([u, v], axis=1), z

    def backproject(self, uv: np.ndarray, z: np.ndarray) -> np.ndarray:
        """(N, 3) optical-frame points from (N, 2) pixel coordinates and (N,) depths in metres."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        z = np.asarray(z, dtype=np.float64).reshape(-1)
        x = (uv[:, 0] - self.cx) / self.fx * z
        y = (uv[:, 1] - self.cy) / self.fy * z
        return np.stack([x, y, z], axis=1)

    def pixel_rays(self) -> np.ndarray:
        """(H, W, 3) ray directions with z = 1 through every pixel centre."""
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        return np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones(u.shape)],
                        axis=-1)

    def check_image(self, image: np.ndarray, what: str = "image") -> None:
        """:raises CameraError: if ``image`` is not ``height × width`` (× channels)."""
        shape = np.shape(image)
        if len(shape) < 2 or shape[:2] != (self.height, self.width):
            raise CameraError(f"{what} is {shape[:2] if len(shape) >= 2 else shape}, the camera "
                              f"is {self.height}x{self.width} (rows x columns)")

    def depth_to_points(self, depth_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Back-project a float depth image (metres, 0 = none) to optical-frame points.

        :returns: ``(points (N, 3), pixels (N, 2) as (row, column))`` for valid pixels.
        :raises CameraError: on a size mismatch.
        """
        depth = np.asarray(depth_m, dtype=np.float64)
        self.check_image(depth, "depth image")
        valid = np.isfinite(depth) & (depth > 0)
        rows, cols = np.nonzero(valid)
        z = depth[rows, cols]
        points = self.backproject(np.stack([cols, rows], axis=1), z)
        return points, np.stack([rows, cols], axis=1)

    def points_to_depth(self, points_cam: np.ndarray) -> np.ndarray:
        """Z-buffer (N, 3) optical-frame points into a float32 depth image (nearest wins)."""
        uv, z = self.project(points_cam)
        ok = np.isfinite(uv).all(axis=1) & (z > 0)
        cols = np.rint(uv[ok, 0]).astype(np.int64)
        rows = np.rint(uv[ok, 1]).astype(np.int64)
        z = z[ok]
        inside = (cols >= 0) & (cols < self.width) & (rows >= 0) & (rows < self.height)
        flat = rows[inside] * self.width + cols[inside]
        depth = np.full(self.width * self.height, np.inf)
        np.minimum.at(depth, flat, z[inside])
        depth[np.isinf(depth)] = 0.0
        return depth.reshape(self.height, self.width).astype(np.float32)

    def resized(self, width: int, height: int) -> PinholeCamera:
        """The same camera seen through an image resized to ``width × height``."""
        sx = width / self.width
        sy = height / self.height
        return PinholeCamera(width, height, self.fx * sx, self.fy * sy,
                             (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5)

    def cropped(self, x0: int, y0: int, width: int, height: int) -> PinholeCamera:
        """The camera of the sub-image with top-left pixel (column x0, row y0)."""
        if x0 < 0 or y0 < 0 or x0 + width > self.width or y0 + height > self.height:
            raise CameraError(f"crop ({x0}, {y0}, {width}x{height}) leaves the "
                              f"{self.width}x{self.height} image")
        return replace(self, width=width, height=height, cx=self.cx - x0, cy=self.cy - y0)
