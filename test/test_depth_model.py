"""The D435 depth model: σ(z) = σ_1m·z²·848/width, 1 mm quantisation, range limits, invalid
edges, grazing angles and dropout, checked on synthetic and rendered depth images."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.depth_model import DepthNoiseModel, depth_edges
from ptpnet_core.errors import CameraError, ConfigError
from ptpnet_core.materials import Material, TableMaterial
from ptpnet_core.mesh import TriangleMesh
from ptpnet_core.paths import config_dir
from ptpnet_core.render import Lighting, Scene, SceneRenderer, box_mesh, look_at, orbit_camera
from ptpnet_core.se3 import make_transform
from ptpnet_core.shoe import Shoe, ShoeGoal

CAMERA = PinholeCamera(640, 480, 615.96, 616.12, 321.53, 240.09)
# Noise, quantisation and range only: edges and dropout are tested on their own.
PLAIN = DepthNoiseModel(dropout_prob=0.0)


def _flat(z: float, shape=(480, 640)) -> tuple[np.ndarray, np.ndarray]:
    return np.full(shape, z, np.float32), np.ones(shape, np.float32)


def _measured_sigma(model: DepthNoiseModel, z: float, seed: int) -> float:
    depth, cosi = _flat(z)
    noisy = model.apply(depth, cosi, np.random.default_rng(seed))
    valid = noisy > 0
    return float(np.sqrt(np.mean((noisy[valid] - z) ** 2)))


def test_model_sigma_is_4_8_mm_at_1_m_for_640_px():
    # 3.6 mm at 848 px, scaled by 848 / 640.
    assert PLAIN.sigma(1.0, 848) == pytest.approx(0.0036)
    assert PLAIN.sigma(1.0, 640) == pytest.approx(0.0036 * 848 / 640)
    assert 0.0046 < PLAIN.sigma(1.0, 640) < 0.0049


@pytest.mark.parametrize("seed", range(3))
def test_sigma_at_1_m_on_a_rendered_fronto_parallel_plane(seed):
    # The camera looks straight down at the table from 1 m: every table pixel is at z = 1 m,
    # seen head-on. The shoe (a small box) stands off to one side and is masked out.
    shoe = _box_shoe((0.05, 0.05, 0.05))
    scene = Scene(shoe=shoe, T_W_shoe=make_transform(np.eye(3), [0.3, 0.25, 0]),
                  material=Material((0.5, 0.5, 0.5), (0.5, 0.5, 0.5)),
                  table=TableMaterial("cloth", (0.5, 0.4, 0.3), seed=seed), lighting=Lighting())
    T_camera_W = look_at([0, 0, 1.0], [0, 0, 0], up_W=[0, 1, 0])
    renderer = SceneRenderer(scene, CAMERA)
    frame = renderer.render(T_camera_W, np.random.default_rng(seed), PLAIN)
    table = ~frame.mask & (frame.depth_clean_m > 0)
    assert table.mean() > 0.9
    np.testing.assert_allclose(frame.depth_clean_m[table], 1.0, atol=1e-6)
    assert frame.cos_incidence[table].min() > 0.8
    valid = table & (frame.depth_m > 0)
    err = frame.depth_m[valid] - frame.depth_clean_m[valid]
    rms = float(np.sqrt(np.mean(err ** 2)))
    expected = PLAIN.sigma(1.0, CAMERA.width)
    assert abs(rms - expected) < 0.2 * expected, (rms, expected)
    assert abs(float(err.mean())) < 0.1 * expected


def test_sigma_grows_as_z_squared_between_0_5_and_1_5_m():
    sigmas = {z: _measured_sigma(PLAIN, z, seed=7) for z in (0.5, 1.0, 1.5)}
    for z, s in sigmas.items():
        model = PLAIN.sigma(z, 640)
        assert abs(s - model) < 0.2 * model, (z, s, model)
    ratio = sigmas[1.5] / sigmas[0.5]
    assert 9 * 0.8 < ratio < 9 * 1.2


def test_sigma_scales_inversely_with_width():
    depth, cosi = _flat(1.0, (240, 848))
    noisy = PLAIN.apply(depth, cosi, np.random.default_rng(3))
    rms = float(np.sqrt(np.mean((noisy[noisy > 0] - 1.0) ** 2)))
    assert abs(rms - 0.0036) < 0.2 * 0.0036


@pytest.mark.parametrize("seed", range(4))
def test_depth_is_quantised_to_1_mm(seed):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.2, 2.5, (120, 160)).astype(np.float32)
    # Smooth depth so that no pixel is an edge.
    depth[:] = depth.mean()
    depth += np.linspace(0, 0.01, 160, dtype=np.float32)
    noisy = PLAIN.apply(depth, np.ones_like(depth), rng)
    valid = noisy > 0
    assert valid.mean() > 0.99
    mm = noisy[valid].astype(np.float64) * 1000
    np.testing.assert_allclose(mm, np.rint(mm), atol=1e-3)


def test_without_quantisation_values_are_continuous():
    model = dataclasses.replace(PLAIN, quantisation_m=0.0)
    depth, cosi = _flat(0.8, (50, 50))
    mm = model.apply(depth, cosi, np.random.default_rng(0)).astype(np.float64) * 1000
    assert np.abs(mm - np.rint(mm)).max() > 0.1


def test_min_and_max_range_read_zero():
    # 640 px wide: σ scales with 848 / width, so a narrow test image would be very noisy.
    depth = np.concatenate([np.full((10, 640), 0.10), np.full((10, 640), 0.12),
                            np.full((10, 640), 2.9), np.full((10, 640), 3.2)]).astype(np.float32)
    # Neighbouring bands differ by far more than the edge threshold; look only at band cores.
    noisy = PLAIN.apply(depth, np.ones_like(depth), np.random.default_rng(0))
    assert (noisy[2:8] == 0).all(), "below min_range_m (0.11 m) must read 0"
    assert (noisy[12:18] > 0).all(), "just above min range must read"
    # σ(2.9 m) ≈ 4 cm, so a few readings cross the 3 m limit and are dropped.
    assert (noisy[22:28] > 0).mean() > 0.9
    assert (noisy[32:38] == 0).all(), "beyond max_range_m (3.0 m) must read 0"


def test_zero_stays_zero():
    depth = np.zeros((20, 20), np.float32)
    assert (PLAIN.apply(depth, np.ones_like(depth), np.random.default_rng(0)) == 0).all()


@pytest.mark.parametrize("width", [1, 2, 3])
def test_both_sides_of_a_depth_step_are_invalid(width):
    model = dataclasses.replace(PLAIN, edge_width_px=width)
    depth = np.full((30, 60), 1.0, np.float32)
    depth[:, 30:] = 0.6
    noisy = model.apply(depth, np.ones_like(depth), np.random.default_rng(0))
    # The jump lies between columns 29 and 30: `width` columns either side are lost.
    assert (noisy[:, 30 - width:30 + width] == 0).all()
    assert (noisy[:, :30 - width] > 0).all()
    assert (noisy[:, 30 + width:] > 0).all()


def test_a_sloped_plane_below_the_jump_threshold_is_not_an_edge():
    # A plane receding 0.5 % of its depth per pixel (a table seen ~20° above grazing).
    depth = (0.6 * 1.005 ** np.arange(80, dtype=np.float32))[:, None].repeat(40, 1)
    assert not depth_edges(depth, PLAIN.edge_jump_fraction).any()
    noisy = PLAIN.apply(depth, np.ones_like(depth), np.random.default_rng(0))
    assert (noisy > 0).all()


def test_edges_next_to_no_depth_are_invalid():
    depth = np.full((20, 20), 0.8, np.float32)
    depth[:, :5] = 0
    noisy = PLAIN.apply(depth, np.ones_like(depth), np.random.default_rng(0))
    assert (noisy[:, 5] == 0).all()
    assert (noisy[:, 6:] > 0).all()


def test_grazing_pixels_are_invalid():
    depth = np.full((20, 90), 0.7, np.float32)
    angle = np.radians(np.arange(90, dtype=np.float32))[None, :].repeat(20, 0)
    noisy = PLAIN.apply(depth, np.cos(angle), np.random.default_rng(0))
    assert (noisy[:, :80] > 0).all(), "up to 80° from the normal still reads"
    assert (noisy[:, 81:] == 0).all(), "beyond 80° reads 0"


def test_grazing_table_far_from_a_low_camera_is_invalid():
    # A camera 10° above the table: pixels towards the horizon see it beyond 80° from its normal.
    scene = Scene(shoe=_box_shoe((0.05, 0.05, 0.05)), T_W_shoe=np.eye(4),
                  material=Material((0.5, 0.5, 0.5), (0.5, 0.5, 0.5)),
                  table=TableMaterial("wood", (0.6, 0.4, 0.2)), table_size_m=(8.0, 8.0),
                  table_resolution_m=0.01)
    T_camera_W = orbit_camera([0, 0, 0], 0.6, np.radians(12), 0.0)
    frame = SceneRenderer(scene, CAMERA).render(T_camera_W, np.random.default_rng(0), PLAIN)
    table = ~frame.mask & (frame.depth_clean_m > 0)
    grazing = table & (frame.cos_incidence < math.cos(math.radians(80)))
    head_on = table & (frame.cos_incidence > math.cos(math.radians(75)))
    assert grazing.sum() > 1000 and head_on.sum() > 1000
    assert (frame.depth_m[grazing] == 0).all()
    assert (frame.depth_m[head_on] > 0).mean() > 0.95


def test_dropout_fraction():
    model = dataclasses.replace(PLAIN, dropout_prob=0.05)
    depth, cosi = _flat(1.0)
    noisy = model.apply(depth, cosi, np.random.default_rng(11))
    lost = float((noisy == 0).mean())
    assert 0.04 < lost < 0.06


def test_same_seed_same_noise_and_different_seed_differs():
    depth, cosi = _flat(0.9, (60, 80))
    a = PLAIN.apply(depth, cosi, np.random.default_rng(5))
    b = PLAIN.apply(depth, cosi, np.random.default_rng(5))
    c = PLAIN.apply(depth, cosi, np.random.default_rng(6))
    np.testing.assert_array_equal(a, b)
    assert (a != c).any()


def _reference_apply(model: DepthNoiseModel, depth: np.ndarray, cosi: np.ndarray,
                     rng: np.random.Generator) -> np.ndarray:
    """Slow, obvious version of ``DepthNoiseModel.apply`` drawing the same random numbers."""
    gauss = rng.standard_normal(depth.shape, dtype=np.float32)
    uniform = rng.random(depth.shape, dtype=np.float32) if model.dropout_prob > 0 else None
    height, width = depth.shape
    jump = np.zeros(depth.shape, bool)
    for r in range(height):
        for c in range(width):
            for rr, cc in ((r, c + 1), (r + 1, c)):
                if rr < height and cc < width:
                    a, b = float(depth[r, c]), float(depth[rr, cc])
                    if (a > 0) != (b > 0) or (a > 0 and abs(a - b) > model.edge_jump_fraction
                                              * min(a, b)):
                        jump[r, c] = jump[rr, cc] = True
    grow = model.edge_width_px - 1
    band = np.zeros_like(jump)
    for r, c in zip(*np.nonzero(jump), strict=True):
        band[max(0, r - grow):r + grow + 1, max(0, c - grow):c + grow + 1] = True
    sigma = model.sigma_1m_m * model.reference_width_px / width
    out = np.zeros(depth.shape, np.float32)
    for r in range(height):
        for c in range(width):
            z = float(depth[r, c])
            if (z <= 0 or not model.min_range_m <= z <= model.max_range_m or band[r, c]
                    or cosi[r, c] < math.cos(math.radians(model.max_incidence_deg))
                    or (uniform is not None and uniform[r, c] < model.dropout_prob)):
                continue
            noisy = z + sigma * z * z * float(gauss[r, c])
            noisy = math.floor(noisy / model.quantisation_m + 0.5) * model.quantisation_m
            out[r, c] = noisy if model.min_range_m <= noisy <= model.max_range_m else 0.0
    return out


@pytest.mark.parametrize("seed", range(5))
def test_fast_apply_matches_the_reference_on_random_scenes(seed):
    rng = np.random.default_rng(seed)
    model = DepthNoiseModel(edge_width_px=int(rng.integers(1, 4)), dropout_prob=0.02)
    # Random blocky depth with holes, slopes and out-of-range patches.
    depth = np.repeat(np.repeat(rng.uniform(0.05, 3.5, (6, 8)), 6, 0), 6, 1).astype(np.float32)
    depth *= (1 + 0.001 * np.arange(48))[None, :].astype(np.float32)
    depth[rng.random(depth.shape) < 0.03] = 0
    cosi = rng.uniform(0.0, 1.0, depth.shape).astype(np.float32)
    fast = model.apply(depth, cosi, np.random.default_rng(100 + seed))
    slow = _reference_apply(model, depth, cosi, np.random.default_rng(100 + seed))
    np.testing.assert_allclose(fast, slow, atol=1e-6)
    assert (fast > 0).any() and (fast == 0).any()


def test_loads_the_repository_config():
    model = DepthNoiseModel.from_yaml(config_dir() / "camera.yaml")
    assert model.sigma_1m_m == pytest.approx(0.0036)
    assert model.reference_width_px == 848
    assert model.quantisation_m == pytest.approx(0.001)
    assert model.min_range_m == pytest.approx(0.11)
    assert model.max_incidence_deg == pytest.approx(80)


def test_config_errors_name_the_field(tmp_path):
    with pytest.raises(ConfigError, match="sigma_1m_m must be >= 0"):
        DepthNoiseModel(sigma_1m_m=-1)
    with pytest.raises(ConfigError, match="max_range_m must be > min_range_m"):
        DepthNoiseModel(min_range_m=2.0, max_range_m=1.0)
    with pytest.raises(ConfigError, match="edge_width_px must be an integer >= 1"):
        DepthNoiseModel(edge_width_px=0)
    with pytest.raises(ConfigError, match="dropout_prob must be a number"):
        DepthNoiseModel(dropout_prob="lots")
    with pytest.raises(ConfigError, match=r"unknown keys \['sigma'\]"):
        DepthNoiseModel.from_dict({"sigma": 0.003})
    no_block = tmp_path / "camera.yaml"
    no_block.write_text("width: 640\n")
    with pytest.raises(ConfigError, match="has no depth_noise block"):
        DepthNoiseModel.from_yaml(no_block)
    with pytest.raises(ConfigError, match="does not exist"):
        DepthNoiseModel.from_yaml(tmp_path / "missing.yaml")


def test_mismatched_images_are_rejected():
    with pytest.raises(CameraError, match="must be the same"):
        PLAIN.apply(np.ones((4, 5)), np.ones((5, 4)), np.random.default_rng(0))


def _box_shoe(size) -> Shoe:
    mesh: TriangleMesh = box_mesh(size)
    return Shoe(name="box", family="scan", mesh=mesh, points=mesh.vertices,
                goal=ShoeGoal(np.zeros(3), np.array([1.0, 0, 0])))
