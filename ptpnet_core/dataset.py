"""The training dataset: shoes → one expert trajectory each → 216 rig views each → files, and a
torch ``Dataset`` that reads them back (with augmentation when asked).

For every shoe of the splits (``splits.py``; train and held-out alike), ``make_dataset``

1. plans one expert trajectory ``W_S`` (N poses T_S_E) with a seed fixed by the dataset seed
   and the shoe's name; a shoe whose plan fails is reported in the manifest's ``failures`` and
   skipped;
2. renders its rig views (``rig.rig_views``: 3 cameras × 72 turntable stops by default) with
   the D435 depth model, each view with a scene drawn from a seeded per-shoe pool of
   ``scenes_per_shoe`` random scenes (shoe material, table, distractors; building a scene
   costs about half a second, rendering a view a few milliseconds) and its own random light;
3. stores each view's gray, depth and mask PNGs, its ``T_camera_shoe`` and its camera-frame
   trajectory ``T_camera_shoe · W_S``.

With ``roll.enabled`` it adds ``roll.views_per_shoe`` views of the shoe rolled about its
heel→toe axis by up to ``roll.max_deg`` (a random rig camera and stop each), resting on the
turntable; their trajectory is ``W_S`` rotated with the shoe except the lift, which stays
``planner.lift_height_m`` straight up from the goal in the table frame
(``augment.roll_trajectory``). These are not re-planned, so the approach is only as free as the
upright plan carried with the shoe.

Images are stored at ``width × height`` (default 320×240, intrinsics ``camera.resized``): 45
shoes × 216 views at 640×480 would need about four times the disk. Shoes are generated in
parallel over ``workers`` processes. The layout is documented in ``docs/dataset_format.md``.
"""

from __future__ import annotations

import json
import os
import zlib
from collections import Counter
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import torch.utils.data
import yaml

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.depth_model import DepthNoiseModel
from ptpnet_core.errors import ConfigError, PtpnetError, ShoeFormatError
from ptpnet_core.expert import ExpertConfig
from ptpnet_core.rig import DEPTH_SCALE_M, RigConfig, depth_to_png16
from ptpnet_core.splits import SPLIT_NAMES, SplitConfig, Splits, make_splits

DATASET_FORMAT = "ptpnet-dataset"
DATASET_VERSION = 1
MANIFEST_NAME = "manifest.json"
DEFAULT_OUT_DIR = Path("data") / "ptpnet"
IMAGE_KINDS = ("gray", "depth", "mask")


# ---------------------------------------------------------------------------------------------
# Configuration


def _check_int(name: str, value, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ConfigError(f"dataset.{name} must be an integer in [{low}, {high}], got {value!r}")
    return value


def _check_fields(cls, section: str, data) -> dict:
    if not isinstance(data, dict):
        raise ConfigError(f"{section} must be a mapping, got {type(data).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{section} has unknown keys {unknown}; expected some of "
                          f"{sorted(known)}")
    return data


@dataclass(frozen=True)
class RollConfig:
    """Extra views of rolled shoes (beyond the paper; its Experiment 4's condition).

    :param enabled: render them.
    :param max_deg: the roll is drawn uniformly in ±this, degrees.
    :param views_per_shoe: rolled views per shoe.
    :raises ConfigError: naming the bad field.
    """

    enabled: bool = False
    max_deg: float = 35.0
    views_per_shoe: int = 72

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ConfigError(f"roll.enabled must be true or false, got {self.enabled!r}")
        if isinstance(self.max_deg, bool) or not isinstance(self.max_deg, (int, float)) \
                or not 0 < self.max_deg <= 60:
            raise ConfigError(f"roll.max_deg must be a number in (0, 60], got {self.max_deg!r}")
        _check_int("roll.views_per_shoe", self.views_per_shoe, 1, 10_000)


@dataclass(frozen=True)
class DatasetConfig:
    """Everything ``make_dataset`` needs (defaults in ``config/dataset.yaml``).

    :param camera: full-resolution intrinsics (``config/camera.yaml``); resized for storage.
    :param seed: seeds every plan, scene, light and noise (per shoe, with its name).
    :param width: stored image width, pixels.
    :param height: stored image height, pixels.
    :param depth_noise: the D435 model applied to the depth, or None for noise-free depth.
    :param rig: the capture rig.
    :param planner: the expert planner.
    :param splits: which shoes, in which split.
    :param roll: extra rolled views.
    :param scenes_per_shoe: size of each shoe's pool of random scenes.
    :param max_distractors: each scene has 0 … this many distractor objects.
    :param table_resolution_m: texel size of the table texture, metres.
    :param min_mask_px: views whose visible shoe has fewer pixels are not stored.
    :param png_compression: OpenCV PNG compression level, 0–9.
    :raises ConfigError: naming the bad field.
    """

    camera: PinholeCamera
    seed: int = 0
    width: int = 320
    height: int = 240
    depth_noise: DepthNoiseModel | None = field(default_factory=DepthNoiseModel)
    rig: RigConfig = field(default_factory=RigConfig)
    planner: ExpertConfig = field(default_factory=ExpertConfig)
    splits: SplitConfig = field(default_factory=SplitConfig)
    roll: RollConfig = field(default_factory=RollConfig)
    scenes_per_shoe: int = 12
    max_distractors: int = 2
    table_resolution_m: float = 0.003
    min_mask_px: int = 50
    png_compression: int = 3

    def __post_init__(self) -> None:
        _check_int("seed", self.seed, 0, 2**32 - 1)
        _check_int("width", self.width, 16, 4096)
        _check_int("height", self.height, 16, 4096)
        _check_int("scenes_per_shoe", self.scenes_per_shoe, 1, 10_000)
        _check_int("max_distractors", self.max_distractors, 0, 10)
        _check_int("min_mask_px", self.min_mask_px, 0, 10**7)
        _check_int("png_compression", self.png_compression, 0, 9)
        if isinstance(self.table_resolution_m, bool) \
                or not isinstance(self.table_resolution_m, (int, float)) \
                or not 1e-4 <= self.table_resolution_m <= 0.05:
            raise ConfigError(f"dataset.table_resolution_m must be in [1e-4, 0.05] m, got "
                              f"{self.table_resolution_m!r}")
        if abs(self.width / self.height - self.camera.width / self.camera.height) > 0.02:
            raise ConfigError(f"dataset size {self.width}x{self.height} does not keep the "
                              f"camera's aspect ratio ({self.camera.width}x{self.camera.height})")

    @property
    def stored_camera(self) -> PinholeCamera:
        """The intrinsics of the stored images."""
        return self.camera.resized(self.width, self.height)

    def to_dict(self) -> dict:
        """Plain JSON-ready data that ``from_dict`` reads back."""
        return {
            "seed": self.seed, "width": self.width, "height": self.height,
            "camera": asdict(self.camera),
            "depth_noise": None if self.depth_noise is None else asdict(self.depth_noise),
            "rig": {k: list(v) if isinstance(v, tuple) else v
                    for k, v in asdict(self.rig).items()},
            "planner": self.planner.to_dict(), "splits": self.splits.to_dict(),
            "roll": asdict(self.roll), "scenes_per_shoe": self.scenes_per_shoe,
            "max_distractors": self.max_distractors,
            "table_resolution_m": self.table_resolution_m, "min_mask_px": self.min_mask_px,
            "png_compression": self.png_compression,
        }

    @classmethod
    def from_dict(cls, data: dict, base_dir: Path | None = None) -> DatasetConfig:
        """Build from a mapping. ``camera`` may be a file name (relative to ``base_dir``, default
        the config directory) or a mapping of intrinsics; ``rig`` and ``planner`` a file name,
        a mapping of fields, or a mapping with ``file`` and fields overriding the file's;
        ``depth_noise`` may be a mapping, ``null`` (no noise) or absent (the camera file's
        ``depth_noise`` block).

        :raises ConfigError: on unknown keys, missing files or bad values.
        """
        data = dict(_check_fields(cls, "dataset config", data))
        if base_dir is None:
            from ptpnet_core.paths import config_dir

            base_dir = config_dir()
        camera_file = None
        camera = data.get("camera", "camera.yaml")
        if isinstance(camera, str):
            camera_file = Path(base_dir) / camera
            camera = PinholeCamera.from_yaml(camera_file)
        else:
            camera = PinholeCamera.from_dict(camera)
        data["camera"] = camera
        if "depth_noise" not in data:
            data["depth_noise"] = (DepthNoiseModel.from_yaml(camera_file) if camera_file
                                   else DepthNoiseModel())
        elif data["depth_noise"] is not None:
            data["depth_noise"] = DepthNoiseModel.from_dict(data["depth_noise"])
        rig = _file_and_overrides(data.get("rig", "rig.yaml"), base_dir, "rig")
        data["rig"] = RigConfig.from_dict({**asdict(RigConfig.from_yaml(rig[0])), **rig[1]}
                                          if rig[0] else rig[1])
        planner = _file_and_overrides(data.get("planner", "planner.yaml"), base_dir, "planner")
        if planner[0]:
            from ptpnet_core.expert import load_expert_config

            data["planner"] = ExpertConfig.from_dict(
                {**load_expert_config(planner[0]).to_dict(), **planner[1]})
        else:
            data["planner"] = ExpertConfig.from_dict(planner[1])
        data["splits"] = SplitConfig.from_dict(data.get("splits"))
        roll = data.get("roll")
        data["roll"] = RollConfig(**_check_fields(RollConfig, "roll", roll)) if roll \
            else RollConfig()
        return cls(**data)


def _file_and_overrides(value, base_dir: Path, section: str) -> tuple[Path | None, dict]:
    """``(file or None, field overrides)`` of a ``rig``/``planner`` entry: a file name, a mapping
    of fields, or a mapping with ``file`` and fields that override the file's."""
    if isinstance(value, str):
        return Path(base_dir) / value, {}
    if not isinstance(value, dict):
        raise ConfigError(f"dataset.{section} must be a file name or a mapping, got "
                          f"{type(value).__name__}")
    overrides = dict(value)
    name = overrides.pop("file", None)
    if name is not None and not isinstance(name, str):
        raise ConfigError(f"dataset.{section}.file must be a file name, got {name!r}")
    return (Path(base_dir) / name if name else None), overrides


def load_dataset_config(path: str | Path | None = None) -> DatasetConfig:
    """Read ``config/dataset.yaml`` (or ``path``); file names inside it are relative to its
    folder.

    :raises ConfigError: if the file is missing, not YAML, or holds a bad value.
    """
    if path is None:
        from ptpnet_core.paths import config_dir

        path = config_dir() / "dataset.yaml"
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read dataset config {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"dataset config {path} is not valid YAML: {exc}") from exc
    return DatasetConfig.from_dict(data or {}, base_dir=path.parent)


# ---------------------------------------------------------------------------------------------
# Generation


def shoe_seed_sequence(seed: int, name: str) -> np.random.SeedSequence:
    """The seed sequence of one shoe: the dataset seed and a stable hash of the shoe's name, so
    that adding or removing shoes leaves every other shoe's data unchanged."""
    return np.random.SeedSequence([seed, zlib.crc32(name.encode())])


def _write_png(path: Path, image: np.ndarray, compression: int) -> None:
    import cv2

    if not cv2.imwrite(str(path), image, [cv2.IMWRITE_PNG_COMPRESSION, compression]):
        raise ShoeFormatError(f"could not write {path}")


def _view_jobs(config: DatasetConfig, shoe, rng: np.random.Generator) -> list[dict]:
    """Every view to render: the rig's, then the rolled ones (``T_table_shoe`` set)."""
    from ptpnet_core.augment import rolled_pose
    from ptpnet_core.rig import rig_views

    views = rig_views(config.rig)
    jobs = [{"stem": v.stem, "camera_index": v.camera_index, "stop": v.stop, "roll_deg": 0.0,
             "T_camera_table": v.T_camera_shoe, "T_table_shoe": None} for v in views]
    if config.roll.enabled:
        for k in range(config.roll.views_per_shoe):
            v = views[int(rng.integers(len(views)))]
            roll_deg = float(rng.uniform(-config.roll.max_deg, config.roll.max_deg))
            jobs.append({"stem": f"r{k:03d}_{v.stem}", "camera_index": v.camera_index,
                         "stop": v.stop, "roll_deg": roll_deg, "T_camera_table": v.T_camera_shoe,
                         "T_table_shoe": rolled_pose(shoe.mesh.vertices, np.radians(roll_deg))})
    return jobs


def view_trajectory(W_S: np.ndarray, T_camera_shoe: np.ndarray, T_camera_table: np.ndarray,
                    T_table_shoe: np.ndarray | None, lift_height_m: float) -> np.ndarray:
    """The (N, 4, 4) label of one view: the expert's ``W_S`` seen from the view's camera,
    ``T_camera_shoe · W_S``; for a rolled view (``T_table_shoe`` not None) the approach rolled
    with the shoe and the lift straight up in the table frame (``augment.roll_trajectory``)."""
    from ptpnet_core.augment import roll_trajectory

    if T_table_shoe is None:
        return T_camera_shoe @ W_S
    return T_camera_table @ roll_trajectory(W_S, T_table_shoe, lift_height_m)


def map_jobs(fn, jobs: list, workers: int, desc: str, progress: bool):
    """Yield ``fn(job)`` for every job, in completion order, with a progress bar over them:
    in this process for ``workers`` 1, else in that many spawned processes (the renderer's
    numba kernels and torch are not fork-safe to share)."""
    from tqdm import tqdm

    with tqdm(total=len(jobs), desc=desc, unit="shoe", disable=not progress) as bar:
        if workers == 1 or len(jobs) <= 1:
            for job in jobs:
                yield fn(job)
                bar.update()
            return
        import multiprocessing

        with multiprocessing.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
            for result in pool.imap_unordered(fn, jobs):
                yield result
                bar.update()


def generate_shoe(config: DatasetConfig, root: str | Path, split: str, name: str) -> dict:
    """Plan, render and write one shoe under ``root/shoes/<name>/``.

    :returns: its manifest record; ``status`` is ``success`` or why it was skipped (the plan's
        status, or ``render_failed``), with ``reason``.
    """
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.expert import plan_expert
    from ptpnet_core.render import Lighting, SceneRenderer, random_scene
    from ptpnet_core.se3 import matrices_to_waypoints

    shoe = resolve_shoe(name)
    plan_seq, scene_seq, view_seq = shoe_seed_sequence(config.seed, name).spawn(3)
    plan_seed = int(plan_seq.generate_state(1)[0])
    record = {"name": name, "family": shoe.family, "split": split, "plan_seed": plan_seed}
    plan = plan_expert(shoe, config.planner, plan_seed)
    if not plan.success:
        return {**record, "status": plan.status, "reason": plan.reason}
    camera = config.stored_camera
    scene_rng = np.random.default_rng(scene_seq)
    view_rng = np.random.default_rng(view_seq)
    try:
        renderers = []
        for _ in range(config.scenes_per_shoe):
            scene = random_scene(shoe, scene_rng, T_W_shoe=np.eye(4),
                                 distractors=int(scene_rng.integers(config.max_distractors + 1)))
            scene = replace(scene, table_resolution_m=config.table_resolution_m)
            renderers.append(SceneRenderer(scene, camera))
        jobs = _view_jobs(config, shoe, view_rng)
        folder = Path(root) / "shoes" / name
        for kind in IMAGE_KINDS:
            (folder / kind).mkdir(parents=True, exist_ok=True)
        kept, T_camera_shoe, T_camera_table, trajectories, skipped = [], [], [], [], 0
        W_S = plan.waypoints_S
        for job in jobs:
            renderer = renderers[int(view_rng.integers(len(renderers)))]
            frame = renderer.render(job["T_camera_table"], view_rng, config.depth_noise,
                                    T_W_shoe=job["T_table_shoe"],
                                    lighting=Lighting.random(view_rng))
            if int(frame.mask.sum()) < config.min_mask_px:
                skipped += 1
                continue
            trajectory = view_trajectory(W_S, frame.T_camera_shoe, job["T_camera_table"],
                                         job["T_table_shoe"], config.planner.lift_height_m)
            stem = job["stem"]
            _write_png(folder / "gray" / f"{stem}.png", frame.gray, config.png_compression)
            _write_png(folder / "depth" / f"{stem}.png", depth_to_png16(frame.depth_m),
                       config.png_compression)
            _write_png(folder / "mask" / f"{stem}.png", frame.mask.astype(np.uint8) * 255,
                       config.png_compression)
            kept.append({k: job[k] for k in ("stem", "camera_index", "stop", "roll_deg")})
            T_camera_shoe.append(frame.T_camera_shoe)
            T_camera_table.append(job["T_camera_table"])
            trajectories.append(trajectory)
    except PtpnetError as exc:
        return {**record, "status": "render_failed", "reason": str(exc)}
    np.savez(folder / "poses.npz", T_camera_shoe=np.asarray(T_camera_shoe).reshape(-1, 4, 4),
             T_camera_table=np.asarray(T_camera_table).reshape(-1, 4, 4),
             trajectory_camera=np.asarray(trajectories).reshape(-1, len(W_S), 4, 4),
             roll_deg=np.array([v["roll_deg"] for v in kept]))
    (folder / "views.json").write_text(json.dumps(kept, indent=0))
    return {**record, "status": "success", "reason": plan.reason,
            "folder": f"shoes/{name}", "trajectory_S": matrices_to_waypoints(W_S).tolist(),
            "views": len(kept), "rolled_views": sum(1 for v in kept if v["roll_deg"] != 0.0),
            "skipped_views": skipped}


def _generate_job(job: tuple) -> dict:
    return generate_shoe(*job)


def make_dataset(config: DatasetConfig, out_dir: str | Path = DEFAULT_OUT_DIR, workers: int = 1,
                 progress: bool = True, splits: Splits | None = None,
                 overwrite: bool = False) -> DatasetManifest:
    """Generate the whole dataset under ``out_dir`` and write its manifest last.

    :param workers: processes generating shoes in parallel (1: in this process).
    :param progress: show a progress bar over shoes on stderr.
    :param splits: the shoes (default ``make_splits(config.splits)``).
    :param overwrite: allow an ``out_dir`` that already holds a dataset manifest.
    :returns: the manifest (also in ``out_dir/manifest.json``).
    :raises ConfigError: if ``out_dir`` already holds a dataset and ``overwrite`` is off, or
        ``workers`` < 1.
    """
    root = Path(out_dir)
    if (root / MANIFEST_NAME).exists() and not overwrite:
        raise ConfigError(f"{root} already holds a dataset ({MANIFEST_NAME}); choose another "
                          "--out or remove it")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    splits = make_splits(config.splits) if splits is None else splits
    root.mkdir(parents=True, exist_ok=True)
    jobs = [(config, root, split, name) for split, name in splits.items()]
    records = list(map_jobs(_generate_job, jobs, workers, "dataset", progress))
    order = {name: k for k, (_, _, _, name) in enumerate(jobs)}
    records.sort(key=lambda r: order[r["name"]])
    manifest = {
        "format": DATASET_FORMAT, "version": DATASET_VERSION,
        "config": config.to_dict(),
        "camera": asdict(config.stored_camera), "depth_scale_m": DEPTH_SCALE_M,
        "splits": splits.to_dict(),
        "shoes": {r["name"]: r for r in records if r["status"] == "success"},
        "failures": [{k: r[k] for k in ("name", "split", "status", "reason")}
                     for r in records if r["status"] != "success"],
    }
    manifest["counts"] = _counts(manifest["shoes"])
    partial = root / f"{MANIFEST_NAME}.partial"
    partial.write_text(json.dumps(manifest, indent=1))
    os.replace(partial, root / MANIFEST_NAME)
    return load_manifest(root)


def _counts(shoes: dict) -> dict:
    per_split = {s: {"shoes": 0, "views": 0} for s in SPLIT_NAMES}
    per_family: Counter = Counter()
    family_views: Counter = Counter()
    for record in shoes.values():
        per_split[record["split"]]["shoes"] += 1
        per_split[record["split"]]["views"] += record["views"]
        per_family[record["family"]] += 1
        family_views[record["family"]] += record["views"]
    return {"shoes": len(shoes), "views": sum(r["views"] for r in shoes.values()),
            "per_split": per_split,
            "per_family": {f: {"shoes": n, "views": family_views[f]}
                           for f, n in sorted(per_family.items())}}


# ---------------------------------------------------------------------------------------------
# Reading


@dataclass(frozen=True, eq=False)
class DatasetManifest:
    """A validated dataset manifest.

    :param root: the dataset folder.
    :param camera: intrinsics of the stored images.
    :param depth_scale_m: metres per unit of the depth PNGs.
    :param splits: shoe names per split, as configured (failed shoes included).
    :param shoes: records of the shoes that were generated, by name.
    :param failures: ``{name, split, status, reason}`` of the shoes skipped.
    :param counts: shoes and views per split and per family.
    :param config: the ``DatasetConfig.to_dict()`` it was made with.
    """

    root: Path
    camera: PinholeCamera
    depth_scale_m: float
    splits: dict[str, list[str]]
    shoes: dict[str, dict]
    failures: list[dict]
    counts: dict
    config: dict

    def shoes_in(self, split: str) -> list[str]:
        """Generated shoes of ``split``, in split order.

        :raises ConfigError: for an unknown split.
        """
        if split not in SPLIT_NAMES:
            raise ConfigError(f"unknown split {split!r}; expected one of {SPLIT_NAMES}")
        return [name for name in self.splits.get(split, []) if name in self.shoes]

    def shoe_dir(self, name: str) -> Path:
        return self.root / self.shoes[name]["folder"]


def load_manifest(root: str | Path) -> DatasetManifest:
    """Read and validate ``root/manifest.json``.

    :raises ShoeFormatError: if it is missing, not JSON, not a ptpnet dataset, of another
        format version, or lacks a field (each named).
    """
    root = Path(root)
    path = root / MANIFEST_NAME
    if not path.is_file():
        raise ShoeFormatError(f"no dataset at {root}: {MANIFEST_NAME} is missing (an "
                              "interrupted `ptpnet dataset make` writes it last)")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ShoeFormatError(f"{path} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict) or data.get("format") != DATASET_FORMAT:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise ShoeFormatError(f"{path} is not a ptpnet dataset: format is {found!r}, expected "
                              f"{DATASET_FORMAT!r}")
    version = data.get("version")
    if version != DATASET_VERSION:
        newer = isinstance(version, int) and version > DATASET_VERSION
        raise ShoeFormatError(
            f"{path} is dataset format version {version!r}; this ptpnet reads version "
            f"{DATASET_VERSION}" + (" (the dataset is newer: update ptpnet)" if newer else
                                    " (regenerate it with `ptpnet dataset make`)"))
    missing = [k for k in ("config", "camera", "depth_scale_m", "splits", "shoes", "failures",
                           "counts") if k not in data]
    if missing:
        raise ShoeFormatError(f"{path} lacks {', '.join(missing)}")
    for name, record in data["shoes"].items():
        absent = [k for k in ("family", "split", "folder", "trajectory_S", "views")
                  if k not in record]
        if absent:
            raise ShoeFormatError(f"{path}: shoe {name} lacks {', '.join(absent)}")
    return DatasetManifest(root=root, camera=PinholeCamera.from_dict(data["camera"]),
                           depth_scale_m=float(data["depth_scale_m"]), splits=data["splits"],
                           shoes=data["shoes"], failures=data["failures"],
                           counts=data["counts"], config=data["config"])


def read_view(manifest: DatasetManifest, name: str, stem: str) -> dict:
    """The stored images of one view: ``gray (H, W) uint8``, ``depth_m (H, W) float32``
    metres, ``mask (H, W) bool``.

    :raises ShoeFormatError: if an image is missing or does not fit the camera.
    """
    import cv2

    folder = manifest.shoe_dir(name)
    images = {}
    for kind in IMAGE_KINDS:
        path = folder / kind / f"{stem}.png"
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise ShoeFormatError(f"dataset image {path} is missing or unreadable")
        if image.shape != (manifest.camera.height, manifest.camera.width):
            raise ShoeFormatError(f"dataset image {path} is {image.shape}, expected "
                                  f"{(manifest.camera.height, manifest.camera.width)}")
        images[kind] = image
    return {"gray": images["gray"],
            "depth_m": (images["depth"].astype(np.float32) * np.float32(manifest.depth_scale_m)),
            "mask": images["mask"] > 127}


class RigDataset(torch.utils.data.Dataset):
    """The views of one split as training samples.

    Each item is a dict: ``gray (H, W) uint8``, ``depth_m (H, W) float32`` metres,
    ``mask (H, W) bool`` (raw, not masked or normalised: training calls ``preprocess``),
    ``trajectory (N, 4, 4) float32`` poses of E in the camera frame, ``T_camera_shoe (4, 4)
    float32``, ``K (3, 3) float32``, ``shoe`` and ``family`` (str), ``view`` (the file stem).

    With an enabled ``augment_config`` every item is augmented (``augment.augment_sample``)
    with a generator seeded by ``(seed, epoch, index)``: reproducible, and different each
    epoch once ``set_epoch`` is called (before the epoch's DataLoader iterator is made).

    With ``mask_depth`` the depth is zeroed outside the mask before augmenting: for PtPNet,
    whose preprocessing keeps only the masked depth anyway, this skips re-projecting the table
    (most of the image), about 3x cheaper per sample, with the same network input.

    :raises ShoeFormatError: if the dataset is missing or malformed.
    :raises ConfigError: for an unknown split.
    """

    def __init__(self, root: str | Path, split: str = "train", augment_config=None,
                 seed: int = 0, mask_depth: bool = False) -> None:
        self.manifest = load_manifest(root)
        self.mask_depth = bool(mask_depth)
        self.split = split
        self.augment_config = augment_config
        self.seed = int(seed)
        self.epoch = 0
        self._shoes = self.manifest.shoes_in(split)
        self._index: list[tuple[int, int]] = []
        self._stems: list[list[str]] = []
        self._poses: list[dict[str, np.ndarray]] = []
        for s, name in enumerate(self._shoes):
            folder = self.manifest.shoe_dir(name)
            try:
                views = json.loads((folder / "views.json").read_text())
                with np.load(folder / "poses.npz") as poses:
                    arrays = {k: poses[k] for k in ("T_camera_shoe", "trajectory_camera")}
            except (OSError, KeyError, json.JSONDecodeError) as exc:
                raise ShoeFormatError(f"dataset shoe {name} at {folder} is incomplete: "
                                      f"{exc}") from exc
            if len(views) != len(arrays["T_camera_shoe"]):
                raise ShoeFormatError(f"dataset shoe {name}: views.json lists {len(views)} "
                                      f"views, poses.npz {len(arrays['T_camera_shoe'])}")
            self._stems.append([v["stem"] for v in views])
            self._poses.append(arrays)
            self._index.extend((s, v) for v in range(len(views)))

    def __len__(self) -> int:
        return len(self._index)

    def families(self) -> list[str]:
        """The shoe family of every item, by index (no image is read)."""
        names = [self.manifest.shoes[name]["family"] for name in self._shoes]
        return [names[s] for s, _ in self._index]

    def set_epoch(self, epoch: int) -> None:
        """Use the augmentation draws of ``epoch``."""
        self.epoch = int(epoch)

    def __getitem__(self, index: int) -> dict:
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} samples")
        s, v = self._index[index]
        name = self._shoes[s]
        camera = self.manifest.camera
        sample = read_view(self.manifest, name, self._stems[s][v])
        sample["trajectory"] = self._poses[s]["trajectory_camera"][v]
        sample["T_camera_shoe"] = self._poses[s]["T_camera_shoe"][v]
        if self.mask_depth:
            sample["depth_m"] = np.where(sample["mask"], sample["depth_m"], np.float32(0))
        if self.augment_config is not None and self.augment_config.enabled:
            from ptpnet_core.augment import augment_sample

            rng = np.random.default_rng([self.seed, self.epoch, index % len(self)])
            sample, _ = augment_sample(sample, camera, self.augment_config, rng)
        sample["trajectory"] = np.asarray(sample["trajectory"], dtype=np.float32)
        sample["T_camera_shoe"] = np.asarray(sample["T_camera_shoe"], dtype=np.float32)
        sample["K"] = camera.K.astype(np.float32)
        sample["shoe"] = name
        sample["family"] = self.manifest.shoes[name]["family"]
        sample["view"] = self._stems[s][v]
        return sample


def dataset_info(root: str | Path) -> dict:
    """Counts per split and family, failures and size on disk of the dataset at ``root``.

    :raises ShoeFormatError: if there is no valid dataset there.
    """
    manifest = load_manifest(root)
    size = sum(p.stat().st_size for p in Path(root).rglob("*") if p.is_file())
    camera = manifest.camera
    return {"root": str(manifest.root), "format": DATASET_FORMAT, "version": DATASET_VERSION,
            "resolution": [camera.width, camera.height], "counts": manifest.counts,
            "failures": manifest.failures, "size_bytes": size}
