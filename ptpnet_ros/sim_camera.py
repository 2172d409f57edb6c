"""``sim_camera``: a simulated RealSense D435 looking at a shoe on the table, publishing what
realsense2_camera publishes.

Out: ``/camera/camera/color/image_raw`` (rgb8), ``/camera/camera/aligned_depth_to_color/
     image_raw`` (16UC1, raw units of ``depth_scale`` metres: millimetres by default),
     ``/camera/camera/color/camera_info`` (K, P = [K | 0], R = I, D = 0, plumb_bob), all three
     with one stamp and frame id ``camera_color_optical_frame``, at ``fps``;
     ``/sim/scene`` (``std_msgs/String``, JSON, latched): the current scene, for ``sim_arm``.
Service: ``~/reset`` (``std_srvs/Trigger``) draws a new scene.

Frames: the world W of the renderer is the table frame and coincides with ``base_link`` (table
top z = 0); the camera sits at ``T_base_camera`` of the calibration file, so what the
perception nodes compute through the calibration lands back in W.

Scenes are seeded: scene k of seed s is drawn from ``numpy.random.default_rng([s, k])`` (shoe
from ``shoes``, position uniform in the workspace box, yaw uniform, materials, light and
distractors), so a seed replays the same sequence of scenes.

A scene is static until ``~/reset``, so it is rendered once, when it is drawn; the frames then
differ only in their stamp and their depth noise. With ``noise_pool`` = n > 0, n noisy depth
images are drawn per scene and published in turn (n = 0 draws fresh noise for every frame).
Rendering 640×480 every frame took most of a core of this project's 2-core machine, which a
real RealSense does not take from the perception nodes it feeds.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.catalog import parse_generated_name, resolve_shoe, scan_names
from ptpnet_core.depth_model import DepthNoiseModel
from ptpnet_core.errors import ConfigError, PtpnetError
from ptpnet_core.kinematics import load_calibration
from ptpnet_core.paths import config_dir
from ptpnet_core.render import SceneRenderer, random_scene, upright_pose
from ptpnet_core.se3 import invert
from ptpnet_core.shoe import Shoe
from ptpnet_ros import qos
from ptpnet_ros.conversions import camera_to_camera_info
from ptpnet_ros.image_conversion import image_to_msg, metres_to_depth
from ptpnet_ros.params import declare_config
from ptpnet_ros.spin import run_node

NODE_NAME = "sim_camera"
# The evaluation shoes of config/dataset.yaml's default splits (held-out instances of the
# training families, the held-out oxford family) and the real scans: never training shoes.
DEFAULT_SHOES = (
    "high_heel_100", "pump_100", "sneaker_100", "boot_100", "loafer_100", "high_heel_101",
    "pump_101", "sneaker_101", "oxford_000", "oxford_001", "oxford_002", "oxford_003",
    "11pro_SL_TRX_FG", "adizero_F50_TRX_FG_LEA",
)


def _interval(name: str, value: tuple[float, ...]) -> None:
    if len(value) != 2 or not value[0] <= value[1]:
        raise ConfigError(f"{name} must be [low, high] with low <= high, metres, got "
                          f"{list(value)}")


@dataclass(frozen=True)
class SimCameraConfig:
    """Parameters of ``sim_camera`` (defaults in ``config/sim_camera.yaml``).

    :raises ConfigError: naming the field.
    """

    fps: float = field(default=30.0, metadata={
        "description": "frames per second", "range": (0.1, 120.0)})
    shoes: tuple[str, ...] = field(default=DEFAULT_SHOES, metadata={
        "description": "shoes a scene is drawn from: generated names (<family>_<seed>), scan "
                       "names or shoe-model folders; unavailable scans are skipped"})
    seed: int = field(default=0, metadata={
        "description": "seed of the scene sequence", "range": (0, 2**31 - 1)})
    distractors: int = field(default=0, metadata={
        "description": "boxes and cylinders placed on the table around the shoe",
        "range": (0, 10)})
    workspace_x: tuple[float, ...] = field(default=(0.35, 0.50), metadata={
        "description": "[low, high] of the shoe origin's x in base_link, metres",
        "range": (-2.0, 2.0)})
    workspace_y: tuple[float, ...] = field(default=(-0.2, 0.2), metadata={
        "description": "[low, high] of the shoe origin's y in base_link, metres",
        "range": (-2.0, 2.0)})
    image_scale: float = field(default=0.5, metadata={
        "description": "image size as a fraction of config/camera.yaml's (intrinsics scaled "
                       "with it); 0.5 = 320x240, the networks' training resolution",
        "range": (0.05, 1.0)})
    depth_noise: bool = field(default=True, metadata={
        "description": "apply the D435 depth error model of config/camera.yaml"})
    depth_scale: float = field(default=0.001, metadata={
        "description": "metres per raw unit of the 16UC1 depth image", "range": (1e-6, 1.0)})
    frame_id: str = field(default="camera_color_optical_frame", metadata={
        "description": "optical frame id of the images and camera info"})
    calibration_path: str = field(default="", metadata={
        "description": "YAML with T_base_camera placing the camera; empty = "
                       "config/calibration.yaml"})
    camera_path: str = field(default="", metadata={
        "description": "YAML with the intrinsics and depth_noise; empty = config/camera.yaml"})
    render_threads: int = field(default=1, metadata={
        "description": "threads shading each frame", "range": (1, 16)})
    noise_pool: int = field(default=8, metadata={
        "description": "noisy depth images drawn per scene and published in turn; 0 = fresh "
                       "noise every frame", "range": (0, 120)})

    def __post_init__(self) -> None:
        if not self.shoes:
            raise ConfigError("shoes must name at least one shoe")
        _interval("workspace_x", self.workspace_x)
        _interval("workspace_y", self.workspace_y)
        if not self.frame_id:
            raise ConfigError("frame_id must not be empty")


def available_shoes(names: tuple[str, ...]) -> tuple[list[str], list[str]]:
    """``(usable, missing)``: generated names and existing scans / shoe folders, and the rest."""
    scans = set(scan_names())
    usable, missing = [], []
    for name in names:
        ok = (parse_generated_name(name) is not None or name in scans
              or (Path(name) / "shoe.yaml").is_file())
        (usable if ok else missing).append(name)
    return usable, missing


def draw_placement(rng: np.random.Generator, shoes: list[str], workspace_x: tuple[float, ...],
                   workspace_y: tuple[float, ...]) -> tuple[str, np.ndarray]:
    """A shoe name and its upright pose ``T_W_shoe`` (4, 4): position uniform in the box, yaw
    uniform in [-pi, pi)."""
    name = shoes[int(rng.integers(len(shoes)))]
    x = rng.uniform(*workspace_x)
    y = rng.uniform(*workspace_y)
    return name, upright_pose(rng.uniform(-np.pi, np.pi), x, y)


class SimCameraNode(Node):
    """See the module docstring. ``**kwargs`` go to ``rclpy.node.Node`` (context, overrides).

    :raises ConfigError: on bad parameters, no usable shoe, or a bad calibration/camera file.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.config: SimCameraConfig = declare_config(self, SimCameraConfig)
        c = self.config
        self.shoes, missing = available_shoes(c.shoes)
        for name in missing:
            self.get_logger().warning(f"shoe {name!r} is not available here; skipping it")
        if not self.shoes:
            raise ConfigError(f"none of the shoes {list(c.shoes)} is available")
        camera_path = Path(c.camera_path) if c.camera_path else config_dir() / "camera.yaml"
        full = PinholeCamera.from_yaml(camera_path)
        self.camera = full.resized(max(1, round(full.width * c.image_scale)),
                                   max(1, round(full.height * c.image_scale)))
        self.noise = DepthNoiseModel.from_yaml(camera_path) if c.depth_noise else None
        self.T_base_camera = load_calibration(c.calibration_path or None)
        self.T_camera_W = invert(self.T_base_camera)
        self._shoe_cache: dict[str, Shoe] = {}
        self._noise_rng = np.random.default_rng([c.seed, 2**32 - 1])
        self.scene_index = -1
        self.scene_info: dict = {}
        self.renderer: SceneRenderer | None = None
        self.frames = 0

        self.pub_color = qos.create_publisher(self, Image, "camera/camera/color/image_raw",
                                              qos.IMAGE)
        self.pub_depth = qos.create_publisher(
            self, Image, "camera/camera/aligned_depth_to_color/image_raw", qos.IMAGE)
        self.pub_info = qos.create_publisher(self, CameraInfo,
                                             "camera/camera/color/camera_info", qos.IMAGE)
        self.pub_scene = qos.create_publisher(self, String, "sim/scene", qos.LATCHED)
        self.new_scene()
        # Timer and reset service share the default mutually exclusive group: a frame is never
        # rendered from a scene that is half replaced.
        self.reset_service = self.create_service(Trigger, "~/reset", self._on_reset)
        self.timer = self.create_timer(1.0 / c.fps, self._on_timer)
        self.get_logger().info(f"{self.camera.width}x{self.camera.height} at {c.fps:g} fps, "
                               f"{len(self.shoes)} shoe(s), seed {c.seed}")

    def _shoe(self, name: str) -> Shoe:
        if name not in self._shoe_cache:
            self._shoe_cache[name] = resolve_shoe(name)
        return self._shoe_cache[name]

    def new_scene(self) -> dict:
        """Draw the next scene of the seeded sequence, build its renderer, publish it on
        ``/sim/scene``.

        :returns: the scene description published (shoe, T_W_shoe, seed, scene_index, …).
        """
        c = self.config
        index = self.scene_index + 1
        rng = np.random.default_rng([c.seed, index])
        name, T_W_shoe = draw_placement(rng, self.shoes, c.workspace_x, c.workspace_y)
        shoe = self._shoe(name)
        scene = random_scene(shoe, rng, T_W_shoe, distractors=c.distractors)
        self.renderer = SceneRenderer(scene, self.camera, threads=c.render_threads)
        self.clean = self.renderer.render(self.T_camera_W, self._noise_rng, None)
        self.color_msg = image_to_msg(self.clean.color, "rgb8", None, c.frame_id)
        self.depth_msgs = [self._depth_msg() for _ in range(c.noise_pool)]
        self.scene_index = index
        self.scene_info = {
            "shoe": name, "family": shoe.family, "seed": c.seed, "scene_index": index,
            "frame_id": "base_link", "T_W_shoe": T_W_shoe.tolist(),
            "T_base_camera": self.T_base_camera.tolist(),
            "distractors": [d.T_W_object.tolist() for d in scene.distractors],
        }
        self.pub_scene.publish(String(data=json.dumps(self.scene_info)))
        self.get_logger().info(f"scene {index}: {name} at x={T_W_shoe[0, 3]:.3f} "
                               f"y={T_W_shoe[1, 3]:.3f} m")
        return self.scene_info

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        try:
            info = self.new_scene()
        except PtpnetError as exc:
            response.success, response.message = False, f"no new scene: {exc}"
            return response
        response.success = True
        response.message = json.dumps({k: info[k] for k in ("shoe", "family", "seed",
                                                            "scene_index", "T_W_shoe")})
        return response

    def _depth_msg(self) -> Image:
        """One 16UC1 depth image of the current scene with freshly drawn noise."""
        clean = self.clean
        depth = clean.depth_clean_m if self.noise is None else self.noise.apply(
            clean.depth_clean_m, clean.cos_incidence, self._noise_rng)
        return image_to_msg(metres_to_depth(depth, "16UC1", self.config.depth_scale), "16UC1",
                            None, self.config.frame_id)

    def _on_timer(self) -> None:
        stamp = self.get_clock().now().to_msg()
        depth = self.depth_msgs[self.frames % len(self.depth_msgs)] if self.depth_msgs \
            else self._depth_msg()
        for msg in (self.color_msg, depth):
            msg.header.stamp = stamp
        self.pub_color.publish(self.color_msg)
        self.pub_depth.publish(depth)
        self.pub_info.publish(camera_to_camera_info(self.camera, self.config.frame_id, stamp))
        self.frames += 1


def main(args=None) -> int:
    return run_node(SimCameraNode, NODE_NAME, args)


if __name__ == "__main__":
    raise SystemExit(main())
