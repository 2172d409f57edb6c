"""Offline evaluation (``ptpnet eval``): the whole learned pipeline in simulation, judged.

Each trial (after the paper's Experiment 2, "anywhere in the image, fully visible", and its
working band of 40–100 cm):

1. a shoe of the chosen set: ``held-out`` (the split's held-out instances and the held-out
   family), ``train`` or ``scans`` (the real scans, ``catalog.scan_names()``); trial i takes
   shoe ``i mod len(set)``, so shoes are evaluated equally often;
2. a placement (:func:`sample_placement`): upright on the table at a random yaw, its origin
   where the ray through a uniformly random pixel meets the table, redrawn until the origin's
   depth lies in ``[min_depth_m, max_depth_m]`` and every mesh vertex projects ``margin_px``
   inside the image;
3. a random scene around it (shoe material, table, light, up to ``max_distractors`` objects;
   any that could hide part of the shoe are left out) rendered through the cell's camera
   (``calibration.yaml``'s ``T_base_camera``, W = base_link, the table top z = 0) with the
   D435 depth model;
4. the UNet's mask, with its zoomed second pass on a far shoe and completed from the depth
   (``ptpnet_core.segment``, as the cell's ``segmentation`` node does; ``zoom.enabled: false``
   and ``completion.enabled: false`` leave them out), or the rendered
   ground-truth mask with ``gt_mask`` → PtPNet → 9 poses of
   E in the camera frame → the depth-guided clearance refinement (``ptpnet_core.refine``,
   as the cell's ``inference`` node does; ``refine.enabled: false`` leaves it out) → W by
   ``T_W_camera`` → ``judge.densify_waypoints`` → ``judge.judge_pick``. A refined approach
   that still passes inside the visible shoe surface is not executed (``refine.reject``, as
   the inference node does not publish it): outcome ``unsafe_approach``, unless one of the
   training experts' routes, tried at the predicted goal, clears it (``ptpnet_core.routes``,
   ``refine.fallback_routes``; the library is ``routes.npz`` beside the checkpoint, none
   without it);
5. the errors of the network's prediction (before the refinement) against the expert's
   trajectory for the same shoe and pose (the expert plan in S mapped by ``T_camera_shoe``):
   per waypoint, the translation distance and the rotation angle; and, as a reference, the
   expert trajectory itself judged at the same pose (``judge_expert``).

A diagnostic beside the policy (``oracle``, ``ptpnet eval --oracle goal|approach``): before
step 4's refinement the prediction's goal and lift, or its approach, are replaced by the
expert's at the same pose (:func:`with_expert_part`), so that a run tells how many picks the
network would make were that part perfect. The errors stay those of the prediction.

Expert trajectories come from the dataset's manifest where it has the shoe (the very plan the
network was trained on), else they are planned with the dataset config's planner and the seed
the dataset would give that shoe. Shoes, plans and signed-distance grids are cached per shoe
within a run.

The figures (:func:`summarise`): ``success_rate`` with its Wilson 95 % interval ``ci95``,
``n``, ``successes``, ``per_shoe``, ``per_family``, ``outcomes`` (counts per judge outcome; a
trial whose prediction fails outright, e.g. an empty mask, counts as ``bad_input``),
``unet_iou`` (mean IoU of the UNet's own mask, one pass over the whole frame, against the
rendered mask; None with ``gt_mask``), ``zoom_iou`` (the same after the zoomed second pass;
None without it), ``mask_iou`` (the same for the mask PtPNet got, after the completion),
``zoom_passes`` (in how many frames the second pass ran, and how many on the table's
objects),
``mask_completion`` (in how many frames the completion applied, and replaced the UNet's
outline),
``translation_error_mm`` and ``rotation_error_deg`` (mean and median over all waypoints of all
trials), ``expert`` (the reference), ``refinement`` (how many predictions the refinement moved, and
by how much, and how many it rejected; ``fallback``: in how many trials training routes were tried,
how many were executed on one, and how many of those picked), ``executed`` (with ``execute``: of
the trials whose trajectory was executed, how many the arm's IK and timing ``refused``, and of the
others the picks judged on the path the arm executes, beside ``plan_successes``, the picks the same
trials' plans make; ``max_deviation_mm``, ``path_s_median``) and per-trial records.

With ``execute`` (``ptpnet eval --execute``), each trajectory that step 4 executes also runs
through the cell's arm: the streamer's IK and ruckig timing at ``path_bound_m`` from the robot's
home, and the judge on the forward kinematics of every setpoint, as ``sim_arm`` judges a pick.
Shoes the camera sees need not be within the arm's reach, so some trials are refused there.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from ptpnet_core import se3
from ptpnet_core.errors import ConfigError, GeometryError, PtpnetError
from ptpnet_core.kinematics import DEFAULT_PATH_BOUND_M
from ptpnet_core.mask_completion import Completion, CompletionConfig
from ptpnet_core.refine import RefineConfig, rejection
from ptpnet_core.segment import Segmentation, ZoomConfig, segment_frame

SHOE_SETS = ("held-out", "train", "validation", "scans")
#: ``"validation"``: shoes for choosing between trained models by their picks, so that the
#: held-out figures stay unused by that choice: this many new instances of every training
#: family, from this seed on (above the training and held-out seeds of the dataset's splits).
VALIDATION_FIRST_SEED = 200
VALIDATION_PER_FAMILY = 4
#: Parts of the prediction :func:`with_expert_part` can replace by the expert's (``ptpnet eval
#: --oracle``): ``"goal"``, the last two waypoints (goal and lift); ``"approach"``, the others.
ORACLE_PARTS = ("goal", "approach")
#: z of the two-sided 95 % normal quantile.
Z95 = 1.959963984540054


# ---------------------------------------------------------------------------------------------
# Figures


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default).

    :param successes: k, 0 ≤ k ≤ n.
    :param n: trials, ≥ 1.
    :returns: ``(low, high)`` in [0, 1], containing ``k / n``.
    :raises ConfigError: for n < 1 or k outside [0, n].
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"a Wilson interval needs n >= 1 trials, got {n!r}")
    if not 0 <= successes <= n:
        raise ConfigError(f"successes must lie in [0, n={n}], got {successes!r}")
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    # Rounding can put an end a hair past p at k = 0 or k = n; the interval must contain p.
    return min(max(0.0, centre - half), p), max(min(1.0, centre + half), p)


def pose_errors(T_pred: np.ndarray, T_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pose errors between two sets of poses in one frame.

    :param T_pred: ``(..., 4, 4)`` predicted poses (rotations proper).
    :param T_true: same shape, the reference.
    :returns: translation distances ``‖t̂ − t‖`` in metres and rotation angles of ``R̂ᵀR`` in
        radians, each of shape ``(...)``.
    :raises GeometryError: on mismatched or non-4×4 shapes.
    """
    T_pred, T_true = np.asarray(T_pred, dtype=np.float64), np.asarray(T_true, dtype=np.float64)
    if T_pred.shape != T_true.shape or T_pred.shape[-2:] != (4, 4):
        raise GeometryError(f"pose arrays must be the same (..., 4, 4) shape, got "
                            f"{T_pred.shape} and {T_true.shape}")
    dt = np.linalg.norm(T_pred[..., :3, 3] - T_true[..., :3, 3], axis=-1)
    R_rel = np.swapaxes(T_pred[..., :3, :3], -1, -2) @ T_true[..., :3, :3]
    return dt, se3.rotation_angle(R_rel)


def _check_oracle(part: str) -> None:
    if part not in ORACLE_PARTS:
        raise ConfigError(f"unknown oracle part {part!r}; expected one of {list(ORACLE_PARTS)}")


def with_expert_part(predicted: np.ndarray, expert: np.ndarray, part: str) -> np.ndarray:
    """A copy of ``predicted`` (N, 4, 4) with one part replaced by ``expert``'s at the same pose:
    ``"goal"`` the goal and lift (the last two waypoints), ``"approach"`` every waypoint before
    them. A diagnostic, not a policy (the expert sees the whole shoe): it tells how many picks
    the network would make with that part perfect (``ptpnet eval --oracle``).

    :raises ConfigError: for a part not in ``ORACLE_PARTS``.
    :raises GeometryError: when the two do not have the same waypoints.
    """
    _check_oracle(part)
    if predicted.shape != expert.shape or predicted.ndim != 3 or len(predicted) < 3:
        raise GeometryError(f"the oracle needs a prediction with the expert's waypoints: got "
                            f"{predicted.shape} against {expert.shape}")
    out = np.array(predicted, dtype=np.float64, copy=True)
    if part == "goal":
        out[-2:] = expert[-2:]
    else:
        out[:-2] = expert[:-2]
    return out


def mask_iou(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Intersection over union of boolean masks ``(..., H, W)`` → ``(...)``; 1 where both are
    empty (nothing to find, nothing found).

    :raises GeometryError: on mismatched shapes.
    """
    pred, true = np.asarray(pred, dtype=bool), np.asarray(true, dtype=bool)
    if pred.shape != true.shape or pred.ndim < 2:
        raise GeometryError(f"masks must be the same (..., H, W) shape, got {pred.shape} and "
                            f"{true.shape}")
    inter = (pred & true).sum(axis=(-1, -2))
    union = (pred | true).sum(axis=(-1, -2))
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)


# ---------------------------------------------------------------------------------------------
# Configuration


def _num(name: str, value, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or not low <= value <= high:
        raise ConfigError(f"eval.{name} must be a number in [{low}, {high}], got {value!r}")
    return float(value)


def _int(name: str, value, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ConfigError(f"eval.{name} must be an integer in [{low}, {high}], got {value!r}")


@dataclass(frozen=True)
class EvalConfig:
    """How trials are made and judged (defaults in ``config/eval.yaml``). File names are
    relative to ``base_dir`` (default the config directory); metres, pixels.

    :param dataset: a dataset folder whose manifest gives the splits and the expert
        trajectories, or None (then both come from ``dataset_config``); a folder without a
        manifest counts as None.
    :param dataset_config: the dataset settings: splits, planner and seed of the expert plans.
    :param camera: intrinsics and D435 depth model.
    :param calibration: ``T_base_camera`` of the cell (the camera's pose over the table).
    :param judge: the success judge's tolerances (its ``judge:`` section).
    :param hook: the hook.
    :param width: rendered image width, pixels (the camera's intrinsics are scaled to it).
    :param height: rendered image height, pixels.
    :param depth_noise: apply the D435 depth model.
    :param min_depth_m: nearest depth of the shoe's origin in the camera frame.
    :param max_depth_m: farthest depth.
    :param margin_px: every shoe vertex projects at least this far inside the image.
    :param max_placement_tries: placements drawn before giving up on a shoe.
    :param max_distractors: each scene has 0 … this many distractor objects.
    :param table_size_m: (x, y) size of the table top around the shoe.
    :param table_resolution_m: table texture texel.
    :param mask_threshold: UNet probability above which a pixel is shoe.
    :param max_reach_m: a predicted waypoint farther than this from the camera is not executed
        (the trial is ``bad_input``): nothing in the cell is that far.
    :param judge_expert: also judge the expert trajectory at each trial's pose.
    :param device: ``"cpu"`` or ``"cuda"`` for the networks.
    :param refine: the depth-guided clearance refinement applied to every prediction
        (``ptpnet_core.refine``; a mapping in the YAML). ``enabled: false`` executes the
        network's waypoints as they come, as the paper.
    :param completion: the depth-guided completion of the UNet's mask
        (``ptpnet_core.mask_completion``; a mapping in the YAML), as the cell's
        ``segmentation`` node does. ``enabled: false`` passes the UNet's mask on as it comes.
    :param zoom: the UNet's zoomed second pass on far shoes (``ptpnet_core.segment``; a mapping
        in the YAML), as the cell's ``segmentation`` node does. ``enabled: false``: one pass
        over the whole frame.
    :param execute: also execute every trajectory on the arm and judge the path it executes
        (:func:`execute_on_arm`), as the cell's ``sim_arm`` does; the success figures stay
        those of the plan.
    :param robot: the arm (``ptpnet_core.kinematics``), for ``execute``.
    :param path_bound_m: the path bound of the IK densification and timing, for ``execute``
        (keep it equal to ``config/trajectory_streamer.yaml``'s ``max_deviation_m``; a test
        checks).
    :param base_dir: where the file names above are looked up (None: the config directory).
    :raises ConfigError: naming the bad field.
    """

    dataset: str | None = "data/ptpnet"
    dataset_config: str = "dataset.yaml"
    camera: str = "camera.yaml"
    calibration: str = "calibration.yaml"
    judge: str = "judge.yaml"
    hook: str = "hook.yaml"
    width: int = 320
    height: int = 240
    depth_noise: bool = True
    min_depth_m: float = 0.4
    max_depth_m: float = 1.0
    margin_px: float = 2.0
    max_placement_tries: int = 2000
    max_distractors: int = 2
    table_size_m: tuple[float, float] = (2.4, 2.4)
    table_resolution_m: float = 0.003
    mask_threshold: float = 0.5
    max_reach_m: float = 3.0
    judge_expert: bool = True
    device: str = "cpu"
    refine: RefineConfig = field(default_factory=RefineConfig)
    completion: CompletionConfig = field(default_factory=CompletionConfig)
    zoom: ZoomConfig = field(default_factory=ZoomConfig)
    execute: bool = False
    robot: str = "robot.yaml"
    path_bound_m: float = DEFAULT_PATH_BOUND_M
    base_dir: str | None = None

    def __post_init__(self) -> None:
        if self.dataset is not None and (not isinstance(self.dataset, (str, os.PathLike))
                                         or not str(self.dataset)):
            raise ConfigError(f"eval.dataset must be a folder or null, got {self.dataset!r}")
        if self.dataset is not None:
            object.__setattr__(self, "dataset", str(self.dataset))
        for name in ("dataset_config", "camera", "calibration", "judge", "hook", "robot"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value:
                raise ConfigError(f"eval.{name} must be a file name, got {value!r}")
        _int("width", self.width, 16, 4096)
        _int("height", self.height, 16, 4096)
        for name in ("depth_noise", "judge_expert", "execute"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"eval.{name} must be true or false, got "
                                  f"{getattr(self, name)!r}")
        _num("min_depth_m", self.min_depth_m, 0.05, 10.0)
        _num("max_depth_m", self.max_depth_m, 0.05, 10.0)
        if self.min_depth_m >= self.max_depth_m:
            raise ConfigError(f"eval.min_depth_m ({self.min_depth_m}) must be below "
                              f"eval.max_depth_m ({self.max_depth_m})")
        _num("margin_px", self.margin_px, 0.0, 1000.0)
        _int("max_placement_tries", self.max_placement_tries, 1, 10**7)
        _int("max_distractors", self.max_distractors, 0, 10)
        try:
            size = tuple(float(s) for s in self.table_size_m)
        except (TypeError, ValueError):
            raise ConfigError(f"eval.table_size_m must be two lengths, got "
                              f"{self.table_size_m!r}") from None
        if len(size) != 2 or not all(0.1 <= s <= 10 for s in size):
            raise ConfigError(f"eval.table_size_m must be two lengths in [0.1, 10] m, got "
                              f"{self.table_size_m!r}")
        object.__setattr__(self, "table_size_m", size)
        _num("table_resolution_m", self.table_resolution_m, 1e-4, 0.05)
        _num("mask_threshold", self.mask_threshold, 1e-6, 1 - 1e-6)
        _num("max_reach_m", self.max_reach_m, 0.1, 100.0)
        _num("path_bound_m", self.path_bound_m, 1e-4, 0.05)
        if not isinstance(self.device, str) or not self.device:
            raise ConfigError(f"eval.device must be 'cpu' or 'cuda', got {self.device!r}")
        if not isinstance(self.refine, RefineConfig):
            object.__setattr__(self, "refine", RefineConfig.from_dict(self.refine))
        if not isinstance(self.completion, CompletionConfig):
            object.__setattr__(self, "completion", CompletionConfig.from_dict(self.completion))
        if not isinstance(self.zoom, ZoomConfig):
            object.__setattr__(self, "zoom", ZoomConfig.from_dict(self.zoom))

    @classmethod
    def from_dict(cls, data: dict, base_dir: str | Path | None = None) -> EvalConfig:
        """:raises ConfigError: on an unknown key or a bad value."""
        if not isinstance(data, dict):
            raise ConfigError(f"eval config must be a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)} - {"base_dir"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"eval config has unknown keys {unknown}; expected some of "
                              f"{sorted(known)}")
        return cls(**data, base_dir=None if base_dir is None else str(base_dir))


def load_eval_config(path: str | Path | None = None, **overrides) -> EvalConfig:
    """Read ``config/eval.yaml`` (or ``path``); file names in it are relative to its folder.

    :param overrides: fields to replace (validated like the file's).
    :raises ConfigError: if the file is missing, not YAML or holds a bad value.
    """
    import yaml

    if path is None:
        from ptpnet_core.paths import config_dir

        path = config_dir() / "eval.yaml"
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read eval config {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"eval config {path} is not valid YAML: {exc}") from exc
    config = EvalConfig.from_dict(data or {}, base_dir=path.parent)
    return replace(config, **overrides) if overrides else config


@dataclass(frozen=True, eq=False)
class EvalSetup:
    """What the files of an ``EvalConfig`` hold, loaded once.

    :param camera: intrinsics at the rendered resolution.
    :param depth_noise: the D435 model, or None.
    :param T_W_camera: (4, 4) camera pose in W (base_link; the table top is z = 0).
    :param judge: the judge's tolerances.
    :param hook: the hook.
    :param dataset_config: splits, planner and seed.
    :param manifest: the dataset's manifest, or None.
    :param splits: shoe names per split.
    :param robot: the arm (``kinematics.RobotModel`` with the hook) when ``config.execute``,
        else None.
    """

    camera: object
    depth_noise: object | None
    T_W_camera: np.ndarray
    judge: object
    hook: object
    dataset_config: object
    manifest: object | None
    splits: dict[str, list[str]]
    robot: object | None = None


def load_setup(config: EvalConfig) -> EvalSetup:
    """Load the camera, calibration, judge, hook, dataset config and manifest of ``config``.

    :raises ConfigError: when a file is missing or bad.
    :raises ShoeFormatError: when ``config.dataset`` holds a malformed manifest.
    """
    from ptpnet_core.camera import PinholeCamera
    from ptpnet_core.dataset import MANIFEST_NAME, load_dataset_config, load_manifest
    from ptpnet_core.depth_model import DepthNoiseModel
    from ptpnet_core.hook import load_hook
    from ptpnet_core.judge import load_judge_config
    from ptpnet_core.kinematics import RobotModel, load_calibration
    from ptpnet_core.paths import config_dir
    from ptpnet_core.splits import make_splits

    base = Path(config.base_dir) if config.base_dir is not None else config_dir()
    camera_file = base / config.camera
    camera = PinholeCamera.from_yaml(camera_file)
    if abs(config.width / config.height - camera.width / camera.height) > 0.02:
        raise ConfigError(f"eval size {config.width}x{config.height} does not keep the camera's "
                          f"aspect ratio ({camera.width}x{camera.height})")
    camera = camera.resized(config.width, config.height)
    noise = DepthNoiseModel.from_yaml(camera_file) if config.depth_noise else None
    dataset_config = load_dataset_config(base / config.dataset_config)
    manifest = None
    if config.dataset is not None and (Path(config.dataset) / MANIFEST_NAME).is_file():
        manifest = load_manifest(config.dataset)
    splits = manifest.splits if manifest is not None \
        else make_splits(dataset_config.splits).to_dict()
    hook = load_hook(base / config.hook)
    robot = RobotModel.from_config(base / config.robot, hook=hook) if config.execute else None
    return EvalSetup(camera=camera, depth_noise=noise,
                     T_W_camera=load_calibration(base / config.calibration),
                     judge=load_judge_config(base / config.judge),
                     hook=hook, dataset_config=dataset_config,
                     manifest=manifest, splits={k: list(v) for k, v in splits.items()},
                     robot=robot)


def shoe_set(name: str, setup: EvalSetup) -> list[str]:
    """The shoe names of set ``name`` (``SHOE_SETS``).

    :raises ConfigError: for an unknown set, or a set without shoes.
    """
    from ptpnet_core.catalog import scan_names

    if name == "held-out":
        names = setup.splits.get("held_out_instances", []) + setup.splits.get("held_out_family",
                                                                              [])
    elif name == "train":
        names = list(setup.splits.get("train", []))
    elif name == "validation":
        from ptpnet_core.catalog import generated_name

        families = setup.dataset_config.splits.train_families
        names = [generated_name(family, seed) for seed in range(
            VALIDATION_FIRST_SEED, VALIDATION_FIRST_SEED + VALIDATION_PER_FAMILY)
            for family in families]
        taken = sorted(set(names) & {n for split in setup.splits.values() for n in split})
        if taken:
            raise ConfigError(f"the validation shoes {taken} are in the dataset's splits; "
                              f"validation needs shoes that no split uses")
    elif name == "scans":
        names = scan_names()
    else:
        raise ConfigError(f"unknown shoe set {name!r}; expected one of {list(SHOE_SETS)}")
    if not names:
        raise ConfigError(f"shoe set {name!r} has no shoes"
                          + (" (no real scans found; see paths.scans_dir)" if name == "scans"
                             else ""))
    return names


# ---------------------------------------------------------------------------------------------
# Trials


def sample_placement(points_S: np.ndarray, camera, T_W_camera: np.ndarray,
                     rng: np.random.Generator, config: EvalConfig) -> np.ndarray:
    """A random upright pose of a shoe fully inside the camera's view (module docstring, 2).

    :param points_S: ``(P, 3)`` points of the shoe in S (its mesh vertices), metres.
    :param camera: the ``PinholeCamera`` of the rendered images.
    :param T_W_camera: (4, 4) camera pose in W; the table top is W's z = 0.
    :returns: (4, 4) ``T_W_shoe``: a yaw about W's z and a point on the table.
    :raises GeometryError: if no placement was found in ``config.max_placement_tries`` draws.
    """
    from ptpnet_core.render import upright_pose

    points_S = np.asarray(points_S, dtype=np.float64)
    T_camera_W = se3.invert(T_W_camera)
    K_inv = np.linalg.inv(camera.K)
    origin_W = T_W_camera[:3, 3]
    margin = config.margin_px
    for _ in range(config.max_placement_tries):
        u, v = rng.uniform(0, camera.width), rng.uniform(0, camera.height)
        yaw = rng.uniform(-np.pi, np.pi)
        # Pixel centres are at integers (OpenCV), so the image spans [-0.5, size - 0.5].
        ray_W = T_W_camera[:3, :3] @ (K_inv @ np.array([u - 0.5, v - 0.5, 1.0]))
        if ray_W[2] >= -1e-9:
            continue  # the ray never reaches the table
        hit = origin_W - origin_W[2] / ray_W[2] * ray_W
        T_W_shoe = upright_pose(yaw, hit[0], hit[1])
        T_camera_shoe = T_camera_W @ T_W_shoe
        if not config.min_depth_m <= T_camera_shoe[2, 3] <= config.max_depth_m:
            continue
        points_cam = points_S @ T_camera_shoe[:3, :3].T + T_camera_shoe[:3, 3]
        if points_cam[:, 2].min() <= 0.05:
            continue
        uv = points_cam[:, :2] / points_cam[:, 2:] * [camera.fx, camera.fy] + [camera.cx,
                                                                               camera.cy]
        inside = (uv[:, 0] >= margin - 0.5) & (uv[:, 0] <= camera.width - 0.5 - margin) \
            & (uv[:, 1] >= margin - 0.5) & (uv[:, 1] <= camera.height - 0.5 - margin)
        if inside.all():
            return T_W_shoe
    raise GeometryError(f"no placement with the whole shoe in view and its origin "
                        f"{config.min_depth_m}–{config.max_depth_m} m from the camera in "
                        f"{config.max_placement_tries} draws")


def _image_box(points_cam: np.ndarray, camera) -> tuple[np.ndarray, float, float]:
    """Pixel bounding box ``[u0, v0, u1, v1]`` and the depth range of points in front."""
    front = points_cam[points_cam[:, 2] > 1e-3]
    if len(front) == 0:
        return np.array([np.inf, np.inf, -np.inf, -np.inf]), np.inf, np.inf
    uv = front[:, :2] / front[:, 2:] * [camera.fx, camera.fy] + [camera.cx, camera.cy]
    return (np.concatenate([uv.min(axis=0), uv.max(axis=0)]), float(front[:, 2].min()),
            float(front[:, 2].max()))


def _unoccluding(distractors, shoe_points_S, T_camera_L, T_L_shoe, camera) -> tuple:
    """The distractors that cannot hide any of the shoe: those whose image box misses the
    shoe's, or that lie wholly behind it."""
    shoe_cam = se3.transform_points(T_camera_L @ T_L_shoe, shoe_points_S)
    shoe_box, _, shoe_far = _image_box(shoe_cam, camera)
    kept = []
    for d in distractors:
        box, near, _ = _image_box(se3.transform_points(T_camera_L @ d.T_W_object,
                                                       d.mesh.vertices), camera)
        overlaps = box[0] <= shoe_box[2] and shoe_box[0] <= box[2] \
            and box[1] <= shoe_box[3] and shoe_box[1] <= box[3]
        if not overlaps or near > shoe_far:
            kept.append(d)
    return tuple(kept)


def dataset_plan_seed(dataset_seed: int, name: str) -> int:
    """The expert-plan seed ``dataset.generate_shoe`` gives shoe ``name`` (first of the three
    child sequences of its seed sequence)."""
    from ptpnet_core.dataset import shoe_seed_sequence

    return int(shoe_seed_sequence(dataset_seed, name).spawn(3)[0].generate_state(1)[0])


@dataclass
class _ShoeCache:
    """Per-shoe state reused across a run's trials."""

    shoe: object
    sdf: object
    expert_S: np.ndarray | None  # noqa: N815 (frame suffix, as in T_S_E)
    plan_status: str


def _shoe_entry(name: str, setup: EvalSetup) -> _ShoeCache:
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.expert import plan_expert, shoe_sdf

    shoe = resolve_shoe(name)
    sdf = shoe_sdf(shoe, setup.judge.sdf_voxel_m)
    manifest = setup.manifest
    if manifest is not None and name in manifest.shoes:
        waypoints = np.asarray(manifest.shoes[name]["trajectory_S"], dtype=np.float64)
        return _ShoeCache(shoe, sdf, se3.waypoints_to_matrices(waypoints, project=False),
                          "success: from the dataset manifest")
    config = setup.dataset_config
    plan = plan_expert(shoe, config.planner, dataset_plan_seed(config.seed, name))
    return _ShoeCache(shoe, sdf, plan.waypoints_S if plan.success else None,
                      f"{plan.status}: {plan.reason}")


def trial_frame(shoe, rng: np.random.Generator, config: EvalConfig,
                setup: EvalSetup) -> tuple[np.ndarray, object]:
    """Steps 2–3 of a trial: ``shoe`` placed at random in the view and its scene rendered.

    :returns: ``T_W_shoe`` (4, 4) and the ``render.Frame``.
    """
    from ptpnet_core.render import SceneRenderer, random_scene

    T_W_shoe = sample_placement(shoe.mesh.vertices, setup.camera, setup.T_W_camera, rng,
                                config)
    # The scene is built around the shoe (frame L: W moved to under the shoe's origin) so
    # that the table and the distractors surround it wherever it stands.
    T_W_L = se3.make_transform(np.eye(3), [T_W_shoe[0, 3], T_W_shoe[1, 3], 0.0])
    T_L_shoe = se3.invert(T_W_L) @ T_W_shoe
    T_camera_L = se3.invert(setup.T_W_camera) @ T_W_L
    scene = random_scene(shoe, rng, T_W_shoe=T_L_shoe,
                         distractors=int(rng.integers(config.max_distractors + 1)))
    scene = replace(
        scene, table_size_m=config.table_size_m,
        table_resolution_m=config.table_resolution_m,
        distractors=_unoccluding(scene.distractors, shoe.mesh.vertices, T_camera_L,
                                 T_L_shoe, setup.camera))
    frame = SceneRenderer(scene, setup.camera).render(T_camera_L, rng, setup.depth_noise)
    return T_W_shoe, frame


#: ``trajectory_fn(frame, mask) -> (N, 4, 4) T_camera_E``: the policy under test. It gets the
#: rendered ``render.Frame`` (a real policy reads only ``gray`` and ``depth_m``) and the mask
#: to use; it may raise ``PtpnetError`` to give up on a frame.
TrajectoryFn = Callable[[object, np.ndarray], np.ndarray]
#: ``mask_fn(frame) -> (H, W) bool``: the segmenter under test; or a
#: ``mask_completion.Completion`` (its ``mask`` is used, its ``unet_mask`` scored too); or a
#: ``segment.Segmentation`` (its ``mask`` used; its first pass, zoomed pass scored too).
MaskFn = Callable[[object], np.ndarray]
#: ``refine_fn(trajectory_cam, frame, mask) -> refine.Refinement``: what the cell does to a
#: prediction before executing it.
RefineFn = Callable[[np.ndarray, object, np.ndarray], object]


def run_trials(trajectory_fn: TrajectoryFn, mask_fn: MaskFn | None, shoe_names: Sequence[str],
               n: int, seed: int, config: EvalConfig, setup: EvalSetup | None = None,
               progress: bool = True, refine_fn: RefineFn | None = None,
               oracle: str | None = None, indices: Sequence[int] | None = None,
               shoe_cache: dict | None = None) -> list[dict]:
    """Run ``n`` trials (module docstring, 1–5) and return one record per trial.

    :param mask_fn: the segmenter, or None to use the rendered ground-truth mask.
    :param refine_fn: applied to each prediction before it is executed (None: executed as
        predicted); the errors are those of the prediction itself.
    :param seed: trial i draws everything from ``default_rng([seed, i])``.
    :returns: per trial: ``index``, ``shoe``, ``family``, ``T_W_shoe`` (4×4 list), ``depth_m``
        (of the shoe's origin in the camera frame), ``success``, ``outcome``, ``message``,
        ``iou`` (of the mask PtPNet got; None without ``mask_fn``), ``unet_iou`` (of the
        UNet's own mask, one pass, before any completion; absent without ``mask_fn``),
        ``zoom_iou`` and ``zoom`` (where ``mask_fn`` returns a ``Segmentation``: the IoU after
        the second pass, and ``windows``, ``on_objects``), ``completion`` (where ``mask_fn``
        returns a ``Completion`` or ``Segmentation``: ``applied``, ``replaced``),
        ``translation_error_m`` and
        ``rotation_error_rad`` (per waypoint lists, None without a prediction or expert plan),
        ``expert_outcome`` (None when not judged), ``refinement`` (None without ``refine_fn`` or a
        prediction, else ``applied``, ``intrusion_before_mm``, ``intrusion_after_mm``,
        ``max_shift_mm``, ``rejected``, ``route`` (the training shoe whose route was executed
        instead of the prediction's approach, or None), ``routes_tried``), ``oracle`` (with
        ``oracle``: whether the shoe had an expert plan to take the part from); with
        ``config.execute``, for every trajectory that was executed: ``executed_outcome`` (the
        judge's verdict on the path the arm executes, :func:`execute_on_arm`, or
        ``EXECUTION_REFUSED``), ``executed_message`` and, unless refused, ``executed_deviation_m``
        and ``executed_path_s`` (how long the hook path takes after the transfer from home).
    :param oracle: one of ``ORACLE_PARTS``, or None: that part of each prediction is replaced
        by the expert's at the same pose (:func:`with_expert_part`) before it is refined and
        executed; the errors stay the prediction's. Shoes without an expert plan keep the
        prediction whole.
    :param indices: run only these of the ``n`` trials (each as it would run among all ``n``:
        a part of the trials for one of several processes); None: all of them.
    :param shoe_cache: a dict to keep the shoes' meshes, grids and expert plans in across
        calls (None: a new one).
    :raises ConfigError: for n < 1, no shoes, an unknown oracle part, an index outside
        ``range(n)``, or ``config.execute`` with a ``setup`` loaded without the arm.
    """
    from tqdm import tqdm

    from ptpnet_core.judge import Outcome, densify_waypoints, judge_pick

    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"n must be an integer >= 1 trials, got {n!r}")
    if not shoe_names:
        raise ConfigError("no shoes to evaluate on")
    if oracle is not None:
        _check_oracle(oracle)
    indices = range(n) if indices is None else [int(i) for i in indices]
    if any(not 0 <= i < n for i in indices):
        raise ConfigError(f"trial indices must lie in [0, {n}), got {list(indices)}")
    setup = load_setup(config) if setup is None else setup
    if config.execute and setup.robot is None:
        raise ConfigError("config.execute needs the arm: pass a setup loaded with it "
                          "(load_setup(config)), or none")
    cache: dict[str, _ShoeCache] = {} if shoe_cache is None else shoe_cache
    records = []
    bar = tqdm(indices, desc="eval", unit="trial", disable=not progress)
    successes = 0
    for i in bar:
        name = shoe_names[i % len(shoe_names)]
        if name not in cache:
            cache[name] = _shoe_entry(name, setup)
        entry = cache[name]
        shoe = entry.shoe
        T_W_shoe, frame = trial_frame(shoe, np.random.default_rng([seed, i]), config, setup)
        record = {"index": i, "shoe": name, "family": shoe.family,
                  "T_W_shoe": T_W_shoe.tolist(), "depth_m": float(frame.T_camera_shoe[2, 3]),
                  "iou": None, "translation_error_m": None, "rotation_error_rad": None,
                  "expert_outcome": None, "refinement": None}
        mask = frame.mask
        if mask_fn is not None:
            segmented = mask_fn(frame)
            if isinstance(segmented, Segmentation):
                record["unet_iou"] = float(mask_iou(segmented.first_pass, frame.mask))
                record["zoom_iou"] = float(mask_iou(segmented.unet_mask, frame.mask))
                record["zoom"] = {"windows": len(segmented.zoom.windows),
                                  "on_objects": bool(segmented.zoom.on_objects)}
                if segmented.completion is not None:
                    record["completion"] = {"applied": bool(segmented.completion.applied),
                                            "replaced": bool(segmented.completion.replaced)}
                segmented = segmented.mask
            elif isinstance(segmented, Completion):
                record["unet_iou"] = float(mask_iou(segmented.unet_mask, frame.mask))
                record["completion"] = {"applied": bool(segmented.applied),
                                        "replaced": bool(segmented.replaced)}
                segmented = segmented.mask
            mask = np.asarray(segmented, dtype=bool)
            record["iou"] = float(mask_iou(mask, frame.mask))
            record.setdefault("unet_iou", record["iou"])
        expert_cam = None if entry.expert_S is None else frame.T_camera_shoe @ entry.expert_S
        try:
            trajectory_cam = np.asarray(trajectory_fn(frame, mask), dtype=np.float64)
            executed_cam = trajectory_cam
            if oracle is not None:
                record["oracle"] = expert_cam is not None
                if expert_cam is not None:
                    executed_cam = with_expert_part(trajectory_cam, expert_cam, oracle)
            unsafe = ""
            if refine_fn is not None:
                refinement = refine_fn(executed_cam, frame, mask)
                executed_cam = refinement.trajectory
                unsafe = rejection(refinement, config.refine)
                record["refinement"] = {
                    "applied": bool(refinement.applied),
                    "intrusion_before_mm": 1e3 * refinement.intrusion_before_m,
                    "intrusion_after_mm": 1e3 * refinement.intrusion_after_m,
                    "max_shift_mm": 1e3 * refinement.max_shift_m,
                    "rejected": bool(unsafe),
                    "route": refinement.route or None,
                    "routes_tried": int(refinement.routes_tried)}
            reach = float(np.linalg.norm(executed_cam[:, :3, 3], axis=1).max())
            if reach > config.max_reach_m:
                raise GeometryError(f"a predicted waypoint is {reach:.2f} m from the camera, "
                                    f"beyond max_reach_m {config.max_reach_m} m")
            path_W = densify_waypoints(setup.T_W_camera @ executed_cam, setup.hook,
                                       setup.judge.max_step_m)
        except PtpnetError as exc:
            verdict_outcome, success, message = Outcome.BAD_INPUT.value, False, \
                f"no trajectory to execute: {exc}"
            trajectory_cam = None
        else:
            if unsafe:
                # Not executed, as the cell's inference node does not publish it.
                verdict_outcome, success, message = Outcome.UNSAFE_APPROACH.value, False, \
                    f"not executed: {unsafe}"
            else:
                verdict = judge_pick(shoe, T_W_shoe, path_W, setup.hook, setup.judge,
                                     sdf=entry.sdf)
                verdict_outcome, success, message = verdict.outcome.value, verdict.success, \
                    verdict.message
                if config.execute:
                    _judge_executed(record, setup.T_W_camera @ executed_cam, shoe, T_W_shoe,
                                    setup, config, entry.sdf)
        record.update(success=bool(success), outcome=verdict_outcome, message=message)
        if expert_cam is not None:
            if trajectory_cam is not None and trajectory_cam.shape == expert_cam.shape:
                dt, dr = pose_errors(trajectory_cam, expert_cam)
                record["translation_error_m"] = dt.tolist()
                record["rotation_error_rad"] = dr.tolist()
            if config.judge_expert:
                expert_path = densify_waypoints(T_W_shoe @ entry.expert_S, setup.hook,
                                                setup.judge.max_step_m)
                record["expert_outcome"] = judge_pick(shoe, T_W_shoe, expert_path, setup.hook,
                                                      setup.judge, sdf=entry.sdf).outcome.value
        records.append(record)
        successes += record["success"]
        bar.set_postfix(success=f"{successes}/{len(records)}")
    bar.close()
    for record in records:
        record["plan_status"] = cache[record["shoe"]].plan_status
    return records


#: ``executed_outcome`` of a trial whose trajectory the arm's IK or timing refused (out of
#: reach, a joint limit, ...): the cell's streamer refuses it the same way.
EXECUTION_REFUSED = "refused"


def execute_on_arm(waypoints_W: np.ndarray, robot, path_bound_m: float,
                   control_rate_hz: float = 125.0) -> tuple[np.ndarray, object]:
    """The hook poses the arm executes for ``waypoints_W`` (N, 4, 4) T_base_E: the cell's
    ``trajectory_streamer`` (IK from the robot's home, densified to ``path_bound_m``; ruckig
    timing at ``control_rate_hz``) and ``sim_arm`` (forward kinematics of every setpoint, from
    home through the lift).

    :returns: ``(K, 4, 4)`` T_base_E per setpoint and the ``timing.TimedTrajectory``.
    :raises PtpnetError: (``UnreachableError``, ``TimingError``) naming why the streamer would
        refuse it.
    """
    from ptpnet_core.timing import time_joint_path

    path = robot.solve_trajectory_ik(waypoints_W, robot.home, max_dev_m=path_bound_m)
    trajectory = time_joint_path(path, robot.limits, control_rate_hz=control_rate_hz)
    return robot.fk_batch(trajectory.positions), trajectory


def _judge_executed(record: dict, waypoints_W: np.ndarray, shoe, T_W_shoe: np.ndarray,
                    setup: EvalSetup, config: EvalConfig, sdf) -> None:
    """Fill ``record``'s ``executed_*`` fields (:func:`run_trials`)."""
    from ptpnet_core.judge import judge_pick

    try:
        path_W, trajectory = execute_on_arm(waypoints_W, setup.robot, config.path_bound_m)
    except PtpnetError as exc:
        record.update(executed_outcome=EXECUTION_REFUSED, executed_message=str(exc))
        return
    verdict = judge_pick(shoe, T_W_shoe, path_W, setup.hook, setup.judge, sdf=sdf)
    record.update(executed_outcome=verdict.outcome.value, executed_message=verdict.message,
                  executed_deviation_m=float(trajectory.max_deviation_m),
                  executed_path_s=float(trajectory.duration_s - trajectory.path_start_s))


def rate_figures(successes: int, n: int) -> dict:
    """``n``, ``successes``, ``success_rate`` and its Wilson 95 % interval ``ci95``."""
    lo, hi = wilson_interval(successes, n)
    return {"n": n, "successes": successes, "success_rate": successes / n, "ci95": [lo, hi]}


def _spread(values: list[float], scale: float) -> dict:
    if not values:
        return {"mean": None, "median": None, "n": 0}
    a = np.asarray(values, dtype=np.float64) * scale
    return {"mean": float(a.mean()), "median": float(np.median(a)), "n": int(a.size)}


def summarise(records: list[dict]) -> dict:
    """The figures of a run's trial records (module docstring).

    :raises ConfigError: for no records.
    """
    from ptpnet_core.judge import Outcome

    if not records:
        raise ConfigError("no trials to summarise")
    n = len(records)
    successes = sum(r["success"] for r in records)
    figures = rate_figures(successes, n)
    groups: dict[str, dict[str, list[dict]]] = {"per_shoe": {}, "per_family": {}}
    for r in records:
        groups["per_shoe"].setdefault(r["shoe"], []).append(r)
        groups["per_family"].setdefault(r["family"], []).append(r)
    for key, by_name in groups.items():
        figures[key] = {name: rate_figures(sum(r["success"] for r in rs), len(rs))
                        for name, rs in sorted(by_name.items())}
    for name, rs in groups["per_shoe"].items():
        figures["per_shoe"][name]["family"] = rs[0]["family"]
    figures["outcomes"] = {o.value: sum(r["outcome"] == o.value for r in records)
                           for o in Outcome}
    ious = [r["iou"] for r in records if r["iou"] is not None]
    figures["mask_iou"] = float(np.mean(ious)) if ious else None
    unet_ious = [r["unet_iou"] for r in records if r.get("unet_iou") is not None]
    figures["unet_iou"] = float(np.mean(unet_ious)) if unet_ious else None
    zoomed = [r for r in records if r.get("zoom") is not None]
    figures["zoom_iou"] = float(np.mean([r["zoom_iou"] for r in zoomed])) if zoomed else None
    figures["zoom_passes"] = None
    if zoomed:
        figures["zoom_passes"] = {"trials": len(zoomed),
                           "second_pass": sum(r["zoom"]["windows"] > 0 for r in zoomed),
                           "on_objects": sum(r["zoom"]["on_objects"] for r in zoomed)}
    completed = [r["completion"] for r in records if r.get("completion") is not None]
    figures["mask_completion"] = None
    if completed:
        figures["mask_completion"] = {"trials": len(completed),
                                 "applied": sum(c["applied"] for c in completed),
                                 "replaced": sum(c["replaced"] for c in completed)}
    figures["translation_error_mm"] = _spread(
        [e for r in records if r["translation_error_m"] for e in r["translation_error_m"]],
        1000.0)
    figures["rotation_error_deg"] = _spread(
        [e for r in records if r["rotation_error_rad"] for e in r["rotation_error_rad"]],
        180.0 / math.pi)
    # Per waypoint (median over trials): where along the trajectory the error is.
    with_errors = [r for r in records if r["translation_error_m"]]
    figures["per_waypoint_error"] = None
    if with_errors:
        dt = np.array([r["translation_error_m"] for r in with_errors])
        dr = np.array([r["rotation_error_rad"] for r in with_errors])
        figures["per_waypoint_error"] = {
            "translation_mm": [float(v) for v in 1000.0 * np.median(dt, axis=0)],
            "rotation_deg": [float(v) for v in np.degrees(np.median(dr, axis=0))]}
    judged = [r for r in records if r["expert_outcome"] is not None]
    figures["expert"] = None
    if judged:
        figures["expert"] = {
            **rate_figures(sum(r["expert_outcome"] == Outcome.PICKED.value for r in judged),
                    len(judged)),
            "outcomes": {o.value: sum(r["expert_outcome"] == o.value for r in judged)
                         for o in Outcome}}
    refined = [r["refinement"] for r in records if r.get("refinement") is not None]
    figures["refinement"] = None
    if refined:
        moved = [r for r in refined if r["applied"]]
        figures["refinement"] = {
            "trials": len(refined),
            "short_of_clearance": sum(r["intrusion_before_mm"] > 0 for r in refined),
            "moved": len(moved),
            "still_short": sum(r["intrusion_after_mm"] > 0.2 for r in refined),
            "rejected": sum(bool(r.get("rejected")) for r in refined),
            "max_shift_mm_median": float(np.median([r["max_shift_mm"] for r in moved]))
            if moved else None}
        # The training routes tried where the prediction was rejected (ptpnet_core.routes).
        fell_back = [r for r in records if (r.get("refinement") or {}).get("routes_tried")]
        routed = [r for r in fell_back if r["refinement"].get("route")]
        figures["refinement"]["fallback"] = {
            "trials": len(fell_back), "routed": len(routed),
            "picked": sum(r["success"] for r in routed),
            "routes": sorted({r["refinement"]["route"] for r in routed})}
    figures["executed"] = _executed_figures(records)
    figures["plans"] = {r["shoe"]: r["plan_status"] for r in records if "plan_status" in r}
    return figures


def _executed_figures(records: list[dict]) -> dict | None:
    """``executed`` of :func:`summarise`: None unless trials were executed on the arm."""
    from ptpnet_core.judge import Outcome

    executed = [r for r in records if r.get("executed_outcome") is not None]
    if not executed:
        return None
    reached = [r for r in executed if r["executed_outcome"] != EXECUTION_REFUSED]
    picked = sum(r["executed_outcome"] == Outcome.PICKED.value for r in reached)
    figures = {"trials": len(executed), "refused": len(executed) - len(reached),
               "reached": len(reached)}
    if reached:
        figures.update(rate_figures(picked, len(reached)))
        figures.update(
            plan_successes=sum(r["success"] for r in reached),
            outcomes={o.value: sum(r["executed_outcome"] == o.value for r in reached)
                      for o in Outcome},
            max_deviation_mm=1e3 * max(r["executed_deviation_m"] for r in reached),
            path_s_median=float(np.median([r["executed_path_s"] for r in reached])))
    return figures


# ---------------------------------------------------------------------------------------------
# The networks


def model_path(path: str | Path, what: str) -> Path:
    """The checkpoint file of a model folder (its ``model.pt``) or the file itself.

    :raises CheckpointError: if there is none, saying what was looked for.
    """
    from ptpnet_core.checkpoint import CheckpointError

    path = Path(path)
    file = path / "model.pt" if path.is_dir() else path
    if not file.is_file():
        hint = {"unet": "train one with `ptpnet train unet` or evaluate with --gt-mask",
                "ptpnet": "train one with `ptpnet train ptpnet`"}.get(what, "")
        raise CheckpointError(f"no {what} model at {path} (expected a folder holding model.pt "
                              f"or a checkpoint file){'; ' + hint if hint else ''}")
    return file


def _trial_functions(trajectory_file: Path, unet_file: Path | None, config: EvalConfig,
                     setup: EvalSetup) -> tuple[TrajectoryFn, MaskFn | None, RefineFn | None]:
    """The trajectory, mask and refinement functions :func:`run_trials` calls for these models
    (``unet_file`` None: the rendered mask; the refinement None when ``config`` disables it)."""
    from ptpnet_core.predictor import MaskPredictor, TrajectoryPredictor
    from ptpnet_core.routes import library_beside, refine_with_fallback

    predictor = TrajectoryPredictor.from_checkpoint(trajectory_file, config.device)
    library = library_beside(trajectory_file, predictor.config.n_waypoints)
    mask_fn = None
    if unet_file is not None:
        segmenter = MaskPredictor.from_checkpoint(unet_file, config.device,
                                                  config.mask_threshold)

        def mask_fn(frame):
            return segment_frame(segmenter, frame.gray, frame.depth_m, frame.camera.K,
                                 config.zoom, config.completion)

    def trajectory_fn(frame, mask):
        return predictor.predict(frame.gray, frame.depth_m, mask, frame.camera.K)

    def refine_fn(trajectory_cam, frame, mask):
        return refine_with_fallback(trajectory_cam, frame.depth_m, mask, frame.camera.K,
                                    setup.hook, config.refine, library)

    return trajectory_fn, mask_fn, refine_fn if config.refine.enabled else None


# One worker process's models, setup and shoes (:func:`_worker_start`), reused by its chunks.
_WORKER: dict = {}


def _worker_start(trajectory_file: Path, unet_file: Path | None, config: EvalConfig) -> None:
    import torch

    torch.set_num_threads(1)
    setup = load_setup(config)
    _WORKER.update(config=config, setup=setup, shoes={},
                   functions=_trial_functions(trajectory_file, unet_file, config, setup))


def _worker_trials(job: tuple) -> list[dict]:
    names, n, seed, oracle, indices = job
    trajectory_fn, mask_fn, refine_fn = _WORKER["functions"]
    return run_trials(trajectory_fn, mask_fn, names, n, seed, _WORKER["config"],
                      _WORKER["setup"], progress=False, refine_fn=refine_fn, oracle=oracle,
                      indices=indices, shoe_cache=_WORKER["shoes"])


def _parallel_trials(trajectory_file: Path, unet_file: Path | None, names: list[str], n: int,
                     seed: int, config: EvalConfig, oracle: str | None, workers: int,
                     progress: bool) -> list[dict]:
    """:func:`run_trials`'s records of all ``n`` trials, run by ``workers`` processes on
    interleaved parts of them (the same records as one process: trial i depends on
    ``(seed, i)`` only)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    from tqdm import tqdm

    # Interleaved chunks of about a quarter of a worker's share each: every chunk meets every
    # shoe, and the bar moves four times per worker.
    step = workers * 4
    chunks = [list(range(k, n, step)) for k in range(min(step, n))]
    context = multiprocessing.get_context("spawn")
    records: list[dict] = []
    try:
        with ProcessPoolExecutor(workers, mp_context=context, initializer=_worker_start,
                                 initargs=(trajectory_file, unet_file, config)) as pool, \
                tqdm(total=n, desc="eval", unit="trial", disable=not progress) as bar:
            for part in pool.map(_worker_trials,
                                 [(names, n, seed, oracle, c) for c in chunks]):
                records += part
                bar.update(len(part))
                bar.set_postfix(success=f"{sum(r['success'] for r in records)}/{len(records)}")
    except BrokenProcessPool:
        raise PtpnetError(f"an evaluation worker process died after {len(records)} of {n} "
                          "trials (out of memory? a calling script without the "
                          "`if __name__ == \"__main__\":` guard?); run again with fewer "
                          "workers, or 1") from None
    return sorted(records, key=lambda r: r["index"])


def evaluate(ptpnet_ckpt: str | Path, unet_ckpt: str | Path | None, shoes: str = "held-out",
             n: int = 100, seed: int = 0, config: EvalConfig | None = None,
             gt_mask: bool = False, progress: bool = True, oracle: str | None = None,
             workers: int = 1) -> dict:
    """Evaluate a trained PtPNet (with a UNet, or the ground-truth mask) in simulation.

    :param ptpnet_ckpt: a PtPNet checkpoint or a model folder holding ``model.pt``.
    :param unet_ckpt: the same for the UNet (unused, may be None, with ``gt_mask``).
    :param shoes: the shoe set, one of ``SHOE_SETS``.
    :param n: trials.
    :param seed: seeds every trial.
    :param config: how trials are made (default ``config/eval.yaml``).
    :param gt_mask: use the rendered mask instead of the UNet's.
    :param oracle: a diagnostic, one of ``ORACLE_PARTS`` or None: that part of each prediction
        is replaced by the expert's (:func:`run_trials`).
    :param workers: processes that share the trials (each a single-threaded copy of the models;
        the records are those of one process). They are spawned, so a script that calls this
        with ``workers`` > 1 needs the usual ``if __name__ == "__main__":`` guard.
    :returns: :func:`summarise`'s figures plus ``shoes`` (the set), ``shoe_names``, ``seed``,
        ``gt_mask``, ``oracle`` (None, or ``part``, ``trials`` and ``applied``: in how many
        trials the shoe had an expert plan to take it from), ``models`` (the checkpoint
        paths), ``workers``, ``seconds`` and ``trials`` (the records, errors in mm and
        degrees).
    :raises CheckpointError: if a model is missing or of the wrong kind.
    :raises ConfigError: for a bad set, ``n``, ``workers`` or config.
    """
    started = time.perf_counter()
    config = load_eval_config() if config is None else config
    if shoes not in SHOE_SETS:
        raise ConfigError(f"unknown shoe set {shoes!r}; expected one of {list(SHOE_SETS)}")
    if oracle is not None:
        _check_oracle(oracle)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"n must be an integer >= 1 trials, got {n!r}")
    trajectory_file = model_path(ptpnet_ckpt, "ptpnet")
    unet_file = None
    if not gt_mask:
        if unet_ckpt is None:
            raise ConfigError("a UNet checkpoint is needed unless gt_mask is set")
        unet_file = model_path(unet_ckpt, "unet")
    setup = load_setup(config)
    names = shoe_set(shoes, setup)
    if workers == 1 or n == 1:
        trajectory_fn, mask_fn, refine_fn = _trial_functions(trajectory_file, unet_file,
                                                             config, setup)
        records = run_trials(trajectory_fn, mask_fn, names, n, seed, config, setup, progress,
                             refine_fn=refine_fn, oracle=oracle)
    else:
        # The files are checked here, so that a wrong one is named before any worker starts;
        # the workers build the networks.
        from ptpnet_core.checkpoint import load_checkpoint

        load_checkpoint(trajectory_file, kind="ptpnet")
        if unet_file is not None:
            load_checkpoint(unet_file, kind="unet")
        records = _parallel_trials(trajectory_file, unet_file, names, n, seed, config, oracle,
                                   min(workers, n), progress)
    figures = summarise(records)
    figures["oracle"] = None if oracle is None else {
        "part": oracle, "trials": len(records),
        "applied": sum(bool(r.get("oracle")) for r in records)}
    for r in records:
        for key, scale, unit in (("translation_error_m", 1000.0, "mm"),
                                 ("rotation_error_rad", 180.0 / math.pi, "deg")):
            values = r.pop(key)
            name = key.rsplit("_", 1)[0] + f"_{unit}"
            r[name] = None if values is None else [v * scale for v in values]
    figures.update(shoes=shoes, shoe_names=list(names), seed=seed, gt_mask=gt_mask,
                   refine=config.refine.enabled,
                   path_bound_m=config.path_bound_m if config.execute else None,
                   completion=None if gt_mask else config.completion.enabled,
                   zoom=None if gt_mask else config.zoom.enabled,
                   models={"ptpnet": str(trajectory_file),
                           "unet": None if unet_file is None else str(unet_file)},
                   workers=workers, seconds=time.perf_counter() - started, trials=records)
    return figures
