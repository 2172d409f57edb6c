"""Depth-guided clearance: nudge a predicted approach out of the shoe surface the camera sees.

Beyond the paper (which executes the network's waypoints as they come). The compact PtPNet
regresses the expert's waypoints to within about 2 cm, and most picks it fails are approach
penetrations 3–9 mm deep into a collar or a heel counter that the judge tolerates to 2 mm. The
frame the network saw also shows those surfaces: the masked depth back-projects to the shoe's
visible points. :func:`refine_trajectory` moves the approach waypoints (the goal by at most
``max_goal_shift_m``, the lift with it, and no waypoint turns) until no collision sphere of the
hook's lower part comes within its radius plus ``clearance_m`` of a visible point: the check a
MoveIt planning scene makes against an octomap of the depth, answered with a few pushes on the
waypoints instead of a replan.

How (all in the camera frame of the frame):

1. The visible points: every masked pixel with a depth reading, back-projected through K.
2. The approach, sampled: between consecutive waypoints up to the goal (the last but one),
   at most ``sample_step_m`` of hook motion apart (|Δt| + reach·Δθ), by the executed
   interpolation (translation linear, rotation slerp: ``se3.interpolate_poses``). At each
   sample, the hook's collision spheres up to ``hook_height_m`` above the catch point.
   Translation is interpolated linearly, so shifting waypoint i by δ_i shifts a sphere at
   fraction s of edge (i, i+1) by exactly (1 − s)·δ_i + s·δ_{i+1}.
3. Each sphere closer than r + clearance to its nearest visible point is pushed away from it
   by the shortfall, the push tilted toward the lift direction (waypoint N−1 minus N−2, the
   table's normal in the expert's plans) where it points less than ``up_bias`` up, so that
   a hook squeezed between two walls rises out rather than rattling sideways. Each movable
   waypoint moves by ``gain`` times the weighted mean of the pushes it carries, its total
   shift capped at ``max_shift_m`` (the goal's at ``max_goal_shift_m``, and the lift keeps
   its place above the goal). The samples on the last edge within 10 % of the goal push the
   goal but are not scored (below): a goal wedged against the surface would otherwise veto
   every other fix. With ``max_goal_shift_m`` 0 the goal stays and those samples are
   ignored.
   Letting the goal move a centimetre (it came within the clearance in a third of the
   failures) turned 77 of 100 held-out picks with the rendered mask into 82, and 66 into 72
   through the UNet (``ptpnet eval … --n 100 --seed 0``).
4. Repeat up to ``iterations`` times, or until the worst shortfall has not improved for a few
   rounds. If it is still short, start again from the approach moved along the lift
   direction by each of ``restart_offsets_m`` (−1 and +1 cm): pushes that stall against one
   side of a collar often clear it from the other. Keep the shifts whose worst remaining
   intrusion is smallest over all starts, and only if it is smaller than the prediction's
   own (a refinement never makes the network's answer worse by its own measure). The two
   restarts cleared 8 of the 14 trials in 100 that stayed short and picked 87 instead of 82
   with the rendered mask, 74 instead of 72 through the UNet (seed 1: 79 and 74 instead of
   78 and 69).

The depth only shows surfaces that face the camera: a penetration of a hidden wall is not seen
and not fixed. Nothing here knows the shoe's model.

Speed: a round looks up only the spheres that can have come within the limit since their last
lookup, on a uniform grid of the points (``_PointGrid``, the answers of a k-d tree with a
distance bound), and moves the spheres in one compiled pass.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np

from ptpnet_core import se3
from ptpnet_core.camera import PinholeCamera
from ptpnet_core.errors import GeometryError
from ptpnet_core.fieldcheck import check_ranged_fields, from_mapping

#: Fraction of the last approach edge, next to the fixed goal, whose intrusions are left alone.
_GOAL_END_FRACTION = 0.9
#: The pushes stop once the worst shortfall is this small (metres): a fraction of a clearance
#: of millimetres, which the pushes otherwise only approach.
_DONE_M = 2e-4
#: ... or when the best shortfall has not improved by _DONE_M for this many rounds.
_PATIENCE = 8
#: Beyond the clearance, how far the spheres' unshifted distances are looked up exactly
#: (metres); a sphere farther than this is only looked up again once a shift could bring it
#: within the clearance.
_LOOKUP_MARGIN_M = 0.006


@dataclass(frozen=True)
class RefineConfig:
    """Settings of :func:`refine_trajectory` (the cell's in ``config/inference.yaml``,
    the evaluation's in ``config/eval.yaml``; metres).

    :raises ConfigError: naming the field.
    """

    enabled: bool = field(default=True, metadata={
        "description": "refine the predicted approach against the visible shoe surface "
                       "(false: publish the network's waypoints unchanged, as the paper)"})
    clearance_m: float = field(default=0.003, metadata={
        "description": "wanted gap between the hook's surface and a visible shoe point, metres",
        "range": (0.0, 0.05)})
    max_shift_m: float = field(default=0.03, metadata={
        "description": "largest shift of one waypoint, metres", "range": (0.0, 0.2)})
    iterations: int = field(default=30, metadata={
        "description": "push rounds at most", "range": (1, 1000)})
    gain: float = field(default=1.5, metadata={
        "description": "a waypoint moves by this times the mean push it carries",
        "range": (0.01, 10.0)})
    up_bias: float = field(default=0.5, metadata={
        "description": "pushes pointing less than this up the lift direction are tilted up "
                       "to it (cosine; 0 = straight away from the surface)",
        "range": (0.0, 1.0)})
    sample_step_m: float = field(default=0.003, metadata={
        "description": "largest hook motion between two checked poses, metres",
        "range": (0.0005, 0.05)})
    hook_height_m: float = field(default=0.12, metadata={
        "description": "spheres of the hook up to this height above the catch point (E's z) "
                       "are checked, metres", "range": (0.0, 1.0)})
    sphere_spacing_m: float = field(default=0.004, metadata={
        "description": "the hook's collision spheres are thinned to about this spacing, metres",
        "range": (0.0, 0.05)})
    max_goal_shift_m: float = field(default=0.01, metadata={
        "description": "largest shift of the goal waypoint (the lift moves with it), metres; "
                       "0: the goal stays as predicted", "range": (0.0, 0.05)})
    restart_offsets_m: tuple[float, ...] = field(default=(-0.01, 0.01), metadata={
        "description": "where the pushes stall short of the clearance, they start again from "
                       "the approach waypoints moved this far along the lift direction (one "
                       "start each), metres", "range": (-0.05, 0.05)})
    max_points: int = field(default=20000, metadata={
        "description": "visible points kept at most (evenly strided)", "range": (100, 10**7)})
    min_points: int = field(default=50, metadata={
        "description": "fewer visible points than this: no refinement", "range": (1, 10**6)})
    reject: bool = field(default=True, metadata={
        "description": "reject a trajectory whose refined approach still passes more than "
                       "reject_penetration_m inside the visible shoe surface: the inference "
                       "node does not publish it, the cell and ptpnet eval do not execute it"})
    reject_penetration_m: float = field(default=0.0, metadata={
        "description": "how far the hook's surface may still pass inside a visible shoe point "
                       "after the refinement before the trajectory is rejected, metres",
        "range": (0.0, 0.05)})
    fallback_routes: int = field(default=8, metadata={
        "description": "where the refined prediction is rejected, this many training routes "
                       "nearest its approach are tried at its goal, nearest first, and the "
                       "first not rejected is executed (ptpnet_core.routes; needs routes.npz "
                       "beside the model); 0: none", "range": (0, 1000)})

    def __post_init__(self) -> None:
        check_ranged_fields(self, "refine")

    @classmethod
    def from_dict(cls, data: dict | None) -> RefineConfig:
        """:raises ConfigError: on an unknown key or a bad value."""
        return from_mapping(cls, data, "refine")


@dataclass(frozen=True, eq=False)
class Refinement:
    """What :func:`refine_trajectory` did.

    :param trajectory: (N, 4, 4) the waypoints to execute (the input's when not ``applied``).
    :param shifts_m: (N, 3) translation added to each waypoint (zeros when not ``applied``).
    :param intrusion_before_m: worst shortfall of the hook's gap to the visible surface below
        r + clearance along the network's approach (0: clear), over the samples that count.
    :param intrusion_after_m: the same along the returned approach.
    :param iterations: push rounds made.
    :param applied: whether the shifts were kept.
    :param reason: a sentence for the log.
    :param route: the training shoe whose expert route replaced the prediction's approach
        (``ptpnet_core.routes.refine_with_fallback``); "" for the prediction's own. The
        shifts and intrusions are then those of the route.
    :param routes_tried: fallback routes refined (0: the prediction was not rejected, or no
        fallback was asked for).
    """

    trajectory: np.ndarray
    shifts_m: np.ndarray
    intrusion_before_m: float
    intrusion_after_m: float
    iterations: int
    applied: bool
    reason: str
    route: str = ""
    routes_tried: int = 0

    @property
    def max_shift_m(self) -> float:
        return float(np.linalg.norm(self.shifts_m, axis=1).max())


def penetration_m(refinement: Refinement, config: RefineConfig) -> float:
    """How far the hook's surface still reaches past a visible shoe point along the returned
    approach, metres (negative: that much clear of it): the shortfall below r + clearance,
    less the clearance."""
    return refinement.intrusion_after_m - config.clearance_m


def rejection(refinement: Refinement, config: RefineConfig) -> str:
    """Why the refined trajectory must not be executed, or "" when it may be: with
    ``config.reject``, its approach still passes more than ``reject_penetration_m`` inside a
    visible shoe point (:func:`penetration_m`). The check a MoveIt user gets from the planning
    scene: a plan that collides with what the camera sees is not executed. Measured on
    held-out seeds 0 and 1 before it existed: all 13 of 200 trials that ended so penetrated
    the shoe, and 162 of the 187 that stayed within 2 mm of the clearance picked."""
    if not (config.enabled and config.reject):
        return ""
    depth = penetration_m(refinement, config)
    if depth <= config.reject_penetration_m:
        return ""
    return (f"the approach still passes {depth * 1e3:.1f} mm inside the shoe surface the camera "
            f"sees after the refinement (refine.reject_penetration_m "
            f"{config.reject_penetration_m * 1e3:.1f} mm): a collision, not executed")


def _check_trajectory(T: np.ndarray) -> None:
    if T.ndim != 3 or T.shape[1:] != (4, 4) or len(T) < 3:
        raise GeometryError(f"trajectory must be (N >= 3, 4, 4) poses (approach, goal, lift), "
                            f"got shape {T.shape}")
    if not np.isfinite(T).all():
        raise GeometryError("trajectory holds NaN or inf")


def _check_frame(depth_m: np.ndarray, mask: np.ndarray, K: np.ndarray) -> None:
    if depth_m.ndim != 2 or mask.shape != depth_m.shape:
        raise GeometryError(f"depth {depth_m.shape} and mask {mask.shape} must be one (H, W) "
                            "size")
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise GeometryError(f"K must be a finite (3, 3) intrinsic matrix with positive focal "
                            f"lengths, got {K.tolist()}")


def visible_points(depth_m: np.ndarray, mask: np.ndarray, K: np.ndarray,
                   max_points: int) -> np.ndarray:
    """(P, 3) camera-frame points of the masked pixels with a finite, positive depth, evenly
    strided down to at most ``max_points``."""
    depth = np.asarray(depth_m, dtype=np.float64)
    valid = mask & np.isfinite(depth) & (depth > 0)
    rows, cols = np.nonzero(valid)
    if len(rows) > max_points:
        keep = np.linspace(0, len(rows) - 1, max_points).astype(np.int64)
        rows, cols = rows[keep], cols[keep]
    camera = PinholeCamera.from_K(K, depth.shape[1], depth.shape[0])
    return camera.backproject(np.stack([cols, rows], axis=1), depth[rows, cols])


def hook_spheres(hook, config: RefineConfig) -> tuple[np.ndarray, float]:
    """The hook's collision spheres that the refinement checks: (K, 3) centres in E up to
    ``hook_height_m`` above the catch point, thinned to about ``sphere_spacing_m``, and
    their radius."""
    centres, radius = hook.collision_spheres()
    centres = np.asarray(centres, dtype=np.float64)
    centres = centres[centres[:, 2] <= config.hook_height_m]
    stride = max(1, int(config.sphere_spacing_m / hook.sphere_spacing_m + 1e-9))
    return centres[::stride], float(radius)


def _approach_samples(T: np.ndarray, reach_m: float, step_m: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Poses along the approach edges (0, 1) … (N−3, N−2) as ``se3.interpolate_poses`` moves:
    (M, 3, 3) rotations, (M, 3) translations, (M,) edge index and (M,) fraction along the edge
    (both ends included)."""
    q = se3.matrix_to_quaternion(T[:-1, :3, :3])
    t = T[:-1, :3, 3]
    quats, trans, edge, frac = [], [], [], []
    for i in range(len(T) - 2):
        angle = 2.0 * math.acos(min(1.0, abs(float(q[i] @ q[i + 1]))))
        motion = float(np.linalg.norm(t[i + 1] - t[i])) + reach_m * angle
        n = max(1, math.ceil(motion / step_m))
        s = np.arange(n + 1) / n
        quats.append(se3.slerp(q[i], q[i + 1], s))
        trans.append(t[i] + s[:, None] * (t[i + 1] - t[i]))
        edge.append(np.full(n + 1, i))
        frac.append(s)
    return (se3.quaternion_to_matrix(np.concatenate(quats)), np.concatenate(trans),
            np.concatenate(edge), np.concatenate(frac))


def _waypoint_shifts(push: np.ndarray, edge: np.ndarray, wa: np.ndarray, wb: np.ndarray,
                     goal: int) -> np.ndarray:
    """(goal, 3): for each movable waypoint the mean of the pushes of the spheres it carries,
    weighted by their interpolation weight on it (zeros where no push reaches)."""
    rows = np.concatenate([edge, edge + 1])
    w = np.concatenate([wa, wb])
    keep = rows < goal
    total = np.zeros((goal, 3))
    np.add.at(total, rows[keep], w[keep, None] * np.concatenate([push, push])[keep])
    weight = np.bincount(rows[keep], weights=w[keep], minlength=goal)
    moving = weight > 0
    total[moving] /= weight[moving, None]
    return total


#: The nearest-point grid holds at most about this many cells (its cells grow beyond the
#: lookup bound where the points span more than that allows).
_GRID_MAX_CELLS = 1 << 21


class _PointGrid:
    """Nearest visible point within a bound, on a uniform grid of cells at least the bound
    wide (so a point within it lies in the 27 cells around the query): the answers of
    ``scipy.spatial.cKDTree.query(x, distance_upper_bound=bound)`` (distance, or inf and
    ``len(points)`` beyond it), for the refinement's many bounded queries at a fraction of
    the cost."""

    def __init__(self, points: np.ndarray, bound_m: float) -> None:
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.bound_m = float(bound_m)
        low = self.points.min(axis=0)
        extent = self.points.max(axis=0) - low
        cell = max(self.bound_m, float(np.prod(extent + self.bound_m) / _GRID_MAX_CELLS)
                   ** (1.0 / 3.0))
        self.low, self.cell = low, cell
        self.dims = (np.floor(extent / cell).astype(np.int64) + 1)
        self.order, self.starts = _grid_build(self.points, low, cell, self.dims)

    def query(self, X: np.ndarray, look: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """(distances, indices) of the nearest point within the bound for the rows of X
        (M, 3) (where ``look``, if given; the others get inf and ``len(points)``)."""
        X = np.ascontiguousarray(X, dtype=np.float64)
        look = np.ones(len(X), dtype=np.bool_) if look is None else look
        return _grid_query(self.points, self.low, self.cell, self.dims, self.order,
                           self.starts, X, look, self.bound_m)


@numba.njit(cache=True, nogil=True)
def _grid_build(points, low, cell, dims):
    """The points' order by cell and each cell's start in it (ncells + 1)."""
    n = len(points)
    flat = np.empty(n, dtype=np.int64)
    for k in range(n):
        ix = min(int((points[k, 0] - low[0]) / cell), dims[0] - 1)
        iy = min(int((points[k, 1] - low[1]) / cell), dims[1] - 1)
        iz = min(int((points[k, 2] - low[2]) / cell), dims[2] - 1)
        flat[k] = (ix * dims[1] + iy) * dims[2] + iz
    order = np.argsort(flat, kind="mergesort")
    starts = np.zeros(dims[0] * dims[1] * dims[2] + 1, dtype=np.int64)
    for k in range(n):
        starts[flat[k] + 1] += 1
    for c in range(1, len(starts)):
        starts[c] += starts[c - 1]
    return order, starts


@numba.njit(cache=True, nogil=True)
def _grid_query(points, low, cell, dims, order, starts, X, look, bound):
    n = len(points)
    d_out = np.full(len(X), np.inf)
    j_out = np.full(len(X), n, dtype=np.int64)
    bound2 = bound * bound
    for m in range(len(X)):
        if not look[m]:
            continue
        fx = (X[m, 0] - low[0]) / cell
        fy = (X[m, 1] - low[1]) / cell
        fz = (X[m, 2] - low[2]) / cell
        if fx < -1.0 or fy < -1.0 or fz < -1.0 or fx >= dims[0] + 1.0 \
                or fy >= dims[1] + 1.0 or fz >= dims[2] + 1.0:
            continue
        cx, cy, cz = math.floor(fx), math.floor(fy), math.floor(fz)
        best, best_j = bound2, -1
        for ix in range(max(cx - 1, 0), min(cx + 1, dims[0] - 1) + 1):
            for iy in range(max(cy - 1, 0), min(cy + 1, dims[1] - 1) + 1):
                base = (ix * dims[1] + iy) * dims[2]
                for iz in range(max(cz - 1, 0), min(cz + 1, dims[2] - 1) + 1):
                    c = base + iz
                    for k in range(starts[c], starts[c + 1]):
                        p = order[k]
                        dx = points[p, 0] - X[m, 0]
                        dy = points[p, 1] - X[m, 1]
                        dz = points[p, 2] - X[m, 2]
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 < best or (d2 == best and best_j >= 0 and p < best_j):
                            best, best_j = d2, p
        if best_j >= 0:
            d_out[m] = math.sqrt(best)
            j_out[m] = best_j
    return d_out, j_out


#: Look up only the spheres that can have come within the limit (see ``intrusion`` in
#: :func:`refine_trajectory`); False looks up every sphere every round (the tests compare).
_PRUNE_LOOKUPS = True


@numba.njit(cache=True, nogil=True)
def _shifted_spheres(X0: np.ndarray, wa: np.ndarray, wb: np.ndarray, edge: np.ndarray,
                     full: np.ndarray, X_ref: np.ndarray, d_ref: np.ndarray, limit_m: float,
                     prune: bool, X: np.ndarray) -> np.ndarray:
    """Sphere centres with the waypoint shifts ``full`` (goal + 1, 3) into X (M, 3): sphere m
    at fraction wb[m] of edge (edge[m], edge[m] + 1) moves by wa·full[edge] + wb·full[edge+1].
    Returns which spheres can be within ``limit_m`` of a point: those whose distance
    ``d_ref`` where they were last looked up (at X_ref; a lower bound beyond the lookup
    margin), less how far they have moved since, is (every sphere without ``prune``). One
    compiled pass: the refinement's rounds spent most of their time on these array
    operations."""
    look = np.empty(len(X0), dtype=np.bool_)
    for m in range(len(X0)):
        i = edge[m]
        moved2 = 0.0
        for r in range(3):
            x = X0[m, r] + wa[m] * full[i, r] + wb[m] * full[i + 1, r]
            X[m, r] = x
            moved2 += (x - X_ref[m, r]) ** 2
        look[m] = not prune or d_ref[m] - math.sqrt(moved2) < limit_m
    return look


def warm_up() -> float:
    """Compile (or load from numba's cache) the refinement's kernels on a few points, so that
    the first frame does not pay for it (the first compilation takes seconds). Returns the
    seconds it took."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    grid = _PointGrid(rng.uniform(0.0, 0.1, (50, 3)), 0.01)
    X0 = np.ascontiguousarray(rng.uniform(0.0, 0.1, (20, 3)))
    X = np.empty_like(X0)
    look = _shifted_spheres(X0, np.full(len(X0), 0.5), np.full(len(X0), 0.5),
                            np.zeros(len(X0), dtype=np.int64), np.zeros((2, 3)), X0.copy(),
                            np.zeros(len(X0)), 0.01, _PRUNE_LOOKUPS, X)
    grid.query(X[look])
    return time.perf_counter() - t0


def refine_trajectory(T_camera_E: np.ndarray, depth_m: np.ndarray, mask: np.ndarray,
                      K: np.ndarray, hook, config: RefineConfig) -> Refinement:
    """Shift the approach waypoints of a predicted trajectory clear of the visible surface
    (module docstring).

    :param T_camera_E: (N, 4, 4) waypoints in the camera optical frame: approach, the goal at
        N−2, the lift at N−1.
    :param depth_m: (H, W) depth in metres of the frame the trajectory was predicted from
        (0 / NaN / inf: no reading).
    :param mask: (H, W) bool shoe mask used for the prediction.
    :param K: (3, 3) intrinsics of these images.
    :param hook: the ``ptpnet_core.hook.Hook``.
    :raises GeometryError: on a malformed input.
    """
    # The trajectory is checked by refine_against_points.
    return refine_against_points(np.asarray(T_camera_E, dtype=np.float64),
                                 frame_points(depth_m, mask, K, config), hook, config)


def frame_points(depth_m: np.ndarray, mask: np.ndarray, K: np.ndarray,
                 config: RefineConfig) -> np.ndarray:
    """The visible points a frame's trajectories are refined against (none when the
    refinement is disabled).

    :raises GeometryError: on a malformed depth, mask or K.
    """
    depth_m = np.asarray(depth_m)
    mask = np.asarray(mask, dtype=bool)
    K = np.asarray(K, dtype=np.float64)
    _check_frame(depth_m, mask, K)
    return visible_points(depth_m, mask, K, config.max_points) if config.enabled \
        else np.empty((0, 3))


def refine_against_points(T_E: np.ndarray, points: np.ndarray, hook, config: RefineConfig
                          ) -> Refinement:
    """:func:`refine_trajectory`'s pushes against any point set in the waypoints' frame: the
    frame's visible points there, or (``ptpnet_core.smooth_expert``) a whole shoe surface.

    :param T_E: (N, 4, 4) waypoints: approach, the goal at N−2, the lift at N−1.
    :param points: (P, 3) surface points in the same frame.
    :raises GeometryError: on malformed waypoints or points.
    """
    T = np.asarray(T_E, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    _check_trajectory(T)
    if points.ndim != 2 or points.shape[1:] != (3,) or not np.isfinite(points).all():
        raise GeometryError(f"points must be finite (P, 3), got {points.shape}")
    n_way = len(T)
    zeros = np.zeros((n_way, 3))

    def unchanged(reason: str, before: float = 0.0, iterations: int = 0) -> Refinement:
        return Refinement(T.copy(), zeros, before, before, iterations, False, reason)

    if not config.enabled:
        return unchanged("refinement disabled")
    if len(points) < config.min_points:
        return unchanged(f"only {len(points)} visible shoe points (< {config.min_points}): "
                         "nothing to refine against")
    up = T[-1, :3, 3] - T[-2, :3, 3]
    if float(np.linalg.norm(up)) < 1e-3:
        return unchanged("the lift waypoint is within 1 mm of the goal: no lift direction")
    up /= np.linalg.norm(up)

    centres, radius = hook_spheres(hook, config)
    reach = float(np.linalg.norm(centres, axis=1).max())
    R_s, t_s, edge_s, frac_s = _approach_samples(T, reach, config.sample_step_m)
    k = len(centres)
    X0 = (np.einsum("mij,kj->mki", R_s, centres) + t_s[:, None]).reshape(-1, 3)
    goal = n_way - 2
    limit = radius + config.clearance_m
    # Only spheres that the largest shift can bring within reach of the points' bounding box
    # are followed (a sphere moves by a blend of two waypoints' shifts: at most max_shift_m).
    pad = limit + config.max_shift_m
    low, high = points.min(axis=0) - pad, points.max(axis=0) + pad
    near = ((low <= X0) & (high >= X0)).all(axis=1)
    if not near.any():
        return unchanged("clear: the approach stays away from the visible surface")
    edge = np.repeat(edge_s, k)[near]
    frac = np.repeat(frac_s, k)[near]
    X0 = X0[near]
    reach_m = limit + _LOOKUP_MARGIN_M
    grid = _PointGrid(points, reach_m)
    wa, wb = 1.0 - frac, frac
    # Waypoints 0 … goal−1 move; the goal (and the lift with it) only by max_goal_shift_m.
    movable = goal + 1 if config.max_goal_shift_m > 0 else goal
    caps = np.full((movable, 1), config.max_shift_m)
    caps[goal:] = config.max_goal_shift_m
    # The last stretch before the goal is not scored: with the goal fixed no shift reaches it,
    # and a goal that may move is pushed by it (below) but must not block every other fix.
    counts = ~((edge == goal - 1) & (frac > _GOAL_END_FRACTION))
    pushes = counts | (movable > goal)

    # Each sphere's distance to the points where it was last looked up (first: unshifted),
    # exact up to limit + the margin (the margin beyond it). A sphere that has moved by m since
    # is at least that distance less m from every point, so a round only looks up the spheres
    # for which that could fall below the limit, and records where they are now: the same
    # answers as looking up every sphere, for a fraction of the queries.
    d_ref = np.minimum(grid.query(X0)[0], reach_m)
    X_ref = X0.copy()

    def intrusion(shift: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sphere centres with waypoint i shifted by shift[i], their shortfall below the
        clearance (0 when clear) and their nearest visible point (``len(points)``: none
        within the limit)."""
        full = np.zeros((goal + 1, 3))
        full[:movable] = shift
        X = np.empty_like(X0)
        look = _shifted_spheres(X0, wa, wb, edge, full, X_ref, d_ref, limit, _PRUNE_LOOKUPS,
                                X)
        # Spheres not looked up get inf: no shortfall, no nearest point.
        d, j = grid.query(X, look)
        inside = d < limit
        short = np.where(inside, limit - d, 0.0)
        nearest = np.where(inside, j, len(points))
        d_ref[look] = np.minimum(d[look], reach_m)
        X_ref[look] = X[look]
        return X, short, nearest

    shift = np.zeros((movable, 3))
    X, short, nearest = intrusion(shift)
    before = float(short[counts].max(initial=0.0))
    if before <= _DONE_M:
        return unchanged("clear: the approach keeps its clearance from the visible surface")
    # Where the pushes from the predicted waypoints stall, they start again from the approach
    # moved along the lift direction (the goal stays put for the start).
    starts = [np.zeros((movable, 3))]
    for offset in config.restart_offsets_m:
        start = np.zeros((movable, 3))
        start[:goal] = offset * up
        starts.append(start)
    best_score, best = before, np.zeros((movable, 3))
    rounds = 0
    for start in starts:
        shift = start.copy()
        X, short, nearest = intrusion(shift)
        score = float(short[counts].max(initial=0.0))
        run_best, best_round = score, 0
        if score < best_score:
            best_score, best = score, shift.copy()
        for r in range(1, config.iterations + 1):
            if score <= _DONE_M:
                break
            rounds += 1
            bad = (short > 0) & pushes
            n = X[bad] - points[nearest[bad]]
            length = np.linalg.norm(n, axis=1, keepdims=True)
            n = np.where(length > 1e-9, n / np.maximum(length, 1e-12), up)
            n = n + up * np.clip(config.up_bias - n @ up, 0.0, None)[:, None]
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            shift += config.gain * _waypoint_shifts(n * short[bad, None], edge[bad], wa[bad],
                                                    wb[bad], movable)
            norm = np.linalg.norm(shift, axis=1, keepdims=True)
            shift *= np.minimum(1.0, caps / np.maximum(norm, 1e-12))
            X, short, nearest = intrusion(shift)
            score = float(short[counts].max(initial=0.0))
            if score < run_best - _DONE_M:
                best_round = r
            run_best = min(run_best, score)
            if score < best_score:
                best_score, best = score, shift.copy()
            if score <= _DONE_M or r - best_round >= _PATIENCE:
                break
        if best_score <= _DONE_M:
            break
    if best_score >= before:
        return unchanged(f"no shift found that reduces the approach's {before * 1e3:.1f} mm "
                         f"intrusion into the visible surface in {rounds} rounds",
                         before, rounds)
    shifts = zeros.copy()
    shifts[:movable] = best
    shifts[goal + 1:] = shifts[goal]
    refined = T.copy()
    refined[:, :3, 3] += shifts
    state = "clear" if best_score <= _DONE_M else f"{best_score * 1e3:.1f} mm short still"
    return Refinement(refined, shifts, before, best_score, rounds, True,
                      f"approach moved up to {np.linalg.norm(best, axis=1).max() * 1e3:.1f} mm "
                      f"off the visible surface ({before * 1e3:.1f} mm short of the "
                      f"clearance before, {state})")
