"""Simulated RGB-D camera: a shoe (and optional distractor boxes and cylinders) on a textured
table, rendered to colour, grayscale, depth and a shoe mask, with the D435 depth model applied.

Frames: W is the table frame (table top is the plane z = 0, z up, the table centred on the
origin); each object has its own frame mapped to W by ``T_W_<object>``; the camera is the
optical frame of ``camera.py`` (x right, y down, z forward), placed by ``T_camera_W``.

Geometry is exact at pixel centres: the table is intersected analytically per pixel
(ray–plane), meshes by a z-buffer rasteriser whose per-pixel depth is the exact intersection of
the pixel-centre ray with the triangle's plane, so a noise-free depth pixel back-projects onto
the surface. Shading is flat (per-face normals): Lambert plus Blinn–Phong specular under one
directional light and ambient light; no shadows.

For many views of one scene build a ``SceneRenderer`` once (it precomputes the table texture and
the per-face albedos) and call its ``render``; ``render()`` is the one-shot convenience.
"""

from __future__ import annotations

import itertools
import math
import threading
from dataclasses import dataclass, field

import numba
import numpy as np

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.depth_model import DepthNoiseModel
from ptpnet_core.errors import GeometryError, RenderError
from ptpnet_core.materials import (
    Material,
    TableMaterial,
    distractor_material,
    shoe_material,
    table_material,
)
from ptpnet_core.mesh import TriangleMesh
from ptpnet_core.se3 import invert, is_rotation, make_transform, rot_z
from ptpnet_core.shoe import Shoe

# Triangles with a corner closer than this to the camera plane are dropped rather than clipped:
# every scene we render keeps the camera well away from the objects.
NEAR_PLANE_M = 0.01

# Fast-math for the shading kernels, minus the flags that assume no inf or NaN: infinity marks
# "nothing hit" in the depth buffers.
_FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}


def _check_transform(T: np.ndarray, what: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise GeometryError(f"{what} must be a finite 4x4 transform, got shape {T.shape}")
    if not is_rotation(T[:3, :3], tol=1e-6) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise GeometryError(f"{what} is not a rigid transform (rotation not orthonormal with "
                            "det +1, or last row not [0, 0, 0, 1])")
    return T


@dataclass(frozen=True)
class Lighting:
    """One directional light plus ambient light.

    :param direction: (3,) unit vector in W from the surface towards the light.
    :param ambient: ambient intensity (fraction of albedo lit everywhere), >= 0.
    :param diffuse: directional intensity, >= 0.
    :param rgb: light colour multiplier, 3 values in [0, 1.5].
    """

    direction: tuple[float, float, float] = (0.3, -0.4, 0.866)
    ambient: float = 0.35
    diffuse: float = 0.7
    rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        d = np.asarray(self.direction, dtype=np.float64)
        if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) < 1e-9:
            raise RenderError(f"light direction must be a non-zero 3-vector, got "
                              f"{self.direction!r}")
        object.__setattr__(self, "direction", tuple(d / np.linalg.norm(d)))
        if not (self.ambient >= 0 and self.diffuse >= 0):
            raise RenderError(f"light intensities must be >= 0, got ambient={self.ambient}, "
                              f"diffuse={self.diffuse}")
        rgb = tuple(float(c) for c in self.rgb)
        if len(rgb) != 3 or not all(0 <= c <= 1.5 for c in rgb):
            raise RenderError(f"light rgb must be 3 values in [0, 1.5], got {self.rgb!r}")
        object.__setattr__(self, "rgb", rgb)

    @classmethod
    def random(cls, rng: np.random.Generator) -> Lighting:
        """A light 30–80° above the table from any azimuth, with seeded intensity and warmth."""
        elevation = rng.uniform(np.radians(30), np.radians(80))
        azimuth = rng.uniform(-np.pi, np.pi)
        direction = (np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                     np.sin(elevation))
        warmth = rng.uniform(-0.08, 0.08)
        return cls(direction=direction, ambient=float(rng.uniform(0.25, 0.45)),
                   diffuse=float(rng.uniform(0.5, 0.85)),
                   rgb=(1.0 + warmth, 1.0, 1.0 - warmth))

    def rotated(self, R_new_old: np.ndarray) -> Lighting:
        """The same light expressed in another frame (``R_new_old`` maps old to new)."""
        return Lighting(tuple(np.asarray(R_new_old) @ np.asarray(self.direction)),
                        self.ambient, self.diffuse, self.rgb)


@dataclass(frozen=True, eq=False)
class Distractor:
    """A non-shoe closed mesh on the table.

    :param mesh: surface in the object's own frame, metres.
    :param T_W_object: (4, 4) pose of the object in W.
    :param material: its appearance.
    """

    mesh: TriangleMesh
    T_W_object: np.ndarray
    material: Material

    def __post_init__(self) -> None:
        object.__setattr__(self, "T_W_object", _check_transform(self.T_W_object, "T_W_object"))


@dataclass(frozen=True, eq=False)
class Scene:
    """What the simulated camera sees.

    :param shoe: the shoe, its mesh in S.
    :param T_W_shoe: (4, 4) pose of S in W (upright on the table: a yaw and an x, y).
    :param material: the shoe's appearance.
    :param table: the table top's appearance.
    :param lighting: the light.
    :param distractors: other objects on the table.
    :param table_size_m: (x, y) size of the table top centred on W's origin, metres; beyond it
        rays see the background (no depth).
    :param table_resolution_m: texel size of the table texture, metres.
    :param background_rgb: colour of whatever lies beyond the table, RGB in [0, 1].
    """

    shoe: Shoe
    T_W_shoe: np.ndarray
    material: Material
    table: TableMaterial
    lighting: Lighting = field(default_factory=Lighting)
    distractors: tuple[Distractor, ...] = ()
    table_size_m: tuple[float, float] = (1.6, 1.2)
    table_resolution_m: float = 0.0015
    background_rgb: tuple[float, float, float] = (0.16, 0.16, 0.18)

    def __post_init__(self) -> None:
        object.__setattr__(self, "T_W_shoe", _check_transform(self.T_W_shoe, "T_W_shoe"))
        object.__setattr__(self, "distractors", tuple(self.distractors))
        if len(self.table_size_m) != 2 or min(self.table_size_m) <= 0:
            raise RenderError(f"table_size_m must be two positive lengths, got "
                              f"{self.table_size_m!r}")
        if not 1e-4 <= self.table_resolution_m <= 0.05:
            raise RenderError(f"table_resolution_m must be in [1e-4, 0.05] m, got "
                              f"{self.table_resolution_m!r}")


@dataclass(frozen=True, eq=False)
class Frame:
    """One rendered RGB-D frame.

    :param color: (H, W, 3) uint8 rgb8.
    :param gray: (H, W) uint8 luma (0.299 R + 0.587 G + 0.114 B).
    :param depth_m: (H, W) float32 metres with the D435 model applied (the clean depth when
        rendered without a noise model), 0 = no reading.
    :param depth_clean_m: (H, W) float32 exact depth along the optical axis, 0 = nothing hit.
    :param mask: (H, W) bool, True exactly where the nearest surface is the shoe.
    :param cos_incidence: (H, W) float32 |cos| of the angle between ray and surface normal.
    :param T_camera_shoe: (4, 4) pose of S in the camera frame.
    :param T_camera_W: (4, 4) pose of W in the camera frame.
    :param camera: the intrinsics.
    """

    color: np.ndarray
    gray: np.ndarray
    depth_m: np.ndarray
    depth_clean_m: np.ndarray
    mask: np.ndarray
    cos_incidence: np.ndarray
    T_camera_shoe: np.ndarray
    T_camera_W: np.ndarray
    camera: PinholeCamera


class SceneRenderer:
    """Renders one scene through one camera from any number of poses.

    Construction precomputes everything that does not depend on the view (table texture, face
    albedos, concatenated mesh arrays); each ``render`` call transforms the vertices, rasterises
    and shades.
    """

    def __init__(self, scene: Scene, camera: PinholeCamera, threads: int = 1) -> None:
        """:param threads: threads shading each view. More than one pays only on idle cores
            (the shading pass splits into row bands; rasterising and noise stay serial).
        :raises RenderError: for an empty mesh or ``threads`` < 1.
        """
        if threads < 1:
            raise RenderError(f"threads must be >= 1, got {threads}")
        self.scene = scene
        self.camera = camera
        self.threads = int(threads)
        meshes = [scene.shoe.mesh] + [d.mesh for d in scene.distractors]
        materials = [scene.material] + [d.material for d in scene.distractors]
        self._object_poses = [scene.T_W_shoe] + [d.T_W_object for d in scene.distractors]
        self._vertex_ranges = []
        faces, albedo, face_object, cull = [], [], [], []
        offset = 0
        for index, (mesh, material) in enumerate(zip(meshes, materials, strict=True)):
            if len(mesh.faces) == 0:
                raise RenderError(f"object {index} of the scene has an empty mesh")
            self._vertex_ranges.append((offset, offset + len(mesh.vertices)))
            faces.append(mesh.faces + offset)
            albedo.append(material.face_albedo(mesh))
            face_object.append(np.full(len(mesh.faces), index, dtype=np.int32))
            # Back faces of a closed, outward-oriented surface are always hidden, so they are
            # skipped; an open scan keeps them (its inside may show through a gap).
            cull.append(np.full(len(mesh.faces), mesh.is_watertight()))
            offset += len(mesh.vertices)
        self._vertices_object = np.concatenate([m.vertices for m in meshes])
        self._faces = np.ascontiguousarray(np.concatenate(faces), dtype=np.int64)
        self._face_albedo = np.ascontiguousarray(np.concatenate(albedo), dtype=np.float32)
        self._face_object = np.concatenate(face_object)
        self._face_cull = np.concatenate(cull)
        self._object_specular = np.array([m.specular for m in materials], dtype=np.float64)
        self._object_shininess = np.array([m.shininess for m in materials], dtype=np.float64)
        self._object_cutoff = _specular_cutoff(self._object_shininess)
        self._texture = scene.table.texture(scene.table_size_m, scene.table_resolution_m)
        self._table_params = np.array([scene.table_size_m[0] / 2, scene.table_size_m[1] / 2,
                                       scene.table_resolution_m, scene.table.specular,
                                       scene.table.shininess,
                                       float(_specular_cutoff(scene.table.shininess))],
                                      dtype=np.float64)
        self._background = np.asarray(scene.background_rgb, dtype=np.float64)

    def render(self, T_camera_W: np.ndarray, rng: np.random.Generator,
               noise: DepthNoiseModel | None = None, T_W_shoe: np.ndarray | None = None,
               lighting: Lighting | None = None) -> Frame:
        """Render the scene seen from ``T_camera_W``.

        :param T_camera_W: (4, 4) pose of W in the camera frame; the camera must be above the
            table plane.
        :param rng: source of the depth noise (unused without ``noise``).
        :param noise: the depth model to apply, or None for ``depth_m`` = the clean depth.
        :param T_W_shoe: override of the scene's shoe pose for this view (cheap: vertices are
            transformed per view anyway).
        :param lighting: override of the scene's lighting for this view.
        :raises GeometryError: if a pose is not a rigid 4×4 transform.
        :raises RenderError: if the camera is not above the table.
        """
        T_camera_W = _check_transform(T_camera_W, "T_camera_W")
        poses = list(self._object_poses)
        if T_W_shoe is not None:
            poses[0] = _check_transform(T_W_shoe, "T_W_shoe")
        T_W_camera = invert(T_camera_W)
        if T_W_camera[2, 3] <= 0:
            raise RenderError(f"the camera is at height {T_W_camera[2, 3]:.3f} m; it must be "
                              "above the table plane z = 0")
        lighting = lighting or self.scene.lighting
        cam = self.camera
        height, width = cam.height, cam.width

        vertices_cam = np.empty_like(self._vertices_object)
        for (start, stop), T_W_obj in zip(self._vertex_ranges, poses, strict=True):
            T = T_camera_W @ T_W_obj
            np.matmul(self._vertices_object[start:stop], T[:3, :3].T, out=vertices_cam[start:stop])
            vertices_cam[start:stop] += T[:3, 3]

        zbuf = np.full((height, width), np.inf)
        fbuf = np.full((height, width), -1, dtype=np.int32)
        normals_cam = np.zeros((len(self._faces), 3))
        _rasterise(vertices_cam, self._faces, self._face_cull, cam.fx, cam.fy, cam.cx, cam.cy,
                   NEAR_PLANE_M, zbuf, fbuf, normals_cam)

        color = np.empty((height, width, 3), dtype=np.uint8)
        gray = np.empty((height, width), dtype=np.uint8)
        depth = np.empty((height, width), dtype=np.float32)
        cosi = np.empty((height, width), dtype=np.float32)
        mask = np.empty((height, width), dtype=np.bool_)
        R_cW = T_camera_W[:3, :3]
        light = np.concatenate([R_cW @ np.asarray(lighting.direction),
                                [lighting.ambient, lighting.diffuse], lighting.rgb])
        args = (zbuf, fbuf, normals_cam, self._face_albedo, self._face_object,
                self._object_specular, self._object_shininess, self._object_cutoff,
                cam.fx, cam.fy, cam.cx, cam.cy,
                np.ascontiguousarray(R_cW[:, 2]), float(R_cW[:, 2] @ T_camera_W[:3, 3]),
                np.ascontiguousarray(T_W_camera[:3, :3]),
                np.ascontiguousarray(T_W_camera[:3, 3]), self._table_params, self._texture,
                light, self._background, color, gray, depth, cosi, mask)
        _in_row_bands(_composite, args, height, self.threads)
        depth_noisy = depth if noise is None else noise.apply(depth, cosi, rng)
        return Frame(color=color, gray=gray, depth_m=depth_noisy, depth_clean_m=depth, mask=mask,
                     cos_incidence=cosi, T_camera_shoe=T_camera_W @ poses[0],
                     T_camera_W=T_camera_W, camera=cam)


def _in_row_bands(kernel, args: tuple, height: int, threads: int) -> None:
    """Run ``kernel(*args, row_start, row_stop)`` over ``height`` rows split into ``threads``
    bands. The kernels release the GIL, so the bands run concurrently; the threads live only
    for this call (nothing persists to break a later fork, unlike a pool)."""
    if threads <= 1:
        kernel(*args, 0, height)
        return
    bands = list(itertools.pairwise(int(b) for b in np.linspace(0, height, threads + 1)))
    workers = [threading.Thread(target=kernel, args=(*args, a, b)) for a, b in bands[1:]]
    for worker in workers:
        worker.start()
    kernel(*args, *bands[0])
    for worker in workers:
        worker.join()


def render(scene: Scene, camera: PinholeCamera, T_camera_W: np.ndarray,
           rng: np.random.Generator, noise: DepthNoiseModel | None = None) -> Frame:
    """Render one view of ``scene`` (see ``SceneRenderer.render``; build a ``SceneRenderer``
    instead when rendering many views of one scene)."""
    return SceneRenderer(scene, camera).render(T_camera_W, rng, noise)


def _specular_cutoff(shininess: np.ndarray | float) -> np.ndarray:
    """n·h below which nh**shininess < 1e-3 (the highlight is invisible in 8-bit colour)."""
    return np.power(1e-3, 1.0 / np.asarray(shininess, dtype=np.float64))


@numba.njit(cache=True, nogil=True)
def _rasterise(vertices, faces, cull, fx, fy, cx, cy, near, zbuf, fbuf, normals):
    """Z-buffer every face into ``zbuf`` (depth, metres) and ``fbuf`` (face index); writes each
    drawn face's unit camera-frame normal into ``normals``. Coverage is tested at pixel centres
    with inclusive edges (a pixel on a shared edge goes to the nearer face, never to neither)."""
    height, width = zbuf.shape
    for f in range(faces.shape[0]):
        ia, ib, ic = faces[f, 0], faces[f, 1], faces[f, 2]
        xa, ya, za = vertices[ia, 0], vertices[ia, 1], vertices[ia, 2]
        xb, yb, zb = vertices[ib, 0], vertices[ib, 1], vertices[ib, 2]
        xc, yc, zc = vertices[ic, 0], vertices[ic, 1], vertices[ic, 2]
        if za < near or zb < near or zc < near:
            continue
        # Plane of the face: n · p = k, with n the (unnormalised) right-hand normal.
        e1x, e1y, e1z = xb - xa, yb - ya, zb - za
        e2x, e2y, e2z = xc - xa, yc - ya, zc - za
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        k = nx * xa + ny * ya + nz * za
        if k == 0.0 or (cull[f] and k >= 0.0):
            # k >= 0: the outward normal points away from the camera (a back face), or the
            # plane passes through the camera (the face is seen edge-on).
            continue
        ua, va = fx * xa / za + cx, fy * ya / za + cy
        ub, vb = fx * xb / zb + cx, fy * yb / zb + cy
        uc, vc = fx * xc / zc + cx, fy * yc / zc + cy
        area = (ub - ua) * (vc - va) - (vb - va) * (uc - ua)
        if area == 0.0:
            continue
        c0 = max(0, math.ceil(min(ua, ub, uc)))
        c1 = min(width - 1, math.floor(max(ua, ub, uc)))
        r0 = max(0, math.ceil(min(va, vb, vc)))
        r1 = min(height - 1, math.floor(max(va, vb, vc)))
        if c0 > c1 or r0 > r1:
            continue
        sign = 1.0 if area > 0 else -1.0
        zmin, zmax = min(za, zb, zc), max(za, zb, zc)
        drawn = False
        for r in range(r0, r1 + 1):
            dy = (r - cy) / fy
            for c in range(c0, c1 + 1):
                w0 = sign * ((uc - ub) * (r - vb) - (vc - vb) * (c - ub))
                w1 = sign * ((ua - uc) * (r - vc) - (va - vc) * (c - uc))
                w2 = sign * ((ub - ua) * (r - va) - (vb - va) * (c - ua))
                if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                    continue
                dx = (c - cx) / fx
                # Exact depth of the pixel-centre ray (dx, dy, 1) on the face's plane, clamped
                # against round-off where the ray grazes the plane.
                z = k / (nx * dx + ny * dy + nz)
                z = min(max(z, zmin), zmax)
                if z < zbuf[r, c]:
                    zbuf[r, c] = z
                    fbuf[r, c] = f
                    drawn = True
        if drawn:
            norm = math.sqrt(nx * nx + ny * ny + nz * nz)
            normals[f, 0] = nx / norm
            normals[f, 1] = ny / norm
            normals[f, 2] = nz / norm


@numba.njit(cache=True, nogil=True, fastmath=_FASTMATH)
def _shade(albedo_r, albedo_g, albedo_b, nx, ny, nz, vx, vy, vz, light, specular, shininess,
           spec_cutoff):
    """Lambert + Blinn–Phong for unit normal n facing the viewer and unit view vector v (surface
    to camera); returns display RGB (unclipped, 0..~1). The specular power is only evaluated
    where n·h exceeds ``spec_cutoff`` (below it the highlight is under 1e-3): pow is the most
    expensive operation per pixel."""
    lx, ly, lz = light[0], light[1], light[2]
    ambient, diffuse = light[3], light[4]
    lam = max(0.0, nx * lx + ny * ly + nz * lz)
    spec = 0.0
    if specular > 0.0 and lam > 0.0:
        hx, hy, hz = lx + vx, ly + vy, lz + vz
        hn = math.sqrt(hx * hx + hy * hy + hz * hz)
        if hn > 0.0:
            nh = (nx * hx + ny * hy + nz * hz) / hn
            if nh > spec_cutoff:
                spec = specular * diffuse * nh ** shininess
    shade = ambient + diffuse * lam
    return ((albedo_r * shade + spec) * light[5], (albedo_g * shade + spec) * light[6],
            (albedo_b * shade + spec) * light[7])


@numba.njit(cache=True, nogil=True, fastmath=_FASTMATH)
def _composite(zbuf, fbuf, normals, face_albedo, face_object, obj_specular, obj_shininess,
               obj_cutoff, fx, fy, cx, cy, table_n, table_k, R_Wc, t_Wc, table_params, texture,
               light, background, color, gray, depth, cosi, mask, row_start, row_stop):
    """Per pixel of rows [row_start, row_stop): intersect the table plane analytically, keep the
    nearer of table and mesh, shade it and write colour, luma, depth, |cos incidence| and the
    shoe mask. Rows are independent, so bands of rows may run in parallel threads."""
    width = zbuf.shape[1]
    half_x, half_y, res = table_params[0], table_params[1], table_params[2]
    table_spec, table_shin, table_cutoff = table_params[3], table_params[4], table_params[5]
    inv_res = 1.0 / res
    inv_255 = 1.0 / 255.0
    tex_rows, tex_cols = texture.shape[0], texture.shape[1]
    for r in range(row_start, row_stop):
        dy = (r - cy) / fy
        for c in range(width):
            dx = (c - cx) / fx
            inv_len = 1.0 / math.sqrt(dx * dx + dy * dy + 1.0)
            vx, vy, vz = -dx * inv_len, -dy * inv_len, -inv_len
            # Table: the plane n · p = k (n its up normal in the camera frame) meets the ray
            # z · (dx, dy, 1) at z = k / (n · d), in front of the camera only if n · d < 0.
            z_table = np.inf
            xw = yw = 0.0
            denom = table_n[0] * dx + table_n[1] * dy + table_n[2]
            if denom < 0.0:
                zt = table_k / denom
                px, py = zt * dx, zt * dy
                xw = R_Wc[0, 0] * px + R_Wc[0, 1] * py + R_Wc[0, 2] * zt + t_Wc[0]
                yw = R_Wc[1, 0] * px + R_Wc[1, 1] * py + R_Wc[1, 2] * zt + t_Wc[1]
                if zt > 0.0 and abs(xw) <= half_x and abs(yw) <= half_y:
                    z_table = zt
            z_mesh = zbuf[r, c]
            if z_mesh < z_table:
                f = fbuf[r, c]
                nx, ny, nz = normals[f, 0], normals[f, 1], normals[f, 2]
                cos_nv = nx * vx + ny * vy + nz * vz
                if cos_nv < 0.0:
                    # An inside (back) face of an open mesh: shade the side we see.
                    nx, ny, nz, cos_nv = -nx, -ny, -nz, -cos_nv
                obj = face_object[f]
                red, green, blue = _shade(face_albedo[f, 0], face_albedo[f, 1], face_albedo[f, 2],
                                          nx, ny, nz, vx, vy, vz, light, obj_specular[obj],
                                          obj_shininess[obj], obj_cutoff[obj])
                depth[r, c] = z_mesh
                cosi[r, c] = cos_nv
                mask[r, c] = obj == 0
            elif z_table < np.inf:
                row = min(tex_rows - 1, int((yw + half_y) * inv_res))
                col = min(tex_cols - 1, int((xw + half_x) * inv_res))
                nx, ny, nz = table_n[0], table_n[1], table_n[2]
                cos_nv = nx * vx + ny * vy + nz * vz
                red, green, blue = _shade(texture[row, col, 0] * inv_255,
                                          texture[row, col, 1] * inv_255,
                                          texture[row, col, 2] * inv_255,
                                          nx, ny, nz, vx, vy, vz, light, table_spec, table_shin,
                                          table_cutoff)
                depth[r, c] = z_table
                cosi[r, c] = cos_nv
                mask[r, c] = False
            else:
                red, green, blue = background[0], background[1], background[2]
                depth[r, c] = 0.0
                cosi[r, c] = 0.0
                mask[r, c] = False
            red = min(255.0, max(0.0, red * 255.0))
            green = min(255.0, max(0.0, green * 255.0))
            blue = min(255.0, max(0.0, blue * 255.0))
            color[r, c, 0] = np.uint8(red + 0.5)
            color[r, c, 1] = np.uint8(green + 0.5)
            color[r, c, 2] = np.uint8(blue + 0.5)
            gray[r, c] = np.uint8(0.299 * red + 0.587 * green + 0.114 * blue + 0.5)


def look_at(eye_W: np.ndarray, target_W: np.ndarray,
            up_W: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) ``T_camera_W`` of an optical-frame camera at ``eye_W`` whose optical axis passes
    through ``target_W``, image "up" (−y) towards ``up_W``.

    :raises GeometryError: if eye and target coincide or the axis is parallel to ``up_W``.
    """
    eye = np.asarray(eye_W, dtype=np.float64)
    target = np.asarray(target_W, dtype=np.float64)
    up = np.asarray(up_W, dtype=np.float64)
    forward = target - eye
    norm = np.linalg.norm(forward)
    if norm < 1e-9:
        raise GeometryError(f"camera eye {eye} and target {target} coincide")
    z = forward / norm
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise GeometryError(f"optical axis {z} is parallel to the up vector {up}")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R_W_camera = np.stack([x, y, z], axis=1)
    return invert(make_transform(R_W_camera, eye))


def orbit_camera(target_W: np.ndarray, distance_m: float, elevation: float,
                 azimuth: float) -> np.ndarray:
    """(4, 4) ``T_camera_W`` of a camera ``distance_m`` from ``target_W`` at ``elevation``
    (radians above the table plane) and ``azimuth`` (radians about W's z from +x), looking at
    the target.

    :raises RenderError: for a non-positive distance or an elevation outside (0, 90°).
    """
    if not distance_m > 0:
        raise RenderError(f"camera distance must be > 0 m, got {distance_m!r}")
    if not 0 < elevation < np.pi / 2:
        raise RenderError(f"camera elevation must be in (0, 90) degrees, got "
                          f"{np.degrees(elevation):.3f}")
    target = np.asarray(target_W, dtype=np.float64)
    offset = distance_m * np.array([np.cos(elevation) * np.cos(azimuth),
                                    np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    return look_at(target + offset, target)


def upright_pose(yaw: float, x: float = 0.0, y: float = 0.0) -> np.ndarray:
    """(4, 4) ``T_W_shoe`` of a shoe standing on the table at (x, y) metres, turned by ``yaw``
    radians about the table normal."""
    return make_transform(rot_z(yaw), [x, y, 0.0])


def box_mesh(size_m: tuple[float, float, float]) -> TriangleMesh:
    """A closed box ``size_m = (x, y, z)`` metres, its frame on the centre of its bottom face."""
    sx, sy, sz = (float(s) for s in size_m)
    if min(sx, sy, sz) <= 0:
        raise GeometryError(f"box size must be positive, got {size_m!r}")
    corners = np.array([[i * sx - sx / 2, j * sy - sy / 2, k * sz]
                        for k in (0, 1) for j in (0, 1) for i in (0, 1)])
    # Vertex index = i + 2j + 4k; each quad listed counter-clockwise seen from outside.
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    faces = [(a, b, c) for a, b, c, _ in quads] + [(a, c, d) for a, _, c, d in quads]
    return TriangleMesh(corners, np.array(faces))


def cylinder_mesh(radius_m: float, height_m: float, segments: int = 32) -> TriangleMesh:
    """A closed upright cylinder, its frame on the centre of its bottom disc."""
    if radius_m <= 0 or height_m <= 0 or segments < 3:
        raise GeometryError(f"cylinder needs radius > 0, height > 0 and >= 3 segments, got "
                            f"{radius_m}, {height_m}, {segments}")
    angles = 2 * np.pi * np.arange(segments) / segments
    ring = np.stack([radius_m * np.cos(angles), radius_m * np.sin(angles)], axis=1)
    vertices = np.concatenate([
        np.column_stack([ring, np.zeros(segments)]),
        np.column_stack([ring, np.full(segments, height_m)]),
        [[0.0, 0.0, 0.0], [0.0, 0.0, height_m]],
    ])
    i = np.arange(segments)
    j = (i + 1) % segments
    bottom_c, top_c = 2 * segments, 2 * segments + 1
    faces = np.concatenate([
        np.stack([i, j, j + segments], axis=1),
        np.stack([i, j + segments, i + segments], axis=1),
        np.stack([np.full(segments, bottom_c), j, i], axis=1),
        np.stack([np.full(segments, top_c), i + segments, j + segments], axis=1),
    ])
    return TriangleMesh(vertices, faces)


def random_distractors(rng: np.random.Generator, count: int, keep_out_xy: np.ndarray,
                       keep_out_radius_m: float, area_half_m: tuple[float, float] = (0.35, 0.3)
                       ) -> tuple[Distractor, ...]:
    """``count`` random boxes and cylinders standing on the table within ±``area_half_m`` of
    W's origin, none closer than ``keep_out_radius_m`` (plus its own size) to ``keep_out_xy``.

    :raises RenderError: if the area is too crowded to place them (after many tries).
    """
    keep_out = np.asarray(keep_out_xy, dtype=np.float64)
    placed: list[Distractor] = []
    tries = 0
    while len(placed) < count:
        tries += 1
        if tries > 200 * max(count, 1):
            raise RenderError(f"could not place {count} distractors outside "
                              f"{keep_out_radius_m} m of {keep_out} in ±{area_half_m} m")
        if rng.random() < 0.5:
            size = rng.uniform([0.03, 0.03, 0.02], [0.12, 0.12, 0.15])
            mesh, reach = box_mesh(tuple(size)), 0.5 * float(np.hypot(size[0], size[1]))
        else:
            radius, height = rng.uniform(0.02, 0.05), rng.uniform(0.03, 0.15)
            mesh, reach = cylinder_mesh(radius, height), radius
        xy = rng.uniform(-np.asarray(area_half_m), np.asarray(area_half_m))
        if np.linalg.norm(xy - keep_out) < keep_out_radius_m + reach:
            continue
        if any(np.linalg.norm(xy - d.T_W_object[:2, 3]) < reach + 0.05 for d in placed):
            continue
        pose = upright_pose(rng.uniform(-np.pi, np.pi), *xy)
        placed.append(Distractor(mesh, pose, distractor_material(rng)))
    return tuple(placed)


def random_scene(shoe: Shoe, rng: np.random.Generator, T_W_shoe: np.ndarray | None = None,
                 distractors: int = 0, table_kind: str | None = None) -> Scene:
    """A seeded scene: ``shoe`` with a family material, a random table top and light, and
    ``distractors`` random objects kept clear of the shoe.

    :param T_W_shoe: the shoe pose; default upright at the origin with a random yaw.
    """
    if T_W_shoe is None:
        T_W_shoe = upright_pose(rng.uniform(-np.pi, np.pi))
    T_W_shoe = _check_transform(T_W_shoe, "T_W_shoe")
    reach = 0.5 * float(np.linalg.norm(shoe.extent()[:2]))
    return Scene(
        shoe=shoe, T_W_shoe=T_W_shoe, material=shoe_material(shoe.family, rng),
        table=table_material(rng, table_kind), lighting=Lighting.random(rng),
        distractors=random_distractors(rng, distractors, T_W_shoe[:2, 3], reach + 0.02)
        if distractors else (),
    )
