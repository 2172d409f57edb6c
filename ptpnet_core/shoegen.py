"""Procedural shoes in six families: oxford, high_heel, pump, sneaker, boot and loafer.

A shoe is an implicit solid sampled on a voxel grid and turned into a closed surface by marching
cubes. The solid is built in a working frame G (origin on the ground under the back of the
heel, x heel→toe, z up) from profiles along the shoe's length s = x / length ∈ [0, 1]:

- the sole outline, a foot-shaped curve of half-width b(s), and its exact 2-D signed distance
  d(x, y) (positive inside);
- the insole (top of the sole) z_i(s), rising from the forefoot to the heel seat (an arched
  plate over a heel post for ``stiletto`` and ``block`` heels, a solid sole for ``flat``);
- the upper: a rounded box over the insole, inset from the sole outline by a welt, whose inner
  height runs from the collar (or shaft) height at the back, through the instep, down to the toe
  box; hollowed by the same box shrunk by the wall thickness, so the cavity goes down to the
  insole;
- the opening: an ellipse seen from above, clipped to leave a rim (ledge) next to the inner
  wall, which removes the upper's roof above it.

The surface is then moved into the shoe frame S (origin on the ground under the centre of the
footprint's bounding box, min z = 0 exactly). Families differ in where the opening is, how large
and how high it is and how the cavity runs, so that a hook path planned for one family often
fails on another (the paper's Experiment 1).

The goal is the centre (centroid) of the opening seen from above, ``GOAL_ABOVE_INSOLE_M`` above
the insole there. The finger points along +x, except where the insole falls more than
``MAX_FLAT_FINGER_DROP_RAD`` over the finger's reach (only a high heel's arch does): there it
points down along the insole, since a level finger would leave over the low vamp. Openings are
kept short enough (front edge about 3–4 cm ahead of the goal) for the hook of
``config/hook.yaml`` to end with most of its finger under the vamp, which is what the success
judge (``judge.py``) asks of a pick.

``Shoe.params`` holds every ``ShoeParams`` field plus figures measured from the construction, in
S: ``opening_x_min_m``, ``opening_x_max_m``, ``opening_half_width_m``, ``opening_area_m2``,
``insole_z_m`` (insole height under the goal), ``collar_z_m`` (mean height of the opening's rim),
``collar_z_min_m``, ``collar_z_max_m``, ``voxel_m`` and, from ``make_shoe``, ``seed``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from types import MappingProxyType

import numpy as np

from ptpnet_core.errors import ConfigError, GeometryError
from ptpnet_core.mesh import TriangleMesh
from ptpnet_core.shoe import Shoe, ShoeGoal

FAMILIES = ("oxford", "high_heel", "pump", "sneaker", "boot", "loafer")
HEEL_STYLES = ("flat", "stiletto", "block")

VOXEL_M = 0.003
"""Finest edge of the marching-cubes voxel in metres; large shoes get a coarser one."""
TARGET_FACES = 32_000
"""Face budget: a shoe whose surface would need more faces at ``VOXEL_M`` is voxelised coarser,
as far as its thinnest wall allows (``_WALL_PER_VOXEL``)."""
_WALL_PER_VOXEL = 1.05
# A wall at least one voxel thick has a sample inside it on every grid line that crosses it, so
# marching cubes cannot punch holes into it.
N_POINTS = 20_000
"""Size of the dense point cloud ``Shoe.points``."""
GOAL_ABOVE_INSOLE_M = 0.03
"""Height of the goal above the insole, like the annotations of the real scans."""
FINGER_REACH_M = 0.05
"""How far ahead of the goal the hook's finger reaches (bend and finger of ``config/hook.yaml``);
the finger direction follows the insole over this length where it falls steeply."""
MAX_FLAT_FINGER_DROP_RAD = np.deg2rad(10.0)
"""Where the insole's chord over ``FINGER_REACH_M`` falls more than this (a high heel's arch),
the finger points along it instead of along +x: a level finger there would leave the cavity
above the vamp instead of reaching under it."""
_CUT_ABOVE_INSOLE_M = 0.01
# The opening removes material this far above the insole and up; below it, inside the rim, there
# is only cavity, so the cut opens the roof and never touches the sole.
_OUTLINE_STEP_M = 0.0003
# Spacing of the points the sole outline is resampled at for its distance field.
_MIN_COMPONENT_FRACTION = 0.01
# Marching cubes can leave crumbs (a few triangles) where a thin feature meets the grid; pieces
# smaller than this fraction of the faces are dropped.

# Global physical limits of every field (a value outside is not a shoe this generator makes).
_LIMITS = MappingProxyType({
    "length_m": (0.22, 0.32),
    "width_m": (0.07, 0.125),
    "heel_width_ratio": (0.5, 0.9),
    "toe_length_frac": (0.12, 0.35),
    "toe_roundness": (1.2, 3.0),
    "welt_m": (0.0, 0.01),
    "sole_thickness_m": (0.005, 0.04),
    "heel_height_m": (0.012, 0.11),
    "heel_seat_frac": (0.15, 0.35),
    "ball_frac": (0.55, 0.75),
    "toe_spring_m": (0.0, 0.025),
    "upper_thickness_m": (0.003, 0.006),
    "collar_thickness_m": (0.003, 0.018),
    "collar_height_m": (0.025, 0.24),
    "collar_end_frac": (0.15, 0.5),
    "vamp_blend_frac": (0.03, 0.3),
    "instep_height_m": (0.03, 0.08),
    "toe_height_m": (0.018, 0.045),
    "roof_radius_m": (0.008, 0.03),
    "opening_x0_frac": (-0.1, 0.2),
    "opening_x1_frac": (0.2, 0.7),
    "opening_width_m": (0.03, 0.12),
    "rim_m": (0.003, 0.012),
    "heel_top_radius_m": (0.0, 0.03),
    "heel_tip_radius_m": (0.0, 0.025),
})

_COMMON = MappingProxyType({
    "length_m": (0.23, 0.31),
    "heel_width_ratio": (0.62, 0.78),
    "toe_length_frac": (0.18, 0.28),
    "heel_seat_frac": (0.22, 0.3),
    "ball_frac": (0.62, 0.7),
    "upper_thickness_m": (0.0035, 0.0055),
    "vamp_blend_frac": (0.1, 0.18),
    "roof_radius_m": (0.012, 0.022),
    "rim_m": (0.004, 0.007),
    "heel_top_radius_m": (0.0, 0.0),
    "heel_tip_radius_m": (0.0, 0.0),
})

# Sampling ranges per family (uniform). ``width_to_length`` sets width_m = length_m * ratio.
_FAMILY_RANGES = MappingProxyType({
    "oxford": MappingProxyType({
        **_COMMON, "width_to_length": (0.34, 0.38), "toe_roundness": (1.7, 2.2),
        "welt_m": (0.003, 0.006), "sole_thickness_m": (0.010, 0.015),
        "upper_thickness_m": (0.004, 0.0055),
        "heel_height_m": (0.025, 0.035), "toe_spring_m": (0.006, 0.012),
        "collar_thickness_m": (0.004, 0.006), "collar_height_m": (0.05, 0.06),
        "collar_end_frac": (0.22, 0.28), "instep_height_m": (0.05, 0.058),
        "toe_height_m": (0.026, 0.034), "opening_x0_frac": (0.05, 0.08),
        "opening_x1_frac": (0.3, 0.33), "opening_width_m": (0.05, 0.06)}),
    "high_heel": MappingProxyType({
        **_COMMON, "length_m": (0.23, 0.27), "width_to_length": (0.31, 0.35),
        "toe_roundness": (1.3, 1.7), "welt_m": (0.0005, 0.0015),
        "sole_thickness_m": (0.007, 0.009), "heel_height_m": (0.07, 0.095),
        "toe_spring_m": (0.003, 0.008), "upper_thickness_m": (0.003, 0.004),
        "collar_thickness_m": (0.003, 0.004), "collar_height_m": (0.032, 0.042),
        "heel_seat_frac": (0.27, 0.3), "collar_end_frac": (0.18, 0.22),
        "instep_height_m": (0.046, 0.054), "toe_height_m": (0.022, 0.028),
        "opening_x0_frac": (-0.04, 0.0), "opening_x1_frac": (0.26, 0.29),
        "opening_width_m": (0.07, 0.085),
        "heel_top_radius_m": (0.011, 0.014), "heel_tip_radius_m": (0.0045, 0.006)}),
    "pump": MappingProxyType({
        **_COMMON, "length_m": (0.23, 0.28), "width_to_length": (0.32, 0.36),
        "toe_roundness": (1.4, 1.9), "welt_m": (0.0005, 0.0015),
        "sole_thickness_m": (0.007, 0.01), "heel_height_m": (0.03, 0.045),
        "heel_seat_frac": (0.26, 0.3), "toe_spring_m": (0.004, 0.009),
        "upper_thickness_m": (0.003, 0.004), "collar_thickness_m": (0.003, 0.004),
        "collar_height_m": (0.036, 0.046), "collar_end_frac": (0.18, 0.22),
        "instep_height_m": (0.046, 0.054), "toe_height_m": (0.021, 0.028),
        "opening_x0_frac": (-0.04, 0.0), "opening_x1_frac": (0.27, 0.31),
        "opening_width_m": (0.075, 0.09), "heel_top_radius_m": (0.018, 0.022),
        "heel_tip_radius_m": (0.014, 0.018)}),
    "sneaker": MappingProxyType({
        **_COMMON, "length_m": (0.25, 0.31), "width_to_length": (0.36, 0.4),
        "heel_width_ratio": (0.76, 0.84), "toe_roundness": (2.2, 2.8),
        "welt_m": (0.003, 0.006), "sole_thickness_m": (0.022, 0.03),
        "heel_height_m": (0.032, 0.042), "toe_spring_m": (0.012, 0.02),
        "upper_thickness_m": (0.0045, 0.0055), "collar_thickness_m": (0.008, 0.011),
        "collar_height_m": (0.064, 0.078), "collar_end_frac": (0.2, 0.26),
        "instep_height_m": (0.056, 0.064), "toe_height_m": (0.03, 0.038),
        "roof_radius_m": (0.018, 0.026), "opening_x0_frac": (0.08, 0.1),
        "opening_x1_frac": (0.28, 0.31), "opening_width_m": (0.05, 0.06),
        "rim_m": (0.004, 0.006)}),
    "boot": MappingProxyType({
        **_COMMON, "length_m": (0.25, 0.31), "width_to_length": (0.35, 0.39),
        "heel_width_ratio": (0.76, 0.84), "rim_m": (0.003, 0.004),
        "toe_roundness": (2.0, 2.6), "welt_m": (0.003, 0.006),
        "sole_thickness_m": (0.012, 0.02), "heel_height_m": (0.03, 0.042),
        "toe_spring_m": (0.006, 0.012), "upper_thickness_m": (0.005, 0.006),
        "collar_thickness_m": (0.005, 0.006), "collar_height_m": (0.14, 0.21),
        "collar_end_frac": (0.24, 0.27), "vamp_blend_frac": (0.04, 0.06),
        "instep_height_m": (0.056, 0.064), "toe_height_m": (0.028, 0.036),
        "opening_x0_frac": (-0.06, -0.02), "opening_x1_frac": (0.24, 0.27),
        "opening_width_m": (0.1, 0.12)}),
    "loafer": MappingProxyType({
        **_COMMON, "width_to_length": (0.33, 0.37), "toe_roundness": (1.8, 2.4),
        "welt_m": (0.001, 0.003), "sole_thickness_m": (0.008, 0.011),
        "heel_height_m": (0.018, 0.025), "toe_spring_m": (0.005, 0.01),
        "collar_thickness_m": (0.004, 0.006), "collar_height_m": (0.04, 0.05),
        "collar_end_frac": (0.2, 0.25), "instep_height_m": (0.045, 0.055),
        "toe_height_m": (0.026, 0.032), "opening_x0_frac": (0.04, 0.06),
        "opening_x1_frac": (0.27, 0.3), "opening_width_m": (0.055, 0.065)}),
})

_HEEL_STYLE = MappingProxyType({
    "oxford": "flat", "high_heel": "stiletto", "pump": "block", "sneaker": "flat",
    "boot": "flat", "loafer": "flat",
})

_HEIGHT_RANGE_M = MappingProxyType({
    "oxford": (0.08, 0.115), "high_heel": (0.1, 0.155), "pump": (0.065, 0.105),
    "sneaker": (0.1, 0.14), "boot": (0.17, 0.265), "loafer": (0.065, 0.09),
})
EXTENT_RANGE_M = MappingProxyType({
    family: (
        (ranges["length_m"][0] - 0.005, ranges["length_m"][1] + 0.005),
        (ranges["length_m"][0] * ranges["width_to_length"][0] - 0.005,
         ranges["length_m"][1] * ranges["width_to_length"][1] + 0.005),
        _HEIGHT_RANGE_M[family])
    for family, ranges in _FAMILY_RANGES.items()
})
"""Bounding-box size ranges in metres of each family's sampled shoes, ((x lo, x hi), (y lo, y hi),
(z lo, z hi)): length and width follow the sampling ranges (± 5 mm for the voxel), the height
comes from heel, collar or shaft, and wall."""


@dataclass(frozen=True)
class ShoeParams:
    """The parameters of one procedural shoe. Lengths in metres; ``*_frac`` are fractions of
    ``length_m`` measured from the back of the heel. The global limits of each field are in
    brackets; each family samples a narrower range (``sample_params``).

    :param length_m: sole length heel→toe [0.22, 0.32].
    :param width_m: sole width at the ball [0.07, 0.125].
    :param heel_width_ratio: sole width at the heel over ``width_m`` [0.5, 0.9].
    :param toe_length_frac: length of the rounded toe cap [0.12, 0.35].
    :param toe_roundness: superellipse exponent of the toe cap, <2 pointed, >2 square [1.2, 3].
    :param welt_m: how far the sole sticks out beyond the upper [0, 0.01].
    :param sole_thickness_m: sole thickness under the forefoot [0.005, 0.04].
    :param heel_height_m: height of the insole above the ground at the heel seat [0.012, 0.11].
    :param heel_seat_frac: where the insole starts to fall from the heel seat [0.15, 0.35].
    :param ball_frac: where the insole has come down to the forefoot [0.55, 0.75].
    :param toe_spring_m: how far the toe tip is lifted off the ground [0, 0.025].
    :param upper_thickness_m: wall thickness of the upper, vamp and toe [0.003, 0.006].
    :param collar_thickness_m: wall thickness around the collar (padding) [0.003, 0.018].
    :param collar_height_m: inner height of the upper above the insole at the back (the shaft
        height for boots) [0.025, 0.24].
    :param collar_end_frac: where the upper starts to fall from collar to instep height
        [0.15, 0.5].
    :param vamp_blend_frac: length of that fall [0.05, 0.3].
    :param instep_height_m: inner height of the vamp at the instep [0.03, 0.08].
    :param toe_height_m: inner height of the toe box [0.018, 0.045].
    :param roof_radius_m: rounding radius where the upper's sides turn into its top [0.008, 0.03].
    :param opening_x0_frac: back end of the opening's ellipse; below 0 the opening reaches the
        back wall and is clipped by the rim [-0.1, 0.2].
    :param opening_x1_frac: front end of the opening's ellipse [0.25, 0.7].
    :param opening_width_m: width of the opening's ellipse before clipping [0.03, 0.12].
    :param rim_m: width of the ledge left between the opening and the inner wall [0.003, 0.012].
    :param heel_style: ``flat`` (solid sole), ``stiletto`` or ``block`` (a post under an arched
        sole plate).
    :param heel_top_radius_m: post radius under the heel seat, 0 for flat [0, 0.03].
    :param heel_tip_radius_m: post radius at the ground, 0 for flat [0, 0.025].
    :raises ConfigError: on a value outside its limits or inconsistent values, naming the field.
    """

    length_m: float
    width_m: float
    heel_width_ratio: float
    toe_length_frac: float
    toe_roundness: float
    welt_m: float
    sole_thickness_m: float
    heel_height_m: float
    heel_seat_frac: float
    ball_frac: float
    toe_spring_m: float
    upper_thickness_m: float
    collar_thickness_m: float
    collar_height_m: float
    collar_end_frac: float
    vamp_blend_frac: float
    instep_height_m: float
    toe_height_m: float
    roof_radius_m: float
    opening_x0_frac: float
    opening_x1_frac: float
    opening_width_m: float
    rim_m: float
    heel_style: str
    heel_top_radius_m: float
    heel_tip_radius_m: float

    def __post_init__(self) -> None:
        for name, (lo, hi) in _LIMITS.items():
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not lo <= value <= hi:
                raise ConfigError(f"ShoeParams.{name} must be a number in [{lo}, {hi}], "
                                  f"got {value!r}")
        if self.heel_style not in HEEL_STYLES:
            raise ConfigError(f"ShoeParams.heel_style must be one of {', '.join(HEEL_STYLES)}, "
                              f"got {self.heel_style!r}")
        if self.heel_style == "flat":
            if self.heel_top_radius_m != 0 or self.heel_tip_radius_m != 0:
                raise ConfigError("ShoeParams.heel_top_radius_m and heel_tip_radius_m must be 0 "
                                  f"for a flat heel, got {self.heel_top_radius_m!r} and "
                                  f"{self.heel_tip_radius_m!r}")
            if self.heel_height_m < self.sole_thickness_m:
                raise ConfigError(f"ShoeParams.heel_height_m ({self.heel_height_m}) must be at "
                                  f"least sole_thickness_m ({self.sole_thickness_m}) for a flat "
                                  "heel")
        else:
            if not 0.003 <= self.heel_tip_radius_m <= self.heel_top_radius_m:
                raise ConfigError(
                    "ShoeParams.heel_tip_radius_m must be in [0.003, heel_top_radius_m] for a "
                    f"{self.heel_style} heel, got {self.heel_tip_radius_m!r} (top "
                    f"{self.heel_top_radius_m!r})")
            if self.heel_height_m < self.sole_thickness_m + 0.015:
                raise ConfigError(f"ShoeParams.heel_height_m ({self.heel_height_m}) must exceed "
                                  f"sole_thickness_m + 0.015 ({self.sole_thickness_m + 0.015}) "
                                  f"for a {self.heel_style} heel")
            if 2 * self.heel_top_radius_m + 0.01 > self.heel_seat_frac * self.length_m:
                raise ConfigError(
                    f"ShoeParams.heel_top_radius_m ({self.heel_top_radius_m}) does not fit under "
                    f"the heel seat ({self.heel_seat_frac} × {self.length_m} m)")
        if self.ball_frac < self.heel_seat_frac + 0.25:
            raise ConfigError(f"ShoeParams.ball_frac ({self.ball_frac}) must be at least "
                              f"heel_seat_frac + 0.25 ({self.heel_seat_frac + 0.25})")
        if self.opening_x1_frac - self.opening_x0_frac < 0.15:
            raise ConfigError(
                f"ShoeParams.opening_x1_frac ({self.opening_x1_frac}) must be at least 0.15 "
                f"beyond opening_x0_frac ({self.opening_x0_frac})")
        if self.collar_height_m < _CUT_ABOVE_INSOLE_M + self.roof_radius_m:
            raise ConfigError(
                f"ShoeParams.collar_height_m ({self.collar_height_m}) must exceed roof_radius_m "
                f"+ {_CUT_ABOVE_INSOLE_M} ({self.roof_radius_m + _CUT_ABOVE_INSOLE_M})")
        walls = 2 * (self.welt_m + self.collar_thickness_m + self.rim_m)
        if walls + 0.02 > self.width_m:
            raise ConfigError(
                f"ShoeParams welt_m, collar_thickness_m and rim_m (2 × {walls / 2:.4f} m) leave "
                f"less than 2 cm of opening across width_m ({self.width_m})")


def _check_family(family: str) -> None:
    if family not in FAMILIES:
        raise ConfigError(f"unknown shoe family {family!r}: expected one of {', '.join(FAMILIES)}")


def family_ranges(family: str) -> MappingProxyType:
    """The (lo, hi) sampling range of every ``ShoeParams`` number for ``family``; ``width_m`` is
    given as ``width_to_length`` (a ratio to ``length_m``).

    :raises ConfigError: on an unknown family.
    """
    _check_family(family)
    return _FAMILY_RANGES[family]


def sample_params(family: str, rng: np.random.Generator) -> ShoeParams:
    """Draw the parameters of one ``family`` shoe uniformly within the family's ranges.

    :raises ConfigError: on an unknown family.
    """
    ranges = family_ranges(family)
    values: dict[str, float | str] = {}
    # Draw in the dataclass's field order so a seed always maps to the same shoe.
    for f in fields(ShoeParams):
        if f.name == "heel_style":
            values[f.name] = _HEEL_STYLE[family]
        elif f.name == "width_m":
            values[f.name] = float(rng.uniform(*ranges["width_to_length"]))
        else:
            values[f.name] = float(rng.uniform(*ranges[f.name]))
    values["width_m"] = float(np.clip(values["width_m"] * values["length_m"],
                                      *_LIMITS["width_m"]))
    return ShoeParams(**values)


# Varied shoes (``make_shoe(..., varied=True)``, named ``<family>_v<seed>``): training data
# beyond the families. Within one family the opening sits at nearly the same place behind the
# heel and the insole at nearly the same height, so a network can place its goal from the
# shoe's outline alone and never learn to find the opening: the shipped network's goal follows
# an opening moved 17-30 mm toward the toe 0.03 of the way, and an insole raised 15 mm 0.60 of
# the way (``ptpnet_core.probe``; docs/measurements.md, session 17). A varied shoe keeps its
# family's outline and draws where its opening is and how high its insole stands from these
# wider ranges, so that those no longer follow from the outline.
VARIED_OPENING_SHIFT_FRAC = (-0.06, 0.12)
"""Both ends of the opening move together by this fraction of the length (+: toward the toe)."""
VARIED_OPENING_LENGTH_SCALE = (0.8, 1.3)
"""The opening's length (``opening_x1_frac - opening_x0_frac``) is scaled by this."""
VARIED_OPENING_WIDTH_SCALE = (0.8, 1.2)
VARIED_INSOLE_RAISE_M = (-0.006, 0.025)
"""Added to the heel height (and to the sole's thickness for a flat heel, so that the whole
insole rises); both are clipped to the global limits."""
_VARIED_TRIES = 50


def params_of(shoe: Shoe) -> ShoeParams:
    """The ``ShoeParams`` a generated shoe was built from (its ``params`` less the figures
    measured from the construction), for ``shoe_from_params`` to rebuild or change it."""
    return ShoeParams(**{f.name: shoe.params[f.name] for f in fields(ShoeParams)})


def move_opening_and_insole(params: ShoeParams, shift_frac: float = 0.0,
                            length_scale: float = 1.0, width_scale: float = 1.0,
                            insole_raise_m: float = 0.0) -> ShoeParams:
    """``params`` with the opening moved by ``shift_frac`` of the length (+: toward the toe),
    its length and width scaled, and the insole raised by ``insole_raise_m`` (the heel, and for
    a flat heel the sole under the forefoot too, so that the whole insole rises). Each value is
    clipped to the global limits; the opening keeps at least the 0.15 length ``ShoeParams``
    asks for.

    :raises ConfigError: if the result is not a valid shoe, naming the field.
    """
    length = (params.opening_x1_frac - params.opening_x0_frac) * length_scale
    x0 = float(np.clip(params.opening_x0_frac + shift_frac, *_LIMITS["opening_x0_frac"]))
    x1 = float(np.clip(x0 + max(length, 0.15), *_LIMITS["opening_x1_frac"]))
    heel = float(np.clip(params.heel_height_m + insole_raise_m, *_LIMITS["heel_height_m"]))
    sole = params.sole_thickness_m
    if params.heel_style == "flat":
        sole = float(np.clip(sole + insole_raise_m, *_LIMITS["sole_thickness_m"]))
    return replace(params, opening_x0_frac=x0, opening_x1_frac=x1, heel_height_m=heel,
                   sole_thickness_m=sole,
                   opening_width_m=float(np.clip(params.opening_width_m * width_scale,
                                                 *_LIMITS["opening_width_m"])))


def _varied_params(family: str, base: ShoeParams, rng: np.random.Generator) -> ShoeParams:
    """``base`` with its opening and insole redrawn from the varied ranges; draws until the
    result is a valid shoe (the first valid draw, so a seed always gives the same shoe)."""
    for _ in range(_VARIED_TRIES):
        shift = rng.uniform(*VARIED_OPENING_SHIFT_FRAC)
        scale = rng.uniform(*VARIED_OPENING_LENGTH_SCALE)
        width = rng.uniform(*VARIED_OPENING_WIDTH_SCALE)
        raise_m = rng.uniform(*VARIED_INSOLE_RAISE_M)
        try:
            return move_opening_and_insole(base, shift, scale, width, raise_m)
        except ConfigError:
            continue
    raise GeometryError(f"no valid varied {family} shoe in {_VARIED_TRIES} draws")


def make_shoe(family: str, seed: int, varied: bool = False) -> Shoe:
    """The procedural shoe ``f"{family}_{seed:03d}"`` (``f"{family}_v{seed:03d}"`` when
    ``varied``): the same (family, seed, varied) always gives the same shoe, different seeds
    different ones. A varied shoe has its family's outline with the opening and the insole drawn
    from wider ranges (``VARIED_*``); it is made for training, the plain shoes are unchanged.

    :raises ConfigError: on an unknown family or a negative or non-integer seed.
    """
    _check_family(family)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"shoe seed must be a non-negative integer, got {seed!r}")
    stream = [int(seed), FAMILIES.index(family)] + ([1] if varied else [])
    rng = np.random.default_rng(stream)
    params = sample_params(family, rng)
    if varied:
        params = _varied_params(family, params, rng)
    name = f"{family}_{'v' if varied else ''}{int(seed):03d}"
    shoe = shoe_from_params(family, params, name, rng=rng)
    shoe.params["seed"] = int(seed)
    shoe.params["varied"] = bool(varied)
    return shoe


def shoe_from_params(family: str, params: ShoeParams, name: str,
                     rng: np.random.Generator | None = None) -> Shoe:
    """Build the shoe described by ``params``.

    :param family: the family label stored on the shoe (the geometry comes from ``params``).
    :param params: the shape.
    :param name: the shoe's name.
    :param rng: generator for the point cloud; a fixed one when omitted, so the result is
        deterministic.
    :returns: the shoe in S: mesh (closed, outward), ``N_POINTS`` surface points, goal at the
        centre of the opening seen from above, ``GOAL_ABOVE_INSOLE_M`` above the insole, finger
        along +x (down along a steep insole, see the module docstring); ``params`` as described
        in the module docstring.
    :raises ConfigError: on an unknown family or a ``params`` that is not ``ShoeParams``.
    :raises GeometryError: if the surface cannot be extracted as one closed piece.
    """
    _check_family(family)
    if not isinstance(params, ShoeParams):
        raise ConfigError(f"params must be ShoeParams, got {type(params).__name__}")
    if rng is None:
        rng = np.random.default_rng(0)
    mesh_G, h = _extract_surface(params)
    lo, hi = mesh_G.bounds()
    # S: under the centre of the footprint's bounding box, sole on z = 0.
    offset = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    T_S_G = np.eye(4)
    T_S_G[:3, 3] = offset
    mesh = mesh_G.transformed(T_S_G)
    opening = _measure_opening(params, h / 3)
    goal_G = np.array([opening["centre_x"], 0.0, opening["insole_z"] + GOAL_ABOVE_INSOLE_M])
    goal = ShoeGoal(position=goal_G + offset,
                    finger_direction=_finger_direction(params, opening["centre_x"]))
    record: dict[str, float | int | str] = dict(asdict(params))
    record.update({
        "opening_x_min_m": opening["x_min"] + offset[0],
        "opening_x_max_m": opening["x_max"] + offset[0],
        "opening_half_width_m": opening["half_width"],
        "opening_area_m2": opening["area"],
        "insole_z_m": opening["insole_z"] + offset[2],
        "collar_z_m": opening["rim_mean"] + offset[2],
        "collar_z_min_m": opening["rim_min"] + offset[2],
        "collar_z_max_m": opening["rim_max"] + offset[2],
        "voxel_m": h,
    })
    record = {k: (float(v) if isinstance(v, (float, np.floating)) else v)
              for k, v in record.items()}
    return Shoe(
        name=name,
        family=family,
        mesh=mesh,
        points=mesh.sample_points(N_POINTS, rng),
        goal=goal,
        source="ptpnet_core.shoegen (procedural)",
        licence="Apache-2.0 (generated by ptpnet)",
        notes=(f"procedural {family}; goal: centre of the collar opening "
               f"({opening['area'] * 1e4:.0f} cm^2), {GOAL_ABOVE_INSOLE_M * 100:.0f} cm above "
               "the insole"),
        params=record,
    )


# ----------------------------------------------------------------------------------------------
# Profiles along the shoe (frame G: x from the back of the heel, metres).


def _smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _outline(p: ShoeParams, n: int = 161) -> tuple[np.ndarray, np.ndarray]:
    """Sole outline: (n,) x positions in G from heel (0) to toe (length) and (n,) half-widths."""
    # Cosine spacing puts more points at the rounded ends, where the outline bends most.
    s = 0.5 * (1.0 - np.cos(np.linspace(0.0, np.pi, n)))
    heel_half = p.heel_width_ratio * p.width_m / 2
    heel_cap_frac = heel_half / p.length_m
    heel_cap = np.sqrt(np.clip(1.0 - (1.0 - np.minimum(s / heel_cap_frac, 1.0)) ** 2, 0, 1))
    toe_start = 1.0 - p.toe_length_frac
    t = np.clip((s - toe_start) / p.toe_length_frac, 0.0, 1.0)
    toe_cap = np.clip(1.0 - t ** p.toe_roundness, 0.0, 1.0) ** (1.0 / p.toe_roundness)
    body = p.heel_width_ratio + (1.0 - p.heel_width_ratio) * _smoothstep(0.15, 0.68, s)
    # The waist under the arch is narrower than a straight line from heel to ball.
    body = body - 0.06 * np.exp(-(((s - 0.42) / 0.12) ** 2))
    half = body * heel_cap * toe_cap
    half *= (p.width_m / 2) / half.max()
    half[0] = half[-1] = 0.0
    return s * p.length_m, half


def _outline_sdf(p: ShoeParams, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Signed distance (metres, positive inside) of points (x, y) in G to the sole outline,
    within ``_OUTLINE_STEP_M`` / 2 of the exact one.

    :param x: (N,) x positions; :param y: (N,) y positions. :returns: (N,).
    """
    from scipy.spatial import cKDTree

    ox, half = _outline(p)
    upper = np.stack([ox, half], axis=1)
    lower = np.stack([ox[-2:0:-1], -half[-2:0:-1]], axis=1)
    poly = np.concatenate([upper, lower, upper[:1]])
    # Resampling the closed curve densely turns distance-to-curve into a nearest-neighbour query.
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.arange(0.0, arc[-1], _OUTLINE_STEP_M)
    dense = np.stack([np.interp(t, arc, poly[:, 0]), np.interp(t, arc, poly[:, 1])], axis=1)
    dist, _ = cKDTree(dense).query(np.stack([x, y], axis=1))
    inside = (x > 0) & (x < p.length_m) & (np.abs(y) < np.interp(x, ox, half))
    return np.where(inside, dist, -dist)


def _insole_z(p: ShoeParams, x: np.ndarray) -> np.ndarray:
    """(N,) height in G of the top of the sole at x."""
    s = x / p.length_m
    spring = p.toe_spring_m * _smoothstep(0.72, 1.0, s) ** 1.5
    drop = (p.heel_height_m - p.sole_thickness_m) * (1.0 - _smoothstep(p.heel_seat_frac,
                                                                       p.ball_frac, s))
    return spring + p.sole_thickness_m + drop


def _sole_bottom_z(p: ShoeParams, x: np.ndarray) -> np.ndarray:
    """(N,) height in G of the underside of the sole at x (solid for flats, a plate of
    ``sole_thickness_m`` measured across its slope for heeled shoes)."""
    s = x / p.length_m
    spring = p.toe_spring_m * _smoothstep(0.72, 1.0, s) ** 1.5
    if p.heel_style == "flat":
        return spring
    dx = 1e-4
    slope = (_insole_z(p, x + dx) - _insole_z(p, x - dx)) / (2 * dx)
    plate = _insole_z(p, x) - p.sole_thickness_m * np.sqrt(1.0 + slope ** 2)
    return np.maximum(plate, spring)


def _wall_thickness(p: ShoeParams, x: np.ndarray) -> np.ndarray:
    """(N,) upper wall thickness at x: collar padding at the back, upper thickness in front."""
    s = x / p.length_m
    w = _smoothstep(p.collar_end_frac - 0.05, p.collar_end_frac + p.vamp_blend_frac, s)
    return p.collar_thickness_m + (p.upper_thickness_m - p.collar_thickness_m) * w


def _inner_height(p: ShoeParams, x: np.ndarray) -> np.ndarray:
    """(N,) inner height of the upper above the insole at x (collar → instep → toe box)."""
    s = x / p.length_m
    vamp_start = p.collar_end_frac + p.vamp_blend_frac
    to_instep = _smoothstep(p.collar_end_frac, vamp_start, s)
    to_toe = _smoothstep(vamp_start, 0.88, s)
    instep = p.instep_height_m + (p.toe_height_m - p.instep_height_m) * to_toe
    return p.collar_height_m + (instep - p.collar_height_m) * to_instep


def _roof_radius(p: ShoeParams, x: np.ndarray) -> np.ndarray:
    """(N,) rounding radius of the outer upper at x (never more than most of its height)."""
    return np.minimum(p.roof_radius_m, 0.8 * (_inner_height(p, x) + _wall_thickness(p, x)))


def _slope_cos(f, p: ShoeParams, x: np.ndarray) -> np.ndarray:
    """(N,) cosine of the slope along x of the height profile ``f(p, x)``.

    Multiplying a vertical offset ``z - f(x)`` by it turns it into (nearly) the distance to that
    surface, which keeps marching cubes' linear interpolation accurate on steep parts (a boot's
    shaft front, a high heel's arch) instead of stair-stepping.
    """
    dx = 1e-4
    slope = (f(p, x + dx) - f(p, x - dx)) / (2 * dx)
    return 1.0 / np.sqrt(1.0 + slope ** 2)


def _outer_top_profile(p: ShoeParams, x: np.ndarray) -> np.ndarray:
    """(N,) height in G of the outer upper's flat top (away from its rounded sides) at x."""
    return _insole_z(p, x) + _inner_height(p, x) + _wall_thickness(p, x)


def _rounded_box(d: np.ndarray, h: np.ndarray, top: np.ndarray, r: np.ndarray,
                 cos_top: np.ndarray) -> np.ndarray:
    """Signed field (positive inside, about metres) in the (d, h) half-plane of the region
    d ≥ 0, h ≤ top whose corner is rounded with radius r (stretched to r / cos_top vertically,
    where the top slopes); d is the inward distance from the side wall, h the height above the
    insole and cos_top the cosine of the top's slope along x. Arrays broadcast."""
    qx = r - d
    qz = (h - (top - r / cos_top)) * cos_top
    outside = (np.hypot(np.maximum(qx, 0.0), np.maximum(qz, 0.0))
               + np.minimum(np.maximum(qx, qz), 0.0) - r)
    return -outside


def _outer_top_z(p: ShoeParams, x: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(N,) height in G of the outer upper's top surface at x, d (d: sole-outline distance)."""
    inner = _inner_height(p, x)
    top = inner + _wall_thickness(p, x)
    r = _roof_radius(p, x)
    cos_top = _slope_cos(_outer_top_profile, p, x)
    du = np.clip(d - p.welt_m, 0.0, None)
    corner = np.sqrt(np.clip(r ** 2 - np.maximum(r - du, 0.0) ** 2, 0.0, None)) / cos_top
    return _insole_z(p, x) + top - r / cos_top + corner


def _opening_field(p: ShoeParams, x: np.ndarray, y: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Signed field (positive inside, about metres) of the opening seen from above: the ellipse
    clipped to leave ``rim_m`` of roof next to the inner wall. Arrays broadcast."""
    ax = (p.opening_x1_frac - p.opening_x0_frac) * p.length_m / 2
    xc = (p.opening_x0_frac + p.opening_x1_frac) * p.length_m / 2
    ay = p.opening_width_m / 2
    ellipse = min(ax, ay) * (1.0 - np.sqrt(((x - xc) / ax) ** 2 + (y / ay) ** 2))
    return np.minimum(ellipse, d - p.welt_m - _wall_thickness(p, x) - p.rim_m)


def _heel_post(p: ShoeParams, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Signed field (positive inside) of the heel post under the heel seat; arrays broadcast."""
    top_z = p.heel_height_m - p.sole_thickness_m / 2
    frac = np.clip(z / top_z, 0.0, 1.0)
    if p.heel_style == "stiletto":
        # A stiletto stays thin most of the way up and flares into the seat.
        radius = p.heel_tip_radius_m + (p.heel_top_radius_m - p.heel_tip_radius_m) * frac ** 2
        exponent = 2.0
    else:
        radius = p.heel_tip_radius_m + (p.heel_top_radius_m - p.heel_tip_radius_m) * frac
        exponent = 4.0
    centre_top = p.heel_top_radius_m + 0.005
    # Leaning slightly forward, the tip sits under the heel bone rather than the heel's back.
    centre_x = centre_top + 0.25 * p.heel_top_radius_m * (1.0 - frac)
    rho = (np.abs(x - centre_x) ** exponent + np.abs(y) ** exponent) ** (1.0 / exponent)
    return np.minimum(np.minimum(radius - rho, z), top_z - z)


def _solid_field(p: ShoeParams, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The shoe as a signed field on a voxel grid in G.

    :returns: (nx, ny, nz) field (positive inside material, float32) and (3,) position of voxel
        (0, 0, 0) in G.
    """
    pad = 2.5 * h
    xs = np.arange(-pad, p.length_m + pad, h)
    ny = int(np.ceil((p.width_m / 2 + pad) / h))
    # Symmetric about y = 0 with no grid plane on it, so no vertex lies on the midline, where
    # the goal is and where a probe would otherwise run exactly along mesh edges.
    ys = (np.arange(-ny, ny) + 0.5) * h
    top = p.heel_height_m + max(p.collar_height_m, p.instep_height_m) + 0.02 + pad
    # z = 0 falls half-way between grid planes so no sample sits exactly on the ground.
    zs = (np.arange(int(np.ceil(top / h)) + 3) - 2.5) * h
    X = xs[:, None, None]
    Y = ys[None, :, None]
    Z = zs[None, None, :]
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    d = _outline_sdf(p, gx.ravel(), gy.ravel()).reshape(gx.shape)[:, :, None]

    z_i = _insole_z(p, xs)[:, None, None]
    z_b = _sole_bottom_z(p, xs)[:, None, None]
    wall = _wall_thickness(p, xs)[:, None, None]
    inner = _inner_height(p, xs)[:, None, None]
    r = _roof_radius(p, xs)[:, None, None]
    cos_top = _slope_cos(_outer_top_profile, p, xs)[:, None, None]
    cos_insole = _slope_cos(_insole_z, p, xs)[:, None, None]
    cos_bottom = _slope_cos(_sole_bottom_z, p, xs)[:, None, None]
    above_floor = (Z - z_b) * cos_bottom
    hz = Z - z_i
    above_insole = hz * cos_insole
    d_upper = d - p.welt_m

    upper = np.minimum(_rounded_box(d_upper, hz, inner + wall, r, cos_top), above_floor)
    sole = np.minimum(np.minimum(d, above_floor), -above_insole)
    cavity = np.minimum(
        _rounded_box(d_upper - wall, hz, inner, np.maximum(r - wall, 0.004), cos_top),
        above_insole)
    cut = np.minimum(_opening_field(p, X, Y, d), hz - _CUT_ABOVE_INSOLE_M)
    solid = np.minimum(np.minimum(np.maximum(upper, sole), -cavity), -cut)
    if p.heel_style != "flat":
        solid = np.maximum(solid, _heel_post(p, X, Y, Z))
    solid = solid.astype(np.float32)
    # An exact zero would put a marching-cubes vertex on a grid node, shared by several edges.
    solid[solid == 0] = np.float32(1e-9)
    return solid, np.array([xs[0], ys[0], zs[0]])


def _choose_voxel(p: ShoeParams) -> tuple[float, np.ndarray, np.ndarray]:
    """Voxel edge (metres) for ``p`` and the field sampled with it (see ``_solid_field``)."""
    field, origin = _solid_field(p, VOXEL_M)
    inside = field > 0
    # Marching cubes makes two triangles per grid edge the surface crosses (measured: 2.01 ± 0.01
    # over all families), and that count scales with 1 / voxel².
    crossings = sum(int(np.count_nonzero(np.diff(inside, axis=axis))) for axis in range(3))
    wanted = VOXEL_M * np.sqrt(2 * crossings / TARGET_FACES)
    thinnest = min(p.upper_thickness_m, p.collar_thickness_m)
    h = float(min(wanted, thinnest / _WALL_PER_VOXEL))
    if h <= VOXEL_M * 1.02:
        return VOXEL_M, field, origin
    field, origin = _solid_field(p, h)
    return h, field, origin


def _extract_surface(p: ShoeParams) -> tuple[TriangleMesh, float]:
    """Closed, outward-oriented surface of the solid in G, one connected piece, and the voxel
    edge in metres it was extracted with."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from skimage.measure import marching_cubes

    h, field, origin = _choose_voxel(p)
    verts, faces, _, _ = marching_cubes(field, level=0.0, spacing=(h, h, h))
    verts = verts.astype(np.float64) + origin
    # Merge vertices marching cubes emitted twice at the same place, then drop faces that
    # collapsed onto an edge.
    _, first, inverse = np.unique(np.round(verts / (h * 1e-6)).astype(np.int64), axis=0,
                                  return_index=True, return_inverse=True)
    verts = verts[first]
    faces = inverse.reshape(-1)[faces]
    a, b, c = faces.T
    faces = faces[(a != b) & (b != c) & (a != c)]
    n = len(verts)
    edges = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    face_label = labels[faces[:, 0]]
    counts = np.bincount(face_label)
    faces = faces[counts[face_label] >= _MIN_COMPONENT_FRACTION * len(faces)]
    used = np.unique(faces)
    remap = np.full(n, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    mesh = TriangleMesh(verts[used], remap[faces])
    if mesh.volume() < 0:
        mesh = TriangleMesh(mesh.vertices, mesh.faces[:, ::-1])
    if not mesh.is_watertight() or mesh.volume() <= 0:
        raise GeometryError(f"shoe surface is not closed and outward (params {p})")
    return mesh, h


def _finger_direction(p: ShoeParams, goal_x: float) -> np.ndarray:
    """(3,) unit finger direction in G (and S) for a goal above the insole at ``goal_x``: +x,
    or down along the insole's chord where it falls more than ``MAX_FLAT_FINGER_DROP_RAD``."""
    z = _insole_z(p, np.array([goal_x, goal_x + FINGER_REACH_M]))
    drop = float(np.arctan2(z[0] - z[1], FINGER_REACH_M))
    if drop <= MAX_FLAT_FINGER_DROP_RAD:
        return np.array([1.0, 0.0, 0.0])
    return np.array([np.cos(drop), 0.0, -np.sin(drop)])


def _measure_opening(p: ShoeParams, step: float) -> dict[str, float]:
    """Figures of the opening in G, measured on an xy grid of ``step`` metres: extent, area,
    centroid x, insole height there and the rim's top heights."""
    ax = (p.opening_x1_frac - p.opening_x0_frac) * p.length_m / 2
    xc = (p.opening_x0_frac + p.opening_x1_frac) * p.length_m / 2
    ay = p.opening_width_m / 2
    xs = np.arange(xc - ax - step, xc + ax + 2 * step, step)
    ys = np.arange(-ay - step, ay + 2 * step, step)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    d = _outline_sdf(p, gx.ravel(), gy.ravel()).reshape(gx.shape)
    inside = _opening_field(p, gx, gy, d) > 0
    if not inside.any():
        raise GeometryError(f"shoe has no opening (params {p})")
    padded = np.pad(inside, 1)
    rim = inside & ~(padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:])
    rim_z = _outer_top_z(p, gx[rim], d[rim])
    centre_x = float(gx[inside].mean())
    return {
        "x_min": float(gx[inside].min()),
        "x_max": float(gx[inside].max()),
        "half_width": float(np.abs(gy[inside]).max()),
        "area": float(inside.sum() * step * step),
        "centre_x": centre_x,
        "insole_z": float(_insole_z(p, np.array([centre_x]))[0]),
        "rim_mean": float(rim_z.mean()),
        "rim_min": float(rim_z.min()),
        "rim_max": float(rim_z.max()),
    }
