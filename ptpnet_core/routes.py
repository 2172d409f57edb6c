"""Fallback routes: when the network's refined approach still collides with the shoe the camera
sees, the training experts' routes, anchored at the network's goal, are tried in turn.

Beyond the paper. ``refine.rejection`` refuses a trajectory whose approach the refinement
could not get out of the visible shoe surface (the check a MoveIt planning scene makes against
an octomap). Such a trajectory is not executed, and the pick fails. The network's goal is
usually still good: the goal tolerates about 6 mm of error in every family (``goal_tolerance``),
while a refused approach is often 2–4 cm off the expert's route for a boot's collar.
:func:`refine_with_fallback` therefore keeps the network's goal and tries the approaches the
expert planned for the training shoes, the experience-based planning of MoveIt's
Lightning/Thunder planners in a small form:

1. The library (:class:`RouteLibrary`) holds each training shoe's expert trajectory in the
   frame of its own goal: ``T_goal_E`` per waypoint. It is built from a dataset's manifest
   (``ptpnet dataset routes``); only the ``train`` split goes in. The shipped one is
   ``models/ptpnet_compact/routes.npz``, next to the weights trained on the same shoes.
2. The prediction's approach, in its goal's frame, is compared with every route's
   (waypoints 1 … N−3: the start and the goal are not the route's shape): mean distance of the
   positions.
3. The ``fallback_routes`` nearest routes are anchored at the predicted goal
   (``T_camera_goal · T_goal_E``) and refined against the same visible points, nearest first.
   The first that the rejection passes is executed; when none does, the network's refused
   trajectory is returned, refused.

Only the visible surface is checked, as for the network's own approach: a route that passes
through a wall the camera cannot see is not caught here. Measured with the shipped models
(``ptpnet eval``): on the validation shoes the fallback picked 13 of the 21 trials in 400 whose
approach was refused; on the held-out shoes 4 of 13.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ptpnet_core import se3
from ptpnet_core.errors import GeometryError, PtpnetError, describe_exception
from ptpnet_core.refine import (
    RefineConfig,
    Refinement,
    _check_trajectory,
    frame_points,
    refine_against_points,
    rejection,
)

#: The library's file name next to a PtPNet checkpoint (``models/ptpnet_compact/routes.npz``).
ROUTES_FILE = "routes.npz"
ROUTES_FORMAT = "ptpnet-routes"
ROUTES_VERSION = 1


class RouteLibraryError(PtpnetError, ValueError):
    """A route library file is missing, not a ptpnet route library, of another version, or
    holds malformed routes."""


@dataclass(frozen=True, eq=False)
class RouteLibrary:
    """Expert routes, each in the frame of its own goal.

    :param names: (M,) the shoe each route was planned for.
    :param families: (M,) its family.
    :param routes_goal: (M, N, 4, 4) ``T_goal_E`` of every waypoint (the goal, at N−2, is the
        identity).
    :raises RouteLibraryError: on mismatched lengths or malformed transforms.
    """

    names: tuple[str, ...]
    families: tuple[str, ...]
    routes_goal: np.ndarray

    def __post_init__(self) -> None:
        routes = np.asarray(self.routes_goal, dtype=np.float64)
        if routes.ndim != 4 or routes.shape[2:] != (4, 4) or routes.shape[1] < 3:
            raise RouteLibraryError(f"routes must be (M, N >= 3, 4, 4) transforms, got shape "
                                    f"{routes.shape}")
        if not np.isfinite(routes).all():
            raise RouteLibraryError("routes hold NaN or inf")
        if not np.allclose(routes[..., 3, :], [0.0, 0.0, 0.0, 1.0]):
            raise RouteLibraryError("routes are not rigid transforms: a bottom row is not "
                                    "[0, 0, 0, 1]")
        if not np.allclose(routes[:, -2], np.eye(4), atol=1e-6):
            raise RouteLibraryError("routes must be expressed in their goal's frame: the goal "
                                    "waypoint (N−2) of each is the identity")
        if len(self.names) != len(routes) or len(self.families) != len(routes):
            raise RouteLibraryError(f"{len(routes)} routes but {len(self.names)} names and "
                                    f"{len(self.families)} families")
        object.__setattr__(self, "names", tuple(str(n) for n in self.names))
        object.__setattr__(self, "families", tuple(str(f) for f in self.families))
        object.__setattr__(self, "routes_goal", routes)

    def __len__(self) -> int:
        return len(self.names)

    @property
    def waypoints(self) -> int:
        return self.routes_goal.shape[1]

    @classmethod
    def from_trajectories(cls, names, families, trajectories) -> RouteLibrary:
        """From (M, N, 4, 4) expert trajectories in any frame (the shoe's: ``trajectory_S``).

        :raises RouteLibraryError: on malformed trajectories.
        """
        T = np.asarray(trajectories, dtype=np.float64)
        if T.ndim != 4 or T.shape[2:] != (4, 4) or T.shape[1] < 3:
            raise RouteLibraryError(f"trajectories must be (M, N >= 3, 4, 4), got {T.shape}")
        goal_inv = se3.invert(T[:, -2])
        return cls(tuple(names), tuple(families), np.einsum("mij,mnjk->mnik", goal_inv, T))

    @classmethod
    def from_manifest(cls, manifest, splits: tuple[str, ...] = ("train",)) -> RouteLibrary:
        """The expert trajectories of a dataset's shoes in ``splits`` (``dataset.DatasetManifest``;
        default the training shoes only: no held-out shoe may inform the fallback).

        :raises RouteLibraryError: when those splits hold no planned shoe.
        """
        names, families, trajectories = [], [], []
        for split in splits:
            for name in manifest.shoes_in(split):
                record = manifest.shoes[name]
                names.append(name)
                families.append(record["family"])
                trajectories.append(se3.waypoints_to_matrices(
                    np.asarray(record["trajectory_S"], dtype=np.float64), project=False))
        if not names:
            raise RouteLibraryError(f"the dataset at {manifest.root} has no planned shoe in "
                                    f"{list(splits)}")
        lengths = {len(t) for t in trajectories}
        if len(lengths) != 1:
            raise RouteLibraryError(f"the expert trajectories have different lengths {lengths}")
        return cls.from_trajectories(names, families, np.stack(trajectories))

    def save(self, path: str | os.PathLike) -> Path:
        """Write a compressed ``.npz`` (plain arrays, loadable without pickle)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as f:
            np.savez_compressed(f, format=np.array(ROUTES_FORMAT),
                                version=np.array(ROUTES_VERSION),
                                names=np.array(self.names, dtype=str),
                                families=np.array(self.families, dtype=str),
                                routes_goal=self.routes_goal)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> RouteLibrary:
        """Read a file written by :meth:`save` (``allow_pickle=False``).

        :raises RouteLibraryError: naming what is wrong with it.
        """
        path = Path(path)
        if not path.is_file():
            raise RouteLibraryError(f"no route library at {path}")
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except Exception as exc:
            # A truncated or damaged npz fails inside zipfile, zlib or numpy's header parser
            # with almost any exception type (BadZipFile, zlib.error, EOFError, KeyError …).
            raise RouteLibraryError(f"{path} is not a readable .npz route library: "
                                    f"{describe_exception(exc)}") from None
        missing = [k for k in ("format", "version", "names", "families", "routes_goal")
                   if k not in arrays]
        if missing:
            raise RouteLibraryError(f"{path} lacks {', '.join(missing)}")
        if str(arrays["format"]) != ROUTES_FORMAT:
            raise RouteLibraryError(f"{path} is not a ptpnet route library: format is "
                                    f"{str(arrays['format'])!r}, expected {ROUTES_FORMAT!r}")
        if int(arrays["version"]) != ROUTES_VERSION:
            raise RouteLibraryError(f"{path} is route library version {int(arrays['version'])}; "
                                    f"this ptpnet reads version {ROUTES_VERSION} (rebuild it "
                                    "with `ptpnet dataset routes`)")
        try:
            return cls(tuple(arrays["names"].tolist()), tuple(arrays["families"].tolist()),
                       arrays["routes_goal"])
        except RouteLibraryError as exc:
            raise RouteLibraryError(f"{path}: {exc}") from None

    def nearest(self, T_E: np.ndarray, k: int) -> list[tuple[int, float]]:
        """The ``k`` routes whose approach is nearest that of ``T_E`` (N, 4, 4), each in its own
        goal's frame: ``(index, mean distance of waypoints 1 … N−3 in metres)``, nearest first.

        :raises GeometryError: when ``T_E`` is malformed or has another number of waypoints.
        """
        T = np.asarray(T_E, dtype=np.float64)
        _check_trajectory(T)
        if len(T) != self.waypoints:
            raise GeometryError(f"the trajectory has {len(T)} waypoints, the routes "
                                f"{self.waypoints}")
        relative = se3.invert(T[-2]) @ T
        inner = slice(1, len(T) - 2)
        d = np.linalg.norm(self.routes_goal[:, inner, :3, 3] - relative[None, inner, :3, 3],
                           axis=2).mean(axis=1)
        order = np.argsort(d, kind="stable")[:max(0, int(k))]
        return [(int(j), float(d[j])) for j in order]

    def anchored(self, T_E: np.ndarray, index: int) -> np.ndarray:
        """Route ``index`` placed at the goal of ``T_E``: ``T_E[N−2] · T_goal_E`` (N, 4, 4)."""
        return np.asarray(T_E, dtype=np.float64)[-2] @ self.routes_goal[index]


def library_beside(model_file: str | os.PathLike,
                   waypoints: int | None = None) -> RouteLibrary | None:
    """The route library ``ROUTES_FILE`` in the folder of a PtPNet checkpoint, or None when
    there is none there.

    :param waypoints: the model's N; a library of routes with another number of waypoints
        cannot serve it.
    :raises RouteLibraryError: when the file is there but unreadable, or does not fit.
    """
    path = Path(model_file).parent / ROUTES_FILE
    if not path.is_file():
        return None
    library = RouteLibrary.load(path)
    if waypoints is not None and library.waypoints != waypoints:
        raise RouteLibraryError(f"{path} holds routes of {library.waypoints} waypoints but the "
                                f"model beside it predicts {waypoints}: rebuild it with "
                                "`ptpnet dataset routes` from the model's dataset")
    return library


def refine_with_fallback(T_camera_E: np.ndarray, depth_m: np.ndarray, mask: np.ndarray,
                         K: np.ndarray, hook, config: RefineConfig,
                         library: RouteLibrary | None) -> Refinement:
    """``refine.refine_trajectory``, and where its result is rejected, the
    ``config.fallback_routes`` nearest routes of ``library`` anchored at the predicted goal,
    refined against the same visible points (module docstring).

    :returns: the first refinement the rejection passes, its ``route`` naming the training
        shoe whose route it is ("" for the network's own); otherwise the network's rejected
        one, with ``routes_tried`` counting the routes that were refused too.
    :raises GeometryError: on a malformed input.
    """
    T = np.asarray(T_camera_E, dtype=np.float64)
    points = frame_points(depth_m, mask, K, config)
    first = refine_against_points(T, points, hook, config)
    if library is None or config.fallback_routes == 0 or not rejection(first, config):
        return first
    candidates = library.nearest(T, config.fallback_routes)
    for tried, (index, distance) in enumerate(candidates, start=1):
        result = refine_against_points(library.anchored(T, index), points, hook, config)
        if not rejection(result, config):
            return dataclasses.replace(
                result, route=library.names[index], routes_tried=tried,
                reason=(f"the prediction's approach stays "
                        f"{(first.intrusion_after_m - config.clearance_m) * 1e3:.1f} mm inside "
                        f"the visible surface; executing the training route of "
                        f"{library.names[index]} ({distance * 1e3:.0f} mm from it, route "
                        f"{tried} of {len(candidates)}) at its goal: {result.reason}"))
    return dataclasses.replace(
        first, routes_tried=len(candidates),
        reason=f"{first.reason}; none of the {len(candidates)} nearest training routes at its "
               "goal clears the visible surface either")
