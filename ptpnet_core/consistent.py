"""A consistent expert: of several equally good plans per shoe, the one nearest its family's.

Beyond the paper. The RRT expert plans one trajectory per shoe from one seed, and the route it
finds is the seed's choice: over the collar from behind, or first forward over the opening and
back; to the left of a boot's shaft or to the right. Every such plan picks its shoe, but a
network that sees two similar shoes with two different routes learns their average, which may
pick neither. In ``data/ptpnet_clear`` the expert's waypoints 2–6 of the 29 training boots
spread 44–58 mm (root-mean-square about the family mean) against 12–39 mm for the other
families, and the compact PtPNet picked 5 of 20 trials on training boots against 17 of 20 on
the other families' training shoes.

:func:`relabel_dataset` takes a dataset made by ``ptpnet dataset make`` and writes a new one
whose images are the same files (hard links where the file system allows, copies otherwise)
and whose expert trajectory per shoe is chosen for consistency:

1. Candidates: the shoe's own plan and ``candidates - 1`` more from ``plan_expert`` with the
   same planner settings and seeds ``plan_seed + 1 …`` (each judged to pick its shoe, as the
   dataset's own plan was; failed seeds are dropped).
2. Consensus, per family of the training split: start from the mean over all
   of the family's candidates, choose for every shoe its candidate nearest the consensus, make
   the consensus the mean of the choices, and repeat until no choice changes (at most
   ``iterations`` rounds). A shoe of a family without reference shoes (the held-out oxford) is
   compared with the mean of all the reference families' consensuses.
3. Distance between two trajectories: the mean over waypoints 2…N (the start is fixed) of
   ‖Δt‖ + ``rotation_weight_m`` · angle(ΔR). The mean of rotations is the chordal mean (the
   projection of their average onto SO(3)).

The camera-frame trajectory of each view is recomputed from the view's stored pose
(``T_camera_shoe · W_S``, or rolled with the shoe as ``ptpnet dataset make`` does). The
manifest records the choice per shoe (``consistency``) and the settings.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ptpnet_core import se3
from ptpnet_core.errors import ConfigError
from ptpnet_core.fieldcheck import check_ranged_fields, from_mapping


@dataclass(frozen=True)
class ConsistencyConfig:
    """Settings of :func:`relabel_dataset`.

    :raises ConfigError: naming the field.
    """

    candidates: int = field(default=6, metadata={
        "description": "plans per shoe to choose from, the dataset's own included",
        "range": (1, 64)})
    iterations: int = field(default=10, metadata={
        "description": "rounds of choose-nearest / re-average at most", "range": (1, 100)})
    rotation_weight_m: float = field(default=0.05, metadata={
        "description": "metres of distance per radian of rotation between two waypoints",
        "range": (0.0, 1.0)})

    def __post_init__(self) -> None:
        check_ranged_fields(self, "consistency")

    @classmethod
    def from_dict(cls, data) -> ConsistencyConfig:
        return from_mapping(cls, data, "consistency")


def trajectory_distance(W_a: np.ndarray, W_b: np.ndarray, rotation_weight_m: float
                        ) -> np.ndarray:
    """Mean over waypoints 2…N of ‖Δt‖ + w · angle(ΔR) between (…, N, 4, 4) trajectories
    (broadcast), in metres."""
    W_a, W_b = np.asarray(W_a, dtype=np.float64), np.asarray(W_b, dtype=np.float64)
    dt = np.linalg.norm(W_a[..., 1:, :3, 3] - W_b[..., 1:, :3, 3], axis=-1)
    R = np.swapaxes(W_a[..., 1:, :3, :3], -1, -2) @ W_b[..., 1:, :3, :3]
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    return (dt + rotation_weight_m * np.arccos(cos)).mean(axis=-1)


def mean_trajectory(trajectories: np.ndarray) -> np.ndarray:
    """Per waypoint, the mean position and the chordal mean rotation of (M, N, 4, 4)."""
    W = np.asarray(trajectories, dtype=np.float64)
    if W.ndim != 4 or W.shape[2:] != (4, 4) or len(W) == 0:
        raise ConfigError(f"mean_trajectory needs (M >= 1, N, 4, 4) trajectories, got {W.shape}")
    out = np.tile(np.eye(4), (W.shape[1], 1, 1))
    out[:, :3, 3] = W[:, :, :3, 3].mean(axis=0)
    out[:, :3, :3] = se3.project_to_so3(W[:, :, :3, :3].mean(axis=0))
    return out


@dataclass(frozen=True)
class Selection:
    """The outcome of :func:`select_consistent`.

    :param choice: per shoe, the index of its chosen candidate.
    :param distance_m: per shoe, the chosen candidate's distance to its consensus.
    :param consensus: per family of the reference shoes, its (N, 4, 4) consensus trajectory.
    :param rounds: rounds run until no choice changed (or the limit).
    """

    choice: dict[str, int]
    distance_m: dict[str, float]
    consensus: dict[str, np.ndarray]
    rounds: int


def select_consistent(candidates: dict[str, np.ndarray], family: dict[str, str],
                      reference: set[str] | frozenset[str], config: ConsistencyConfig
                      ) -> Selection:
    """Choose one candidate per shoe, nearest its family's consensus (module docstring, 2–3).

    :param candidates: per shoe, (K_s >= 1, N, 4, 4) trajectories T_S_E.
    :param family: per shoe, its family.
    :param reference: the shoes whose choices define the consensuses (at least one).
    :raises ConfigError: on an empty candidate set, a shoe without a family, no reference shoe
        or trajectories of different lengths.
    """
    if not candidates:
        raise ConfigError("select_consistent needs at least one shoe")
    lengths = set()
    for name, C in candidates.items():
        C = np.asarray(C)
        if C.ndim != 4 or C.shape[2:] != (4, 4) or len(C) == 0:
            raise ConfigError(f"{name}: candidates must be (K >= 1, N, 4, 4), got {C.shape}")
        if name not in family:
            raise ConfigError(f"{name} has candidates but no family")
        lengths.add(C.shape[1])
    if len(lengths) != 1:
        raise ConfigError(f"candidates have different numbers of waypoints: {sorted(lengths)}")
    ref = [n for n in candidates if n in reference]
    if not ref:
        raise ConfigError("no reference shoe among the candidates: no family consensus to "
                          "choose by")
    ref_families = sorted({family[n] for n in ref})
    w = config.rotation_weight_m
    consensus = {f: mean_trajectory(np.concatenate(
        [np.asarray(candidates[n]) for n in ref if family[n] == f])) for f in ref_families}
    choice: dict[str, int] = {}
    rounds = 0
    while rounds < config.iterations:
        rounds += 1
        new = {n: int(np.argmin(trajectory_distance(candidates[n], consensus[family[n]], w)))
               for n in ref}
        changed = new != choice
        choice = new
        consensus = {f: mean_trajectory(np.array(
            [candidates[n][choice[n]] for n in ref if family[n] == f])) for f in ref_families}
        if not changed:
            break
    fallback = mean_trajectory(np.array([consensus[f] for f in ref_families]))
    distance = {}
    for n, C in candidates.items():
        target = consensus.get(family[n], fallback)
        d = trajectory_distance(C, target, w)
        choice[n] = int(np.argmin(d))
        distance[n] = float(d[choice[n]])
    return Selection(choice, distance, consensus, rounds)


def plan_candidates(name: str, planner, base_seed: int, count: int
                    ) -> list[tuple[int, np.ndarray]]:
    """``count`` plans of shoe ``name`` with seeds ``base_seed``, ``base_seed + 1``, …: the
    successful ones as ``(seed, W_S)``."""
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.expert import make_checker, plan_expert

    shoe = resolve_shoe(name)
    checker = make_checker(shoe, planner)
    out = []
    for k in range(count):
        seed = (int(base_seed) + k) % 2**32
        plan = plan_expert(shoe, planner, seed, checker=checker)
        if plan.success:
            out.append((seed, plan.waypoints_S))
    return out


def _candidates_job(job: tuple) -> tuple[str, list[tuple[int, np.ndarray]]]:
    name, planner, base_seed, count = job
    return name, plan_candidates(name, planner, base_seed, count)


def _link_or_copy(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def relabel_dataset(src: str | Path, out: str | Path, config: ConsistencyConfig,
                    workers: int = 1, progress: bool = True, overwrite: bool = False) -> dict:
    """Write ``out``: the dataset ``src`` with each shoe's expert trajectory chosen by
    :func:`select_consistent` among its plans (module docstring).

    :returns: a summary: ``shoes``, ``changed`` (shoes whose trajectory is not the dataset's
        own), per family the root-mean-square spread of the waypoints before and after.
    :raises ConfigError: if ``out`` holds a dataset and ``overwrite`` is off, ``out`` is
        ``src``, or ``workers`` < 1.
    :raises ShoeFormatError: if ``src`` is not a dataset.
    """
    from ptpnet_core.dataset import MANIFEST_NAME, DatasetConfig, load_manifest, map_jobs

    src, out = Path(src), Path(out)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    manifest = load_manifest(src)
    if out.resolve() == src.resolve():
        raise ConfigError(f"--out {out} is the source dataset; relabelling writes a new one")
    if (out / MANIFEST_NAME).exists() and not overwrite:
        raise ConfigError(f"{out} already holds a dataset ({MANIFEST_NAME}); choose another "
                          "--out or remove it")
    data_config = DatasetConfig.from_dict(manifest.config)
    planner = data_config.planner
    records = manifest.shoes
    jobs = [(name, planner, int(r["plan_seed"]) + 1, config.candidates - 1)
            for name, r in records.items() if config.candidates > 1]
    planned = dict(map_jobs(_candidates_job, jobs, workers, "candidates", progress))
    seeds: dict[str, list[int]] = {}
    candidates: dict[str, np.ndarray] = {}
    for name, r in records.items():
        own = se3.waypoints_to_matrices(np.asarray(r["trajectory_S"], dtype=np.float64))
        found = planned.get(name, [])
        seeds[name] = [int(r["plan_seed"])] + [s for s, _ in found]
        candidates[name] = np.array([own] + [W for _, W in found])
    family = {name: r["family"] for name, r in records.items()}
    reference = set(manifest.shoes_in("train"))
    selection = select_consistent(candidates, family, reference, config)

    chosen = {}
    for name in records:
        k = selection.choice[name]
        chosen[name] = (candidates[name][k], {
            "candidates": len(candidates[name]), "chosen": k, "seed": seeds[name][k],
            "distance_to_consensus_m": selection.distance_m[name]})
    new_records = write_relabelled(src, out, manifest, chosen, "consistency", progress)
    families = sorted(set(family.values()))
    spread = {}
    for f in families:
        ref = [n for n in records if family[n] == f and n in reference]
        if len(ref) < 2:
            continue
        spread[f] = {"before_mm": waypoint_spread_mm([candidates[n][0] for n in ref]),
                     "after_mm": waypoint_spread_mm([candidates[n][selection.choice[n]]
                                                     for n in ref])}
    summary = {"source": str(src), "shoes": len(records),
               "changed": sum(1 for n in records if selection.choice[n] != 0),
               "rounds": selection.rounds, "spread_per_waypoint": spread,
               "config": asdict(config)}
    write_manifest(src, out, new_records, "consistency", summary)
    return summary


def waypoint_spread_mm(trajectories: list[np.ndarray]) -> list[float]:
    """Per waypoint of (N, 4, 4) trajectories, the root-mean-square distance of their positions
    from the mean position, mm to 0.1 ([] for fewer than two)."""
    if len(trajectories) < 2:
        return []
    P = np.array([np.asarray(W)[:, :3, 3] for W in trajectories])
    return [round(float(v) * 1e3, 1) for v in np.sqrt(((P - P.mean(0)) ** 2).sum(-1).mean(0))]


def write_relabelled(src: Path, out: Path, manifest, chosen: dict[str, tuple[np.ndarray, dict]],
                     key: str, progress: bool = True) -> dict[str, dict]:
    """Write the shoe folders of a relabelled copy of the dataset ``src`` into ``out``: the
    source's images (hard links where the file system allows, copies otherwise) and views, and
    each view's camera-frame trajectory recomputed from its stored pose for the shoe's new
    expert trajectory.

    :param chosen: per shoe of the manifest, its new (N, 4, 4) T_S_E and what the manifest
        records about the choice under ``key``.
    :returns: the new manifest's shoe records.
    """
    from tqdm import tqdm

    from ptpnet_core.augment import rolled_pose
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.dataset import IMAGE_KINDS, DatasetConfig, view_trajectory

    lift_height_m = DatasetConfig.from_dict(manifest.config).planner.lift_height_m
    out.mkdir(parents=True, exist_ok=True)
    new_records = {}
    for name, r in tqdm(manifest.shoes.items(), desc="relabel", unit="shoe",
                        disable=not progress):
        W, info = chosen[name]
        src_dir, dst_dir = src / r["folder"], out / r["folder"]
        for kind in IMAGE_KINDS:
            (dst_dir / kind).mkdir(parents=True, exist_ok=True)
            for png in sorted((src_dir / kind).glob("*.png")):
                target = dst_dir / kind / png.name
                if not target.exists():
                    _link_or_copy(png, target)
        shutil.copy2(src_dir / "views.json", dst_dir / "views.json")
        with np.load(src_dir / "poses.npz") as z:
            poses = {k: z[k] for k in z.files}
        points = resolve_shoe(name).mesh.vertices if np.any(poses["roll_deg"]) else None
        poses["trajectory_camera"] = np.array([
            view_trajectory(W, T_cs, T_ct, None if roll == 0.0 else
                            rolled_pose(points, np.radians(float(roll))), lift_height_m)
            for T_cs, T_ct, roll in zip(poses["T_camera_shoe"], poses["T_camera_table"],
                                        poses["roll_deg"], strict=True)]).reshape(-1, len(W), 4, 4)
        np.savez(dst_dir / "poses.npz", **poses)
        new_records[name] = {**r, "trajectory_S": se3.matrices_to_waypoints(W).tolist(),
                             key: info}
    return new_records


def write_manifest(src: Path, out: Path, records: dict[str, dict], key: str,
                   summary: dict) -> None:
    """The source's manifest with the new shoe records and ``summary`` under ``key``, written
    last and atomically: a relabelling that stopped early leaves no manifest."""
    from ptpnet_core.dataset import MANIFEST_NAME

    data = json.loads((src / MANIFEST_NAME).read_text())
    data["shoes"] = records
    data[key] = summary
    partial = out / f"{MANIFEST_NAME}.partial"
    partial.write_text(json.dumps(data, indent=1))
    os.replace(partial, out / MANIFEST_NAME)
