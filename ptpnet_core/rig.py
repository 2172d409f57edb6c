"""The simulated data-capture rig of the paper: the shoe stands on a turntable, three cameras at
different elevations look at it, and the turntable stops every 5° for a full turn, so each shoe
yields 3 × 72 = 216 views with exact ``T_camera_shoe``.

Frames: the room frame W has its origin at the turntable centre on the turntable plane, z up.
The shoe frame S sits on the turntable origin, so at stop k it is W rotated by k·step about z.
Cameras are fixed in W (``orbit_camera`` at their elevation and azimuth, looking at a point
``target_height_m`` above the centre).

``capture`` renders every view and writes, under ``out_dir``::

    color/c<camera>_s<stop>.png   rgb image (stored by OpenCV as BGR PNG)
    gray/c<camera>_s<stop>.png    8-bit grayscale
    depth/c<camera>_s<stop>.png   16-bit depth in millimetres (D435 model applied), 0 = none
    mask/c<camera>_s<stop>.png    shoe mask, 0 / 255
    manifest.json                 intrinsics, rig settings and every view's T_camera_shoe
"""

from __future__ import annotations

import json
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import yaml

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.depth_model import DepthNoiseModel
from ptpnet_core.errors import ConfigError, ShoeFormatError
from ptpnet_core.render import SceneRenderer, orbit_camera, random_scene
from ptpnet_core.se3 import make_transform, rot_z
from ptpnet_core.shoe import Shoe

MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = "ptpnet-capture-1"
DEPTH_SCALE_M = 0.001
IMAGE_KINDS = ("color", "gray", "depth", "mask")
# Views rendered ahead of the PNG writer before rendering waits: bounds memory to a few frames.
_MAX_PENDING_WRITES = 8


@dataclass(frozen=True)
class RigConfig:
    """Settings of the capture rig (defaults in ``config/rig.yaml``).

    :param elevations_deg: elevation of each camera above the turntable plane, degrees.
    :param azimuths_deg: azimuth of each camera about the turntable axis, degrees (one each).
    :param distance_m: distance from each camera to the look-at point, metres.
    :param target_height_m: height of the look-at point above the turntable centre, metres.
    :param stops: turntable stops per capture.
    :param step_deg: turntable rotation between stops, degrees.
    :param png_compression: OpenCV PNG compression level of the written images, 0–9.
    :raises ConfigError: naming the field that is out of range.
    """

    elevations_deg: tuple[float, ...] = (20.0, 40.0, 60.0)
    azimuths_deg: tuple[float, ...] = (0.0, 120.0, 240.0)
    distance_m: float = 0.65
    target_height_m: float = 0.06
    stops: int = 72
    step_deg: float = 5.0
    png_compression: int = 1

    def __post_init__(self) -> None:
        elevations = tuple(float(e) for e in self.elevations_deg)
        azimuths = tuple(float(a) for a in self.azimuths_deg)
        if not elevations or not all(0 < e < 90 for e in elevations):
            raise ConfigError(f"rig elevations_deg must be one or more angles in (0, 90), got "
                              f"{self.elevations_deg!r}")
        if len(azimuths) != len(elevations):
            raise ConfigError(f"rig azimuths_deg needs one angle per camera "
                              f"({len(elevations)}), got {self.azimuths_deg!r}")
        object.__setattr__(self, "elevations_deg", elevations)
        object.__setattr__(self, "azimuths_deg", azimuths)
        if not self.distance_m > 0:
            raise ConfigError(f"rig distance_m must be > 0, got {self.distance_m!r}")
        if not 0 <= self.target_height_m < self.distance_m:
            raise ConfigError(f"rig target_height_m must be in [0, distance_m), got "
                              f"{self.target_height_m!r}")
        if int(self.stops) != self.stops or self.stops < 1:
            raise ConfigError(f"rig stops must be a positive integer, got {self.stops!r}")
        if not 0 < self.step_deg <= 360:
            raise ConfigError(f"rig step_deg must be in (0, 360], got {self.step_deg!r}")
        if int(self.png_compression) != self.png_compression or not 0 <= self.png_compression <= 9:
            raise ConfigError(f"rig png_compression must be an integer in 0..9, got "
                              f"{self.png_compression!r}")
        object.__setattr__(self, "stops", int(self.stops))
        object.__setattr__(self, "png_compression", int(self.png_compression))

    @property
    def n_views(self) -> int:
        return len(self.elevations_deg) * self.stops

    @classmethod
    def from_dict(cls, data: dict) -> RigConfig:
        """:raises ConfigError: on unknown keys or bad values."""
        if not isinstance(data, dict):
            raise ConfigError(f"rig settings must be a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"rig settings have unknown keys {unknown}; expected some of "
                              f"{sorted(known)}")
        return cls(**data)

    @classmethod
    def from_yaml(cls, path: str | Path | None = None) -> RigConfig:
        """Load ``path`` (default ``config/rig.yaml``).

        :raises ConfigError: if the file is missing or a value is bad.
        """
        if path is None:
            from ptpnet_core.paths import config_dir

            path = config_dir() / "rig.yaml"
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"rig file {path} does not exist")
        with path.open() as f:
            return cls.from_dict(yaml.safe_load(f) or {})


@dataclass(frozen=True, eq=False)
class RigView:
    """One view of the rig.

    :param index: position in ``rig_views`` order (camera-major: camera · stops + stop).
    :param camera_index: which camera.
    :param stop: turntable stop, 0 … stops − 1.
    :param elevation_deg: that camera's elevation, degrees.
    :param turntable_deg: turntable angle at that stop, degrees.
    :param T_camera_shoe: (4, 4) pose of S in the camera's optical frame.
    """

    index: int
    camera_index: int
    stop: int
    elevation_deg: float
    turntable_deg: float
    T_camera_shoe: np.ndarray

    @property
    def stem(self) -> str:
        """File name stem of this view's images, ``c<camera>_s<stop>``."""
        return f"c{self.camera_index}_s{self.stop:03d}"


def camera_poses(rig: RigConfig) -> np.ndarray:
    """(C, 4, 4) ``T_camera_W`` of every rig camera (W: turntable frame at stop 0)."""
    target = np.array([0.0, 0.0, rig.target_height_m])
    return np.stack([orbit_camera(target, rig.distance_m, np.radians(e), np.radians(a))
                     for e, a in zip(rig.elevations_deg, rig.azimuths_deg, strict=True)])


def rig_views(rig: RigConfig) -> list[RigView]:
    """Every view of the rig, camera-major, with ``T_camera_shoe = T_camera_W · Rz(stop·step)``.
    """
    views = []
    for cam_index, T_camera_W in enumerate(camera_poses(rig)):
        for stop in range(rig.stops):
            angle = stop * rig.step_deg
            T_W_shoe = make_transform(rot_z(np.radians(angle)), np.zeros(3))
            views.append(RigView(index=len(views), camera_index=cam_index, stop=stop,
                                 elevation_deg=rig.elevations_deg[cam_index],
                                 turntable_deg=angle, T_camera_shoe=T_camera_W @ T_W_shoe))
    return views


@dataclass(frozen=True, eq=False)
class CaptureManifest:
    """What ``capture`` wrote: enough to reload every view with its pose and intrinsics.

    :param shoe_name: the shoe captured.
    :param shoe_family: its family.
    :param seed: the seed of the scene (materials, table, light) and the depth noise.
    :param camera: the intrinsics of every view.
    :param rig: the rig settings.
    :param views: every view, in ``rig_views`` order.
    :param depth_scale_m: metres per unit of the depth PNGs.
    """

    shoe_name: str
    shoe_family: str
    seed: int
    camera: PinholeCamera
    rig: RigConfig
    views: tuple[RigView, ...]
    depth_scale_m: float = DEPTH_SCALE_M

    def image_path(self, root: str | Path, view: RigView, kind: str) -> Path:
        """Where the ``kind`` image (color, gray, depth or mask) of ``view`` lies under ``root``.

        :raises ConfigError: for an unknown kind.
        """
        if kind not in IMAGE_KINDS:
            raise ConfigError(f"image kind must be one of {IMAGE_KINDS}, got {kind!r}")
        return Path(root) / kind / f"{view.stem}.png"

    def to_dict(self) -> dict:
        """Plain JSON-ready data (every ``T_camera_shoe`` as a nested 4×4 list)."""
        return {
            "format": MANIFEST_FORMAT,
            "shoe": {"name": self.shoe_name, "family": self.shoe_family},
            "seed": self.seed,
            "camera": {"width": self.camera.width, "height": self.camera.height,
                       "fx": self.camera.fx, "fy": self.camera.fy,
                       "cx": self.camera.cx, "cy": self.camera.cy},
            "depth_scale_m": self.depth_scale_m,
            "rig": {k: list(v) if isinstance(v, tuple) else v
                    for k, v in asdict(self.rig).items()},
            "views": [{"index": v.index, "camera_index": v.camera_index, "stop": v.stop,
                       "elevation_deg": v.elevation_deg, "turntable_deg": v.turntable_deg,
                       "images": {k: f"{k}/{v.stem}.png" for k in IMAGE_KINDS},
                       "T_camera_shoe": v.T_camera_shoe.tolist()} for v in self.views],
        }

    @classmethod
    def from_dict(cls, data: dict) -> CaptureManifest:
        """:raises ShoeFormatError: if ``data`` is not a capture manifest."""
        if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
            found = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise ShoeFormatError(f"not a capture manifest: format is {found!r}, expected "
                                  f"{MANIFEST_FORMAT!r}")
        try:
            views = tuple(RigView(index=int(v["index"]), camera_index=int(v["camera_index"]),
                                  stop=int(v["stop"]), elevation_deg=float(v["elevation_deg"]),
                                  turntable_deg=float(v["turntable_deg"]),
                                  T_camera_shoe=np.asarray(v["T_camera_shoe"], dtype=np.float64))
                          for v in data["views"])
            return cls(shoe_name=data["shoe"]["name"], shoe_family=data["shoe"]["family"],
                       seed=int(data["seed"]), camera=PinholeCamera.from_dict(data["camera"]),
                       rig=RigConfig.from_dict(data["rig"]), views=views,
                       depth_scale_m=float(data["depth_scale_m"]))
        except (KeyError, TypeError) as exc:
            raise ShoeFormatError(f"capture manifest lacks or garbles {exc}") from exc

    def save(self, out_dir: str | Path) -> Path:
        """Write ``manifest.json`` into ``out_dir`` and return its path."""
        path = Path(out_dir) / MANIFEST_NAME
        path.write_text(json.dumps(self.to_dict(), indent=1))
        return path

    @classmethod
    def load(cls, path: str | Path) -> CaptureManifest:
        """Read a manifest from its file or from the capture folder holding it.

        :raises ShoeFormatError: if it is missing or malformed.
        """
        path = Path(path)
        if path.is_dir():
            path = path / MANIFEST_NAME
        if not path.is_file():
            raise ShoeFormatError(f"no capture manifest at {path}")
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ShoeFormatError(f"capture manifest {path} is not valid JSON: {exc}") from exc
        return cls.from_dict(data)


def depth_to_png16(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) uint16 millimetres from float metres (0 stays 0; beyond 65.535 m saturates)."""
    return np.clip(np.rint(np.asarray(depth_m) / DEPTH_SCALE_M), 0, 65535).astype(np.uint16)


def write_frame_images(paths: dict[str, Path], color: np.ndarray, gray: np.ndarray,
                       depth_m: np.ndarray, mask: np.ndarray, png_compression: int) -> None:
    """Write one frame's colour (rgb8 in, stored BGR as OpenCV does), gray, 16-bit mm depth and
    0/255 mask PNGs to ``paths[kind]``.

    :raises ShoeFormatError: if OpenCV cannot write a file.
    """
    import cv2

    params = [cv2.IMWRITE_PNG_COMPRESSION, png_compression]
    images = {"color": cv2.cvtColor(color, cv2.COLOR_RGB2BGR), "gray": gray,
              "depth": depth_to_png16(depth_m), "mask": mask.astype(np.uint8) * 255}
    for kind, image in images.items():
        if not cv2.imwrite(str(paths[kind]), image, params):
            raise ShoeFormatError(f"could not write {paths[kind]}")


def capture(shoe: Shoe, rig: RigConfig, camera: PinholeCamera, out_dir: str | Path, seed: int,
            progress: bool = True, noise: DepthNoiseModel | None = None,
            clean_depth: bool = False) -> CaptureManifest:
    """Render and write every rig view of ``shoe``; see the module docstring for the layout.

    :param noise: the depth model (default: the ``depth_noise`` block of config/camera.yaml).
    :param clean_depth: write the noise-free depth instead.
    :param seed: seeds the scene's materials, table and light and the depth noise.
    :param progress: show a progress bar on stderr.
    :returns: the manifest, also written to ``out_dir/manifest.json``.
    """
    from tqdm import tqdm

    out = Path(out_dir)
    for kind in IMAGE_KINDS:
        (out / kind).mkdir(parents=True, exist_ok=True)
    if noise is None and not clean_depth:
        noise = DepthNoiseModel.from_yaml()
    rng = np.random.default_rng(seed)
    scene = random_scene(shoe, rng, T_W_shoe=np.eye(4))
    renderer = SceneRenderer(scene, camera)
    views = rig_views(rig)
    manifest = CaptureManifest(shoe_name=shoe.name, shoe_family=shoe.family, seed=seed,
                               camera=camera, rig=rig, views=tuple(views))
    # Render in the turntable frame (shoe and table top turn together), with the room's light
    # turned the other way; PNG encoding (which releases the GIL) overlaps the next render.
    pending: list[Future] = []
    with ThreadPoolExecutor(max_workers=1) as writer:
        for view in tqdm(views, desc=f"capture {shoe.name}", unit="view", disable=not progress):
            lighting = scene.lighting.rotated(rot_z(-np.radians(view.turntable_deg)))
            frame = renderer.render(view.T_camera_shoe, rng, None if clean_depth else noise,
                                    lighting=lighting)
            paths = {kind: manifest.image_path(out, view, kind) for kind in IMAGE_KINDS}
            pending.append(writer.submit(write_frame_images, paths, frame.color, frame.gray,
                                         frame.depth_m, frame.mask, rig.png_compression))
            while len(pending) > _MAX_PENDING_WRITES:
                pending.pop(0).result()
        for future in pending:
            future.result()
    manifest.save(out)
    return manifest
