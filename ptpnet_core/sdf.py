"""Signed-distance grids of triangle meshes: the collision geometry of a shoe.

A :class:`SignedDistanceGrid` samples the signed distance to a mesh on a regular grid in the
mesh's own frame (the shoe frame S for shoes), in metres, negative inside material, and
interpolates it trilinearly.

How the grid is built (:meth:`SignedDistanceGrid.from_mesh`):

- **Sign** by ray parity along grid columns in all three axis directions. Each triangle is
  rasterised onto the columns it covers with a tie-breaking rule (symbolic perturbation of the
  column, as in a rasteriser's top-left rule), so a column through a shared edge or vertex of a
  closed surface counts exactly one crossing. A column with an odd number of crossings has
  passed through a hole and does not vote; the remaining columns vote by majority (a tie counts
  as inside), so a small hole in a scan cannot flood the inside.
- **Distance** exactly (closest point on triangle) for every node within two voxels of a
  triangle; further out, each node takes the exact distance to the triangle nearest the closest
  near-surface node (a closest-point transform by Euclidean distance transform), improved by two
  sweeps in which each node tries its neighbours' triangles. That is an upper bound on the true
  distance, within 0.05 mm of it at 99 % of the nodes of a scanned shoe at 2 mm (0.4 mm at
  worst).
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from ptpnet_core.errors import GeometryError, MeshFormatError, describe_exception
from ptpnet_core.mesh import TriangleMesh

#: Most nodes a grid may have (float32 values; building needs about 30 bytes a node).
MAX_NODES = 40_000_000
#: Nodes within this many voxels of a triangle get the exact distance.
BAND_VOXELS = 2.0
_FORMAT_VERSION = 1
#: Air around a shoe in its cached grid (:func:`cached_grid`): more than the hook needs to see
#: its clearance near the shoe.
CACHE_PADDING_M = 0.05


# --------------------------------------------------------------------------------------------
# Kernels (numba, cached on disk). Grid coordinates are g = (p - origin) / voxel.


@numba.njit(cache=True, inline="always")
def _dist2_point_triangle(px, py, pz, t) -> float:
    """Squared distance from a point to triangle t (3, 3) (Ericson, Real-Time Collision
    Detection §5.1.5: classify the point by the triangle's Voronoi regions)."""
    ax, ay, az = t[0, 0], t[0, 1], t[0, 2]
    abx, aby, abz = t[1, 0] - ax, t[1, 1] - ay, t[1, 2] - az
    acx, acy, acz = t[2, 0] - ax, t[2, 1] - ay, t[2, 2] - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz = ax, ay, az
    else:
        bpx, bpy, bpz = px - t[1, 0], py - t[1, 1], pz - t[1, 2]
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        cpx, cpy, cpz = px - t[2, 0], py - t[2, 1], pz - t[2, 2]
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vc = d1 * d4 - d3 * d2
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz = t[1, 0], t[1, 1], t[1, 2]
        elif d6 >= 0.0 and d5 <= d6:
            qx, qy, qz = t[2, 0], t[2, 1], t[2, 2]
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            v = d1 / (d1 - d3)
            qx, qy, qz = ax + v * abx, ay + v * aby, az + v * abz
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            w = d2 / (d2 - d6)
            qx, qy, qz = ax + w * acx, ay + w * acy, az + w * acz
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            qx = t[1, 0] + w * (t[2, 0] - t[1, 0])
            qy = t[1, 1] + w * (t[2, 1] - t[1, 1])
            qz = t[1, 2] + w * (t[2, 2] - t[1, 2])
        else:
            denom = 1.0 / (va + vb + vc)
            v = vb * denom
            w = vc * denom
            qx = ax + abx * v + acx * w
            qy = ay + aby * v + acy * w
            qz = az + abz * v + acz * w
    dx, dy, dz = px - qx, py - qy, pz - qz
    return dx * dx + dy * dy + dz * dz


@numba.njit(cache=True, nogil=True)
def _band_distances(tri, origin, h, dist2, tri_id, band):
    """Exact squared distances (metres²) at every node within ``band`` metres of a triangle's
    bounding box and plane; ``tri`` (F, 3, 3) non-degenerate triangles in metres."""
    n0, n1, n2 = dist2.shape
    for f in range(tri.shape[0]):
        t = tri[f]
        lo0 = min(t[0, 0], t[1, 0], t[2, 0]) - band
        lo1 = min(t[0, 1], t[1, 1], t[2, 1]) - band
        lo2 = min(t[0, 2], t[1, 2], t[2, 2]) - band
        hi0 = max(t[0, 0], t[1, 0], t[2, 0]) + band
        hi1 = max(t[0, 1], t[1, 1], t[2, 1]) + band
        hi2 = max(t[0, 2], t[1, 2], t[2, 2]) + band
        i0 = max(0, math.ceil((lo0 - origin[0]) / h))
        j0 = max(0, math.ceil((lo1 - origin[1]) / h))
        k0 = max(0, math.ceil((lo2 - origin[2]) / h))
        i1 = min(n0 - 1, math.floor((hi0 - origin[0]) / h))
        j1 = min(n1 - 1, math.floor((hi1 - origin[1]) / h))
        k1 = min(n2 - 1, math.floor((hi2 - origin[2]) / h))
        ux, uy, uz = t[1, 0] - t[0, 0], t[1, 1] - t[0, 1], t[1, 2] - t[0, 2]
        vx, vy, vz = t[2, 0] - t[0, 0], t[2, 1] - t[0, 1], t[2, 2] - t[0, 2]
        nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        nx, ny, nz = nx / norm, ny / norm, nz / norm
        for i in range(i0, i1 + 1):
            px = origin[0] + i * h
            for j in range(j0, j1 + 1):
                py = origin[1] + j * h
                for k in range(k0, k1 + 1):
                    pz = origin[2] + k * h
                    plane = (px - t[0, 0]) * nx + (py - t[0, 1]) * ny + (pz - t[0, 2]) * nz
                    if abs(plane) > band:
                        continue
                    d2 = _dist2_point_triangle(px, py, pz, t)
                    if d2 < dist2[i, j, k]:
                        dist2[i, j, k] = d2
                        tri_id[i, j, k] = f


@numba.njit(cache=True, nogil=True)
def _far_distances(tri, origin, h, dist2, tri_id, seed_index, band):
    """Fill nodes beyond the band with the exact distance to the triangle of their nearest
    near-surface node (``seed_index`` (3, n0, n1, n2) from the Euclidean distance transform)."""
    n0, n1, n2 = dist2.shape
    band2 = band * band
    for i in range(n0):
        px = origin[0] + i * h
        for j in range(n1):
            py = origin[1] + j * h
            for k in range(n2):
                if dist2[i, j, k] <= band2:
                    continue
                f = tri_id[seed_index[0, i, j, k], seed_index[1, i, j, k], seed_index[2, i, j, k]]
                d2 = _dist2_point_triangle(px, py, origin[2] + k * h, tri[f])
                if d2 < dist2[i, j, k]:
                    dist2[i, j, k] = d2
                    tri_id[i, j, k] = f


@numba.njit(cache=True, nogil=True)
def _sweep_distances(tri, origin, h, dist2, tri_id, band, forward):
    """One Gauss–Seidel sweep over the nodes beyond the band (in raster order, or reversed):
    each tries the triangles of its six neighbours and keeps the nearest, so a better triangle
    found anywhere travels along the sweep."""
    n0, n1, n2 = dist2.shape
    band2 = band * band
    for ii in range(n0):
        i = ii if forward else n0 - 1 - ii
        px = origin[0] + i * h
        for jj in range(n1):
            j = jj if forward else n1 - 1 - jj
            py = origin[1] + j * h
            for kk in range(n2):
                k = kk if forward else n2 - 1 - kk
                if dist2[i, j, k] <= band2:
                    continue
                pz = origin[2] + k * h
                for m in range(6):
                    a, b, c = i, j, k
                    step = 1 if m % 2 == 0 else -1
                    if m < 2:
                        a += step
                    elif m < 4:
                        b += step
                    else:
                        c += step
                    if a < 0 or b < 0 or c < 0 or a >= n0 or b >= n1 or c >= n2:
                        continue
                    f = tri_id[a, b, c]
                    if f == tri_id[i, j, k]:
                        continue
                    d2 = _dist2_point_triangle(px, py, pz, tri[f])
                    if d2 < dist2[i, j, k]:
                        dist2[i, j, k] = d2
                        tri_id[i, j, k] = f


@numba.njit(cache=True, inline="always")
def _lex_less(au, av, bu, bv) -> bool:
    return au < bu or (au == bu and av < bv)


@numba.njit(cache=True, inline="always")
def _edge_weight(pu, pv, iu, iv, ju, jv, sigma):
    """Edge function of edge i→j at p, positive inside a triangle of orientation ``sigma``,
    computed from the edge's endpoints in a canonical (lexicographic) order so that the two
    triangles sharing the edge get bitwise the same value; and whether p on the edge line
    belongs to this triangle (the triangle on the canonical edge's left side takes it)."""
    if _lex_less(iu, iv, ju, jv):
        e = (ju - iu) * (pv - iv) - (jv - iv) * (pu - iu)
        s = sigma
    else:
        e = (iu - ju) * (pv - jv) - (iv - jv) * (pu - ju)
        s = -sigma
    return s * e, s > 0.0


@numba.njit(cache=True, nogil=True)
def _column_votes(g, a, b, c, shape, inside_votes, valid_votes, raw_votes):
    """Ray parity along axis ``a`` for every grid column (b, c); ``g`` (F, 3, 3) triangles in
    grid coordinates. Adds 1 to ``raw_votes`` at nodes with odd parity, and for columns with an
    even number of crossings adds 1 to ``valid_votes`` and to ``inside_votes`` where inside."""
    na, nb, nc = shape[a], shape[b], shape[c]
    stride = np.array([shape[1] * shape[2], shape[2], 1])
    n_tri = g.shape[0]
    counts = np.zeros(nb * nc + 1, dtype=np.int64)
    for sweep in range(2):
        if sweep == 1:
            offsets = np.zeros(nb * nc + 1, dtype=np.int64)
            for q in range(nb * nc):
                offsets[q + 1] = offsets[q] + counts[q]
            depths = np.empty(offsets[nb * nc], dtype=np.float64)
            fill = offsets[:-1].copy()
        for f in range(n_tri):
            u0, v0, w0 = g[f, 0, b], g[f, 0, c], g[f, 0, a]
            u1, v1, w1 = g[f, 1, b], g[f, 1, c], g[f, 1, a]
            u2, v2, w2 = g[f, 2, b], g[f, 2, c], g[f, 2, a]
            area = (u1 - u0) * (v2 - v0) - (v1 - v0) * (u2 - u0)
            if area == 0.0:
                continue
            sigma = 1.0 if area > 0.0 else -1.0
            jb0 = max(0, math.ceil(min(u0, u1, u2)))
            jb1 = min(nb - 1, math.floor(max(u0, u1, u2)))
            jc0 = max(0, math.ceil(min(v0, v1, v2)))
            jc1 = min(nc - 1, math.floor(max(v0, v1, v2)))
            for jb in range(jb0, jb1 + 1):
                pu = float(jb)
                for jc in range(jc0, jc1 + 1):
                    pv = float(jc)
                    e0, t0 = _edge_weight(pu, pv, u1, v1, u2, v2, sigma)
                    if e0 < 0.0 or (e0 == 0.0 and not t0):
                        continue
                    e1, t1 = _edge_weight(pu, pv, u2, v2, u0, v0, sigma)
                    if e1 < 0.0 or (e1 == 0.0 and not t1):
                        continue
                    e2, t2 = _edge_weight(pu, pv, u0, v0, u1, v1, sigma)
                    if e2 < 0.0 or (e2 == 0.0 and not t2):
                        continue
                    q = jb * nc + jc
                    if sweep == 0:
                        counts[q] += 1
                    else:
                        total = e0 + e1 + e2
                        depth = (e0 * w0 + e1 * w1 + e2 * w2) / total if total > 0 else w0
                        depths[fill[q]] = min(max(depth, min(w0, w1, w2)), max(w0, w1, w2))
                        fill[q] += 1
    for jb in range(nb):
        for jc in range(nc):
            q = jb * nc + jc
            column = np.sort(depths[offsets[q]:offsets[q + 1]])
            valid = column.shape[0] % 2 == 0
            base = jb * stride[b] + jc * stride[c]
            crossed = 0
            for t in range(na):
                while crossed < column.shape[0] and column[crossed] < t:
                    crossed += 1
                node = base + t * stride[a]
                odd = crossed % 2 == 1
                if odd:
                    raw_votes[node] += 1
                if valid:
                    valid_votes[node] += 1
                    if odd:
                        inside_votes[node] += 1


@numba.njit(cache=True, inline="always")
def sample_trilinear(values, origin, h, x, y, z) -> float:
    """Trilinear interpolation of the grid ``values`` (n0, n1, n2) with node (i, j, k) at
    ``origin + h·(i, j, k)``, at the point (x, y, z) in metres. Outside the grid: the value at
    the nearest point of the grid box plus the distance to it. Callable from numba code."""
    n0, n1, n2 = values.shape
    gx = (x - origin[0]) / h
    gy = (y - origin[1]) / h
    gz = (z - origin[2]) / h
    cx = min(max(gx, 0.0), n0 - 1.0)
    cy = min(max(gy, 0.0), n1 - 1.0)
    cz = min(max(gz, 0.0), n2 - 1.0)
    extra = 0.0
    if cx != gx or cy != gy or cz != gz:
        extra = h * math.sqrt((gx - cx) ** 2 + (gy - cy) ** 2 + (gz - cz) ** 2)
    i = min(int(cx), n0 - 2)
    j = min(int(cy), n1 - 2)
    k = min(int(cz), n2 - 2)
    fx, fy, fz = cx - i, cy - j, cz - k
    c00 = values[i, j, k] * (1 - fx) + values[i + 1, j, k] * fx
    c01 = values[i, j, k + 1] * (1 - fx) + values[i + 1, j, k + 1] * fx
    c10 = values[i, j + 1, k] * (1 - fx) + values[i + 1, j + 1, k] * fx
    c11 = values[i, j + 1, k + 1] * (1 - fx) + values[i + 1, j + 1, k + 1] * fx
    c0 = c00 * (1 - fy) + c10 * fy
    c1 = c01 * (1 - fy) + c11 * fy
    return c0 * (1 - fz) + c1 * fz + extra


@numba.njit(cache=True, nogil=True)
def _query(values, origin, h, points, out):
    for n in range(points.shape[0]):
        out[n] = sample_trilinear(values, origin, h, points[n, 0], points[n, 1], points[n, 2])


# --------------------------------------------------------------------------------------------


def grid_cache_key(mesh: TriangleMesh, voxel_m: float, padding_m: float) -> str:
    """A hex digest that changes with the mesh, the grid parameters and the build method; store
    it beside a cached grid to know when to rebuild."""
    digest = hashlib.sha256()
    digest.update(f"sdf-v{_FORMAT_VERSION}-band{BAND_VOXELS}-{voxel_m!r}-{padding_m!r}".encode())
    digest.update(np.ascontiguousarray(mesh.vertices).tobytes())
    digest.update(np.ascontiguousarray(mesh.faces).tobytes())
    return digest.hexdigest()


def _as_points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 0 or p.shape[-1] != 3:
        raise GeometryError(f"points must have shape (..., 3), got {p.shape}")
    if not np.isfinite(p).all():
        raise GeometryError("points contain NaN or inf")
    return p


@dataclass(frozen=True, eq=False)
class SignedDistanceGrid:
    """Signed distance to a surface sampled on a regular grid, in metres, negative inside.

    :param values: (n0, n1, n2) float32 signed distances; node (i, j, k) lies at
        ``origin + voxel_m·(i, j, k)`` in the mesh's frame, each axis with at least 2 nodes.
    :param origin: (3,) position of node (0, 0, 0) in metres.
    :param voxel_m: node spacing in metres.
    :param key: :func:`grid_cache_key` of what it was built from ("" if unknown).
    :raises GeometryError: on wrong shapes, non-finite values or a non-positive spacing.
    """

    values: np.ndarray
    origin: np.ndarray
    voxel_m: float
    key: str = ""

    def __post_init__(self) -> None:
        values = np.ascontiguousarray(self.values, dtype=np.float32)
        origin = np.array(self.origin, dtype=np.float64)
        if values.ndim != 3 or min(values.shape) < 2:
            raise GeometryError(f"grid values must have shape (n0, n1, n2) with every n >= 2, "
                                f"got {values.shape}")
        if not np.isfinite(values).all():
            raise GeometryError("grid values contain NaN or inf")
        if origin.shape != (3,) or not np.isfinite(origin).all():
            raise GeometryError(f"grid origin must be 3 finite numbers, got {self.origin!r}")
        voxel = float(self.voxel_m)
        if not (math.isfinite(voxel) and voxel > 0):
            raise GeometryError(f"voxel size must be a positive number of metres, got {voxel}")
        values.setflags(write=False)
        origin.setflags(write=False)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "voxel_m", voxel)

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def from_mesh(cls, mesh: TriangleMesh, voxel_m: float = 0.002,
                  padding_m: float = 0.05) -> SignedDistanceGrid:
        """Sample the signed distance to ``mesh`` over its bounding box grown by ``padding_m``.

        The mesh should be closed (watertight or a closed triangle soup); small holes are
        tolerated (see the module docstring). Orientation of the faces does not matter.

        :raises GeometryError: if the mesh has no area, a parameter is out of range or the grid
            would exceed :data:`MAX_NODES` nodes.
        """
        if not (math.isfinite(voxel_m) and voxel_m > 0):
            raise GeometryError(f"voxel_m must be a positive number of metres, got {voxel_m}")
        if not (math.isfinite(padding_m) and padding_m >= 0):
            raise GeometryError(f"padding_m must be a non-negative number of metres, got "
                                f"{padding_m}")
        tri = mesh.triangles
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        # Zero-area faces carry no surface: their edges belong to their neighbours too.
        tri = np.ascontiguousarray(tri[np.linalg.norm(cross, axis=1) > 0])
        if len(tri) == 0:
            raise GeometryError("cannot build a signed-distance grid of a mesh with no area")
        lo, hi = mesh.bounds()
        origin = lo - padding_m
        shape = tuple(int(n) for n in np.ceil((hi - lo + 2 * padding_m) / voxel_m - 1e-9) + 1)
        shape = tuple(max(n, 2) for n in shape)
        nodes = shape[0] * shape[1] * shape[2]
        if nodes > MAX_NODES:
            raise GeometryError(
                f"a {voxel_m} m grid over {np.round(hi - lo + 2 * padding_m, 4).tolist()} m "
                f"needs {nodes} nodes, more than {MAX_NODES}; use a larger voxel_m")
        values = _signed_distances(tri, origin, voxel_m, shape)
        return cls(values, origin, voxel_m, grid_cache_key(mesh, voxel_m, padding_m))

    # -- geometry -----------------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.values.shape

    def bounds(self) -> np.ndarray:
        """(2, 3) first and last node positions in metres."""
        return np.stack([self.origin, self.origin + self.voxel_m * (np.array(self.shape) - 1)])

    def node_coordinates(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The node positions along x, y and z in metres (1-D arrays of n0, n1, n2)."""
        return tuple(self.origin[a] + self.voxel_m * np.arange(n)
                     for a, n in enumerate(self.shape))

    def lipschitz(self) -> float:
        """A Lipschitz constant of :meth:`query` (metres per metre): the largest node-to-node
        slope along each axis (at least 1), combined as a Euclidean norm. For an exact signed
        distance it is √3; code that bounds the distance over a ball uses it."""
        slopes = [max(1.0, float(np.abs(np.diff(self.values, axis=a)).max()) / self.voxel_m)
                  for a in range(3)]
        return math.sqrt(sum(s * s for s in slopes))

    def query(self, points: np.ndarray) -> np.ndarray:
        """Signed distance in metres at (..., 3) points (same frame as the grid), shape (...).

        Trilinear inside the grid; outside, the value at the nearest point of the grid box plus
        the distance to the box (positive, at least the padding the grid was built with).

        :raises GeometryError: on a wrong shape or NaN/inf.
        """
        p = _as_points(points)
        flat = np.ascontiguousarray(p.reshape(-1, 3))
        out = np.empty(len(flat))
        _query(self.values, self.origin, self.voxel_m, flat, out)
        return out.reshape(p.shape[:-1])

    def gradient(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) gradient of :meth:`query` by central differences half a voxel wide: the
        direction away from the surface (length about 1 away from the surface and the medial
        axis). Same frame as the grid.

        :raises GeometryError: on a wrong shape or NaN/inf.
        """
        p = _as_points(points)
        eps = self.voxel_m / 2
        steps = np.eye(3) * eps
        plus = self.query(p[..., None, :] + steps)
        minus = self.query(p[..., None, :] - steps)
        return (plus - minus) / (2 * eps)

    # -- files --------------------------------------------------------------------------------

    def save(self, path: str | Path) -> None:
        """Write the grid to an ``.npz`` file (no pickled objects)."""
        np.savez_compressed(Path(path), values=self.values, origin=self.origin,
                            voxel_m=np.float64(self.voxel_m), key=np.str_(self.key),
                            format_version=np.int64(_FORMAT_VERSION))

    @classmethod
    def load(cls, path: str | Path) -> SignedDistanceGrid:
        """Read a grid written by :meth:`save`.

        :raises MeshFormatError: if the file is missing, not an npz of this format or holds
            inconsistent arrays.
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except Exception as exc:
            # A truncated or damaged npz fails inside zipfile, zlib or numpy's header parser
            # with almost any exception type (BadZipFile, zlib.error, EOFError, KeyError,
            # TokenError …); every one means "not a readable grid".
            raise MeshFormatError(f"cannot read signed-distance grid {path}: "
                                  f"{describe_exception(exc)}") from exc
        missing = {"values", "origin", "voxel_m", "key", "format_version"} - set(arrays)
        if missing:
            raise MeshFormatError(f"signed-distance grid {path} lacks {sorted(missing)}")
        if int(arrays["format_version"]) != _FORMAT_VERSION:
            raise MeshFormatError(f"signed-distance grid {path} has format version "
                                  f"{int(arrays['format_version'])}, expected {_FORMAT_VERSION}")
        try:
            return cls(arrays["values"], arrays["origin"], float(arrays["voxel_m"]),
                       str(arrays["key"]))
        except GeometryError as exc:
            raise MeshFormatError(f"signed-distance grid {path} is inconsistent: {exc}") from exc


def _signed_distances(tri: np.ndarray, origin: np.ndarray, h: float,
                      shape: tuple[int, int, int]) -> np.ndarray:
    """(n0, n1, n2) float32 signed distances of the nodes to the triangles (F, 3, 3)."""
    from scipy.ndimage import distance_transform_edt

    band = BAND_VOXELS * h
    dist2 = np.full(shape, np.inf)
    tri_id = np.full(shape, -1, dtype=np.int32)
    _band_distances(tri, origin, h, dist2, tri_id, band)
    seeds = dist2 <= h * h
    # Every surface point has a node within √3/2 voxel, so the band always holds seeds.
    seed_index = distance_transform_edt(~seeds, return_distances=False, return_indices=True)
    _far_distances(tri, origin, h, dist2, tri_id, seed_index.astype(np.int32), band)
    for forward in (True, False):
        _sweep_distances(tri, origin, h, dist2, tri_id, band, forward)

    g = np.ascontiguousarray((tri - origin) / h)
    n = shape[0] * shape[1] * shape[2]
    inside_votes = np.zeros(n, dtype=np.int8)
    valid_votes = np.zeros(n, dtype=np.int8)
    raw_votes = np.zeros(n, dtype=np.int8)
    shape_arr = np.array(shape, dtype=np.int64)
    for a, b, c in ((2, 0, 1), (0, 1, 2), (1, 2, 0)):
        _column_votes(g, a, b, c, shape_arr, inside_votes, valid_votes, raw_votes)
    # A node that no axis can judge (every column through it crossed a hole) falls back to the
    # majority of the raw parities.
    inside = np.where(valid_votes > 0, 2 * inside_votes >= valid_votes, raw_votes >= 2)
    dist = np.sqrt(dist2)
    return np.where(inside.reshape(shape), -dist, dist).astype(np.float32)


# --------------------------------------------------------------------------------------------
# On-disk cache


def sdf_cache_dir() -> Path:
    """Where signed-distance grids are cached: ``$PTPNET_CACHE_DIR/sdf``, else
    ``~/.cache/ptpnet/sdf``."""
    root = os.environ.get("PTPNET_CACHE_DIR")
    base = Path(root) if root else Path.home() / ".cache" / "ptpnet"
    return base / "sdf"


def cached_grid(mesh: TriangleMesh, voxel_m: float, cache_dir: str | Path | None = None,
                padding_m: float = CACHE_PADDING_M) -> SignedDistanceGrid:
    """The ``SignedDistanceGrid`` of ``mesh`` at ``voxel_m``, loaded from the cache when a grid
    of the same mesh and settings was built before (:func:`grid_cache_key`), else built and
    saved there (building takes seconds; loading milliseconds).

    :param cache_dir: cache folder (default :func:`sdf_cache_dir`).
    :raises GeometryError: if the grid cannot be built (see :meth:`SignedDistanceGrid.from_mesh`).
    """
    key = grid_cache_key(mesh, voxel_m, padding_m)
    cache_dir = sdf_cache_dir() if cache_dir is None else Path(cache_dir)
    path = cache_dir / f"{key[:40]}.npz"
    if path.is_file():
        try:
            grid = SignedDistanceGrid.load(path)
            if grid.key == key:
                return grid
        except MeshFormatError:
            pass  # a truncated or stale cache entry: rebuild it
    grid = SignedDistanceGrid.from_mesh(mesh, voxel_m=voxel_m, padding_m=padding_m)
    cache_dir.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f"{path.stem}.{os.getpid()}.partial.npz")
    grid.save(partial)
    os.replace(partial, path)  # atomic, so a concurrent reader never sees half a file
    return grid
