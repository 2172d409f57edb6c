"""A PNG sheet of renders of one shoe: colour from around the turntable, plus the depth and the
mask of one view, each tile labelled. For people looking at shoes, not for training."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.depth_model import DepthNoiseModel
from ptpnet_core.paths import config_dir
from ptpnet_core.render import SceneRenderer, orbit_camera, random_scene, upright_pose
from ptpnet_core.shoe import Shoe

# (elevation, azimuth) in degrees of the colour tiles; azimuth 180 looks at the heel.
VIEWS_DEG = ((35, -60), (35, 30), (35, 120), (35, 210), (70, -90), (15, 0))
TILE_WIDTH = 320


def _label(tile: np.ndarray, text: str) -> np.ndarray:
    tile = tile.copy()
    cv2.putText(tile, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(tile, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1,
                cv2.LINE_AA)
    return tile


def _depth_tile(depth_m: np.ndarray) -> np.ndarray:
    valid = depth_m > 0
    if not valid.any():
        return np.zeros((*depth_m.shape, 3), dtype=np.uint8)
    lo, hi = np.percentile(depth_m[valid], [1, 99])
    scaled = np.clip((depth_m - lo) / max(hi - lo, 1e-6), 0, 1)
    colored = cv2.applyColorMap((255 * (1 - scaled)).astype(np.uint8), cv2.COLORMAP_TURBO)
    colored[~valid] = 0
    return cv2.cvtColor(colored, cv2.COLOR_BGR2RGB)


def shoe_sheet(shoe: Shoe, seed: int = 0, distance_m: float = 0.55) -> np.ndarray:
    """(H, W, 3) rgb8 sheet: the six ``VIEWS_DEG`` in colour, then depth (D435 noise, turbo
    colour map, black = no reading) and mask of the first view."""
    rng = np.random.default_rng(seed)
    camera = PinholeCamera.from_yaml(config_dir() / "camera.yaml")
    noise = DepthNoiseModel.from_yaml(config_dir() / "camera.yaml")
    renderer = SceneRenderer(random_scene(shoe, rng, T_W_shoe=upright_pose(0.0)), camera)
    target = np.array([0.0, 0.0, 0.5 * shoe.extent()[2]])
    tiles = []
    first = None
    for elevation, azimuth in VIEWS_DEG:
        frame = renderer.render(orbit_camera(target, distance_m, np.radians(elevation),
                                             np.radians(azimuth)), rng, noise)
        first = first or frame
        tiles.append(_label(frame.color, f"elev {elevation}  azim {azimuth}"))
    tiles.append(_label(_depth_tile(first.depth_m), "depth (D435 model)"))
    tiles.append(_label(np.repeat(first.mask[..., None] * np.uint8(255), 3, axis=2), "mask"))
    height = round(TILE_WIDTH * camera.height / camera.width)
    small = [cv2.resize(t, (TILE_WIDTH, height), interpolation=cv2.INTER_AREA) for t in tiles]
    rows = [np.concatenate(small[i:i + 4], axis=1) for i in range(0, len(small), 4)]
    sheet = np.concatenate(rows, axis=0)
    banner = np.full((36, sheet.shape[1], 3), 255, dtype=np.uint8)
    extent = " x ".join(f"{v * 100:.1f}" for v in shoe.extent())
    cv2.putText(banner, f"{shoe.name}  ({shoe.family})  {extent} cm  "
                f"{len(shoe.mesh.faces)} faces", (8, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.65,
                (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([banner, sheet], axis=0)


def write_shoe_sheet(shoe: Shoe, path: str | Path, seed: int = 0) -> Path:
    """Write ``shoe_sheet`` to a PNG file (parent folders created) and return its path.

    :raises OSError: naming the path when OpenCV cannot write it (it says so only by its
        return value)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(shoe_sheet(shoe, seed), cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write the contact sheet to {path}")
    return path
