"""Robot kinematics with pinocchio: the arm of ``config/robot.yaml`` (a UR5 from
example-robot-data) carrying the hook, forward kinematics of the hook tool frame E, damped
least-squares IK, Cartesian-path IK for a 9-waypoint hook trajectory, and the camera calibration.
The model comes from pinocchio; on a chain of revolute joints (the UR5) the hot paths (FK of many
rows, the IK iteration, the step checks) run in the compiled kernels of
:mod:`ptpnet_core.chain_kernels`, which agree with pinocchio to rounding (tested).

Frames: ``base_link`` is the robot base (z up, the table top is the plane z = 0); ``tool0`` is the
flange; E is the hook tool frame of ``config/hook.yaml``. ``T_base_E`` maps E to base_link.
Joint vectors are (6,) radians in the order of ``RobotModel.joint_names``.

A ``RobotModel`` owns one pinocchio ``Data`` that every call reuses, so one instance must not be
used from two threads at once (make one per thread).
"""

from __future__ import annotations

import enum
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import yaml

from ptpnet_core import chain_kernels
from ptpnet_core.errors import ConfigError, GeometryError, PtpnetError
from ptpnet_core.paths import config_dir
from ptpnet_core.se3 import is_rotation, make_transform, quaternion_to_matrix

#: Default bound, metres, on how far the executed hook (E's origin, the finger tip, the shaft
#: top) may stray from the planned piecewise path (:meth:`RobotModel.solve_trajectory_ik` and
#: ``trajectory_streamer``'s ``max_deviation_m``). 1 mm, not the 5 mm the cell may allow: the
#: refinement keeps 3 mm from the visible shoe and the judge forgives 2 mm inside it, so a
#: 5 mm bound spends the whole margin. Of 158 held-out trials within the arm's reach whose plan
#: picked (``ptpnet eval --execute``, seeds 0 and 1), the path the arm executed failed 25 at
#: 5 mm (mostly penetrating the shoe), 3 at 1.5 mm and none at 1 mm (docs/measurements.md).
DEFAULT_PATH_BOUND_M = 0.001

_ROBOT_FIELDS = ("urdf", "base_frame", "flange_frame", "joint_names", "position_lower",
                 "position_upper", "max_velocity", "max_acceleration", "max_jerk", "home", "ik")
_IK_FIELDS = ("max_iterations", "first_waypoint_iterations", "position_tolerance_m",
              "rotation_tolerance_deg", "max_joint_step_rad", "min_segment_m", "densify_share",
              "first_waypoint_restarts")
#: Name of the pinocchio frame added for the hook tool frame E.
TOOL_FRAME = "hook_E"
_EYE3 = np.eye(3)
_EYE6 = np.eye(6)
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])


class UnreachableError(PtpnetError):
    """A waypoint of a hook trajectory (or the path to it) has no IK solution: out of reach, at a
    joint limit, no convergence, or a branch flip between consecutive path points."""


class IKStatus(enum.Enum):
    """Outcome of :meth:`RobotModel.solve_ik`."""

    SUCCESS = "success"
    OUT_OF_REACH = "out of reach"
    JOINT_LIMIT = "joint limit"
    NO_CONVERGENCE = "no convergence"


@dataclass(frozen=True, eq=False)
class IKResult:
    """One IK solve.

    :param status: why it ended (``IKStatus.SUCCESS`` when both errors are within tolerance).
    :param q: (6,) best joint vector found, radians, within the joint limits.
    :param position_error_m: distance between the reached and the asked origin of E.
    :param rotation_error_rad: geodesic angle between the reached and the asked orientation.
    :param iterations: Levenberg–Marquardt iterations used.
    :param reason: a sentence for people (empty on success).
    """

    status: IKStatus
    q: np.ndarray
    position_error_m: float
    rotation_error_rad: float
    iterations: int
    reason: str

    @property
    def success(self) -> bool:
        return self.status is IKStatus.SUCCESS


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Per-joint limits, each (6,): positions (rad), velocity (rad/s), acceleration (rad/s²) and
    jerk (rad/s³), the last three positive.

    :raises ConfigError: on a wrong shape, non-finite value, lower ≥ upper or a non-positive
        derivative limit.
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray

    def __post_init__(self) -> None:
        n = None
        for name in ("lower", "upper", "velocity", "acceleration", "jerk"):
            value = np.array(getattr(self, name), dtype=np.float64)
            if value.ndim != 1 or (n is not None and value.shape[0] != n):
                raise ConfigError(f"joint limit '{name}' must be a vector of {n or 'n'} numbers, "
                                  f"got shape {value.shape}")
            n = value.shape[0]
            if not np.isfinite(value).all():
                raise ConfigError(f"joint limit '{name}' must be finite, got {value.tolist()}")
            if name in ("velocity", "acceleration", "jerk") and (value <= 0).any():
                raise ConfigError(f"joint limit '{name}' must be positive, got {value.tolist()}")
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        if (self.lower >= self.upper).any():
            raise ConfigError(f"joint position limits need lower < upper, got lower "
                              f"{self.lower.tolist()} and upper {self.upper.tolist()}")

    @property
    def dof(self) -> int:
        return int(self.lower.shape[0])


@dataclass(frozen=True)
class IKSettings:
    """IK tunables (``ik:`` in robot.yaml).

    :param max_iterations: iterations for one pose seeded near its solution.
    :param first_waypoint_iterations: iterations for the first waypoint, whose seed (the current
        joint state) may be far from it.
    :param position_tolerance_m: success bound on the position error of E.
    :param rotation_tolerance_deg: success bound on the rotation error of E, degrees.
    :param max_joint_step_rad: largest change of any joint between consecutive dense path
        points; a larger one that does not shrink when the step is subdivided is a branch flip.
    :param min_segment_m: Cartesian length (translation plus 0.1 m per radian) below which a path
        step is not subdivided further.
    :param first_waypoint_restarts: extra seeds (the start state perturbed, from a fixed
        generator) tried for the first waypoint when the start state itself does not converge;
        the solution nearest the start state wins.
    :param densify_share: share of the path's deviation bound that the joint-space lines
        between dense points may use; the rest is left to the timing, whose pass-through
        motion rounds the path a little more. 0.65 (0.5 before the 1 mm bound): with the
        chord's sag counted, the IK's lines hold more tightly than they did, and the timing's
        rest was spent in more rounds of slowing down (IK + timing of the synthetic pick
        7.4 ms at 0.5, 5.1 at 0.65, 4.3 at 0.8, with the same picks at 0.65;
        docs/measurements.md).
    """

    max_iterations: int = 60
    first_waypoint_iterations: int = 300
    position_tolerance_m: float = 0.0005
    rotation_tolerance_deg: float = 0.2
    max_joint_step_rad: float = 0.5
    min_segment_m: float = 0.0005
    densify_share: float = 0.65
    first_waypoint_restarts: int = 8

    def __post_init__(self) -> None:
        for name in ("max_iterations", "first_waypoint_iterations", "first_waypoint_restarts"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"ik {name} must be a positive integer, got {value!r}")
        for name in _IK_FIELDS[2:7]:
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not math.isfinite(value) or value <= 0):
                raise ConfigError(f"ik {name} must be a positive number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.densify_share > 1.0:
            raise ConfigError(f"ik densify_share must be in (0, 1], got {self.densify_share}")


@dataclass(frozen=True, eq=False)
class JointPath:
    """A hook trajectory solved into joint space: dense Cartesian points on the planned
    piecewise path (translation linear, rotation slerp between waypoints) and their joints.

    :param positions: (M, 6) joint vectors, radians; the joint-space line between consecutive
        rows keeps E's origin within ``max_dev_m`` of the planned path.
    :param poses_base: (M, 4, 4) T_base_E targets of the rows of ``positions``.
    :param segment: (M,) index i of the planned segment [waypoint i, waypoint i+1] each dense
        point lies on (the last waypoint belongs to the last segment).
    :param waypoint_rows: (N,) row of ``positions`` that solves each waypoint.
    :param waypoints_base: (N, 4, 4) the planned waypoints T_base_E.
    :param q_start: (6,) the joint state the path was seeded from (the robot's current state).
    :param max_dev_m: the Cartesian deviation bound the path was densified for.
    :param robot: the model that solved it (its FK verifies the timed trajectory).
    """

    positions: np.ndarray
    poses_base: np.ndarray
    segment: np.ndarray
    waypoint_rows: np.ndarray
    waypoints_base: np.ndarray
    q_start: np.ndarray
    max_dev_m: float
    robot: RobotModel

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.robot.joint_names


def _fail(path: Path | str, message: str) -> ConfigError:
    return ConfigError(f"{path}: {message}")


def _number_list(data: dict, name: str, n: int, path: Path, kind: str = "robot field"
                 ) -> np.ndarray:
    value = data.get(name)
    if (not isinstance(value, list) or len(value) != n
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
            or not all(math.isfinite(v) for v in value)):
        raise _fail(path, f"{kind} '{name}' must be a list of {n} finite numbers, got "
                          f"{value!r}")
    return np.array(value, dtype=np.float64)


def _share_roots(package: str) -> list[Path]:
    """Candidate ``share/<package>`` folders: ROS prefixes, the interpreter's prefix and cmeel's
    prefix beside every site-packages folder (where example-robot-data's wheel puts it)."""
    roots: list[Path] = []
    for var in ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH"):
        roots += [Path(p) for p in os.environ.get(var, "").split(os.pathsep) if p]
    roots.append(Path(sys.prefix))
    for entry in sys.path:
        site = Path(entry)
        roots.append(site / "cmeel.prefix")
        # cmeel appends its own .../cmeel.prefix/lib/pythonX.Y/site-packages to sys.path.
        if len(site.parents) > 2 and site.parents[2].name == "cmeel.prefix":
            roots.append(site.parents[2])
    return [root / "share" / package for root in roots]


def resolve_urdf(spec: str, relative_to: Path | None = None) -> Path:
    """The URDF file named by ``spec``: ``package://<package>/<path>`` (looked up under the
    ``share/`` folders of ROS prefixes, the Python prefix and the cmeel prefix), an absolute
    path, or a path relative to ``relative_to``.

    :raises ConfigError: if no such file exists (the message lists where it looked).
    """
    if spec.startswith("package://"):
        package, _, rel = spec[len("package://"):].partition("/")
        if not package or not rel:
            raise ConfigError(f"URDF '{spec}' must look like package://<package>/<path>")
        tried = []
        for root in _share_roots(package):
            candidate = root / rel
            if candidate.is_file():
                return candidate
            tried.append(str(root))
        raise ConfigError(f"cannot find URDF '{spec}': no {rel} under share/{package} in "
                          f"{', '.join(dict.fromkeys(tried))}")
    path = Path(spec)
    if not path.is_absolute() and relative_to is not None:
        path = relative_to / path
    if not path.is_file():
        raise ConfigError(f"URDF file {path} does not exist")
    return path


def _is_rigid(T: np.ndarray, tol: float) -> bool:
    """Whether a finite (4, 4) array is a rigid transform within ``tol`` (orthonormal rotation
    with det +1, last row [0 0 0 1]); scalar arithmetic, since it runs for every IK target."""
    R = T[:3, :3]
    if np.abs(R.T @ R - _EYE3).max() > tol or np.abs(T[3] - _LAST_ROW).max() > tol:
        return False
    det = (R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1])
           - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
           + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0]))
    return abs(det - 1.0) <= tol


def _validate_pose(T: np.ndarray, what: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise GeometryError(f"{what} must be a 4x4 transform, got shape {T.shape}")
    if not np.isfinite(T).all():
        raise GeometryError(f"{what} contains NaN or inf")
    if not _is_rigid(T, 1e-5):
        raise GeometryError(f"{what} is not a rigid transform (rotation not orthonormal with "
                            f"det +1, or last row not [0 0 0 1])")
    return T


def _distance_to_segments(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(K, P) distances of points p (K, P, 3) to the segments [a, b] (P, 3) (a point where
    a = b): each point column to its own segment."""
    return chain_kernels.segment_distances(np.ascontiguousarray(p, dtype=np.float64),
                                           np.ascontiguousarray(a, dtype=np.float64),
                                           np.ascontiguousarray(b, dtype=np.float64))


class _SegmentInterpolator:
    """Poses on the planned segment from A to B at fractions s: translation linear, rotation
    along the shortest geodesic R_A·exp(s·log(R_Aᵀ R_B)). This is the curve of
    :func:`ptpnet_core.se3.interpolate_poses` (slerp is that geodesic), computed with pinocchio's
    exp/log because the path densification evaluates it hundreds of times per trajectory."""

    def __init__(self, A: np.ndarray, B: np.ndarray, pin) -> None:
        self._pin = pin
        self._R_a = A[:3, :3]
        self._t_a = A[:3, 3]
        self._dt = B[:3, 3] - A[:3, 3]
        self._w = np.array(pin.log3(A[:3, :3].T @ B[:3, :3]))
        #: Cartesian size of the segment: translation plus 0.1 m per radian of rotation.
        self.length_m = float(np.linalg.norm(self._dt) + 0.1 * np.linalg.norm(self._w))

    def __call__(self, s: float) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self._R_a @ self._pin.exp3(s * self._w)
        T[:3, 3] = self._t_a + s * self._dt
        return T


class _ChainFK:
    """Forward kinematics and IK of one frame by the compiled kernels of
    :mod:`ptpnet_core.chain_kernels`: the product of each joint's fixed placement and its
    rotation about its axis, along the chain from the root to the frame's joint. Only for
    chains of 1-DoF revolute joints about a placement axis (pinocchio's ``JointModelRX``/``RY``/
    ``RZ``, which a UR's URDF gives); :meth:`build` returns None for any other model, which then
    keeps pinocchio. It agrees with pinocchio to rounding (tested); the trajectory IK and checks
    call it for every path point and setpoint, where pinocchio's per-call overhead dominated."""

    _AXES: ClassVar[dict[str, int]] = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}

    def __init__(self, placements: np.ndarray, axes: list[int], q_index: list[int],
                 T_root_frame_tail: np.ndarray) -> None:
        # (J, 4, 4) parent joint ← this joint at q = 0; the axes; the joints' q entries.
        self.placements = np.ascontiguousarray(placements, dtype=np.float64)
        self.axes = np.asarray(axes, dtype=np.int64)
        self.q_index = np.asarray(q_index, dtype=np.int64)
        self.tail = np.ascontiguousarray(T_root_frame_tail, dtype=np.float64)  # frame in joint

    @classmethod
    def build(cls, model, frame_id: int) -> _ChainFK | None:
        chain = []
        joint = model.frames[frame_id].parentJoint
        while joint != 0:
            chain.append(joint)
            joint = model.parents[joint]
        chain.reverse()
        axes = [cls._AXES.get(model.joints[j].shortname()) for j in chain]
        if not chain or any(a is None for a in axes) \
                or any(model.joints[j].nq != 1 for j in chain):
            return None
        placements = np.array([model.jointPlacements[j].homogeneous for j in chain])
        return cls(placements, axes, [model.joints[j].idx_q for j in chain],
                   np.array(model.frames[frame_id].placement.homogeneous))

    def points(self, Q: np.ndarray, T_out_root: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(K, P, 3) ``points`` (P, 3) of the frame, in the frame ``T_out_root`` maps the root
        into, for joint rows Q (K, nq)."""
        return chain_kernels.chain_points(self.placements, self.axes, self.q_index, self.tail,
                                          np.ascontiguousarray(Q, dtype=np.float64),
                                          np.ascontiguousarray(T_out_root[:3, :3]),
                                          np.ascontiguousarray(T_out_root[:3, 3]),
                                          np.ascontiguousarray(points, dtype=np.float64))

    def solve(self, T_root_goal: np.ndarray, q_seed: np.ndarray, lower: np.ndarray,
              upper: np.ndarray, iterations: int, stop_position_m: float,
              stop_rotation_rad: float) -> tuple[np.ndarray, int, float, float]:
        """:func:`ptpnet_core.chain_kernels.solve_ik`: (q, iterations, position error m,
        rotation error rad)."""
        q, it, position_error, rotation_error = chain_kernels.solve_ik(
            self.placements, self.axes, self.q_index, self.tail,
            np.ascontiguousarray(T_root_goal[:3, :3]), np.ascontiguousarray(T_root_goal[:3, 3]),
            np.ascontiguousarray(q_seed, dtype=np.float64), lower, upper, int(iterations),
            float(stop_position_m), float(stop_rotation_rad))
        return q, int(it), float(position_error), float(rotation_error)


class RobotModel:
    """The arm with the hook: pinocchio model and data, limits, home pose and IK settings.

    Build it with :meth:`from_config`. ``T_flange_E`` is the hook mount (tool0 ← E).
    """

    def __init__(self, urdf_path: Path, base_frame: str, flange_frame: str,
                 joint_names: tuple[str, ...], T_flange_E: np.ndarray,
                 position_lower: np.ndarray | None, position_upper: np.ndarray | None,
                 max_velocity: np.ndarray, max_acceleration: np.ndarray, max_jerk: np.ndarray,
                 home: np.ndarray, ik: IKSettings,
                 tool_points_E: np.ndarray | None = None) -> None:
        """See :meth:`from_config` for the meaning of each argument. ``tool_points_E`` (P, 3):
        the points of the tool, in E, whose paths the deviation bounds hold for (default E's
        origin alone; :meth:`from_config` with a hook adds its finger tip and shaft top).

        :raises ConfigError: on a URDF that fails to parse, unknown frames or joints, joint names
            out of the model's order, or a home configuration outside the limits.
        """
        import pinocchio as pin

        self._pin = pin
        try:
            self.model = pin.buildModelFromUrdf(str(urdf_path))
        except (RuntimeError, ValueError) as exc:
            raise ConfigError(f"cannot build a pinocchio model from {urdf_path}: {exc}") from exc
        model = self.model
        names = tuple(model.names[i] for i in range(1, model.njoints))
        if tuple(joint_names) != names or model.nq != len(names) or model.nv != len(names):
            raise ConfigError(f"robot joint_names must be the URDF's 1-DoF joints in order "
                              f"{list(names)}, got {list(joint_names)}")
        for frame in (base_frame, flange_frame):
            if not model.existFrame(frame):
                raise ConfigError(f"URDF {urdf_path} has no frame '{frame}'")
        T_flange_E = np.array(T_flange_E, dtype=np.float64)
        try:
            _validate_pose(T_flange_E, "hook mount T_flange_E")
        except GeometryError as exc:
            raise ConfigError(str(exc)) from exc
        self.joint_names = names
        self.urdf_path = Path(urdf_path)
        self.base_frame = base_frame
        self.flange_frame = flange_frame
        self.T_flange_E = T_flange_E
        self._T_E_flange = np.linalg.inv(T_flange_E)
        self.ik = ik
        points = np.zeros((1, 3)) if tool_points_E is None else np.asarray(tool_points_E,
                                                                            dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or not len(points) \
                or not np.isfinite(points).all():
            raise ConfigError(f"tool_points_E must be (P, 3) finite points, got shape "
                              f"{points.shape}")
        self.tool_points_E = np.ascontiguousarray(points)
        self._tool_radius = float(np.linalg.norm(points, axis=1).max())

        flange = model.frames[model.getFrameId(flange_frame)]
        self.tool_frame_id = model.addFrame(pin.Frame(
            TOOL_FRAME, flange.parentJoint, model.getFrameId(flange_frame),
            flange.placement * pin.SE3(T_flange_E), pin.FrameType.OP_FRAME))
        self.flange_frame_id = model.getFrameId(flange_frame)
        self.data = model.createData()
        self._chain_fk = _ChainFK.build(model, self.tool_frame_id)

        lower = np.array(model.lowerPositionLimit, dtype=np.float64)
        upper = np.array(model.upperPositionLimit, dtype=np.float64)
        # robot.yaml may only narrow the URDF's range, never widen it.
        if position_lower is not None:
            lower = np.maximum(lower, position_lower)
        if position_upper is not None:
            upper = np.minimum(upper, position_upper)
        self.limits = JointLimits(lower, upper, max_velocity, max_acceleration, max_jerk)
        home = np.asarray(home, dtype=np.float64)
        if home.shape != (len(names),) or (home < lower).any() or (home > upper).any():
            raise ConfigError(f"robot home {home.tolist()} must lie within the joint limits "
                              f"[{lower.tolist()}, {upper.tolist()}]")
        home.setflags(write=False)
        self.home = home

        # base_link hangs off the model root by fixed joints, so its placement is constant.
        q0 = np.clip(np.zeros(model.nq), lower, upper)
        pin.framesForwardKinematics(model, self.data, q0)
        base_id = model.getFrameId(base_frame)
        if model.frames[base_id].parentJoint != 0:
            carrier = model.names[model.frames[base_id].parentJoint]
            raise ConfigError(f"robot base_frame '{base_frame}' must be fixed to the model root, "
                              f"not carried by joint {carrier}")
        self._T_world_base = self.data.oMf[base_id].copy()
        self._T_base_world = self._T_world_base.inverse()
        self._T_base_world_h = np.array(self._T_base_world.homogeneous)
        self._T_world_base_h = np.array(self._T_world_base.homogeneous)
        # A bound on the flange's distance from the first joint (triangle inequality over the
        # chain's offsets) tells a pose that is certainly out of reach without iterating.
        self._reach_centre = np.array(self.data.oMi[1].translation)
        offsets = [model.jointPlacements[i].translation for i in range(2, model.njoints)]
        offsets.append(flange.placement.translation)
        self.reach_m = float(sum(np.linalg.norm(o) for o in offsets))

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def from_config(cls, robot_yaml: str | Path | None = None,
                    hook: object | None = None) -> RobotModel:
        """Build the robot of ``robot_yaml`` (default ``config_dir()/robot.yaml``) carrying
        ``hook`` (a :class:`ptpnet_core.hook.Hook`, or a (4, 4) T_flange_E array; default the
        hook of ``config/hook.yaml``).

        robot.yaml holds ``urdf`` (``package://…``, absolute, or relative to the yaml),
        ``base_frame``, ``flange_frame``, ``joint_names``, optional ``position_lower`` /
        ``position_upper`` (rad, narrowing the URDF's limits; null keeps them), ``max_velocity``
        (rad/s), ``max_acceleration`` (rad/s²), ``max_jerk`` (rad/s³), ``home`` (rad) and ``ik``
        (:class:`IKSettings`).

        :raises ConfigError: naming the file and the field that is missing or wrong.
        """
        path = Path(robot_yaml) if robot_yaml is not None else config_dir() / "robot.yaml"
        try:
            data = yaml.safe_load(path.read_text())
        except OSError as exc:
            raise ConfigError(f"cannot read robot file {path}: {exc}") from exc
        except yaml.YAMLError as exc:
            raise ConfigError(f"robot file {path} is not valid YAML: {exc}") from exc
        if not isinstance(data, dict):
            raise ConfigError(f"robot file {path} must hold a mapping, got "
                              f"{type(data).__name__}")
        unknown = sorted(set(data) - set(_ROBOT_FIELDS))
        if unknown:
            raise _fail(path, f"unknown robot field(s): {', '.join(unknown)}; expected "
                              f"{', '.join(_ROBOT_FIELDS)}")
        required = [f for f in _ROBOT_FIELDS if f not in ("position_lower", "position_upper")]
        missing = [f for f in required if f not in data]
        if missing:
            raise _fail(path, f"robot field(s) missing: {', '.join(missing)}")
        for name in ("urdf", "base_frame", "flange_frame"):
            if not isinstance(data[name], str) or not data[name]:
                raise _fail(path, f"robot field '{name}' must be a non-empty string, got "
                                  f"{data[name]!r}")
        names = data["joint_names"]
        if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
            raise _fail(path, f"robot field 'joint_names' must be a list of strings, got "
                              f"{names!r}")
        n = len(names)
        bounds = {name: (None if data.get(name) is None else _number_list(data, name, n, path))
                  for name in ("position_lower", "position_upper")}
        ik_data = data["ik"]
        if not isinstance(ik_data, dict) or set(ik_data) - set(_IK_FIELDS):
            raise _fail(path, f"robot field 'ik' must be a mapping with keys among "
                              f"{', '.join(_IK_FIELDS)}, got {ik_data!r}")
        try:
            ik = IKSettings(**ik_data)
            urdf = resolve_urdf(data["urdf"], path.parent)
            if hook is None:
                from ptpnet_core.hook import load_hook

                hook = load_hook()
            T_flange_E = cls._hook_mount(hook)
            return cls(urdf, data["base_frame"], data["flange_frame"], tuple(names), T_flange_E,
                       bounds["position_lower"], bounds["position_upper"],
                       _number_list(data, "max_velocity", n, path),
                       _number_list(data, "max_acceleration", n, path),
                       _number_list(data, "max_jerk", n, path),
                       _number_list(data, "home", n, path), ik, cls._tool_points(hook))
        except ConfigError as exc:
            if str(exc).startswith(str(path)):
                raise
            raise _fail(path, str(exc)) from exc

    @staticmethod
    def _tool_points(hook: object) -> np.ndarray | None:
        """E's origin, the finger tip and the shaft top of a hook (the L's ends: a turn of E
        that keeps its origin on the path swings them most); None for a bare mount."""
        if isinstance(hook, np.ndarray) or not hasattr(hook, "finger_tip"):
            return None
        return np.array([np.zeros(3), hook.finger_tip(), hook.shaft_top()])

    @staticmethod
    def _hook_mount(hook: object) -> np.ndarray:
        if isinstance(hook, np.ndarray):
            return hook
        mount = getattr(hook, "T_flange_E", None)
        if mount is None:
            raise ConfigError(f"hook must be a Hook or a (4, 4) T_flange_E array, got "
                              f"{type(hook).__name__}")
        return np.asarray(mount)

    # -- forward kinematics -------------------------------------------------------------------

    def _check_q(self, q: np.ndarray, what: str = "joint vector q") -> np.ndarray:
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (self.model.nq,):
            raise GeometryError(f"{what} must have shape ({self.model.nq},), got {q.shape}")
        if not np.isfinite(q).all():
            raise GeometryError(f"{what} contains NaN or inf: {q.tolist()}")
        return q

    def fk(self, q: np.ndarray) -> np.ndarray:
        """T_base_E (4, 4) of the hook tool frame at joints ``q`` (6,) radians: the flange pose
        times the hook mount.

        :raises GeometryError: on a wrong shape or non-finite joints.
        """
        q = self._check_q(q)
        self._pin.framesForwardKinematics(self.model, self.data, q)
        return (self._T_base_world * self.data.oMf[self.tool_frame_id]).homogeneous

    def _joint_rows(self, Q: np.ndarray) -> np.ndarray:
        """``Q`` as float (K, nq) rows.

        :raises GeometryError: on a wrong shape or non-finite joints.
        """
        Q = np.asarray(Q, dtype=np.float64)
        if Q.ndim != 2 or Q.shape[1] != self.model.nq:
            raise GeometryError(f"joint rows Q must have shape (K, {self.model.nq}), got "
                                f"{Q.shape}")
        if not np.isfinite(Q).all():
            raise GeometryError("joint rows Q contain NaN or inf")
        return Q

    def fk_batch(self, Q: np.ndarray) -> np.ndarray:
        """(K, 4, 4) T_base_E for joint rows Q (K, 6).

        :raises GeometryError: on a wrong shape or non-finite joints.
        """
        Q = self._joint_rows(Q)
        out = np.empty((len(Q), 4, 4))
        pin, model, data, fid = self._pin, self.model, self.data, self.tool_frame_id
        for k, q in enumerate(Q):
            pin.framesForwardKinematics(model, data, q)
            out[k] = (self._T_base_world * data.oMf[fid]).homogeneous
        return out

    def fk_tool_points(self, Q: np.ndarray) -> np.ndarray:
        """(K, P, 3) positions in base_link of the ``tool_points_E`` for joint rows Q (K, 6)
        (the hot path of the trajectory checks: by :class:`_ChainFK`'s compiled kernel where
        the chain allows it, else pinocchio updating only E's placement per row)."""
        Q = self._joint_rows(Q)
        if self._chain_fk is not None:
            return self._chain_fk.points(Q, self._T_base_world_h, self.tool_points_E)
        pin, model, data, fid = self._pin, self.model, self.data, self.tool_frame_id
        R = np.empty((len(Q), 3, 3))
        t = np.empty((len(Q), 3))
        for k, q in enumerate(Q):
            pin.forwardKinematics(model, data, q)
            M = self._T_base_world * pin.updateFramePlacement(model, data, fid)
            R[k], t[k] = M.rotation, M.translation
        return np.einsum("kij,pj->kpi", R, self.tool_points_E) + t[:, None]

    def fk_flange(self, q: np.ndarray) -> np.ndarray:
        """T_base_tool0 (4, 4): the flange pose at joints ``q`` (6,) radians."""
        q = self._check_q(q)
        self._pin.framesForwardKinematics(self.model, self.data, q)
        return (self._T_base_world * self.data.oMf[self.flange_frame_id]).homogeneous

    # -- inverse kinematics -------------------------------------------------------------------

    def solve_ik(self, T_base_E: np.ndarray, q_seed: np.ndarray,
                 max_iterations: int | None = None) -> IKResult:
        """Joints placing the hook tool frame E at ``T_base_E`` (4, 4), starting from ``q_seed``
        (6,) radians (clipped into the limits), by Levenberg–Marquardt on the SE(3) log error
        with pinocchio's local frame Jacobian, every iterate projected into the joint limits.

        The solution is the one nearest the seed that the iteration finds; seed with the
        previous solution to stay on one IK branch.

        :param max_iterations: default ``ik.max_iterations``.
        :raises GeometryError: on a non-finite or non-rigid pose or a bad seed.
        """
        T = _validate_pose(T_base_E, "target pose T_base_E")
        q = self._check_q(q_seed, "IK seed q_seed")
        return self._solve_ik(T, q, self.ik.max_iterations if max_iterations is None
                              else max_iterations)

    def _solve_ik(self, T: np.ndarray, q_seed: np.ndarray, iterations: int) -> IKResult:
        """:meth:`solve_ik` on a validated rigid ``T`` and finite seed: by the compiled kernel
        (:func:`ptpnet_core.chain_kernels.solve_ik`) on a revolute chain, else by
        :meth:`_solve_ik_pinocchio`, the same damped iteration on pinocchio's SE(3) log."""
        lower, upper = self.limits.lower, self.limits.upper
        q = np.clip(q_seed, lower, upper)
        target = self._T_world_base_h @ T
        reach = self._out_of_reach(target)
        if reach:
            return self._result(IKStatus.OUT_OF_REACH, q, T, 0, reach)
        tol_p = self.ik.position_tolerance_m
        tol_r = math.radians(self.ik.rotation_tolerance_deg)
        # Iterate well past the success tolerance: the last steps are nearly free (quadratic
        # convergence) and leave margin for the path checks downstream.
        if self._chain_fk is not None:
            q, it, position_error, rotation_error = self._chain_fk.solve(
                target, q, lower, upper, iterations, tol_p * 0.02, tol_r * 0.02)
            q.setflags(write=False)
            result = IKResult(IKStatus.SUCCESS, q, position_error, rotation_error, it, "")
        else:
            q, it = self._solve_ik_pinocchio(target, q, iterations, tol_p, tol_r)
            result = self._result(IKStatus.SUCCESS, q, T, it, "")
        if result.position_error_m <= tol_p and result.rotation_error_rad <= tol_r:
            return result
        q = result.q
        at_limit = [self.joint_names[j] for j in range(len(q))
                    if q[j] <= lower[j] + 1e-9 or q[j] >= upper[j] - 1e-9]
        residual = (f"residual {result.position_error_m * 1000:.2f} mm and "
                    f"{math.degrees(result.rotation_error_rad):.2f} deg after {it} iterations")
        if at_limit:
            status, why = (IKStatus.JOINT_LIMIT,
                           f"joint(s) {', '.join(at_limit)} at their limit, {residual}")
        else:
            status, why = IKStatus.NO_CONVERGENCE, f"no convergence, {residual}"
        return IKResult(status, q, result.position_error_m, result.rotation_error_rad, it, why)

    def _solve_ik_pinocchio(self, target_h: np.ndarray, q: np.ndarray, iterations: int,
                            tol_p: float, tol_r: float) -> tuple[np.ndarray, int]:
        """Levenberg–Marquardt on the SE(3) log error with pinocchio's local frame Jacobian
        (for chains the kernel does not cover): (q, iterations)."""
        pin = self._pin
        target = pin.SE3(target_h)
        model, data, fid = self.model, self.data, self.tool_frame_id
        lower, upper = self.limits.lower, self.limits.upper

        def error(q_: np.ndarray):
            pin.forwardKinematics(model, data, q_)
            dM = pin.updateFramePlacement(model, data, fid).actInv(target)
            return pin.log6(dM).vector, dM

        e, dM = error(q)
        cost = float(e @ e)
        # Levenberg–Marquardt with Sugihara's damping (λ = μ‖e‖² + λ0): nearly Gauss–Newton close
        # to the solution, gradient-like far from it, and robust at singularities.
        mu = 1.0
        it = 0
        while it < iterations:
            if np.linalg.norm(e[:3]) <= tol_p * 0.02 and np.linalg.norm(e[3:]) <= tol_r * 0.02:
                break
            it += 1
            J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
            J = -pin.Jlog6(dM.inverse()) @ J
            JJt = J @ J.T
            lam = mu * cost + 1e-8
            while True:
                step = -J.T @ np.linalg.solve(JJt + lam * _EYE6, e)
                biggest = np.abs(step).max()
                if biggest > 0.5:
                    step *= 0.5 / biggest
                q_new = np.clip(q + step, lower, upper)
                e_new, dM_new = error(q_new)
                cost_new = float(e_new @ e_new)
                if cost_new < cost or lam > 1e6:
                    break
                lam *= 10.0
            if cost_new >= cost:
                break
            q, e, dM, cost = q_new, e_new, dM_new, cost_new
            mu = max(mu * 0.5, 1e-3)
        return q, it

    def _out_of_reach(self, target_world: np.ndarray) -> str:
        """Why the pose ``target_world`` (4, 4) of E in the model's root frame is certainly out
        of reach, or "" when it may be reachable."""
        flange = target_world[:3, :3] @ self._T_E_flange[:3, 3] + target_world[:3, 3]
        distance = float(np.linalg.norm(flange - self._reach_centre))
        if distance <= self.reach_m:
            return ""
        return (f"out of reach: the flange would be {distance:.3f} m from the first joint, "
                f"beyond the arm's reach of {self.reach_m:.3f} m")

    def _result(self, status: IKStatus, q: np.ndarray, T: np.ndarray, iterations: int,
                reason: str) -> IKResult:
        """Result with errors measured directly on the pose reached at ``q``."""
        self._pin.forwardKinematics(self.model, self.data, q)
        T_reached = (self._T_base_world * self._pin.updateFramePlacement(
            self.model, self.data, self.tool_frame_id)).homogeneous
        R_rel = T_reached[:3, :3].T @ T[:3, :3]
        angle = math.acos(max(-1.0, min(1.0, (np.trace(R_rel) - 1.0) / 2.0)))
        q = q.copy()
        q.setflags(write=False)
        return IKResult(status, q, float(np.linalg.norm(T_reached[:3, 3] - T[:3, 3])), angle,
                        iterations, reason)

    def solve_trajectory_ik(self, waypoints_base: np.ndarray, q_start: np.ndarray,
                            max_dev_m: float = DEFAULT_PATH_BOUND_M) -> JointPath:
        """Joint path through the hook waypoints ``waypoints_base`` (N, 4, 4) T_base_E, the first
        seeded by ``q_start`` (6,) radians (the current joint state), each next one by the
        previous solution.

        Between waypoints the planned path (translation linear, rotation slerp, as
        :func:`ptpnet_core.se3.interpolate_poses`) is densified adaptively: a step is accepted
        when its IK succeeds, no joint moves more than ``ik.max_joint_step_rad`` and E's origin
        on the joint-space line between the two points (checked at 1/4, 1/2, 3/4) stays within
        ``ik.densify_share · max_dev_m`` of the planned segment (so within ``max_dev_m``, with
        the rest left for the timing); otherwise the step is halved, and grows again after a
        success. A segment's first step is twice the last one accepted before it (Cartesian
        size, at most the whole segment): most segments take two or more steps, and trying each
        whole first cost a rejected solve on most of them (12–14 % of the solves).

        :raises GeometryError: naming the waypoint that is non-finite or not rigid.
        :raises UnreachableError: naming the waypoint, its position in base_link and why (out
            of reach, joint limit, no convergence with the residual, or a joint jump).
        """
        W = np.asarray(waypoints_base, dtype=np.float64)
        if W.ndim != 3 or W.shape[1:] != (4, 4) or len(W) < 1:
            raise GeometryError(f"waypoints_base must have shape (N, 4, 4) with N >= 1, got "
                                f"{W.shape}")
        for i, T in enumerate(W):
            _validate_pose(T, f"waypoint {i} of {len(W)}")
        if not (math.isfinite(max_dev_m) and max_dev_m > 0):
            raise GeometryError(f"max_dev_m must be a positive number of metres, got "
                                f"{max_dev_m!r}")
        q_start = self._check_q(q_start, "q_start")
        for i, T in enumerate(W):
            reach = self._out_of_reach(self._T_world_base_h @ T)
            if reach:
                raise self._unreachable(W, i, reach)

        first = self._solve_first(W[0], q_start)
        if not first.success:
            raise self._unreachable(W, 0, first.reason)
        rows, poses, segment, waypoint_rows = [first.q], [W[0]], [0], [0]
        fractions = np.array([0.25, 0.5, 0.75])
        line_bound = self.ik.densify_share * max_dev_m
        last_m = None  # Cartesian size of the last accepted step
        for i in range(len(W) - 1):
            A, B = W[i], W[i + 1]
            segment_pose = _SegmentInterpolator(A, B, self._pin)
            length = segment_pose.length_m
            s = 0.0
            # As after a success: twice the last accepted step (the first segment, and the
            # one after a repeated waypoint, whose step had no length: whole). A zero step
            # never advanced, and a trajectory with a waypoint given twice hung the streamer.
            step = 1.0 if not last_m else min(1.0, 2.0 * last_m / max(length, 1e-12))
            while s < 1.0:
                s_new = 1.0 if s + step >= 1.0 - 1e-9 else s + step
                T_new = segment_pose(s_new) if s_new < 1.0 else B
                q_prev, T_prev = rows[-1], poses[-1]
                result = self._solve_ik(T_new, q_prev, self.ik.max_iterations)
                why = ""
                if not result.success:
                    why = result.reason
                else:
                    jump = np.abs(result.q - q_prev)
                    if jump.max() > self.ik.max_joint_step_rad:
                        j = int(jump.argmax())
                        why = (f"joint {self.joint_names[j]} jumps {jump[j]:.2f} rad between "
                               f"consecutive path points (an IK branch flip or a singularity)")
                    else:
                        # Measured against the step's chord, which the plan's turning tool
                        # points leave by up to r·θ²/8: that sag counts against the bound too
                        # (at a 1 mm bound it is a fair part of it, and the timing, which
                        # measures against the plan itself, refused such paths "even at rest").
                        dev = self._step_deviation(q_prev, result.q, fractions, T_prev,
                                                   T_new) + self._chord_sag(T_prev, T_new)
                        if dev > line_bound:
                            why = (f"the joint motion leaves the planned path by "
                                   f"{dev * 1000:.1f} mm (limit {line_bound * 1000:.1f} mm)")
                if why:
                    if (s_new - s) * length <= self.ik.min_segment_m:
                        raise self._unreachable(
                            W, i + 1, f"on the way from waypoint {i} (at {s_new:.3f} of the "
                                      f"segment): {why}")
                    step = (s_new - s) / 2.0
                    continue
                rows.append(result.q)
                poses.append(T_new)
                segment.append(i)
                last_m = (s_new - s) * length
                s, step = s_new, min(2.0 * (s_new - s), 1.0)
            waypoint_rows.append(len(rows) - 1)
        positions = np.array(rows)
        return JointPath(positions=positions, poses_base=np.array(poses),
                         segment=np.array(segment, dtype=np.int64),
                         waypoint_rows=np.array(waypoint_rows, dtype=np.int64),
                         waypoints_base=W.copy(), q_start=q_start.copy(),
                         max_dev_m=float(max_dev_m), robot=self)

    def _line_deviation(self, Q: np.ndarray, T_a: np.ndarray, T_b: np.ndarray) -> float:
        """Largest distance of a tool point at joint rows Q from the straight segment that
        point travels between the poses T_a and T_b (a short step: the planned arc is that
        chord). With E's origin alone, a turn of the hook along the joint-space line would go
        unbounded: measured in the cell, 4.9 mm at E's origin came with 7.5° of extra turn and
        6 mm of the finger into the shoe."""
        pts = self.tool_points_E
        p = self.fk_tool_points(Q)
        a = pts @ T_a[:3, :3].T + T_a[:3, 3]
        b = pts @ T_b[:3, :3].T + T_b[:3, 3]
        return float(_distance_to_segments(p, a, b).max())

    def _chord_sag(self, T_a: np.ndarray, T_b: np.ndarray) -> float:
        """How far the chord from T_a to T_b lies, at most, from the planned motion of any tool
        point between them (rotation at a constant rate: r·θ²/8 for a point r from E's
        origin turning by θ)."""
        cos = (np.trace(T_a[:3, :3].T @ T_b[:3, :3]) - 1.0) / 2.0
        angle = math.acos(min(1.0, max(-1.0, cos)))
        return self._tool_radius * angle * angle / 8.0

    def _step_deviation(self, q_a: np.ndarray, q_b: np.ndarray, fractions: np.ndarray,
                        T_a: np.ndarray, T_b: np.ndarray) -> float:
        """:meth:`_line_deviation` at the rows q_a + f·(q_b − q_a), f in ``fractions``: in one
        compiled call on a revolute chain (the trajectory IK checks every step so)."""
        chain = self._chain_fk
        if chain is None:
            return self._line_deviation(q_a + fractions[:, None] * (q_b - q_a), T_a, T_b)
        base = self._T_base_world_h
        return float(chain_kernels.line_deviation(
            chain.placements, chain.axes, chain.q_index, chain.tail,
            np.ascontiguousarray(base[:3, :3]), np.ascontiguousarray(base[:3, 3]),
            self.tool_points_E, np.ascontiguousarray(q_a), np.ascontiguousarray(q_b),
            fractions, np.ascontiguousarray(T_a), np.ascontiguousarray(T_b)))

    def _solve_first(self, T: np.ndarray, q_start: np.ndarray) -> IKResult:
        """IK of the first waypoint from the start state, then, if that fails short of being out
        of reach, from perturbed start states; the successful solution nearest the start."""
        result = self._solve_ik(T, q_start, self.ik.first_waypoint_iterations)
        if result.success or result.status is IKStatus.OUT_OF_REACH:
            return result
        # A fixed generator: the same request always gives the same solution.
        rng = np.random.default_rng(0)
        best = None
        for _ in range(self.ik.first_waypoint_restarts):
            seed = q_start + rng.normal(0.0, 0.8, len(q_start))
            candidate = self._solve_ik(T, seed, self.ik.first_waypoint_iterations)
            if candidate.success and (best is None or np.abs(candidate.q - q_start).max()
                                      < np.abs(best.q - q_start).max()):
                best = candidate
        return result if best is None else best

    def _unreachable(self, W: np.ndarray, index: int, why: str) -> UnreachableError:
        x, y, z = W[index, :3, 3]
        return UnreachableError(f"waypoint {index} of {len(W)} at ({x:.3f}, {y:.3f}, {z:.3f}) m "
                                f"in {self.base_frame} is unreachable: {why}")


# -- camera calibration ------------------------------------------------------------------------

def _calibration_matrix(value: object, path: Path) -> np.ndarray:
    if not isinstance(value, dict):
        raise _fail(path, f"'T_base_camera' must be a mapping with 'translation' and "
                          f"'rotation_xyzw', or 'matrix', got {value!r}")
    if "matrix" in value:
        if set(value) != {"matrix"}:
            raise _fail(path, "'T_base_camera' holds either 'matrix' or 'translation' + "
                              f"'rotation_xyzw', not both; got keys {sorted(value)}")
        M = value["matrix"]
        try:
            T = np.array(M, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise _fail(path, f"'T_base_camera.matrix' must be 4 rows of 4 numbers, got "
                              f"{M!r}") from exc
        if T.shape != (4, 4):
            raise _fail(path, f"'T_base_camera.matrix' must be 4x4, got shape {T.shape}")
        return T
    if set(value) != {"translation", "rotation_xyzw"}:
        raise _fail(path, f"'T_base_camera' needs exactly 'translation' and 'rotation_xyzw' "
                          f"(or 'matrix'), got keys {sorted(value)}")
    t = _number_list(value, "translation", 3, path, "'T_base_camera' field")
    q = _number_list(value, "rotation_xyzw", 4, path, "'T_base_camera' field")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > 1e-3:
        raise _fail(path, f"'T_base_camera.rotation_xyzw' must be a unit quaternion, got "
                          f"{q.tolist()} with norm {norm:.6f}")
    return make_transform(quaternion_to_matrix(np.array([q[3], q[0], q[1], q[2]])), t)


def load_calibration(path: str | Path | None = None) -> np.ndarray:
    """T_base_camera (4, 4): base_link ← camera_color_optical_frame, from ``path`` (default
    ``config_dir()/calibration.yaml``), given as ``translation`` [x, y, z] metres plus
    ``rotation_xyzw`` (ROS order), or as a 4×4 ``matrix``.

    :raises ConfigError: if the file is missing or unreadable, or the transform is malformed,
        non-finite or not rigid (the message names the field).
    """
    path = Path(path) if path is not None else config_dir() / "calibration.yaml"
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read calibration file {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"calibration file {path} is not valid YAML: {exc}") from exc
    if not isinstance(data, dict) or "T_base_camera" not in data:
        raise _fail(path, "calibration must be a mapping with a 'T_base_camera' entry")
    unknown = sorted(set(data) - {"T_base_camera", "parent_frame", "child_frame"})
    if unknown:
        raise _fail(path, f"unknown calibration field(s): {', '.join(unknown)}")
    for key, expected in (("parent_frame", "base_link"),
                          ("child_frame", "camera_color_optical_frame")):
        if key in data and data[key] != expected:
            raise _fail(path, f"calibration '{key}' must be '{expected}', got {data[key]!r}")
    T = _calibration_matrix(data["T_base_camera"], path)
    if not np.isfinite(T).all():
        raise _fail(path, f"'T_base_camera' contains NaN or inf: {T.tolist()}")
    if not is_rotation(T[:3, :3], 1e-6) or not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):
        raise _fail(path, f"'T_base_camera' must be rigid (orthonormal rotation with det +1 and "
                          f"last row [0 0 0 1]), got {T.tolist()}")
    return T
