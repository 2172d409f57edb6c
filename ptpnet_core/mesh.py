"""Triangle meshes: the one in-memory surface type shared by shoes, the renderer and collision.

Reading and writing files lives in ``mesh_io``; this module holds the type and its geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ptpnet_core.errors import GeometryError


@dataclass(frozen=True, eq=False)
class TriangleMesh:
    """A triangle surface in metres.

    :param vertices: (V, 3) float64 positions in metres.
    :param faces: (F, 3) int64 vertex indices, counter-clockwise seen from outside (outward
        normals by the right-hand rule).
    :raises GeometryError: on wrong shapes, non-finite vertices or out-of-range indices.
    """

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise GeometryError(f"mesh vertices must have shape (V, 3), got {vertices.shape}")
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise GeometryError(f"mesh faces must have shape (F, 3), got {faces.shape}")
        if not np.isfinite(vertices).all():
            raise GeometryError("mesh vertices contain NaN or inf")
        if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise GeometryError(
                f"mesh face indices must lie in [0, {len(vertices) - 1}], "
                f"got [{faces.min()}, {faces.max()}]"
            )
        vertices.setflags(write=False)
        faces.setflags(write=False)
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)

    @property
    def triangles(self) -> np.ndarray:
        """(F, 3, 3) corner positions of every face."""
        return self.vertices[self.faces]

    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned min and max corner in metres."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def extent(self) -> np.ndarray:
        """(3,) size of the axis-aligned bounding box in metres."""
        lo, hi = self.bounds()
        return hi - lo

    def face_normals(self) -> np.ndarray:
        """(F, 3) unit outward normals (zero for degenerate faces)."""
        tri = self.triangles
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)

    def face_areas(self) -> np.ndarray:
        """(F,) triangle areas in m²."""
        tri = self.triangles
        return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)

    def volume(self) -> float:
        """Signed enclosed volume in m³ (positive for a closed, outward-oriented surface)."""
        tri = self.triangles
        return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6)

    def boundary_edge_count(self) -> int:
        """Number of undirected edges used by exactly one face (0 for a closed surface)."""
        edges = np.sort(self.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        return int((counts == 1).sum())

    def is_watertight(self) -> bool:
        """True when every directed edge appears once and its reverse once: a closed, consistently
        oriented 2-manifold."""
        if len(self.faces) == 0:
            return False
        directed = self.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        n = len(self.vertices)
        keys = directed[:, 0] * n + directed[:, 1]
        reverse = directed[:, 1] * n + directed[:, 0]
        unique, counts = np.unique(keys, return_counts=True)
        if (counts != 1).any():
            return False
        return bool(np.isin(reverse, unique, assume_unique=False).all())

    def sample_points(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """(n, 3) points drawn uniformly by area over the surface.

        :raises GeometryError: if ``n`` is negative or the mesh has no area.
        """
        if n < 0:
            raise GeometryError(f"number of sample points must be >= 0, got {n}")
        areas = self.face_areas()
        total = areas.sum()
        if total <= 0:
            raise GeometryError("cannot sample points on a mesh with zero area")
        face = rng.choice(len(areas), size=n, p=areas / total)
        r1 = np.sqrt(rng.random(n))
        r2 = rng.random(n)
        tri = self.triangles[face]
        return (
            (1 - r1)[:, None] * tri[:, 0]
            + (r1 * (1 - r2))[:, None] * tri[:, 1]
            + (r1 * r2)[:, None] * tri[:, 2]
        )

    def transformed(self, T: np.ndarray) -> TriangleMesh:
        """This mesh with vertices mapped by the 4×4 rigid transform ``T``."""
        T = np.asarray(T, dtype=np.float64)
        if T.shape != (4, 4):
            raise GeometryError(f"transform must be 4x4, got {T.shape}")
        return TriangleMesh(self.vertices @ T[:3, :3].T + T[:3, 3], self.faces)
