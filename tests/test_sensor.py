"""The depth-sensor model (occlupose.sim.sensor): realism checks, naive twins of the kernels, errors."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import optimize
from scipy.special import ndtr, ndtri

from occlupose.camera import Intrinsics
from occlupose.sim import scenario, sensor, simulate
from occlupose.sim.sensor import apply_sensor, incidence_angle_rad
from occlupose.sim.sensor_models import (KINECT_V1, KINECT_V2, REALSENSE_D435, SENSOR_PRESETS, DisparityQuantisation, Dropout,
                                         EdgeEffects, LateralNoise, ProjectorShadow, SensorModel)

from naive import (naive_apply_sensor, naive_deviates, naive_edges, naive_lateral, naive_measure, naive_shadow,
                   naive_theta_from_depth, naive_theta_from_normals, rays)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SKELTRACK = DATA / "depth" / "skeltrack_kinect_person_frames"
SMALL_K = Intrinsics(60.0, 62.0, 31.5, 19.5, 64, 40)


# ----------------------------------------------------------------------------------------------
# Scenes


def plane(k: Intrinsics, distance_m: float, tilt_rad: float = 0.0):
    """A wall through (0, 0, distance) turned by ``tilt`` about the camera y axis.

    Returns its exact z-depth (H, W) float32, its unit normals facing the camera (H, W, 3) and the
    true incidence angle (H, W).
    """
    normal = np.array([math.sin(tilt_rad), 0.0, math.cos(tilt_rad)])
    r = rays(k)
    depth = distance_m * normal[2] / (r @ normal)
    theta = np.arccos(np.abs(r @ normal) / np.linalg.norm(r, axis=-1))
    normals = np.broadcast_to(-normal, r.shape).astype(np.float32)
    return depth.astype(np.float32), normals, theta


def box_scene(k: Intrinsics, wall_m=2.5, box_m=1.2, rows=(180, 300), cols=(260, 380)) -> np.ndarray:
    depth = np.full(k.shape, wall_m, dtype=np.float32)
    depth[rows[0] : rows[1], cols[0] : cols[1]] = box_m
    return depth


def random_scene(seed: int, k: Intrinsics = SMALL_K) -> np.ndarray:
    """Seeded random depth: a tilted wall, boxes in front of it, and holes (0)."""
    rng = np.random.default_rng(seed)
    depth, _, _ = plane(k, rng.uniform(1.5, 3.5), rng.uniform(-0.6, 0.6))
    h, w = k.shape
    for _ in range(6):
        v0, u0 = rng.integers(0, h - 4), rng.integers(0, w - 4)
        v1, u1 = v0 + rng.integers(3, 15), u0 + rng.integers(3, 20)
        depth[v0:v1, u0:u1] = rng.uniform(0.3, 1.4) if rng.random() < 0.8 else 0.0
    depth[rng.random(k.shape) < 0.02] = 0.0
    depth[depth > 0] += rng.normal(0, 0.003, (depth > 0).sum()).astype(np.float32)
    return depth


def small(model: SensorModel) -> SensorModel:
    return dataclasses.replace(model, intrinsics=SMALL_K)


def level_spacing_mm(values_mm: np.ndarray, centre_mm: float, half_window_mm: float = 60.0) -> float:
    """Mean spacing of the distinct depth levels within ``centre +- half_window``."""
    levels = np.unique(values_mm[np.abs(values_mm - centre_mm) <= half_window_mm])
    assert levels.size >= 5, f"too few depth levels near {centre_mm} mm: {levels}"
    return float((levels[-1] - levels[0]) / (levels.size - 1))


# ----------------------------------------------------------------------------------------------
# Fast == naive on seeded random inputs


def test_deviates_kernel_matches_bit_splitting_and_the_inverse_normal_cdf():
    raw = np.random.default_rng(0).bit_generator.random_raw(2 * 3000).reshape(2, 50, 60)
    fast = np.empty((6, 50, 60), dtype=np.float32)
    sensor._deviates_kernel(raw, sensor._NORMAL_TABLE, fast)
    naive = naive_deviates(raw)
    np.testing.assert_allclose(fast[4:], naive[4:], atol=1e-7)
    inner = np.abs(fast[:4]) < 4.0  # np.interp clamps beyond the table; the kernel extrapolates
    np.testing.assert_allclose(fast[:4][inner], naive[:4][inner], atol=1e-5)
    central = np.abs(fast[:4]) < 3
    np.testing.assert_allclose(fast[:4][central], ndtri(_uniforms(raw))[central], atol=2e-3)


def _uniforms(raw):
    """The first four 21-bit uniforms of each pixel, (4, H, W) float64."""
    fields = [(raw[j // 3] >> np.uint64(21 * (j % 3))) & np.uint64(2**21 - 1) for j in range(4)]
    return np.stack([(f.astype(np.float64) + 0.5) / 2**21 for f in fields])


def test_normal_deviates_have_unit_variance_and_light_tails():
    raw = np.random.default_rng(1).bit_generator.random_raw(2 * 480 * 640).reshape(2, 480, 640)
    out = np.empty((6, 480, 640), dtype=np.float32)
    sensor._deviates_kernel(raw, sensor._NORMAL_TABLE, out)
    normals, uniforms = out[:4].astype(np.float64), out[4:].astype(np.float64)
    assert abs(normals.mean()) < 0.005 and abs(normals.std() - 1.0) < 0.003
    assert abs(np.mean(normals**4) - 3.0) < 0.05 and np.abs(normals).max() < 4.2
    assert 0 < uniforms.min() and uniforms.max() < 1 and abs(uniforms.mean() - 0.5) < 0.002


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_theta_kernels_match_naive(seed):
    depth = random_scene(seed)
    fast = incidence_angle_rad(depth, SMALL_K, jump_fraction=0.05)
    np.testing.assert_allclose(fast, naive_theta_from_depth(depth, SMALL_K, 0.05), atol=2e-5)
    normals = np.random.default_rng(seed).normal(size=depth.shape + (3,))
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    fast = incidence_angle_rad(depth, SMALL_K, normals)
    np.testing.assert_allclose(fast, naive_theta_from_normals(depth, normals, SMALL_K), atol=2e-5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lateral_edge_shadow_and_measure_kernels_match_naive(seed):
    model = dataclasses.replace(small(KINECT_V2), edges=EdgeEffects(1, 0.05, 0.3, 0.4), dropout=Dropout(0.05),
                                disparity=DisparityQuantisation(sigma_d=0.5), shadow=ProjectorShadow())
    rng = np.random.default_rng(seed)
    depth = random_scene(seed)
    theta = incidence_angle_rad(depth, SMALL_K)
    n_u, n_v, n_z, n_d = rng.normal(size=(4,) + depth.shape).astype(np.float32)
    u_edge, u_drop = rng.random((2,) + depth.shape).astype(np.float32)
    depth_j, theta_j = np.empty_like(depth), np.empty_like(theta)
    sensor._lateral_kernel(depth, theta, n_u, n_v, 1.5, 0.2, model.max_incidence_rad, depth_j, theta_j)
    naive_model = dataclasses.replace(model, lateral=LateralNoise(1.5, 0.2))
    expected_depth, expected_theta = naive_lateral(depth, theta, n_u, n_v, naive_model)
    np.testing.assert_array_equal(depth_j, expected_depth)
    np.testing.assert_array_equal(theta_j, expected_theta)
    assert (depth_j != depth).mean() > 0.1  # the jitter moved things

    for radius in (1, 2):
        edge, partner = np.empty(depth.shape, np.uint8), np.empty(depth.shape, np.float32)
        sensor._edge_kernel(depth_j, radius, 0.05, edge, partner)
        naive_edge, naive_partner = naive_edges(depth_j, radius, 0.05)
        np.testing.assert_array_equal(edge.astype(bool), naive_edge)
        np.testing.assert_allclose(partner, naive_partner, atol=1e-7)
        assert 0.05 < naive_edge.mean() < 0.9

    for baseline, tolerance, s in ((0.075, 0.01, 4), (-0.3, 0.0, 2), (0.12, 0.05, 3)):
        shadow = np.empty(depth.shape, np.uint8)
        sensor._shadow_kernel(depth_j, SMALL_K.fx * baseline, tolerance, s, shadow)
        naive = naive_shadow(depth_j, SMALL_K.fx * baseline, tolerance, s)
        np.testing.assert_array_equal(shadow.astype(bool), naive)
        assert naive.sum() > 10

    a, q = model.axial, model.disparity
    out = np.empty(depth.shape, np.float32)
    sensor._measure_kernel(depth_j, theta_j, edge, partner, shadow, n_z, n_d, u_edge, u_drop,
                           a.c0_m, a.c1, a.c2_per_m, a.z0_m, a.angle_gain, a.angle_power, model.max_incidence_rad,
                           True, q.scale_m, q.offset, q.sigma_d, model.storage_step_m, 0.3, 0.4, 0.05,
                           model.dropout.grazing_start_rad, model.near_m, model.far_m, out)
    naive = naive_measure(depth_j, theta_j, edge.astype(bool), partner, shadow.astype(bool), n_z, n_d, u_edge, u_drop, model)
    np.testing.assert_array_equal(out == 0, naive == 0)
    np.testing.assert_allclose(out, naive, atol=2e-6)


@pytest.mark.parametrize("preset, seed", [(KINECT_V1, 0), (KINECT_V2, 1), (KINECT_V1, 2), (REALSENSE_D435, 3)])
def test_apply_sensor_matches_the_naive_pipeline(preset, seed):
    model = small(preset)
    depth = random_scene(seed)
    fast = apply_sensor(depth, model, np.random.default_rng(seed))
    naive = naive_apply_sensor(depth, model, np.random.default_rng(seed))
    np.testing.assert_array_equal(fast == 0, naive == 0)
    np.testing.assert_allclose(fast, naive, atol=2e-6)
    assert 0.1 < (fast == 0).mean() < 0.9


# ----------------------------------------------------------------------------------------------
# Geometry


def test_presets_expose_their_intrinsics():
    assert KINECT_V1.intrinsics == Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
    assert KINECT_V2.intrinsics == Intrinsics(365.0, 365.0, 256.0, 212.0, 512, 424)
    assert KINECT_V1.shadow.baseline_m == 0.075 and KINECT_V2.shadow is None and KINECT_V2.disparity is None
    assert (KINECT_V1.near_m, KINECT_V1.far_m, KINECT_V2.near_m, KINECT_V2.far_m) == (0.5, 8.0, 0.5, 4.5)


@pytest.mark.parametrize("tilt_deg", [0.0, 25.0, -50.0])
def test_estimated_incidence_angle_is_exact_on_planes_and_agrees_with_normals(tilt_deg):
    depth, normals, theta = plane(KINECT_V1.intrinsics, 2.0, math.radians(tilt_deg))
    np.testing.assert_allclose(incidence_angle_rad(depth, KINECT_V1.intrinsics), theta, atol=2e-4)
    np.testing.assert_allclose(incidence_angle_rad(depth, KINECT_V1.intrinsics, normals), theta, atol=1e-4)  # acos near 0


def test_published_noise_values():
    z = np.array([1.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(KINECT_V1.axial_sigma_m(z, 0.0), [0.0019, 0.0061, 0.0140, 0.0258], atol=1e-4)
    np.testing.assert_allclose(KINECT_V2.axial_sigma_m(z, 0.0), [0.0013, 0.0017, 0.0027, 0.0043], atol=1e-4)
    np.testing.assert_allclose(KINECT_V1.lateral_sigma_px(math.radians(45)), 0.835)
    np.testing.assert_allclose(KINECT_V1.disparity.step_m(2.0), 2.85e-3 * 4, rtol=0.01)


def test_projector_shadow_of_a_box_is_the_predicted_band_on_its_minus_x_side():
    k = KINECT_V1.intrinsics
    depth = box_scene(k)
    shadow = np.empty(k.shape, np.uint8)
    sensor._shadow_kernel(depth, k.fx * 0.075, 0.01, 4, shadow)
    width = k.fx * 0.075 * (1 / 1.2 - 1 / 2.5)  # 17.1 px
    rows = shadow[180:300]
    assert np.all(np.abs(rows.sum(axis=1) - width) <= 1)
    assert rows[:, : 260 - 19].sum() == 0 and rows[:, 260:].sum() == 0 and shadow[:180].sum() == 0


# ----------------------------------------------------------------------------------------------
# Realism: quantisation


@pytest.mark.parametrize("z_m, published_mm", [(1.0, 3), (1.25, 5), (1.5, 6), (2.0, 11)])
def test_quantisation_steps_of_a_tilted_wall_match_the_published_values(z_m, published_mm):
    depth, _, _ = plane(KINECT_V1.intrinsics, z_m, math.radians(15))
    measured = apply_sensor(depth, KINECT_V1, np.random.default_rng(3))
    spacing = level_spacing_mm(np.round(measured[measured > 0] * 1000), z_m * 1000)
    assert spacing == pytest.approx(2.85e-3 * z_m**2 * 1000, rel=0.15)
    assert spacing == pytest.approx(published_mm, rel=0.15)


@pytest.mark.skipif(not SKELTRACK.is_dir(), reason=f"real Kinect frames not found at {SKELTRACK} (../shared/data is a developer resource)")
def test_quantisation_steps_match_real_kinect_v1_frames():
    files = sorted(SKELTRACK.glob("*.u16le"))
    assert files, f"no *.u16le frames in {SKELTRACK}"
    real_mm = np.concatenate([np.unique(np.fromfile(f, "<u2")) for f in files]).astype(np.float64)
    real_mm = real_mm[real_mm > 0]
    for z_m in (1.0, 1.25, 1.5, 2.0):
        depth, _, _ = plane(KINECT_V1.intrinsics, z_m, math.radians(15))
        measured = apply_sensor(depth, KINECT_V1, np.random.default_rng(4))
        simulated = level_spacing_mm(np.round(measured[measured > 0] * 1000), z_m * 1000)
        real = level_spacing_mm(real_mm, z_m * 1000)
        assert simulated == pytest.approx(real, rel=0.15), f"at {z_m} m: simulated {simulated:.2f} mm, real {real:.2f} mm"


# ----------------------------------------------------------------------------------------------
# Realism: axial noise against distance


def _wall_error(model: SensorModel, z_m: float, seed: int):
    depth, _, theta = plane(model.intrinsics, z_m)
    measured = apply_sensor(depth, model, np.random.default_rng(seed))
    valid = measured > 0
    assert valid.mean() > 0.98
    return (measured[valid].astype(np.float64) - depth[valid]), theta[valid], depth[valid].astype(np.float64)


def quantised_error_std(z_m: float, sigma_m: float, q: DisparityQuantisation, storage_m: float) -> float:
    """Exact std of the reading of a wall at ``z_m`` with Gaussian noise ``sigma_m``, then disparity and storage rounding.

    Sums over the disparity levels: level ``d`` holds noisy depths in
    ``[scale / (offset - d + 1/2), scale / (offset - d - 1/2))`` and reads ``scale / (offset - d)``.
    """
    centre = math.floor(q.offset - q.scale_m / z_m)
    d = np.arange(centre - 40, centre + 41, dtype=np.float64)
    lo, hi = q.scale_m / (q.offset - d + 0.5), q.scale_m / (q.offset - d - 0.5)
    p = ndtr((hi - z_m) / sigma_m) - ndtr((lo - z_m) / sigma_m)
    value = np.round(q.scale_m / (q.offset - d) / storage_m) * storage_m
    assert abs(p.sum() - 1) < 1e-9
    mean = np.sum(p * value)
    return float(np.sqrt(np.sum(p * (value - mean) ** 2)))


@pytest.mark.parametrize("z_m", [0.75, 1.0, 1.5, 2.0, 3.0, 4.0])
def test_kinect_v1_noise_against_distance_follows_nguyen(z_m):
    unquantised = dataclasses.replace(KINECT_V1, disparity=None, storage_step_m=0.0)
    error, theta, z = _wall_error(unquantised, z_m, seed=int(z_m * 100))
    predicted = np.sqrt(np.mean(KINECT_V1.axial_sigma_m(z, theta) ** 2))
    assert error.std() == pytest.approx(predicted, rel=0.01)
    assert abs(error.mean()) < 0.01 * predicted
    # quantised to disparity levels, then stored in millimetres, as the sensor does
    error, theta, z = _wall_error(KINECT_V1, z_m, seed=int(z_m * 100) + 1)
    sigma = np.sqrt(np.mean(KINECT_V1.axial_sigma_m(z, theta) ** 2))
    predicted = quantised_error_std(z_m, sigma, KINECT_V1.disparity, KINECT_V1.storage_step_m)
    assert error.std() == pytest.approx(predicted, rel=0.02)
    # Widrow: a uniform rounding error of one disparity step adds Delta^2 / 12 in variance
    widrow = np.sqrt(sigma**2 + KINECT_V1.disparity.step_m(z_m) ** 2 / 12)
    assert error.std() == pytest.approx(widrow, rel=0.10)


@pytest.mark.parametrize("z_m", [0.75, 1.0, 2.0, 3.0, 4.0])
def test_kinect_v2_noise_against_distance_follows_fankhauser(z_m):
    error, theta, z = _wall_error(KINECT_V2, z_m, seed=int(z_m * 100))
    predicted = np.sqrt(np.mean(KINECT_V2.axial_sigma_m(z, theta) ** 2 + 1e-6 / 12))
    assert error.std() == pytest.approx(predicted, rel=0.02)


# ----------------------------------------------------------------------------------------------
# Realism: missing data at edges


def test_kinect_v1_loses_a_band_along_a_box_outline_mostly_on_the_projector_shadow_side():
    model = dataclasses.replace(KINECT_V1, dropout=Dropout(prob=0.0))
    k = model.intrinsics
    depth = box_scene(k)
    measured = apply_sensor(depth, model, np.random.default_rng(5))
    missing = measured[200:280] == 0
    left = missing[:, 260 - 30 : 262].sum(axis=1).mean()
    right = missing[:, 378 : 380 + 30].sum(axis=1).mean()
    width = k.fx * 0.075 * (1 / 1.2 - 1 / 2.5)
    assert width <= left <= width + 4
    assert 0.2 < right < 3 and left > 5 * right
    top = (measured[178:182, 270:370] == 0).mean()
    bottom = (measured[298:302, 270:370] == 0).mean()
    assert 0.1 < top < 0.8 and 0.1 < bottom < 0.8
    flat = np.ones(k.shape, bool)
    flat[180 - 4 : 300 + 4, 260 - 22 : 380 + 4] = False
    flat[180 + 4 : 300 - 4, 260 + 4 : 380 - 4] = True
    assert (measured[flat] == 0).sum() == 0


def test_kinect_v2_edges_have_flying_pixels_and_symmetric_dropout_without_a_shadow():
    model = dataclasses.replace(KINECT_V2, dropout=Dropout(prob=0.0))
    k = model.intrinsics
    depth = box_scene(k, rows=(150, 270), cols=(200, 320))
    measured = apply_sensor(depth, model, np.random.default_rng(6))
    missing = measured[170:250] == 0
    left = missing[:, 200 - 30 : 202].sum(axis=1).mean()
    right = missing[:, 318 : 320 + 30].sum(axis=1).mean()
    assert 0.2 < left < 3 and 0.2 < right < 3 and 0.5 < left / right < 2
    flying = (measured > 1.3) & (measured < 2.4)
    assert flying.sum() > 100
    rows, cols = np.nonzero(flying)
    assert rows.min() >= 147 and rows.max() <= 272 and cols.min() >= 197 and cols.max() <= 322
    flat = np.ones(k.shape, bool)
    flat[150 - 4 : 270 + 4, 200 - 4 : 320 + 4] = False
    flat[150 + 4 : 270 - 4, 200 + 4 : 320 - 4] = True
    assert (measured[flat] == 0).sum() == 0
    assert np.abs(measured[flat] - depth[flat]).max() < 0.05


# ----------------------------------------------------------------------------------------------
# Range, dropout, reproducibility


@pytest.mark.parametrize("preset", [KINECT_V1, KINECT_V2])
def test_near_and_far_limits(preset):
    rng = np.random.default_rng(7)
    far = preset.far_m
    for z_m, valid_fraction in ((0.45, 0.0), (far + 1.0, 0.0), (0.55, 0.99), (far - 0.2 * far / 4.5, 0.95)):
        depth, _, _ = plane(preset.intrinsics, z_m)
        measured = apply_sensor(depth, preset, rng)
        if valid_fraction == 0.0:
            assert (measured == 0).all(), f"readings at {z_m} m"
        else:
            assert (measured > 0).mean() > valid_fraction
            assert preset.near_m <= measured[measured > 0].min() and measured.max() <= preset.far_m
    custom = dataclasses.replace(preset, near_m=1.0, far_m=2.0)
    for z_m, expect_valid in ((0.9, False), (1.5, True), (2.2, False)):
        measured = apply_sensor(plane(preset.intrinsics, z_m)[0], custom, rng)
        assert ((measured > 0).mean() > 0.98) if expect_valid else (measured == 0).all()


@pytest.mark.parametrize("preset", [KINECT_V1, KINECT_V2])
@pytest.mark.parametrize("prob", [0.0, 0.1, 0.3])
def test_random_dropout_rate_matches_its_parameter(preset, prob):
    model = dataclasses.replace(preset, dropout=Dropout(prob=prob))
    depth, _, _ = plane(preset.intrinsics, 1.5)
    measured = apply_sensor(depth, model, np.random.default_rng(8))
    tolerance = 4 * math.sqrt(max(prob * (1 - prob), 1e-12) / depth.size)
    assert abs((measured == 0).mean() - prob) <= tolerance


def test_grazing_surfaces_drop_out_more():
    model = dataclasses.replace(KINECT_V1, dropout=Dropout(prob=0.01))
    depth, _, _ = plane(model.intrinsics, 1.5)
    _, normals, _ = plane(model.intrinsics, 1.5, math.radians(78))  # normals of a steep wall
    theta = naive_theta_from_normals(depth, normals, model.intrinsics)
    assert theta.max() > math.radians(85) and theta.min() < math.radians(60)
    measured = apply_sensor(depth, model, np.random.default_rng(9), normals_camera=normals)
    assert (measured == 0).mean() == pytest.approx(model.dropout.probability(theta).mean(), abs=0.005)


@pytest.mark.parametrize("preset", [KINECT_V1, KINECT_V2])
def test_same_seed_same_image_and_input_not_mutated(preset):
    depth = box_scene(preset.intrinsics, rows=(100, 200), cols=(150, 250))
    _, normals, _ = plane(preset.intrinsics, 2.5)
    depth_copy, normals_copy = depth.copy(), normals.copy()
    first = apply_sensor(depth, preset, np.random.default_rng(10), normals)
    again = apply_sensor(depth, preset, np.random.default_rng(10), normals)
    other = apply_sensor(depth, preset, np.random.default_rng(11), normals)
    assert first.dtype == np.float32 and first.shape == preset.intrinsics.shape
    np.testing.assert_array_equal(first, again)
    assert (first != other).mean() > 0.3
    np.testing.assert_array_equal(depth, depth_copy)
    np.testing.assert_array_equal(normals, normals_copy)


# ----------------------------------------------------------------------------------------------
# Errors


def _bad(array, where, value):
    array = array.copy()
    array[where] = value
    return array


@pytest.mark.parametrize("depth, match", [
    (_bad(np.ones((40, 64), np.float32), (3, 5), np.nan), r"Expected finite depth_clean_m.*nan.*\(3, 5\)"),
    (_bad(np.ones((40, 64)), (0, 0), np.inf), r"Expected finite depth_clean_m.*inf"),
    (_bad(np.ones((40, 64)), (2, 1), -0.5), r"Expected non-negative depth_clean_m.*-0.5.*\(2, 1\)"),
    (np.ones(40 * 64), r"Expected depth_clean_m with shape \(40, 64\).*got shape \(2560,\)"),
    (np.ones((40, 64, 1)), r"Expected depth_clean_m with shape \(40, 64\).*got shape \(40, 64, 1\)"),
    (np.ones((64, 40)), r"Expected depth_clean_m with shape \(40, 64\).*got shape \(64, 40\)"),
    (np.full((40, 64), "1"), r"Expected depth_clean_m a real-valued.*dtype <U1"),
    (np.ones((40, 64), bool), r"Expected depth_clean_m a real-valued.*dtype bool"),
])
def test_bad_depth_raises(depth, match):
    with pytest.raises(ValueError, match=match):
        apply_sensor(depth, small(KINECT_V1), np.random.default_rng(0))


def test_bad_normals_model_and_rng_raise():
    model, depth, rng = small(KINECT_V1), np.ones((40, 64), np.float32), np.random.default_rng(0)
    normals = np.zeros((40, 64, 3))
    normals[..., 2] = -1.0
    with pytest.raises(ValueError, match=r"Expected normals_camera with shape \(40, 64, 3\).*got shape \(40, 64\)"):
        apply_sensor(depth, model, rng, normals[..., 0])
    with pytest.raises(ValueError, match=r"Expected unit normals_camera.*norms from 2"):
        apply_sensor(depth, model, rng, normals * 2)
    with pytest.raises(ValueError, match=r"Expected finite normals_camera"):
        apply_sensor(depth, model, rng, _bad(normals, (1, 1, 0), np.nan))
    apply_sensor(_bad(depth, (1, 1), 0.0), model, rng, _bad(normals, (1, 1, 0), np.nan))  # no depth, normal unused
    with pytest.raises(ValueError, match=r"Expected rng a numpy.random.Generator, got int"):
        apply_sensor(depth, model, 0)
    with pytest.raises(ValueError, match=r"Expected rng a numpy.random.Generator, got RandomState"):
        apply_sensor(depth, model, np.random.RandomState(0))
    with pytest.raises(ValueError, match=r"Expected model a SensorModel, got Intrinsics"):
        apply_sensor(depth, SMALL_K, rng)
    with pytest.raises(ValueError, match=r"Expected intrinsics an Intrinsics, got tuple"):
        incidence_angle_rad(depth, (60, 60, 32, 20))


@pytest.mark.parametrize("make, match", [
    (lambda: Dropout(prob=1.5), r"Expected Dropout.prob a finite number >= 0.0 and <= 1.0, got 1.5"),
    (lambda: Dropout(grazing_start_rad=2.0), r"Expected Dropout.grazing_start_rad"),
    (lambda: EdgeEffects(dropout_prob=0.7, flying_prob=0.5), r"dropout_prob \+ flying_prob <= 1, got 0.7 \+ 0.5"),
    (lambda: EdgeEffects(radius_px=1.5), r"Expected EdgeEffects.radius_px an integer in 0..8, got 1.5"),
    (lambda: EdgeEffects(jump_fraction=0.0), r"Expected EdgeEffects.jump_fraction a finite number > 0.0"),
    (lambda: ProjectorShadow(supersample=1), r"Expected ProjectorShadow.supersample an integer in 2..16, got 1"),
    (lambda: DisparityQuantisation(scale_m=float("nan")), r"Expected DisparityQuantisation.scale_m a finite number"),
    (lambda: dataclasses.replace(KINECT_V1, far_m=0.4), r"Expected SensorModel.far_m a finite number > 0.5"),
    (lambda: dataclasses.replace(KINECT_V1, near_m=-1.0), r"Expected SensorModel.near_m a finite number >= 0.0"),
    (lambda: dataclasses.replace(KINECT_V1, shadow="yes"), r"Expected SensorModel.shadow a ProjectorShadow or None, got str"),
    (lambda: dataclasses.replace(KINECT_V1, intrinsics=Intrinsics(525, 525, 320, 240, 640, 480, (0.1, 0, 0, 0, 0))),
     r"Expected undistorted \(pinhole\) intrinsics"),
])
def test_bad_parameters_raise(make, match):
    with pytest.raises(ValueError, match=match):
        make()


# ----------------------------------------------------------------------------------------------
# The presets (issue 18): resolution, field of view, working range, noise; the scenario's sensor names

AZURE_RECORDING = DATA / "real" / "pyk4a" / "recording.mkv"
SENSORS_DOC = Path(__file__).resolve().parents[1] / "docs" / "sensors.md"
#: Per preset, as tabled in docs/sensors.md: (width, height), the field of view its pinhole spans (deg, h x v),
#: the device's nominal field of view (its spec sheet) and its working range (m).
PRESET_TABLE = {
    "kinect_v1": ((640, 480), (62.7, 49.1), (57.0, 43.0), (0.5, 8.0)),
    "kinect_v2": ((512, 424), (70.1, 60.3), (70.6, 60.0), (0.5, 4.5)),
    "azure_kinect_nfov_unbinned": ((640, 576), (64.7, 58.9), (75.0, 65.0), (0.5, 3.86)),
    "azure_kinect_wfov_binned": ((512, 512), (120.0, 120.0), (120.0, 120.0), (0.25, 2.88)),
    "realsense_d435": ((848, 480), (87.0, 56.5), (87.0, 58.0), (0.3, 3.0)),
}
#: Presets whose pinhole does not span the nominal field of view, and why (docs/sensors.md).
NOT_FOV_MATCHED = {"kinect_v1": "ROS default f = 525 px, kept as it was",
                   "azure_kinect_nfov_unbinned": "a real calibration without its lens distortion"}
PRESETS = list(SENSOR_PRESETS.values())


def fov_deg(k: Intrinsics) -> tuple[float, float]:
    """Horizontal and vertical field of view of a pinhole, from the outer edges of the outer pixels."""
    h = math.atan((k.cx + 0.5) / k.fx) + math.atan((k.width - 0.5 - k.cx) / k.fx)
    v = math.atan((k.cy + 0.5) / k.fy) + math.atan((k.height - 0.5 - k.cy) / k.fy)
    return math.degrees(h), math.degrees(v)


def test_the_registry_lists_every_preset_once_under_its_own_name_and_the_docs_table_them_all():
    assert list(SENSOR_PRESETS) == list(PRESET_TABLE)
    assert all(name == model.name for name, model in SENSOR_PRESETS.items())
    doc = SENSORS_DOC.read_text(encoding="utf-8")
    assert all(f"`{name}`" in doc for name in SENSOR_PRESETS)


@pytest.mark.parametrize("model", PRESETS, ids=list(SENSOR_PRESETS))
def test_every_preset_has_its_resolution_a_pinhole_and_its_working_range(model):
    (width, height), _, _, (near_m, far_m) = PRESET_TABLE[model.name]
    k = model.intrinsics
    assert (k.width, k.height) == (width, height) and k.shape == (height, width)
    assert not k.has_distortion and 0 < k.cx < width - 1 and 0 < k.cy < height - 1
    assert (model.near_m, model.far_m) == (near_m, far_m)
    measured = apply_sensor(np.full(k.shape, (near_m + far_m) / 2, np.float32), model, np.random.default_rng(20))
    assert measured.shape == (height, width) and measured.dtype == np.float32


@pytest.mark.parametrize("model", PRESETS, ids=list(SENSOR_PRESETS))
def test_the_pinhole_field_of_view_is_the_documented_one(model):
    _, pinhole, nominal, _ = PRESET_TABLE[model.name]
    computed = fov_deg(model.intrinsics)
    np.testing.assert_allclose(computed, pinhole, atol=0.1)
    if model.name not in NOT_FOV_MATCHED:
        np.testing.assert_allclose(computed, nominal, atol=2.0)


def _azure_depth_calibration(path: Path) -> list[float]:
    """The depth camera's 14 normalised parameters (cx cy fx fy k1-k6 codx cody p2 p1) from the .mkv's calibration.json."""
    raw = path.read_bytes()
    start = raw.rfind(b"{", 0, raw.find(b'"CalibrationInformation"'))
    assert start >= 0, f"no calibration.json attachment in {path}"
    calibration, _ = json.JSONDecoder().raw_decode(raw[start:].decode("latin-1"))
    cameras = calibration["CalibrationInformation"]["Cameras"]
    depth = next(c for c in cameras if c["Purpose"] == "CALIBRATION_CameraPurposeDepth")
    assert (depth["SensorWidth"], depth["SensorHeight"]) == (1024, 1024)
    return depth["Intrinsics"]["ModelParameters"]


def _distorted_fov_deg(params, binned_px: int, crop_px: tuple[int, int], size: tuple[int, int]) -> tuple[float, float]:
    """Field of view of a depth mode with its rational (k1-k6) and tangential distortion, as the Sensor SDK maps it."""
    cx, cy, fx, fy = params[0] * binned_px - crop_px[0] - 0.5, params[1] * binned_px - crop_px[1] - 0.5, params[2] * binned_px, params[3] * binned_px
    k1, k2, k3, k4, k5, k6, _, _, p2, p1 = params[4:]

    def distort(xy):
        x, y = xy
        r2 = x * x + y * y
        g = (1 + k1 * r2 + k2 * r2**2 + k3 * r2**3) / (1 + k4 * r2 + k5 * r2**2 + k6 * r2**3)
        return np.array([x * g + 2 * p1 * x * y + p2 * (r2 + 2 * x * x), y * g + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y])

    def angle_deg(u, v):
        target = np.array([(u - cx) / fx, (v - cy) / fy])
        solution = optimize.root(lambda xy: distort(xy) - target, target, tol=1e-12)
        assert solution.success
        return math.degrees(math.atan(np.hypot(*solution.x)))

    width, height = size
    return angle_deg(-0.5, cy) + angle_deg(width - 0.5, cy), angle_deg(cx, -0.5) + angle_deg(cx, height - 0.5)


@pytest.mark.skipif(not AZURE_RECORDING.is_file(), reason=f"Azure Kinect recording not found at {AZURE_RECORDING} (../shared/data is a developer resource)")
def test_azure_presets_against_a_real_factory_calibration():
    params = _azure_depth_calibration(AZURE_RECORDING)
    nfov = SENSOR_PRESETS["azure_kinect_nfov_unbinned"].intrinsics
    real = (params[2] * 1024, params[3] * 1024, params[0] * 1024 - 192.5, params[1] * 1024 - 180.5)
    np.testing.assert_allclose((nfov.fx, nfov.fy, nfov.cx, nfov.cy), real, atol=0.01)
    # with its lens distortion, that calibration spans the spec's 75 x 65 deg (NFOV) and 120 x 120 deg (WFOV)
    np.testing.assert_allclose(_distorted_fov_deg(params, 1024, (192, 180), (640, 576)), (75.0, 65.0), atol=2.0)
    np.testing.assert_allclose(_distorted_fov_deg(params, 512, (0, 0), (512, 512)), (120.0, 120.0), atol=1.0)
    # a pinhole at the real WFOV focal length would span only about 91 deg: why the preset's f is matched to 120
    real_wfov = Intrinsics(params[2] * 512, params[3] * 512, params[0] * 512 - 0.5, params[1] * 512 - 0.5, 512, 512)
    assert max(fov_deg(real_wfov)) < 95.0


@pytest.mark.parametrize("fraction", [0.5, 0.9])
@pytest.mark.parametrize("model", PRESETS, ids=list(SENSOR_PRESETS))
def test_a_wall_inside_the_range_reads_with_the_modelled_noise(model, fraction):
    z_m = model.near_m + fraction * (model.far_m - model.near_m)
    error, theta, z = _wall_error(model, z_m, seed=int(z_m * 100) + 21)
    sigma = np.sqrt(np.mean(model.axial_sigma_m(z, theta) ** 2))
    if model.disparity is None:
        predicted = np.sqrt(sigma**2 + model.storage_step_m**2 / 12)
    else:
        predicted = quantised_error_std(z_m, sigma, model.disparity, model.storage_step_m)
    assert error.std() == pytest.approx(predicted, rel=0.03)
    assert abs(error.mean()) < 0.05 * predicted + 1e-4


def clear_of(model: SensorModel, limit_m: float, side: float) -> float:
    """The wall distance just beyond ``limit_m`` (side +1) or short of it (-1) whose readings all stay on that side.

    The noise band: 4.2 axial sigma (the normal deviates end at 4.14), one disparity step and one storage step.
    """
    _, _, theta = plane(model.intrinsics, limit_m)
    z_m = limit_m
    for _ in range(20):
        step_m = 0.0 if model.disparity is None else float(model.disparity.step_m(z_m))
        z_m = limit_m + side * (4.2 * float(model.axial_sigma_m(z_m, theta).max()) + step_m + model.storage_step_m)
    return z_m


@pytest.mark.parametrize("model", PRESETS, ids=list(SENSOR_PRESETS))
def test_walls_beyond_far_or_nearer_than_near_give_no_reading(model):
    rng = np.random.default_rng(22)
    assert model.far_m < clear_of(model, model.far_m, +1) < 1.25 * model.far_m
    for z_m in (clear_of(model, model.far_m, +1), model.far_m + 1.0, clear_of(model, model.near_m, -1), 0.8 * model.near_m):
        assert (apply_sensor(plane(model.intrinsics, z_m)[0], model, rng) == 0).all(), f"{model.name}: readings at {z_m} m"
    for z_m in (model.near_m + 0.03, 0.95 * model.far_m):
        measured = apply_sensor(plane(model.intrinsics, z_m)[0], model, rng)
        assert (measured > 0).mean() > 0.98, f"{model.name}: {(measured == 0).mean():.1%} missing at {z_m} m"
        assert model.near_m <= measured[measured > 0].min() and measured.max() <= model.far_m


def test_scenario_sensor_names_are_the_registry_and_build_their_presets():
    assert scenario.SENSORS == tuple(SENSOR_PRESETS)
    assert simulate._sensor_models() is SENSOR_PRESETS
    for name, model in SENSOR_PRESETS.items():
        data = {"duration_s": 1.0, "room": {"size_m": [5.0, 4.0, 2.6]},
                "cameras": [{"name": "cam", "sensor": name, "position_m": [2.5, 0.2, 1.5], "look_at_m": [2.5, 3.0, 0.8]}]}
        cameras, sensors = simulate.build_cameras(scenario.parse_scenario(data))
        assert sensors == [model] and cameras[0].intrinsics == model.intrinsics


def test_an_unknown_sensor_name_raises_naming_the_valid_ones():
    data = {"duration_s": 1.0, "room": {"size_m": [5.0, 4.0, 2.6]},
            "cameras": [{"name": "cam", "sensor": "kinect_v3", "position_m": [2.5, 0.2, 1.5], "look_at_m": [2.5, 3.0, 0.8]}]}
    valid = ", ".join(SENSOR_PRESETS)
    assert valid == "kinect_v1, kinect_v2, azure_kinect_nfov_unbinned, azure_kinect_wfov_binned, realsense_d435"
    with pytest.raises(scenario.ScenarioError, match=rf"\[\[cameras\]\] 0: 'sensor' must be one of {valid}, got 'kinect_v3'"):
        scenario.parse_scenario(data)
