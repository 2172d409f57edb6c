"""The paper's Experiment 1 in simulation: is there one trajectory that picks every shoe?

Paper (Experiments, "Comparison of Training Trajectories"): for the four shoes and their four
RRT trajectories, each shoe is placed at a known, fixed location on the table and each
trajectory is executed there, 10 times per combination. Each trajectory picked its own shoe
every time and mostly failed on the others (0–80 %).

Here: the four named shoes (``catalog.PAPER_SHOES``) are generated; each one's expert trajectory
is planned once (``plan_seed``) in its own shoe frame and executed as that fixed shoe-frame motion
at the nominal pose ``T_W_nominal`` (``pose_xy_m``, ``pose_yaw_deg``) on the table. In trial i
every shoe is placed at the nominal pose disturbed by the same placement error i (uniform in
±``position_error_m`` in x and y of W and ±``yaw_error_deg`` about the vertical through S's
origin), the way a person puts a shoe back on its mark, so that rates are not only 0 or 100 %
and every cell sees the same placements. Each attempt is judged by ``judge.judge_pick``.

The result is ``matrix[trajectory_shoe][picked_shoe]``, the success rate, with the outcome
counts of every cell.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from ptpnet_core import se3
from ptpnet_core.errors import ConfigError
from ptpnet_core.judge import JudgeConfig, Outcome, Verdict, densify_waypoints, judge_pick


@dataclass(frozen=True)
class Experiment1Config:
    """The ``experiment1:`` section of ``config/judge.yaml``; metres and degrees.

    :raises ConfigError: on a value out of range, naming the field.
    """

    shoes: tuple[str, ...] = ("oxford_000", "high_heel_000", "pump_000", "sneaker_000")
    pose_xy_m: tuple[float, float] = (0.55, 0.0)
    pose_yaw_deg: float = 90.0
    position_error_m: float = 0.005
    yaw_error_deg: float = 3.0
    trials: int = 10
    plan_seed: int = 0

    def __post_init__(self) -> None:
        shoes = tuple(self.shoes)
        if len(shoes) < 1 or not all(isinstance(s, str) and s for s in shoes):
            raise ConfigError(f"experiment1.shoes must be a non-empty list of names, got {shoes}")
        if len(set(shoes)) != len(shoes):
            raise ConfigError(f"experiment1.shoes lists a shoe twice: {list(shoes)}")
        object.__setattr__(self, "shoes", shoes)
        xy = tuple(float(v) for v in self.pose_xy_m)
        if len(xy) != 2 or not all(math.isfinite(v) for v in xy):
            raise ConfigError(f"experiment1.pose_xy_m must be 2 finite numbers, got "
                              f"{self.pose_xy_m!r}")
        object.__setattr__(self, "pose_xy_m", xy)
        for name in ("pose_yaw_deg", "position_error_m", "yaw_error_deg"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ConfigError(f"experiment1.{name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not 0 <= self.position_error_m <= 0.05:
            raise ConfigError(f"experiment1.position_error_m must lie in [0, 0.05] m, got "
                              f"{self.position_error_m}")
        if not 0 <= self.yaw_error_deg <= 30:
            raise ConfigError(
                f"experiment1.yaw_error_deg must lie in [0, 30], got {self.yaw_error_deg}")
        for name in ("trials", "plan_seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"experiment1.{name} must be an integer, got {value!r}")
        if self.trials < 1:
            raise ConfigError(f"experiment1.trials must be >= 1, got {self.trials}")

    @classmethod
    def from_dict(cls, data: dict) -> Experiment1Config:
        """:raises ConfigError: on unknown keys or bad values."""
        if not isinstance(data, dict):
            raise ConfigError(f"experiment1 config must be a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown experiment1 config keys {unknown}; known: "
                              f"{sorted(known)}")
        return cls(**data)


def load_experiment1_config(path: str | Path | None = None) -> Experiment1Config:
    """The ``experiment1:`` section of ``config/judge.yaml`` (or of the YAML file at ``path``).

    :raises ConfigError: if the file is missing, malformed or holds bad values.
    """
    from ptpnet_core.judge import load_judge_yaml

    return Experiment1Config.from_dict(load_judge_yaml(path).get("experiment1", {}))


def nominal_pose(config: Experiment1Config) -> np.ndarray:
    """(4, 4) ``T_W_S`` of the fixed placement: S's origin at ``pose_xy_m`` on the table
    (z = 0), yawed by ``pose_yaw_deg``."""
    return se3.make_transform(se3.rot_z(math.radians(config.pose_yaw_deg)),
                              [*config.pose_xy_m, 0.0])


def placements(config: Experiment1Config, trials: int, rng: np.random.Generator) -> np.ndarray:
    """(trials, 4, 4) ``T_W_S`` of each trial: the nominal pose moved by a uniform error of up
    to ``position_error_m`` in x and y of W and turned by up to ``yaw_error_deg`` about the
    vertical through S's origin."""
    T_nominal = nominal_pose(config)
    d_xy = rng.uniform(-config.position_error_m, config.position_error_m, (trials, 2))
    d_yaw = np.radians(rng.uniform(-config.yaw_error_deg, config.yaw_error_deg, trials))
    out = np.empty((trials, 4, 4))
    for i in range(trials):
        out[i] = se3.make_transform(se3.rot_z(d_yaw[i]) @ T_nominal[:3, :3],
                                    T_nominal[:3, 3] + [*d_xy[i], 0.0])
    return out


@dataclass(frozen=True)
class Experiment1Result:
    """What Experiment 1 measured.

    :param shoes: the shoes, in the order of rows and columns.
    :param trials: attempts per cell.
    :param matrix: ``matrix[trajectory_shoe][picked_shoe]`` success rate in [0, 1].
    :param counts: ``counts[trajectory_shoe][picked_shoe][outcome]`` attempts per outcome.
    :param examples: ``examples[trajectory_shoe][picked_shoe]``: the judge's message of the
        cell's first attempt, to say why a cell fails.
    :param plan_status: each shoe's expert plan status and reason.
    """

    shoes: tuple[str, ...]
    trials: int
    matrix: dict[str, dict[str, float]]
    counts: dict[str, dict[str, dict[str, int]]]
    examples: dict[str, dict[str, str]] = field(default_factory=dict)
    plan_status: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """``{"matrix", "counts", "trials", "shoes", "examples", "plans"}``, JSON-ready."""
        return {"matrix": self.matrix, "counts": self.counts, "trials": self.trials,
                "shoes": list(self.shoes), "examples": self.examples, "plans": self.plan_status}


def plan_trajectories(shoes: dict, seed: int, expert_config=None) -> tuple[dict, dict]:
    """Each shoe's expert trajectory, planned once.

    :param shoes: ``{name: Shoe}``.
    :returns: ``({name: (9, 4, 4) waypoints T_S_E}, {name: status line})``; a failed plan has
        no waypoints entry.
    """
    from ptpnet_core.expert import load_expert_config, plan_expert

    expert_config = load_expert_config() if expert_config is None else expert_config
    waypoints, status = {}, {}
    for name, shoe in shoes.items():
        plan = plan_expert(shoe, expert_config, seed)
        status[name] = f"{plan.status}: {plan.reason}"
        if plan.success:
            waypoints[name] = plan.waypoints_S
    return waypoints, status


def run_experiment1(
    config: Experiment1Config,
    judge_config: JudgeConfig,
    hook,
    trials: int | None = None,
    seed: int = 0,
    trajectories: dict | None = None,
    shoes: dict | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Experiment1Result:
    """Execute every shoe's trajectory on every shoe ``trials`` times and judge each attempt.

    :param trials: attempts per cell (default ``config.trials``).
    :param seed: seeds the placement errors.
    :param trajectories: ``{shoe name: (N, 4, 4) waypoints T_S_E}`` to use instead of planning
        (plans are made with ``config.plan_seed`` otherwise).
    :param shoes: ``{name: Shoe}`` for the names in ``config.shoes``, instead of resolving them
        from the catalogue (e.g. shoes with edited goals).
    :param progress: called as ``progress(done, total)`` after each attempt.
    :raises ConfigError: if ``trials`` < 1.
    """
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.sdf import cached_grid

    trials = config.trials if trials is None else trials
    if trials < 1:
        raise ConfigError(f"trials must be >= 1, got {trials}")
    given = {} if shoes is None else shoes
    shoes = {name: given[name] if name in given else resolve_shoe(name) for name in config.shoes}
    if trajectories is None:
        trajectories, plan_status = plan_trajectories(shoes, config.plan_seed)
    else:
        plan_status = {name: "given" for name in trajectories}
    sdfs = {name: cached_grid(shoe.mesh, judge_config.sdf_voxel_m) for name, shoe in shoes.items()}
    T_W_nominal = nominal_pose(config)
    T_W_trials = placements(config, trials, np.random.default_rng(seed))
    total = len(shoes) ** 2 * trials
    done = 0
    matrix, counts, examples = {}, {}, {}
    for traj in config.shoes:
        matrix[traj], counts[traj], examples[traj] = {}, {}, {}
        path_W = None
        if traj in trajectories:
            path_W = densify_waypoints(T_W_nominal @ trajectories[traj], hook,
                                       judge_config.max_step_m)
        for name, shoe in shoes.items():
            verdicts = []
            for T_W_shoe in T_W_trials:
                if path_W is None:
                    verdicts.append(Verdict(False, Outcome.BAD_INPUT,
                                            f"no trajectory: {plan_status.get(traj, 'missing')}"))
                else:
                    verdicts.append(judge_pick(shoe, T_W_shoe, path_W, hook, judge_config,
                                               sdf=sdfs[name]))
                done += 1
                if progress is not None:
                    progress(done, total)
            matrix[traj][name] = sum(v.success for v in verdicts) / trials
            cell = {}
            for v in verdicts:
                cell[v.outcome.value] = cell.get(v.outcome.value, 0) + 1
            counts[traj][name] = cell
            examples[traj][name] = verdicts[0].message
    return Experiment1Result(tuple(config.shoes), trials, matrix, counts, examples, plan_status)


def run(args) -> dict:
    """``ptpnet experiments 1``: run with the project's configs and hook, showing progress on
    stderr; returns the JSON figures (:meth:`Experiment1Result.to_dict`)."""
    from tqdm import tqdm

    from ptpnet_core.hook import load_hook
    from ptpnet_core.judge import load_judge_config

    config = load_experiment1_config()
    trials = config.trials if args.trials is None else args.trials
    with tqdm(total=len(config.shoes) ** 2 * trials, desc="experiment 1", unit="attempt") as bar:
        result = run_experiment1(config, load_judge_config(), load_hook(), trials=trials,
                                 seed=args.seed, progress=lambda done, _: bar.update(done - bar.n))
    return result.to_dict()


def table(figures: dict) -> list[dict]:
    """Rows for people from :func:`run`'s figures: one per trajectory, a column per shoe."""
    shoes = figures["shoes"]
    return [{"trajectory": traj, **{shoe: f"{100 * figures['matrix'][traj][shoe]:.0f}%"
                                    for shoe in shoes}} for traj in shoes]
