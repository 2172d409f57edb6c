"""The shoe: its surface, dense point cloud and goal annotation, all in the shoe frame S
(origin on the ground plane under the centre of the sole's footprint, x heel→toe, z up).

Reading and writing the shoe-model folder of DESIGN.md lives in ``shoe_io``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ptpnet_core.errors import ShoeFormatError
from ptpnet_core.mesh import TriangleMesh


@dataclass(frozen=True, eq=False)
class ShoeGoal:
    """Where the hook's catch point must sit at the end of the approach, and the unit direction
    its finger points there; both in S, metres."""

    position: np.ndarray
    finger_direction: np.ndarray

    def __post_init__(self) -> None:
        position = np.asarray(self.position, dtype=np.float64)
        direction = np.asarray(self.finger_direction, dtype=np.float64)
        if position.shape != (3,) or not np.isfinite(position).all():
            raise ShoeFormatError(f"goal.position must be 3 finite numbers, got {self.position!r}")
        if direction.shape != (3,) or not np.isfinite(direction).all():
            raise ShoeFormatError(
                f"goal.finger_direction must be 3 finite numbers, got {self.finger_direction!r}")
        norm = np.linalg.norm(direction)
        if norm < 1e-9:
            raise ShoeFormatError("goal.finger_direction must not be the zero vector")
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "finger_direction", direction / norm)


@dataclass(frozen=True, eq=False)
class Shoe:
    """A shoe model in S.

    :param name: unique name, also the folder name on disk.
    :param family: ``oxford``, ``high_heel``, ``pump``, ``sneaker``, ``boot``, ``loafer`` or
        ``scan`` for real scans.
    :param mesh: closed surface in metres, in S.
    :param points: (N, 3) dense point cloud on the surface, in S.
    :param goal: the goal annotation.
    :param params: the generator parameters (empty for scans).
    """

    name: str
    family: str
    mesh: TriangleMesh
    points: np.ndarray
    goal: ShoeGoal
    source: str = ""
    licence: str = ""
    notes: str = ""
    params: dict = field(default_factory=dict)

    def extent(self) -> np.ndarray:
        """(3,) bounding-box size of the mesh in metres (x·y·z)."""
        return self.mesh.extent()
