"""Procedural materials: shoe uppers and soles by family, table tops (wood or cloth) and
distractor objects. All are seeded, so a scene renders the same way twice.

Colours are display RGB albedos in [0, 1]. A mesh material becomes one albedo per face
(``face_albedo``): the base or sole colour modulated by smooth 3-D noise evaluated at the face
centroid plus a little per-face grain, so the grayscale image carries texture, as real leather,
mesh fabric and rubber do. A table material becomes an RGB texture image over the table plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ptpnet_core.errors import ConfigError
from ptpnet_core.mesh import TriangleMesh

# Per-family palettes: (upper colours, sole colours), display RGB in [0, 1]. Leather families get
# browns, tans and blacks with leather-like soles; sneakers get bright uppers and white or gum
# soles; scans (untextured here) get the broad mix real athletic shoes show.
_BLACK = (0.08, 0.08, 0.09)
_DARK_BROWN = (0.27, 0.16, 0.09)
_BROWN = (0.45, 0.28, 0.15)
_TAN = (0.70, 0.52, 0.33)
_OXBLOOD = (0.36, 0.10, 0.10)
_NAVY = (0.12, 0.16, 0.32)
_NUDE = (0.85, 0.68, 0.57)
_RED = (0.75, 0.10, 0.12)
_WHITE = (0.90, 0.90, 0.88)
_GREY = (0.55, 0.56, 0.58)
_BLUE = (0.15, 0.40, 0.80)
_GREEN = (0.20, 0.60, 0.30)
_ORANGE = (0.95, 0.50, 0.10)
_YELLOW = (0.95, 0.85, 0.20)
_PINK = (0.90, 0.45, 0.65)
_GUM = (0.72, 0.50, 0.28)
_LEATHER_SOLE = (0.40, 0.26, 0.15)

PALETTES: dict[str, tuple[tuple[tuple[float, float, float], ...],
                          tuple[tuple[float, float, float], ...]]] = {
    "oxford": ((_BLACK, _DARK_BROWN, _BROWN, _TAN, _OXBLOOD),
               (_BLACK, _LEATHER_SOLE, _DARK_BROWN)),
    "loafer": ((_BLACK, _DARK_BROWN, _BROWN, _TAN, _NAVY), (_BLACK, _LEATHER_SOLE, _GUM)),
    "boot": ((_BLACK, _DARK_BROWN, _BROWN, _TAN, _GREY), (_BLACK, _GUM, _DARK_BROWN)),
    "pump": ((_BLACK, _NUDE, _RED, _NAVY, _OXBLOOD, _PINK), (_BLACK, _LEATHER_SOLE)),
    "high_heel": ((_BLACK, _NUDE, _RED, _PINK, _WHITE, _OXBLOOD), (_BLACK, _LEATHER_SOLE)),
    "sneaker": ((_WHITE, _BLUE, _RED, _GREEN, _ORANGE, _YELLOW, _BLACK, _GREY, _PINK),
                (_WHITE, _GUM, _BLACK, _GREY)),
    "scan": ((_WHITE, _BLACK, _BLUE, _RED, _GREY, _ORANGE, _GREEN, _YELLOW),
             (_WHITE, _BLACK, _GREY, _ORANGE)),
}

# Shininess per family: polished leather glints, fabric does not.
_SPECULAR = {"oxford": (0.25, 0.45), "loafer": (0.2, 0.4), "boot": (0.1, 0.3),
             "pump": (0.25, 0.5), "high_heel": (0.3, 0.55), "sneaker": (0.03, 0.12),
             "scan": (0.03, 0.15)}


@dataclass(frozen=True)
class Material:
    """Appearance of a closed mesh (shoe or distractor).

    :param base_rgb: albedo of the main surface (the upper), RGB in [0, 1].
    :param sole_rgb: albedo below ``sole_height_m`` (the sole), RGB in [0, 1].
    :param sole_height_m: faces whose centroid is below this height in the object frame (z up)
        take the sole colour; 0 = no sole band.
    :param texture_amplitude: relative albedo variation of the smooth noise, in [0, 1).
    :param texture_scale_m: wavelength of the smooth noise, metres.
    :param grain: relative per-face random albedo variation, in [0, 1).
    :param specular: Blinn–Phong specular weight, in [0, 1].
    :param shininess: Blinn–Phong exponent, >= 1.
    :param seed: seed of the noise field.
    :raises ConfigError: naming the field that is out of range.
    """

    base_rgb: tuple[float, float, float]
    sole_rgb: tuple[float, float, float]
    sole_height_m: float = 0.0
    texture_amplitude: float = 0.15
    texture_scale_m: float = 0.03
    grain: float = 0.05
    specular: float = 0.1
    shininess: float = 20.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("base_rgb", "sole_rgb"):
            rgb = tuple(float(c) for c in getattr(self, name))
            if len(rgb) != 3 or not all(0.0 <= c <= 1.0 for c in rgb):
                raise ConfigError(f"material {name} must be 3 values in [0, 1], "
                                  f"got {getattr(self, name)!r}")
            object.__setattr__(self, name, rgb)
        _check_range("sole_height_m", self.sole_height_m, 0.0, 1.0)
        _check_range("texture_amplitude", self.texture_amplitude, 0.0, 0.999)
        _check_range("texture_scale_m", self.texture_scale_m, 1e-4, 10.0)
        _check_range("grain", self.grain, 0.0, 0.999)
        _check_range("specular", self.specular, 0.0, 1.0)
        _check_range("shininess", self.shininess, 1.0, 1e4)

    def face_albedo(self, mesh: TriangleMesh) -> np.ndarray:
        """(F, 3) float32 albedo of every face of ``mesh`` (given in the object frame, z up)."""
        rng = np.random.default_rng(self.seed)
        centroids = mesh.triangles.mean(axis=1)
        base = np.where((centroids[:, 2] < self.sole_height_m)[:, None],
                        np.asarray(self.sole_rgb), np.asarray(self.base_rgb))
        smooth = smooth_noise(centroids, self.texture_scale_m, rng)
        grain = rng.uniform(-1.0, 1.0, len(centroids))
        factor = 1.0 + self.texture_amplitude * smooth + self.grain * grain
        return np.clip(base * factor[:, None], 0.0, 1.0).astype(np.float32)


@dataclass(frozen=True)
class TableMaterial:
    """Appearance of the table top: a seeded procedural texture.

    :param kind: ``wood`` (grain rings and streaks) or ``cloth`` (a woven check).
    :param base_rgb: mean albedo, RGB in [0, 1].
    :param contrast: relative albedo variation of the pattern, in [0, 1).
    :param scale_m: pattern wavelength (wood ring spacing, cloth weave period), metres.
    :param specular: Blinn–Phong specular weight, in [0, 1].
    :param shininess: Blinn–Phong exponent, >= 1.
    :param seed: seed of the pattern.
    """

    kind: str
    base_rgb: tuple[float, float, float]
    contrast: float = 0.3
    scale_m: float = 0.02
    specular: float = 0.05
    shininess: float = 10.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in TABLE_KINDS:
            raise ConfigError(f"table material kind must be one of {TABLE_KINDS}, "
                              f"got {self.kind!r}")
        rgb = tuple(float(c) for c in self.base_rgb)
        if len(rgb) != 3 or not all(0.0 <= c <= 1.0 for c in rgb):
            raise ConfigError(f"table base_rgb must be 3 values in [0, 1], got {self.base_rgb!r}")
        object.__setattr__(self, "base_rgb", rgb)
        _check_range("contrast", self.contrast, 0.0, 0.999)
        _check_range("scale_m", self.scale_m, 1e-4, 10.0)
        _check_range("specular", self.specular, 0.0, 1.0)
        _check_range("shininess", self.shininess, 1.0, 1e4)

    def texture(self, size_m: tuple[float, float], resolution_m: float) -> np.ndarray:
        """(rows, cols, 3) uint8 RGB texture covering a table ``size_m = (x, y)`` metres; texel
        (i, j) covers x ∈ [j, j+1)·res − x/2 and y ∈ [i, i+1)·res − y/2 (table frame, centred).

        :raises ConfigError: on a non-positive size or resolution.
        """
        if resolution_m <= 0 or min(size_m) <= 0:
            raise ConfigError(f"table texture needs a positive size and resolution, got "
                              f"{size_m} m at {resolution_m} m")
        rng = np.random.default_rng(self.seed)
        cols = max(1, int(np.ceil(size_m[0] / resolution_m)))
        rows = max(1, int(np.ceil(size_m[1] / resolution_m)))
        x = (np.arange(cols) + 0.5) * resolution_m - size_m[0] / 2
        y = (np.arange(rows) + 0.5) * resolution_m - size_m[1] / 2
        X, Y = np.meshgrid(x.astype(np.float32), y.astype(np.float32))
        if self.kind == "wood":
            pattern = _wood(X, Y, self.scale_m, rng)
        else:
            pattern = _cloth(X, Y, self.scale_m, rng)
        factor = 1.0 + self.contrast * pattern
        rgb = np.asarray(self.base_rgb, dtype=np.float32) * factor[..., None]
        return np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8)


TABLE_KINDS = ("wood", "cloth")


def _check_range(name: str, value: float, low: float, high: float) -> None:
    if not (isinstance(value, (int, float)) and low <= value <= high):
        raise ConfigError(f"material {name} must be in [{low}, {high}], got {value!r}")


def smooth_noise(points: np.ndarray, scale_m: float, rng: np.random.Generator,
                 octaves: int = 3) -> np.ndarray:
    """(N,) smooth pseudo-random field in about [-1, 1] at (N, 3) points: a sum of random plane
    waves with wavelengths ``scale_m``, ``scale_m/2``, … (cheap, seeded, band-limited)."""
    points = np.asarray(points, dtype=np.float64)
    out = np.zeros(len(points))
    total = 0.0
    for octave in range(octaves):
        k = 2 * np.pi * (2 ** octave) / scale_m
        amplitude = 0.5 ** octave
        for _ in range(4):
            direction = rng.normal(size=points.shape[1])
            direction /= np.linalg.norm(direction)
            out += amplitude * np.sin(k * (points @ direction) + rng.uniform(0, 2 * np.pi))
            total += amplitude
    return out * (2.0 / total)


def _smooth_field(X: np.ndarray, Y: np.ndarray, scale_m: float,
                  rng: np.random.Generator) -> np.ndarray:
    """``smooth_noise`` over the texel grid (X, Y): the field varies over ``scale_m`` (many
    texels), so it is evaluated on every 8th texel and interpolated, 64× less work."""
    import cv2

    xc, yc = X[::8, ::8], Y[::8, ::8]
    pts = np.stack([xc.ravel(), yc.ravel(), np.zeros(xc.size)], axis=1)
    coarse = smooth_noise(pts, scale_m, rng, octaves=2).reshape(xc.shape).astype(np.float32)
    # Texel centres of the coarse grid sit at 8·i (+0) in the fine grid: align with an affine
    # warp rather than resize's centre-to-centre convention.
    rows, cols = X.shape
    warp = np.array([[1 / 8, 0, 0], [0, 1 / 8, 0]], dtype=np.float64)
    return cv2.warpAffine(coarse, warp, (cols, rows),
                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


def _wood(X: np.ndarray, Y: np.ndarray, scale_m: float, rng: np.random.Generator) -> np.ndarray:
    # Rings of a log sawn along its length: distance from an axis far off the table, warped by
    # smooth noise, gives long curved grain lines; fine streaks add the fibre.
    angle = rng.uniform(0, np.pi)
    u = X * np.float32(np.cos(angle)) + Y * np.float32(np.sin(angle))
    v = -X * np.float32(np.sin(angle)) + Y * np.float32(np.cos(angle))
    warp = _smooth_field(X, Y, 30 * scale_m, rng)
    centre = np.float32(rng.uniform(0.5, 2.0))
    rings = np.sqrt((v + centre) ** 2 + (0.05 * u) ** 2) / np.float32(scale_m) + 0.8 * warp
    # sin⁸ by squaring (numpy's general power is several times slower): thin dark rings.
    ring = np.square(np.square(np.square(np.sin(np.float32(2 * np.pi) * rings)))) * 2 - 1
    # Fibre streaks no finer than 6 mm so a camera ~0.6 m away (about 1 mm a pixel) resolves
    # them instead of aliasing them into moiré.
    streaks = np.sin(np.float32(2 * np.pi / max(0.3 * scale_m, 0.006)) * v + 3 * warp)
    return np.clip(0.6 * ring + 0.25 * streaks + 0.15 * warp, -1, 1).astype(np.float32)


def _cloth(X: np.ndarray, Y: np.ndarray, scale_m: float, rng: np.random.Generator) -> np.ndarray:
    # A weave: warp and weft threads alternate over and under (a checker of sine ridges), with a
    # coarse check and slow dye variation on top.
    k = np.float32(np.pi / max(0.2 * scale_m, 0.004))
    warp = np.sin(2 * k * X)
    weft = np.sin(2 * k * Y)
    over = np.sin(k * X) * np.sin(k * Y) > 0
    weave = np.where(over, np.abs(warp), np.abs(weft)) * 2 - 1
    kc = np.float32(2 * np.pi / (3 * scale_m))
    check = np.where(np.sin(kc * X) * np.sin(kc * Y) > 0, np.float32(1), np.float32(-1))
    dye = _smooth_field(X, Y, 10 * scale_m, rng)
    return np.clip(0.35 * weave + 0.4 * check + 0.25 * dye, -1, 1).astype(np.float32)


def shoe_material(family: str, rng: np.random.Generator) -> Material:
    """A plausible random material for a shoe of ``family`` (a generated family or ``scan``).

    :raises ConfigError: for an unknown family.
    """
    if family not in PALETTES:
        raise ConfigError(f"no material palette for shoe family {family!r}; expected one of "
                          f"{sorted(PALETTES)}")
    uppers, soles = PALETTES[family]
    base = np.asarray(uppers[rng.integers(len(uppers))])
    sole = np.asarray(soles[rng.integers(len(soles))])
    # A small hue/brightness jitter so two shoes of one colour name still differ.
    base = np.clip(base * rng.uniform(0.85, 1.15) + rng.normal(0, 0.03, 3), 0, 1)
    sole = np.clip(sole * rng.uniform(0.9, 1.1), 0, 1)
    spec_lo, spec_hi = _SPECULAR[family]
    heeled = family in ("pump", "high_heel")
    return Material(
        base_rgb=tuple(base),
        sole_rgb=tuple(sole),
        sole_height_m=float(rng.uniform(0.004, 0.008) if heeled else rng.uniform(0.012, 0.03)),
        texture_amplitude=float(rng.uniform(0.08, 0.25)),
        texture_scale_m=float(rng.uniform(0.015, 0.06)),
        grain=float(rng.uniform(0.02, 0.08)),
        specular=float(rng.uniform(spec_lo, spec_hi)),
        shininess=float(rng.uniform(10, 60)),
        seed=int(rng.integers(2**31)),
    )


def table_material(rng: np.random.Generator, kind: str | None = None) -> TableMaterial:
    """A random table top: light or dark wood, or a coloured cloth (``kind`` None = either)."""
    if kind is None:
        kind = TABLE_KINDS[rng.integers(len(TABLE_KINDS))]
    if kind == "wood":
        woods = ((0.72, 0.55, 0.37), (0.55, 0.38, 0.22), (0.82, 0.70, 0.52), (0.40, 0.27, 0.17))
        base = np.asarray(woods[rng.integers(len(woods))]) * rng.uniform(0.9, 1.1)
        return TableMaterial("wood", tuple(np.clip(base, 0, 1)),
                             contrast=float(rng.uniform(0.15, 0.35)),
                             scale_m=float(rng.uniform(0.01, 0.03)),
                             specular=float(rng.uniform(0.02, 0.12)),
                             shininess=float(rng.uniform(8, 30)), seed=int(rng.integers(2**31)))
    return TableMaterial(kind, tuple(rng.uniform(0.25, 0.8, 3)),
                         contrast=float(rng.uniform(0.1, 0.3)),
                         scale_m=float(rng.uniform(0.01, 0.04)), specular=0.0, shininess=1.0,
                         seed=int(rng.integers(2**31)))


def distractor_material(rng: np.random.Generator) -> Material:
    """A random plain-coloured material for a distractor object (no sole band)."""
    rgb = tuple(rng.uniform(0.1, 0.9, 3))
    return Material(base_rgb=rgb, sole_rgb=rgb, texture_amplitude=float(rng.uniform(0.0, 0.15)),
                    texture_scale_m=float(rng.uniform(0.02, 0.1)), grain=0.02,
                    specular=float(rng.uniform(0.0, 0.4)), shininess=float(rng.uniform(5, 80)),
                    seed=int(rng.integers(2**31)))
