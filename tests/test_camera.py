"""Pinhole cameras: projection round trips, distortion, pose conventions, validation."""

from __future__ import annotations

import numpy as np
import pytest

from occlupose.camera import Camera, Intrinsics, as_transform, look_at_transform

KINECT = Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
DISTORTED = Intrinsics(594.2, 591.0, 339.3, 242.7, 640, 480, (0.06, 0.04, -7.6e-4, 5.0e-4, 0.0))


def random_pose(rng):
    eye = rng.uniform(-3, 3, 3)
    return look_at_transform(eye, eye + rng.normal(size=3) + [0.0, 0.0, 0.01], up=(0, 0, 1))


@pytest.mark.parametrize("intrinsics", [KINECT, DISTORTED])
@pytest.mark.parametrize("seed", range(3))
def test_backproject_then_project_is_identity(intrinsics, seed):
    rng = np.random.default_rng(seed)
    camera = Camera("c", intrinsics, random_pose(rng))
    uv = rng.uniform([0, 0], [640, 480], size=(500, 2))
    depth = rng.uniform(0.3, 8.0, 500)
    points = camera.backproject(uv, depth)
    uv_back, z = camera.project(points)
    np.testing.assert_allclose(uv_back, uv, atol=1e-6)
    np.testing.assert_allclose(z, depth, atol=1e-9)


@pytest.mark.parametrize("intrinsics", [KINECT, DISTORTED])
def test_project_then_backproject_is_identity(intrinsics):
    rng = np.random.default_rng(7)
    camera = Camera("c", intrinsics, np.eye(4))
    points = np.column_stack([rng.uniform(-1, 1, 300), rng.uniform(-0.7, 0.7, 300), rng.uniform(1, 5, 300)])
    uv, z = camera.project(points)
    np.testing.assert_allclose(camera.backproject(uv, z), points, atol=1e-6)


def test_distortion_moves_points_as_opencv_defines_it():
    xy = np.array([[0.3, -0.2]])
    k1, k2, p1, p2, k3 = DISTORTED.distortion
    x, y = 0.3, -0.2
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    expected = [x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x), y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y]
    np.testing.assert_allclose(DISTORTED.distort(xy)[0], expected)


def test_opencv_frame_conventions():
    camera = Camera.look_at("c", KINECT, eye=(0, 0, 1), target=(5, 0, 1))  # looking along world +x, z up
    uv, z = camera.project(np.array([[2.0, 0.0, 1.0], [2.0, -0.5, 1.0], [2.0, 0.0, 1.5]]))
    np.testing.assert_allclose(uv[0], [319.5, 239.5])
    assert uv[1, 0] > 319.5  # world -y is to the camera's right: larger u
    assert uv[2, 1] < 239.5  # world up is image up: smaller v
    np.testing.assert_allclose(z, 2.0)
    np.testing.assert_allclose(camera.T_camera_world @ camera.T_world_camera, np.eye(4), atol=1e-12)


def test_points_behind_the_camera_project_to_nan():
    camera = Camera("c", KINECT)
    uv, z = camera.project(np.array([[0.0, 0.0, -1.0]]))
    assert np.isnan(uv).all() and z[0] == -1.0


def test_ray_map_agrees_with_backproject():
    camera = Camera("c", DISTORTED, random_pose(np.random.default_rng(1)))
    depth = np.full(DISTORTED.shape, 2.0)
    points = camera.backproject_image(depth)
    uv = np.array([[17.0, 400.0], [600.0, 3.0]])
    expected = camera.backproject(uv, np.array([2.0, 2.0]))
    np.testing.assert_allclose(points[400, 17], expected[0], atol=1e-5)
    np.testing.assert_allclose(points[3, 600], expected[1], atol=1e-5)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(fx=0.0), "fx > 0"),
        (dict(width=0), "width"),
        (dict(height=2.5), "height"),
        (dict(distortion=(0.1, 0.2)), r"shape \(5,\)"),
        (dict(cx=float("nan")), "cx"),
    ],
)
def test_bad_intrinsics(kwargs, match):
    values = dict(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)
    values.update(kwargs)
    with pytest.raises(ValueError, match=match):
        Intrinsics(**values)


def test_bad_pose_and_camera():
    with pytest.raises(ValueError, match=r"shape \(4, 4\), got shape \(3, 4\)"):
        as_transform(np.eye(4)[:3])
    scaled = np.eye(4)
    scaled[0, 0] = 1.1
    with pytest.raises(ValueError, match="rotation matrix"):
        as_transform(scaled)
    with pytest.raises(ValueError, match="depth_scale"):
        Camera("c", KINECT, depth_scale=-1.0)
    with pytest.raises(ValueError, match="folder name"):
        Camera("a/b", KINECT)
    with pytest.raises(ValueError, match="different from eye"):
        look_at_transform((1, 1, 1), (1, 1, 1))
    with pytest.raises(ValueError, match="backproject|shape"):
        Camera("c", KINECT).backproject_image(np.zeros((10, 10)))


def test_pose_is_read_only():
    camera = Camera("c", KINECT)
    with pytest.raises(ValueError):
        camera.T_world_camera[0, 0] = 2.0


# ----------------------------------------------------------------------------------- the rational model
#: An Azure Kinect's depth camera (the factory calibration of pyk4a's test recording, converted as the
#: Sensor SDK does): OpenCV's rational model, (k1, k2, p1, p2, k3, k4, k5, k6).
AZURE_DISTORTION = (0.5479397773742676, -0.020971370860934258, 2.0557534298859537e-05, -7.210415787994862e-05,
                    -0.002652231603860855, 0.8896790742874146, 0.08613020926713943, -0.013910384848713875)
AZURE_NFOV = Intrinsics(504.6076354980469, 504.7325134277344, 332.78106689453125, 348.8297119140625, 640, 576,
                        AZURE_DISTORTION)
AZURE_WFOV = Intrinsics(252.30381774902344, 252.3662567138672, 262.1405334472656, 264.16485595703125, 512, 512,
                        AZURE_DISTORTION)


def _opencv(intrinsics):
    k = intrinsics
    return np.array([[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]]), np.array(k.distortion)


@pytest.mark.parametrize("intrinsics", [AZURE_NFOV, DISTORTED], ids=["rational", "brown-conrady"])
def test_projection_is_opencvs_projectpoints(intrinsics):
    import cv2

    rng = np.random.default_rng(11)
    rays = np.column_stack([rng.uniform(-0.6, 0.6, 400), rng.uniform(-0.5, 0.5, 400), np.ones(400)])
    points = rays * rng.uniform(0.5, 5, (400, 1))
    K, D = _opencv(intrinsics)
    expected, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), K, D)
    uv, _ = Camera("c", intrinsics).project(points)
    np.testing.assert_allclose(uv, expected[:, 0], rtol=0, atol=1e-9)


def test_rational_undistortion_is_opencvs_undistortpoints():
    import cv2

    rng = np.random.default_rng(12)
    uv = rng.uniform([0, 0], [640, 576], size=(500, 2))
    K, D = _opencv(AZURE_NFOV)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 500, 1e-15)  # OpenCV's fixed point, converged
    expected = cv2.undistortPoints(uv[:, None], K, D, R=None, P=None, criteria=criteria)[:, 0]
    np.testing.assert_allclose(AZURE_NFOV.normalised_from_pixels(uv), expected, rtol=0, atol=1e-9)
    assert np.abs(AZURE_NFOV.normalised_from_pixels(uv) - uv / 500).max() > 0.05  # the lens does bend the rays


def test_eight_coefficients_without_k4_to_k6_are_brown_conrady():
    eight = Intrinsics(594.2, 591.0, 339.3, 242.7, 640, 480, (0.06, 0.04, -7.6e-4, 5.0e-4, 0.0, 0.0, 0.0, 0.0))
    assert eight == DISTORTED and eight.distortion == DISTORTED.distortion and not eight.is_rational
    assert AZURE_NFOV.is_rational and len(AZURE_NFOV.distortion) == 8 and DISTORTED.domain_radius == np.inf
    with pytest.raises(ValueError, match=r"shape \(5,\) .* or \(8,\) .*got shape \(6,\)"):
        Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480, (0.1,) * 6)


def test_a_wide_angle_rational_lens_has_finite_rays_and_round_trips_inside_its_domain():
    """The Azure Kinect's WFOV fisheye: OpenCV's fixed point diverges over a third of the image; the
    rays are finite everywhere, exact up to 72 deg off the axis, and the image corners (beyond the
    lens model's one-to-one domain, 73 deg, which read nothing) get the rays at its edge."""
    camera = Camera("wide", AZURE_WFOV)
    rays = camera.ray_map.astype(np.float64)
    assert np.isfinite(rays).all()
    radius = np.hypot(rays[..., 0], rays[..., 1])
    assert 3.1 < AZURE_WFOV.domain_radius < 3.3 and radius.max() <= AZURE_WFOV.domain_radius * (1 + 1e-6)  # float32
    v, u = np.mgrid[0:512, 0:512]
    inside = radius < 3.0  # tan(71.6 deg)
    uv = AZURE_WFOV.pixels_from_normalised(rays[inside])
    np.testing.assert_allclose(uv, np.column_stack([u[inside], v[inside]]), atol=2e-3)  # float32 rays: 1e-3 px
    assert inside.mean() > 0.9 and np.isclose(radius[0, 0], AZURE_WFOV.domain_radius, rtol=1e-6)
    beyond = np.array([[np.tan(np.radians(80.0)), 0.0, 1.0]])  # would fold back into the image
    assert np.isnan(camera.project(beyond)[0]).all() and np.isfinite(camera.project([[0.5, 0.2, 1.0]])[0]).all()
