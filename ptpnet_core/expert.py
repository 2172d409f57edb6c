"""The RRT expert (paper, Methods, "RRT Trajectory Generation"): a 9-waypoint hooking trajectory
of the hook frame E in the shoe frame S, from a fixed start near the shoe to a goal inside it,
then a lift.

Pipeline. The start pose is fixed relative to the shoe (``start_height_m`` above the table,
``start_behind_heel_m`` behind the heel, finger along +x, shaft vertical). The goal pose is
derived from the shoe's one annotation (``goal_pose``: E's origin, the catch point, at
``goal.position``, x along ``goal.finger_direction``, z as close to up as is orthogonal to x) by
the goal search of ``goal_search``: a deterministic grid of poses around it (along the finger,
up and down, finger pitched down, small yaw), each judged with the judge's own criteria as "goal,
then a straight lift", at the shoe's placement and at Experiment 1's placement errors, the best
first (the annotated pose itself whenever it already holds well). The search runs once per shoe
and is kept on the ``ShoeChecker``. A bidirectional RRT (``rrt.rrt_connect``: Kuffner's SE(3)
sampling and metric, 10 % goal bias) plans a free path from the start to the best goal against
the shoe's signed-distance grid and the table, shortcut smoothing (100 iterations) straightens
it, and greedy vertex pruning drops the vertices that a free straight edge makes unnecessary.

Verification. The 9 waypoints are checked for collisions (below), then for robustness: the
approach is sampled at the judge's step with the shoe moved by each placement error of
``goal_search.ROBUST_PLACEMENTS``; where it would go deeper into the shoe than the judge allows
(less half a millimetre), the RRT plans again, up to ``robust_replans`` times. Then
``judge.judge_pick`` judges the densified trajectory with the shoe at its own pose. A trajectory
that does not pick the shoe gives way to a plan to the next-best goal (up to ``goal_tries``),
within the time budget; the plan carries the verdict. Statuses say why a plan failed: the RRT's,
``too_many_vertices``, ``trajectory_in_collision``, ``no_goal`` (the search found no goal pose
that picks: its reason counts the candidates by failed criterion) and ``not_picked``.

Margins. Poses are free at ``clearance_margin_m`` (4 mm: Experiment 1 places the shoe with a
few millimetres of error, and an approach that grazes the collar at the judge's 2 mm tolerance
scrapes it there). A shoe whose opening leaves no goal at that margin is planned at
``narrow_clearance_margin_m`` instead (its goal line says so). With ``approach_clearance_m``
above the margin, poses whose catch point is farther than ``approach_zone_radius_m`` from the
goal's need that much clearance instead (``rrt.ZonedEdgeChecker``): shortcut smoothing pulls a
path taut against whatever it passes, so without it the approach skims the heel's rim at the
margin, and a network imitating it, a few millimetres off, scrapes the rim. A shoe that no plan
reaches with the larger clearance is planned with each of ``approach_clearance_fallbacks_m`` in
turn (a decreasing ladder, e.g. 15 then 10 mm), then at the margin alone; its reason says which
clearances no plan kept.

Waypoints: how the paper's "one lift waypoint 20 cm above the goal" and "9 evenly spaced
waypoints from the smoothed trajectory" are read here. The executed trajectory is the piecewise
interpolation between consecutive waypoints (translation linear, rotation slerp, exactly
``se3.interpolate_poses``), so the waypoints must be chosen such that *that* motion is free and
reaches the goal, not merely the smoothed path:

- waypoint 9 is the lift: the goal pose raised by ``lift_height_m`` in z of S;
- waypoint 8 is the goal pose itself (the searched goal);
- waypoints 1..8 lie on the smoothed approach path, 1 = start, 8 = goal, *every vertex of the
  smoothed path among them* (so interpolating between them traces the smoothed path exactly, a
  sub-edge of an interpolated edge being the same motion), and the remaining ones inserted along
  its edges as evenly by arc length as the vertices allow (each extra point goes to the edge
  whose pieces are currently longest). A smoothed path with more than 8 vertices after pruning
  is simplified further (more rounds of shortcuts and pruning); if it still has more, the RRT
  plans again (its generator running on) while the time budget lasts, and only then is the plan
  reported as ``too_many_vertices``.
- The final trajectory is verified edge by edge: the approach (waypoints 1..8) against the shoe
  and table, sampled so that no hook point moves more than the edge resolution between samples,
  none of which may penetrate deeper than ``penetration_tolerance_m``; the lift edge against the
  table only, since touching the shoe there is the pick.

Clearance guarantee. A pose is free when its clearance (``collision.HookCollisionChecker``) is at
least ``clearance_margin_m`` (m). Edges are checked at poses between which no hook point moves
more than δ = 2·(m + τ)/L, τ = ``penetration_tolerance_m`` and L the Lipschitz constant of the
shoe grid's trilinear interpolation (``sdf.SignedDistanceGrid.lipschitz``, ≈ 1.9); by the
argument in ``rrt`` every planned edge then has clearance ≥ m − L·δ/2 = −τ all along it.

Arc length is the motion bound ``|Δt| + r·Δθ`` with r the hook's largest radius (``rrt``).

Collision geometry. A ``HookCollisionChecker`` over the shoe's ``SignedDistanceGrid``; building
the grid takes seconds, so grids are cached on disk (``sdf.cached_grid``) under a hash of the
mesh and grid settings. ``plan_time_s`` counts planning (RRT, smoothing, waypoints, all
verification including the judge), not building or loading the grid nor the per-shoe goal
search (``goal_search_s``).

Rotation sampling. ``rotation_sampling: uniform`` is the paper's (Kuffner's uniform SO(3)).
``near_goal`` draws rotations uniformly (Haar measure) from the ball of ``max_rotation_deg``
around the goal rotation, an option for when uniform sampling wastes the budget on poses that
can never enter a shoe opening.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import yaml

from ptpnet_core import rrt, se3
from ptpnet_core.collision import PARALLEL_MIN_POSES
from ptpnet_core.errors import ConfigError, GeometryError, ShoeFormatError
from ptpnet_core.paths import config_dir
from ptpnet_core.shoe import Shoe

ROTATION_SAMPLINGS = ("uniform", "near_goal")
# Extra shortcut + pruning rounds for a smoothed path with more vertices than waypoints.
_EXTRA_SIMPLIFY_ROUNDS = 5
# Of the judge's penetration tolerance, this much is kept back when the expert checks its
# approach at the placement errors, for the judge sampling the path at other poses.
_ROBUST_SAMPLING_SLACK_M = 0.0005
# The goal-search grids of ExpertConfig and the range each value must lie in.
_GOAL_GRIDS = (("goal_along_finger_m", -0.1, 0.1), ("goal_height_m", -0.05, 0.05),
               ("goal_pitch_down_deg", 0.0, 60.0), ("goal_yaw_deg", -30.0, 30.0))


@dataclass(frozen=True)
class ExpertConfig:
    """Everything the expert planner needs besides the shoe (defaults in
    ``config/planner.yaml``). Metres, radians (except ``max_rotation_deg``), seconds, frame S.

    :raises ConfigError: on a value out of range, naming the field.
    """

    start_height_m: float = 0.25
    start_behind_heel_m: float = 0.15
    sampling_margin_m: float = 0.05
    sampling_headroom_m: float = 0.12
    rotation_sampling: str = "uniform"
    max_rotation_deg: float = 45.0
    rotation_weight_m: float = 0.5
    step_m: float = 0.05
    goal_bias: float = 0.1
    greedy_extend: bool = True
    clearance_margin_m: float = 0.004
    narrow_clearance_margin_m: float = 0.002
    approach_clearance_m: float = 0.0
    approach_clearance_fallbacks_m: tuple[float, ...] = ()
    approach_zone_radius_m: float = 0.05
    penetration_tolerance_m: float = 0.001
    max_iterations: int = 20000
    time_limit_s: float = 2.0
    shortcut_iterations: int = 100
    lift_height_m: float = 0.20
    n_waypoints: int = 9
    sdf_voxel_m: float = 0.002
    table_z_m: float = 0.0
    goal_search: bool = True
    goal_along_finger_m: tuple[float, ...] = (-0.01, 0.0, 0.01, 0.02, 0.03, 0.04, 0.05)
    goal_height_m: tuple[float, ...] = (-0.015, -0.0075, 0.0, 0.0075, 0.015)
    goal_pitch_down_deg: tuple[float, ...] = (0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0)
    goal_yaw_deg: tuple[float, ...] = (-6.0, 0.0, 6.0)
    placement_error_m: float = 0.005
    placement_yaw_error_deg: float = 3.0
    goal_capture_slack_m: float = 0.01
    goal_tries: int = 3
    robust_replans: int = 4

    def __post_init__(self) -> None:
        for name, low, high in _GOAL_GRIDS:
            values = getattr(self, name)
            if isinstance(values, (int, float)) or not hasattr(values, "__len__"):
                values = (values,)
            values = tuple(values)
            if not values or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                    and low <= v <= high for v in values):
                raise ConfigError(f"planner.{name} must be a non-empty list of numbers in "
                                  f"[{low:g}, {high:g}], got {getattr(self, name)!r}")
            object.__setattr__(self, name, tuple(float(v) for v in values))
        positive = ("start_height_m", "start_behind_heel_m", "rotation_weight_m", "step_m",
                    "penetration_tolerance_m", "time_limit_s", "lift_height_m", "sdf_voxel_m")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"planner.{name} must be a positive number, got {value!r}")
        for name in ("sampling_margin_m", "sampling_headroom_m", "clearance_margin_m",
                     "narrow_clearance_margin_m", "approach_clearance_m",
                     "placement_error_m", "placement_yaw_error_deg", "goal_capture_slack_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"planner.{name} must be a number >= 0, got {value!r}")
        fallbacks = self.approach_clearance_fallbacks_m
        if isinstance(fallbacks, (int, float)) or not hasattr(fallbacks, "__len__"):
            fallbacks = (fallbacks,)
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                   and 0 <= v < self.approach_clearance_m for v in fallbacks) \
                or list(fallbacks) != sorted(fallbacks, reverse=True):
            raise ConfigError(f"planner.approach_clearance_fallbacks_m must be a decreasing list "
                              f"of numbers >= 0 below approach_clearance_m "
                              f"({self.approach_clearance_m!r}), got "
                              f"{self.approach_clearance_fallbacks_m!r}")
        object.__setattr__(self, "approach_clearance_fallbacks_m",
                           tuple(float(v) for v in fallbacks))
        if not (isinstance(self.approach_zone_radius_m, (int, float))
                and math.isfinite(self.approach_zone_radius_m)
                and self.approach_zone_radius_m > 0):
            raise ConfigError(f"planner.approach_zone_radius_m must be a positive number, got "
                              f"{self.approach_zone_radius_m!r}")
        if not isinstance(self.table_z_m, (int, float)) or not math.isfinite(self.table_z_m):
            raise ConfigError(f"planner.table_z_m must be a finite number, got "
                              f"{self.table_z_m!r}")
        for name in ("greedy_extend", "goal_search"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"planner.{name} must be true or false, got "
                                  f"{getattr(self, name)!r}")
        if self.rotation_sampling not in ROTATION_SAMPLINGS:
            raise ConfigError(f"planner.rotation_sampling must be one of "
                              f"{', '.join(ROTATION_SAMPLINGS)}, got {self.rotation_sampling!r}")
        if not 0 < self.max_rotation_deg <= 180:
            raise ConfigError(f"planner.max_rotation_deg must lie in (0, 180], got "
                              f"{self.max_rotation_deg!r}")
        if not 0 <= self.goal_bias < 1:
            raise ConfigError(f"planner.goal_bias must lie in [0, 1), got {self.goal_bias!r}")
        for name, low in (("max_iterations", 1), ("shortcut_iterations", 0), ("n_waypoints", 3),
                          ("goal_tries", 1), ("robust_replans", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ConfigError(f"planner.{name} must be an integer >= {low}, got {value!r}")

    def edge_resolution_m(self, lipschitz: float) -> float:
        """δ = 2·(margin + tolerance)/L: the edge resolution at which checks with clearance ≥
        the margin guarantee clearance ≥ −tolerance all along the approach, for a clearance
        function with Lipschitz constant L (``rrt``)."""
        return rrt.resolution_for(self.clearance_margin_m, self.penetration_tolerance_m,
                                  lipschitz)

    @classmethod
    def from_dict(cls, data: dict) -> ExpertConfig:
        """A config from a mapping of field names; unknown names are an error.

        :raises ConfigError: on an unknown field or a bad value.
        """
        if not isinstance(data, dict):
            raise ConfigError(f"planner config must be a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown planner config field(s) {', '.join(unknown)}; known: "
                              f"{', '.join(sorted(known))}")
        return cls(**data)

    def to_dict(self) -> dict:
        """Plain YAML/JSON-ready data (lists, not tuples) that ``from_dict`` reads back."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def load_expert_config(path: str | Path | None = None) -> ExpertConfig:
    """Read ``config/planner.yaml`` (or ``path``).

    :raises ConfigError: if the file is missing, not YAML, or holds a bad value.
    """
    path = Path(path) if path is not None else config_dir() / "planner.yaml"
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read planner config {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"planner config {path} is not valid YAML: {exc}") from exc
    return ExpertConfig.from_dict(data or {})


# ---------------------------------------------------------------------------------------------
# Poses


def goal_pose(shoe: Shoe) -> np.ndarray:
    """T_S_E (4, 4) at the goal: origin (the catch point) at ``goal.position``, x along
    ``goal.finger_direction``, z the world up made orthogonal to x, y = z × x.

    :raises ShoeFormatError: if the finger direction is within 1° of vertical (no z is defined).
    """
    x = shoe.goal.finger_direction
    up = np.array([0.0, 0.0, 1.0])
    z = up - np.dot(up, x) * x
    if np.linalg.norm(z) < math.sin(math.radians(1.0)):
        raise ShoeFormatError(f"shoe {shoe.name}: goal.finger_direction {x.tolist()} is "
                              "vertical; the planner needs a finger direction with a horizontal "
                              "component")
    z /= np.linalg.norm(z)
    return se3.make_transform(np.stack([x, np.cross(z, x), z], axis=1), shoe.goal.position)


def start_pose(shoe: Shoe, config: ExpertConfig) -> np.ndarray:
    """T_S_E (4, 4) of the fixed start: ``start_behind_heel_m`` behind the heel (the mesh's
    smallest x), at the goal's y, ``start_height_m`` above the table; finger along +x, shaft up."""
    lo, _ = shoe.mesh.bounds()
    t = [lo[0] - config.start_behind_heel_m, shoe.goal.position[1],
         config.table_z_m + config.start_height_m]
    return se3.make_transform(np.eye(3), t)


def sampling_box(shoe: Shoe, config: ExpertConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` (3,) corners of the box translations are sampled in: the shoe's bounds
    and the start, grown by ``sampling_margin_m`` sideways, cut at the table below and reaching
    ``sampling_headroom_m`` above the higher of the shoe's top and the start (room for the hook,
    finger first, to pass over a tall collar)."""
    lo, hi = shoe.mesh.bounds()
    start = start_pose(shoe, config)[:3, 3]
    low = np.minimum(lo, start) - config.sampling_margin_m
    high = np.maximum(hi, start) + config.sampling_margin_m
    low[2] = config.table_z_m
    high[2] = max(hi[2], start[2]) + config.sampling_headroom_m
    return low, high


def near_rotation_sampler(R_centre: np.ndarray, max_angle_rad: float):
    """``sample(rng) -> (3, 3)``: rotations uniform (Haar) in the ball of ``max_angle_rad``
    around ``R_centre``, as ``R_centre · exp(θ·axis)`` with the axis uniform on the sphere and θ
    drawn by rejection from the Haar density ∝ 1 − cos θ on [0, max_angle_rad]."""
    ceiling = 1 - math.cos(max_angle_rad)

    def sample(rng: np.random.Generator) -> np.ndarray:
        while True:
            theta = rng.random() * max_angle_rad
            if rng.random() * ceiling <= 1 - math.cos(theta):
                break
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        q = np.r_[math.cos(theta / 2), math.sin(theta / 2) * axis]
        return R_centre @ se3.quaternion_to_matrix(q)

    return sample


# ---------------------------------------------------------------------------------------------
# Collision geometry


def sdf_cache_dir() -> Path:
    """Where signed-distance grids are cached (``sdf.sdf_cache_dir``)."""
    from ptpnet_core.sdf import sdf_cache_dir as cache_dir

    return cache_dir()


def shoe_sdf(shoe: Shoe, voxel_m: float, cache_dir: Path | None = None):
    """The shoe's ``SignedDistanceGrid`` at ``voxel_m`` from the on-disk cache, built there the
    first time (``sdf.cached_grid``).

    :param cache_dir: cache folder (default ``sdf_cache_dir()``).
    """
    from ptpnet_core.sdf import cached_grid

    return cached_grid(shoe.mesh, voxel_m, cache_dir)


@dataclass(frozen=True, eq=False)
class ShoeChecker:
    """The geometry of one shoe for the expert: a ``HookCollisionChecker`` (hook against the
    shoe's grid and the table, in S), a Lipschitz constant of its clearance (the grid's,
    computed once because it scans the whole grid), the judge's config and grid, and a cache of
    goal searches (``goal_search``).

    :param collision: the ``collision.HookCollisionChecker``.
    :param lipschitz: L ≥ 1 of the clearance in the hook points' positions.
    :param judge_config: the ``judge.JudgeConfig`` the expert verifies its plans with.
    :param judge_sdf: the shoe's grid at ``judge_config.sdf_voxel_m``.
    """

    collision: object
    lipschitz: float
    judge_config: object
    judge_sdf: object
    _searches: dict = field(default_factory=dict, repr=False)

    @property
    def hook(self):
        return self.collision.hook

    def clearance(self, T_S_E: np.ndarray) -> np.ndarray:
        """(M,) clearance in metres of (M, 4, 4) hook poses (negative = penetration)."""
        return self.collision.clearance(T_S_E)

    def static_judge(self, shoe: Shoe, config: ExpertConfig):
        """The shoe's ``goal_search.StaticJudge`` for ``config``'s lift and table, built once
        and kept on this checker (the goal search judges its candidates with it)."""
        from ptpnet_core.goal_search import StaticJudge

        judge = self._searches.get("judge")
        if judge is None or judge.params[0] != config.lift_height_m \
                or judge.params[12] != config.table_z_m:
            judge = StaticJudge.build(shoe, self.hook, self.judge_sdf, self.judge_config,
                                      config.lift_height_m, config.table_z_m)
            self._searches["judge"] = judge
        return judge

    def goal_search(self, shoe: Shoe, config: ExpertConfig):
        """The ranked goal poses of ``shoe`` (``goal_search.search_goals``), searched once per
        goal annotation and search settings and kept on this checker.

        :raises ShoeFormatError: if the shoe's goal cannot define a pose.
        """
        from ptpnet_core.goal_search import search_goals

        T_S_G = goal_pose(shoe)
        key = (T_S_G.tobytes(), config.goal_along_finger_m, config.goal_height_m,
               config.goal_pitch_down_deg, config.goal_yaw_deg, config.placement_error_m,
               config.placement_yaw_error_deg, config.goal_capture_slack_m,
               config.clearance_margin_m, config.lift_height_m, config.table_z_m)
        if key not in self._searches:
            self._searches[key] = search_goals(shoe, T_S_G, config, self.collision,
                                               self.static_judge(shoe, config))
        return self._searches[key]


def searched_goals(shoe: Shoe, config: ExpertConfig, checker: ShoeChecker):
    """``(config, search)``: the goal search the expert plans from, and the config it plans
    with: ``config`` itself, or, for an opening too narrow for any goal at
    ``clearance_margin_m``, ``config`` at ``narrow_clearance_margin_m`` when that finds one (the
    approach is then less robust to placement errors).

    :raises ShoeFormatError: if the shoe's goal cannot define a pose.
    """
    search = checker.goal_search(shoe, config)
    if not search.candidates and config.narrow_clearance_margin_m < config.clearance_margin_m:
        narrow = dataclasses.replace(config, clearance_margin_m=config.narrow_clearance_margin_m)
        if checker.goal_search(shoe, narrow).candidates:
            return narrow, checker.goal_search(shoe, narrow)
    return config, search


def make_checker(shoe: Shoe, config: ExpertConfig, hook=None, cache_dir: Path | None = None,
                 judge_config=None) -> ShoeChecker:
    """The ``ShoeChecker`` of ``shoe`` on the table at ``config.table_z_m``; its grids come from
    the cache when they can (``shoe_sdf``).

    :param hook: the hook (default ``load_hook()``).
    :param judge_config: the judge's tolerances (default ``judge.load_judge_config()``).
    """
    from ptpnet_core.collision import HookCollisionChecker
    from ptpnet_core.hook import load_hook
    from ptpnet_core.judge import load_judge_config

    hook = load_hook() if hook is None else hook
    judge_config = load_judge_config() if judge_config is None else judge_config
    grid = shoe_sdf(shoe, config.sdf_voxel_m, cache_dir)
    judge_grid = (grid if judge_config.sdf_voxel_m == config.sdf_voxel_m
                  else shoe_sdf(shoe, judge_config.sdf_voxel_m, cache_dir))
    return ShoeChecker(HookCollisionChecker(hook, grid, table_z=config.table_z_m),
                       max(1.0, float(grid.lipschitz())), judge_config, judge_grid)


def _table_clearance(hook, table_z_m: float):
    """``clearance(T (M,4,4)) -> (M,)`` of the hook's spheres above the table plane only."""
    centres, radius = hook.collision_spheres()
    centres = np.asarray(centres, dtype=np.float64)

    def clearance(T: np.ndarray) -> np.ndarray:
        z = T[:, 2, :3] @ centres.T + T[:, 2, 3:4]
        return z.min(axis=1) - radius - table_z_m

    return clearance


# ---------------------------------------------------------------------------------------------
# Waypoints


def spread_waypoints(path: np.ndarray, n: int, radius_m: float) -> np.ndarray:
    """(n, 4, 4) waypoints on a (K, 4, 4) path with K ≤ n: every vertex kept, the n − K others
    inserted on its edges as evenly by arc length (motion bound) as the vertices allow.

    :raises GeometryError: if the path has more than ``n`` vertices.
    """
    path = np.asarray(path, dtype=np.float64)
    if len(path) > n:
        raise GeometryError(f"a path of {len(path)} vertices cannot be kept in {n} waypoints")
    lengths = rrt.segment_lengths(path, radius_m)
    extra = np.zeros(len(lengths), dtype=np.int64)
    for _ in range(n - len(path)):
        # Each extra point goes where the pieces are longest (ties: the earliest edge).
        extra[int(np.argmax(lengths / (extra + 1)))] += 1
    pieces = [path[:1]]
    for a, b, m in zip(path[:-1], path[1:], extra, strict=True):
        pieces.append(rrt.interpolate(a, b, np.arange(1, m + 2) / (m + 1)))
        pieces[-1][-1] = b  # the vertex itself, exactly
    return np.concatenate(pieces)


# ---------------------------------------------------------------------------------------------
# The expert


class ExpertStatus:
    """Status names of an ``ExpertPlan``: the RRT's (``rrt.PlanStatus`` values), two of the
    waypoint stage, and two of the goal and the verification."""

    SUCCESS = rrt.PlanStatus.SUCCESS.value
    TOO_MANY_VERTICES = "too_many_vertices"
    TRAJECTORY_IN_COLLISION = "trajectory_in_collision"
    NO_GOAL = "no_goal"
    NOT_PICKED = "not_picked"


@dataclass(frozen=True, eq=False)
class ExpertPlan:
    """A hooking trajectory for one shoe.

    :param shoe: the shoe's name.
    :param seed: the seed of the planner's random generator.
    :param status: ``success`` or why not: an ``rrt.PlanStatus`` value, ``too_many_vertices``,
        ``trajectory_in_collision``, ``no_goal`` (no goal pose around the annotation picks the
        shoe) or ``not_picked`` (every planned trajectory was judged not to pick it).
    :param reason: one human-readable line.
    :param waypoints_S: (N, 4, 4) poses T_S_E (N = ``n_waypoints``; (0, 4, 4) on failure).
    :param dense_path_S: (D, 4, 4) the executed trajectory, lift included, sampled so that no hook
        point moves more than the edge resolution between samples ((0, 4, 4) on failure).
    :param rrt_path_S: (K, 4, 4) the raw RRT path, before smoothing ((0, 4, 4) if none).
    :param plan_time_s: seconds of planning (RRT, smoothing, waypoints, verification by the
        judge), not the per-shoe goal search (``goal_search_s``).
    :param collision_checks: hook poses checked in all of that.
    :param iterations: RRT iterations.
    :param goal_S: (4, 4) the goal pose T_S_E planned to (of the last goal tried; None when
        there was none).
    :param goal: one line describing that goal relative to the annotation.
    :param verdict: the judge's ``Verdict`` of the trajectory at the shoe's own pose (None when
        no trajectory was planned).
    :param goal_search_s: seconds this call spent searching goal poses (0 when the checker
        had the search cached).
    :param goals_tried: goal poses planned to.
    :param placement_clearance_m: the approach's smallest clearance with the shoe at each of
        ``goal_search.ROBUST_PLACEMENTS`` (nan without a trajectory); below
        −(``shoe_tolerance_m`` − 0.5 mm) the reason says it is not robust.
    """

    shoe: str
    seed: int
    status: str
    reason: str
    waypoints_S: np.ndarray  # noqa: N815 (frame suffix, as in T_S_E)
    dense_path_S: np.ndarray  # noqa: N815 (frame suffix, as in T_S_E)
    rrt_path_S: np.ndarray  # noqa: N815 (frame suffix, as in T_S_E)
    plan_time_s: float
    collision_checks: int
    iterations: int
    goal_S: np.ndarray | None = None  # noqa: N815 (frame suffix, as in T_S_E)
    goal: str = ""
    verdict: object = None
    goal_search_s: float = 0.0
    goals_tried: int = 0
    placement_clearance_m: float = math.nan

    @property
    def success(self) -> bool:
        return self.status == ExpertStatus.SUCCESS

    def to_json(self) -> dict:
        """A JSON-ready dict; ``waypoints`` is N lists of 12 numbers
        ``[x, y, z, r11, …, r33]`` in S (DESIGN.md's waypoint convention)."""
        return {
            "shoe": self.shoe,
            "seed": self.seed,
            "status": self.status,
            "reason": self.reason,
            "plan_time_s": self.plan_time_s,
            "goal_search_s": self.goal_search_s,
            "collision_checks": self.collision_checks,
            "iterations": self.iterations,
            "goal": self.goal,
            "goals_tried": self.goals_tried,
            "placement_clearance_m": self.placement_clearance_m,
            "verdict": None if self.verdict is None else self.verdict.to_dict(),
            "frame": "S",
            "waypoints": se3.matrices_to_waypoints(self.waypoints_S).tolist(),
        }


@dataclass(frozen=True)
class _Attempt:
    """The outcome of planning to one goal pose."""

    status: str
    reason: str
    waypoints: np.ndarray
    dense: np.ndarray
    rrt_path: np.ndarray
    iterations: int
    verdict: object = None
    placement_clearance_m: float = math.nan
    goal: int = 0


def plan_expert(shoe: Shoe, config: ExpertConfig, seed: int,
                checker: ShoeChecker | None = None) -> ExpertPlan:
    """Plan the expert trajectory for ``shoe`` (see the module docstring).

    The goal pose is the best of the shoe's goal search (``goal_search``; the annotated pose
    alone with ``goal_search: false``). The trajectory to it is judged by ``judge.judge_pick``
    at the shoe's own pose; one that does not pick the shoe gives way to a plan to the next
    goal, up to ``goal_tries`` goals, while the time budget lasts.

    :param seed: seeds the planner's only random generator: the same seed gives the same plan.
    :param checker: the shoe's ``ShoeChecker`` (default ``make_checker``, whose grid is cached
        on disk); pass one to plan many seeds on one shoe (its goal search is kept on it).
    :returns: an ``ExpertPlan``; failures are statuses, not exceptions.
    :raises ShoeFormatError: if the shoe's goal cannot define a pose.
    """
    if checker is None:
        checker = make_checker(shoe, config)
    empty = np.empty((0, 4, 4))
    T_annotated = goal_pose(shoe)
    t_search = time.perf_counter()
    if config.goal_search:
        config, search = searched_goals(shoe, config, checker)
        goals = [(c.T_S_E, c.describe()) for c in search.candidates[:config.goal_tries]]
        if config.clearance_margin_m == config.narrow_clearance_margin_m:
            goals = [(T, f"{text}, at the narrow margin {config.clearance_margin_m * 1000:g} mm")
                     for T, text in goals]
        reason_no_goal = search.reason
    else:
        goals = [(T_annotated, "the annotated goal (no search)")]
        reason_no_goal = ""
    search_s = time.perf_counter() - t_search
    if goals:
        _warm_up(checker, start_pose(shoe, config))
    t0 = time.perf_counter()
    if not goals:
        return ExpertPlan(shoe.name, seed, ExpertStatus.NO_GOAL, reason_no_goal, empty, empty,
                          empty, time.perf_counter() - t0, 0, 0, goal_search_s=search_s)
    hook = checker.hook
    radius = float(hook.max_radius_m())
    resolution = config.edge_resolution_m(checker.lipschitz)
    zoned = config.approach_clearance_m > config.clearance_margin_m
    if zoned:
        edges = rrt.ZonedEdgeChecker(checker.clearance, radius, resolution,
                                     config.clearance_margin_m, config.approach_clearance_m,
                                     goals[0][0][:3, 3], config.approach_zone_radius_m,
                                     checker.lipschitz)
    else:
        edges = rrt.DiscretisedEdgeChecker(checker.clearance, radius, resolution,
                                           config.clearance_margin_m, checker.lipschitz)
    rng = np.random.default_rng(seed)
    T_W_S = se3.make_transform(np.eye(3), [0.0, 0.0, -config.table_z_m])
    robust_floor = _robust_floor(checker.judge_config)
    iterations, failures, replans = 0, [], 0
    fallbacks: list[_Attempt] = []  # free and judged-to-be-planned, but not robust
    attempt, k = None, 0
    while k < len(goals):
        if attempt is not None and time.perf_counter() - t0 >= config.time_limit_s:
            break
        if zoned:
            edges.set_zone_centre(goals[k][0][:3, 3])
        attempt = dataclasses.replace(
            _plan_to_goal(shoe, config, goals[k][0], hook, edges, radius, resolution, rng, t0,
                          iterations), goal=k)
        iterations = attempt.iterations
        if attempt.status == ExpertStatus.SUCCESS:
            clearance, checks = _placement_clearance(checker, config, attempt.waypoints[:-1])
            attempt = dataclasses.replace(attempt, placement_clearance_m=clearance)
            edges.checks += checks
            if attempt.placement_clearance_m < robust_floor and replans < config.robust_replans:
                # Free where the shoe is, but the placement errors would push it into the shoe:
                # plan to the same goal again (the generator runs on).
                fallbacks.append(attempt)
                replans += 1
                continue
            attempt = _judge_attempt(shoe, attempt, checker, T_W_S)
            if attempt.status == ExpertStatus.SUCCESS:
                break
        failures.append(f"goal {k + 1}: {attempt.status}: {attempt.reason}")
        k += 1
    if attempt.status != ExpertStatus.SUCCESS:
        # Out of goals or time: the most robust of the trajectories set aside, if one picks.
        for fallback in sorted(fallbacks, key=lambda a: -a.placement_clearance_m):
            judged = _judge_attempt(shoe, fallback, checker, T_W_S)
            if judged.status == ExpertStatus.SUCCESS:
                attempt = judged
                break
    if attempt.status != ExpertStatus.SUCCESS and zoned:
        # No approach keeps the larger clearance (a tight or tall collar): plan this shoe with
        # the next smaller one of the fallbacks, or with the margin alone, and say so.
        smaller = config.approach_clearance_fallbacks_m
        retry = dataclasses.replace(config, approach_clearance_m=smaller[0] if smaller else 0.0,
                                    approach_clearance_fallbacks_m=smaller[1:])
        replanned = plan_expert(shoe, retry, seed, checker)
        why = "; ".join(failures) or f"{attempt.status}: {attempt.reason}"
        return dataclasses.replace(
            replanned, reason=f"{replanned.reason}; planned without the approach clearance of "
                              f"{config.approach_clearance_m * 1000:g} mm, which no plan kept "
                              f"({why})",
            plan_time_s=replanned.plan_time_s + time.perf_counter() - t0,
            collision_checks=replanned.collision_checks + edges.checks,
            iterations=replanned.iterations + iterations)
    goal_S, goal_text = goals[attempt.goal]
    reason = attempt.reason
    if attempt.status == ExpertStatus.SUCCESS:
        if attempt.placement_clearance_m < robust_floor:
            reason += (f"; not robust to the placement errors: the approach comes "
                       f"{-attempt.placement_clearance_m * 1000:.1f} mm into the shoe moved by "
                       f"{config.placement_error_m * 1000:g} mm and "
                       f"{config.placement_yaw_error_deg:g}°")
    elif len(failures) > 1:
        reason = f"{len(failures)} goals tried, none picks: " + "; ".join(failures)
    ok = attempt.status == ExpertStatus.SUCCESS
    return ExpertPlan(shoe.name, seed, attempt.status, reason,
                      attempt.waypoints if ok else empty, attempt.dense if ok else empty,
                      attempt.rrt_path, time.perf_counter() - t0, edges.checks, iterations,
                      goal_S, goal_text, attempt.verdict, search_s, len(failures) + ok,
                      attempt.placement_clearance_m)


def _warm_up(checker: ShoeChecker, T_S_E: np.ndarray) -> None:
    """Compile (or load from numba's cache) the planner's kernels before its clock starts:
    the RRT's pose kernels and the clearance kernel in both its one-thread and its parallel
    form (the goal search may have used only one). With a cold cache the compilation took
    longer than the 2 s budget, and a shoe that plans in 0.2 s failed with ``time_limit``
    after 0 iterations."""
    rrt.warm_up()
    for count in (1, PARALLEL_MIN_POSES):
        checker.clearance(np.repeat(T_S_E[None], count, axis=0))


def _robust_floor(judge_config) -> float:
    """Clearance (m) the approach must keep at every placement of ``goal_search`` so that the
    judge, sampling elsewhere along it, does not see more than its ``shoe_tolerance_m``: half
    a millimetre of that tolerance is kept for the difference in sampling."""
    return -(judge_config.shoe_tolerance_m - _ROBUST_SAMPLING_SLACK_M)


def _placements(config: ExpertConfig) -> np.ndarray:
    from ptpnet_core.goal_search import placement_offsets

    return placement_offsets(config)


def _placement_clearance(checker: ShoeChecker, config: ExpertConfig,
                         approach: np.ndarray) -> tuple[float, int]:
    """``(clearance m, poses checked)``: the smallest clearance of the hook along the (N, 4, 4)
    approach waypoints, interpolated at the judge's step, with the shoe moved to each placement
    of ``goal_search``. The table does not move with the shoe, and the moves are horizontal, so
    its clearance is unchanged."""
    dense = checker.collision.path_poses(approach, checker.judge_config.max_step_m)
    moved = np.einsum("pij,njk->pnik", se3.invert(_placements(config)), dense)
    return float(checker.clearance(moved.reshape(-1, 4, 4)).min()), moved.shape[0] * len(dense)


def _judge_attempt(shoe: Shoe, attempt: _Attempt, checker: ShoeChecker,
                   T_W_S: np.ndarray) -> _Attempt:
    """The attempt with the judge's verdict on its trajectory, executed with the shoe at its
    own pose (``T_W_S``); a trajectory that does not pick becomes ``not_picked``."""
    from ptpnet_core.judge import densify_waypoints, judge_pick

    cfg = checker.judge_config
    path_W = densify_waypoints(T_W_S @ attempt.waypoints, checker.hook, cfg.max_step_m)
    verdict = judge_pick(shoe, T_W_S, path_W, checker.hook, cfg, sdf=checker.judge_sdf)
    if verdict.success:
        return dataclasses.replace(attempt, verdict=verdict,
                                   reason=f"{attempt.reason}; judged {verdict.message}")
    return dataclasses.replace(attempt, status=ExpertStatus.NOT_PICKED, verdict=verdict,
                               reason=f"the planned trajectory does not pick the shoe: "
                                      f"{verdict.message}")


def _plan_to_goal(shoe: Shoe, config: ExpertConfig, T_goal: np.ndarray, hook, edges,
                  radius: float, resolution: float, rng: np.random.Generator, t0: float,
                  iterations: int) -> _Attempt:
    """RRT from the fixed start to ``T_goal``, smoothing, waypoints and their verification
    against collisions (module docstring), within what is left of the time budget since
    ``t0``; ``iterations`` already spent count against ``max_iterations``."""
    T_start = start_pose(shoe, config)
    rotations = (None if config.rotation_sampling == "uniform"
                 else near_rotation_sampler(T_goal[:3, :3], math.radians(config.max_rotation_deg)))
    primitives = rrt.RrtPrimitives(
        sample=rrt.box_pose_sampler(*sampling_box(shoe, config), rotations),
        distance=rrt.kuffner_distance(config.rotation_weight_m),
        steer=rrt.make_steer(config.step_m, radius),
        edge_free=edges.edge_free,
        pose_free=edges.pose_free,
        checks=edges.count,
    )
    empty = np.empty((0, 4, 4))
    n_approach = config.n_waypoints - 1
    rrt_path = empty

    def attempt(status: str, reason: str, waypoints=empty, dense=empty) -> _Attempt:
        return _Attempt(status, reason, waypoints, dense, rrt_path, iterations)

    # A path whose smoothing keeps more vertices than there are approach waypoints is replanned
    # (the generator runs on) for as long as the time budget lasts.
    while True:
        remaining = config.time_limit_s - (time.perf_counter() - t0)
        if remaining <= 0 or iterations >= config.max_iterations:
            return attempt(ExpertStatus.TOO_MANY_VERTICES if rrt_path.size else
                           rrt.PlanStatus.TIME_LIMIT.value,
                           f"every path found within {config.time_limit_s:g} s kept more than "
                           f"{n_approach} vertices after smoothing" if rrt_path.size else
                           f"no time left of the {config.time_limit_s:g} s budget")
        params = rrt.RrtParams(max(1, config.max_iterations - iterations), remaining,
                               config.goal_bias, config.greedy_extend)
        result = rrt.rrt_connect(T_start, T_goal, primitives, params, rng)
        iterations += result.iterations
        rrt_path = result.path
        if not result.success:
            return attempt(result.status.value, result.message)
        smoothed = rrt.shortcut_path(result.path, edges.edge_free, rng,
                                     config.shortcut_iterations, radius)
        smoothed = rrt.prune_vertices(smoothed, edges.edge_free)
        for _ in range(_EXTRA_SIMPLIFY_ROUNDS):
            if len(smoothed) <= n_approach:
                break
            # Too many vertices to keep them all as waypoints: simplify further.
            smoothed = rrt.prune_vertices(
                rrt.shortcut_path(smoothed, edges.edge_free, rng, config.shortcut_iterations,
                                  radius), edges.edge_free)
        if len(smoothed) <= n_approach:
            break
    approach = spread_waypoints(smoothed, n_approach, radius)
    lift = approach[-1].copy()
    lift[2, 3] += config.lift_height_m
    waypoints = np.concatenate([approach, lift[None]])

    # Verify what will be executed. The approach traces the smoothed path, every edge of which
    # was checked, so its clearance is at least −tolerance everywhere; sampled at the same
    # resolution, no sample may fall below that.
    dense_approach = _dense(approach, radius, resolution)
    worst = float(edges.clearances(dense_approach).min())
    if worst < -config.penetration_tolerance_m:
        return attempt(ExpertStatus.TRAJECTORY_IN_COLLISION,
                       f"the interpolated approach penetrates the shoe or table by {-worst:.4f} "
                       f"m, more than the tolerance {config.penetration_tolerance_m} m")
    dense_lift = rrt.discretise_edge(approach[-1], lift, radius, resolution)
    table_clear = float(_table_clearance(hook, config.table_z_m)(dense_lift).min())
    edges.checks += len(dense_lift)
    if table_clear < config.clearance_margin_m:
        return attempt(ExpertStatus.TRAJECTORY_IN_COLLISION,
                       f"the lift comes within {table_clear:.4f} m of the table")
    dense = np.concatenate([dense_approach, dense_lift[1:]])
    return attempt(ExpertStatus.SUCCESS,
                   f"{result.message}; smoothed to {len(smoothed)} vertices, minimum sampled "
                   f"approach clearance {worst:.4f} m", waypoints, dense)


def _dense(path: np.ndarray, radius_m: float, resolution_m: float) -> np.ndarray:
    """(D, 4, 4) the piecewise-interpolated path sampled at the edge resolution, vertices once."""
    pieces = [path[:1]]
    for a, b in itertools.pairwise(path):
        pieces.append(rrt.discretise_edge(a, b, radius_m, resolution_m)[1:])
    return np.concatenate(pieces)
