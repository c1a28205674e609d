"""The hypothesis renderer and the observation function of III-C.2 (``occlupose.hypotheses``).

The naive twin (tests/naive.py) renders in the world frame, per part, with every ray of the grid (no culling), and
solves each surface's quadratic in the part's own frame; the kernel works in the camera frame with
culled rectangles. They must agree on seeded random hypotheses, including parts that cross the
camera plane, lie behind it, or have no length.
"""

from __future__ import annotations

import numpy as np
import pytest

from occlupose.camera import Camera, Intrinsics
from occlupose.hypotheses import Likelihood, LikelihoodParams, log_likelihood, render_bases, sigma, sigma_over_base
from occlupose.raycast import RegionOfInterest, render

from naive import naive_render, naive_sigma

SMALL = Intrinsics(60.0, 60.0, 31.5, 23.5, 64, 48)
SMALL_DISTORTED = Intrinsics(58.0, 61.0, 30.0, 25.0, 64, 48, distortion=(0.12, -0.05, 0.002, -0.001, 0.01))
KINECT = Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
EYE, TARGET = (0.0, -3.0, 1.0), (0.0, 0.0, 1.0)
ARM = [2, 3]  # the right arm in standing_person


# --------------------------------------------------------------------------------------------
# hypotheses built by hand


def standing_person():
    """A person 3 m in front of the camera, arms down: (10, 2, 3) segments (world m) and (10, 2) radii."""
    seg = np.zeros((10, 2, 3))
    rad = np.zeros((10, 2))
    seg[0], rad[0] = [[0, 0, 0.95], [0, 0, 1.45]], [0.15, 0.13]  # torso
    seg[1], rad[1] = [[0, 0, 1.55], [0, 0, 1.70]], [0.09, 0.09]  # head
    for first, x in ((2, 0.2), (4, -0.2)):  # arms
        seg[first], rad[first] = [[x, 0, 1.40], [1.2 * x, 0, 1.12]], [0.05, 0.045]
        seg[first + 1], rad[first + 1] = [[1.2 * x, 0, 1.12], [1.25 * x, 0, 0.85]], [0.045, 0.035]
    for first, x in ((6, 0.1), (8, -0.1)):  # legs
        seg[first], rad[first] = [[x, 0, 0.90], [x, 0, 0.48]], [0.08, 0.06]
        seg[first + 1], rad[first + 1] = [[x, 0, 0.48], [x, 0, 0.07]], [0.055, 0.04]
    return seg, rad


def random_hypotheses(rng, n, awkward=True):
    """``n`` random hypotheses around the person's place; with ``awkward``, a few awkward parts."""
    segs = np.empty((n, 10, 2, 3))
    segs[:, :, 0] = rng.uniform([-0.5, -0.4, 0.2], [0.5, 0.4, 1.8], (n, 10, 3))
    segs[:, :, 1] = segs[:, :, 0] + rng.normal(0, 0.3, (n, 10, 3))
    radii = rng.uniform(0.02, 0.15, (10, 2))
    if not awkward:
        return segs, radii
    segs[0, 0] = [[0.3, -3.3, 1.0], [0.2, -2.5, 1.1]]  # crosses the camera plane (y = -3)
    segs[1, 1] = [[0.0, -3.6, 1.0], [0.1, -3.4, 1.0]]  # behind the camera
    segs[2, 2] = [[0.1, 0.0, 1.2], [0.1, 0.0, 1.2]]  # no length: a sphere
    segs[3, 3] = [[-0.3, -0.2, 1.0], [-0.27, 0.15, 1.03]]  # a flaring cone seen from its narrow end
    radii[3] = [0.01, 0.15]
    return segs, radii


def rotate_about(points, pivot, axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rotation = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
    return (points - pivot) @ rotation.T + pivot


def kinect():
    return Camera.look_at("kinect", KINECT, EYE, TARGET)


def full_render(camera, seg, rad, active=None):
    """Full-resolution depth image of a hypothesis (the kernel at stride 1)."""
    blank = RegionOfInterest.from_observation(camera, np.zeros(camera.shape), np.zeros(camera.shape, bool), 1)
    return render(blank, seg, rad, active)


@pytest.fixture(scope="module")
def observed():
    """The standing person's own rendering as the observation: (camera, depth, mask, seg, rad)."""
    camera = kinect()
    seg, rad = standing_person()
    depth = full_render(camera, seg, rad)
    return camera, depth, depth > 0, seg, rad


# --------------------------------------------------------------------------------------------
# the kernel against its twin


@pytest.mark.parametrize("intrinsics, stride", [(SMALL, 1), (SMALL, 2), (SMALL_DISTORTED, 1), (SMALL_DISTORTED, 3)])
def test_kernel_matches_the_naive_twin_on_random_hypotheses(intrinsics, stride):
    rng = np.random.default_rng(7 + stride)
    camera = Camera.look_at("small", intrinsics, EYE, TARGET)
    segs, radii = random_hypotheses(rng, 8)
    truth, truth_radii = random_hypotheses(rng, 1, awkward=False)
    depth = naive_render(camera, 1, truth[0], truth_radii) + rng.normal(0, 0.03, camera.shape)
    depth = np.clip(depth, 0, None) * (depth > 0.2)
    mask = (depth > 0) & (rng.random(camera.shape) > 0.1)
    active = rng.random(10) > 0.2
    active[:4] = True  # keep the awkward parts
    roi = RegionOfInterest.from_observation(camera, depth, mask, stride)
    fast = sigma(roi, segs, radii, active)
    for n in range(len(segs)):
        reference = naive_render(camera, stride, segs[n], radii, active)
        np.testing.assert_allclose(render(roi, segs[n], radii, active), reference, rtol=0, atol=1e-9)
        assert fast[n] == pytest.approx(naive_sigma(reference, depth, mask, stride), abs=1e-8)
    drawn = naive_render(camera, stride, segs[0], radii, active) > 0
    assert drawn.any() and not drawn.all()  # the cases are not empty
    assert (fast > 0).all() and len(set(fast.round(6))) == len(fast)


def test_rendered_points_lie_on_the_surface_and_nothing_is_in_front():
    """Against the definition (the union of the frustum and the two spheres), not the twin."""
    camera = Camera.look_at("small", SMALL, EYE, TARGET)
    segs, radii = random_hypotheses(np.random.default_rng(3), 6)
    roi = RegionOfInterest.from_observation(camera, np.zeros(camera.shape), np.zeros(camera.shape, bool), 1)
    rays = np.concatenate([roi.rays.reshape(-1, 2), np.ones((roi.rays.size // 2, 1))], axis=1)
    for n in (2, 3, 5):  # in front of the camera
        depth = render(roi, segs[n], radii).reshape(-1)
        assert (depth > 0).sum() > 50

        def inside_margin(points_world):
            """Signed margin per point (< 0 inside); min over parts of the components' implicit functions."""
            out = np.full(len(points_world), np.inf)
            for (a, b), (r0, r1) in zip(segs[n], radii):
                out = np.minimum(out, np.linalg.norm(points_world - a, axis=1) - r0)
                out = np.minimum(out, np.linalg.norm(points_world - b, axis=1) - r1)
                length = np.linalg.norm(b - a)
                if length > 1e-9:
                    h = (points_world - a) @ (b - a) / length
                    radial = np.linalg.norm(points_world - a - h[:, None] * (b - a) / length, axis=1)
                    cone = np.where((h >= 0) & (h <= length), radial - (r0 + (r1 - r0) * h / length), np.inf)
                    out = np.minimum(out, cone)
            return out

        hit = depth > 0
        points = camera.world_from_camera(rays[hit] * depth[hit, None])
        assert np.abs(inside_margin(points)).max() < 1e-9
        for fraction in np.linspace(0.05, 0.999, 60):  # everything before the hit, and every missed ray, is outside
            z = np.where(hit, depth * fraction, 1.0 + 5.0 * fraction)
            assert (inside_margin(camera.world_from_camera(rays * z[:, None])) > 0).all()


def test_a_batch_scores_like_one_hypothesis_at_a_time(observed):
    camera, depth, mask, seg, rad = observed
    roi = RegionOfInterest.from_observation(camera, depth, mask, 4)
    segs = seg[None] + np.random.default_rng(1).normal(0, 0.04, (13, 10, 1, 3))
    batch = sigma(roi, segs, rad)
    singles = [sigma(roi, segs[n : n + 1], rad)[0] for n in range(len(segs))]
    np.testing.assert_array_equal(batch, singles)
    np.testing.assert_array_equal(sigma(roi, segs, rad), batch)  # deterministic


@pytest.mark.parametrize("soft", [False, True])
@pytest.mark.parametrize("moved", [[2, 3], [1], [6, 7, 8, 9]])
def test_drawing_moved_parts_over_shared_bases_equals_the_full_sigma(observed, moved, soft):
    """Partitioned search: the fixed parts drawn once per base, the moved parts per hypothesis."""
    camera, depth, mask, seg, rad = observed
    params = LikelihoodParams(soft_silhouette=soft)
    roi = RegionOfInterest.from_observation(camera, depth, mask, 4)
    rng = np.random.default_rng(len(moved))
    bases = seg[None] + rng.normal(0, 0.05, (5, 10, 1, 3))
    bases[0, 4] = [[-0.2, 0.0, 1.4], [-1.5, 0.0, 2.5]]  # a base part far outside the silhouette's box
    index = rng.integers(0, 5, 40)
    segs = bases[index] + rng.normal(0, 0.08, (40, 10, 2, 3)) * np.isin(np.arange(10), moved)[None, :, None, None]
    segs[0, moved[0]] = [[0.0, -1.0, 1.0], [1.0, -1.5, 0.5]]  # a moved part far outside too
    moved_parts = np.isin(np.arange(10), moved)
    hidden = np.zeros(10, bool)
    hidden[5] = True  # a hidden part: drawn by neither
    base = render_bases(roi, bases, rad, ~moved_parts & ~hidden, params)
    over = sigma_over_base(roi, base, index, segs, rad, moved_parts, params)
    np.testing.assert_allclose(over, sigma(roi, segs, rad, ~hidden, params), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(base.sigma, sigma(roi, bases, rad, ~moved_parts & ~hidden, params), rtol=1e-12, atol=1e-9)
    with pytest.raises(ValueError, match="disjoint"):
        sigma_over_base(roi, base, index, segs, rad, ~hidden, params)
    with pytest.raises(ValueError, match="base_index"):
        sigma_over_base(roi, base, index + 5, segs, rad, moved_parts, params)


# --------------------------------------------------------------------------------------------
# the observation function on hand-built cases


def test_the_true_pose_scores_zero_and_shifts_score_worse_monotonically(observed):
    camera, depth, mask, seg, rad = observed
    likelihood = Likelihood(camera, depth, mask)
    shifts = [0.0, 0.02, 0.05, 0.10, 0.20]
    segs = np.stack([seg + [dx, 0.0, 0.0] for dx in shifts])
    scores = likelihood.sigma(segs, rad)
    assert scores[0] == 0.0
    assert (np.diff(scores) > 0).all(), scores
    assert likelihood.sigma((seg + [0, 0.05, 0])[None], rad)[0] > 0  # 5 cm further away also costs


def test_agreement_is_one_for_the_true_pose_and_falls_as_it_shifts(observed):
    """The tracker's confidence: 1 - sigma / (pixels in the union of the two silhouettes), where rendered
    pixels without a reading are not compared (they cannot tell)."""
    camera, depth, mask, seg, rad = observed
    likelihood = Likelihood(camera, depth, mask)
    values = [likelihood.agreement(seg + [dx, 0.0, 0.0], rad) for dx in (0.0, 0.05, 0.10, 0.30, 5.0)]
    assert values[0] == 1.0 and all(0.0 <= v <= 1.0 for v in values)
    assert (np.diff(values) < 0).all(), values
    assert values[-1] == 0.0  # 5 m off: the two silhouettes do not meet, every pixel in their union costs 1
    # by hand on the sampled grid: sigma over the count of pixels in either silhouette
    roi = likelihood.rois[0]
    shifted = seg + [0.10, 0.0, 0.0]
    drawn, d_r = render(roi, shifted, rad), roi.depth_m
    compared = (drawn > 0) & (d_r > 0)
    n = np.count_nonzero(compared | roi.silhouette)
    f = np.where(compared & roi.silhouette, np.minimum(np.abs(drawn - d_r) / 0.10, 1.0), 1.0)
    total = float((f[compared] ** 2).sum() + np.count_nonzero(roi.silhouette & ~compared))
    assert values[2] == pytest.approx(1.0 - total / n)
    assert total < likelihood.sigma(shifted[None], rad)[0]  # sigma charges the pixels drawn off the person
    nothing = Likelihood(camera, np.zeros(camera.shape), np.zeros(camera.shape, bool))
    assert nothing.agreement(seg + [0.0, -50.0, 0.0], rad) == 0.0  # behind the camera, nothing observed


@pytest.mark.parametrize("axis, angle", [((0, 1, 0), -1.0), ((1, 0, 0), 1.0)])  # out sideways; forward, towards the camera
def test_an_arm_rotated_away_scores_worse(observed, axis, angle):
    camera, depth, mask, seg, rad = observed
    moved = seg.copy()
    moved[ARM] = rotate_about(seg[ARM].reshape(-1, 3), seg[ARM[0], 0], axis, angle).reshape(2, 2, 3)
    scores = Likelihood(camera, depth, mask).sigma(np.stack([seg, moved]), rad)
    assert scores[0] == 0.0 and scores[1] > 20


def test_f1_is_the_depth_difference_over_D_clipped_at_one(observed):
    camera, depth, mask, seg, rad = observed
    n = int((mask[::4, ::4]).sum())
    for offset_m, D_m, expected in [(0.05, 0.10, 0.25), (0.03, 0.10, 0.09), (0.05, 0.20, 0.0625), (0.3, 0.10, 1.0)]:
        likelihood = Likelihood(camera, np.where(mask, depth + offset_m, 0.0), mask, LikelihoodParams(D_m=D_m))
        assert likelihood.sigma(seg[None], rad)[0] == pytest.approx(expected * n, rel=1e-9)


def test_inactive_parts_are_neither_rendered_nor_scored(observed):
    camera, _, _, seg, rad = observed
    active = np.ones(10, bool)
    active[ARM] = False
    depth = full_render(camera, seg, rad, active)
    assert (depth > 0).sum() < (full_render(camera, seg, rad) > 0).sum()
    likelihood = Likelihood(camera, depth, depth > 0)
    assert likelihood.sigma(seg[None], rad, active)[0] == 0.0
    assert likelihood.sigma(seg[None], rad)[0] > 0
    nothing = np.zeros(10, bool)
    assert likelihood.sigma(seg[None], rad, nothing)[0] == (depth[::4, ::4] > 0).sum()


@pytest.mark.parametrize("f_mismatch", [1.0, 0.5])
def test_silhouette_pixels_outside_the_mask_count_fully(observed, f_mismatch):
    camera, depth, mask, seg, rad = observed
    cut = mask.copy()
    cut[:, 322:] = False  # the person's left half is not in the label
    cut[300:310] = False  # nor a band across the legs
    likelihood = Likelihood(camera, depth, cut, LikelihoodParams(f_mismatch=f_mismatch))
    extra = int((mask[::4, ::4] & ~cut[::4, ::4]).sum())
    assert extra > 100
    assert likelihood.sigma(seg[None], rad)[0] == pytest.approx(f_mismatch ** 2 * extra, rel=1e-12)


def test_pixels_without_a_reading_are_not_observed(observed):
    camera, depth, mask, seg, rad = observed
    holes = depth.copy()
    holes[200:240, 300:340] = 0.0  # the mask still holds these pixels
    n = int((depth[200:240:4, 300:340:4] > 0).sum())
    assert n > 0
    assert Likelihood(camera, holes, mask).sigma(seg[None], rad)[0] == n


@pytest.mark.parametrize("stride", [1, 4])
def test_unknown_pixels_without_a_reading_cost_nothing_where_drawn(observed, stride):
    """Our extension: a pixel with no reading where ``unknown`` holds (a static surface was measured
    there before) cannot tell; a part drawn on it costs nothing. Pixels with a reading, and pixels
    without one outside ``unknown``, score as in the paper; the kernels agree with the written-out
    function on random hypotheses (every kernel path: sigma, over shared bases)."""
    camera, depth, mask, seg, rad = observed
    rng = np.random.default_rng(5)
    holes = depth * (rng.random(camera.shape) > 0.3)  # a third of the pixels read nothing
    unknown = rng.random(camera.shape) > 0.5
    segs = seg[None] + rng.normal(0, 0.05, (6, 1, 1, 3))
    params = LikelihoodParams(subsample=stride)
    like = Likelihood.from_cameras([camera], [holes], [mask], params, unknown=[unknown])
    paper = Likelihood.from_cameras([camera], [holes], [mask], params)
    fast, full = like.sigma(segs, rad), paper.sigma(segs, rad)
    blank = (holes[::stride, ::stride] <= 0) & unknown[::stride, ::stride]
    for n in range(len(segs)):
        drawn = naive_render(camera, stride, segs[n], rad)
        reference = naive_sigma(np.where(blank, 0.0, drawn), holes, mask, stride)
        assert fast[n] == pytest.approx(reference, abs=1e-8)
        assert full[n] == pytest.approx(naive_sigma(drawn, holes, mask, stride), abs=1e-8)
        assert fast[n] < full[n]
    moved = np.zeros(10, bool)
    moved[2:6] = True
    bases = like.render_bases(segs, rad, ~moved)
    np.testing.assert_allclose(like.sigma_over(bases, np.arange(len(segs)), segs, rad, moved), fast, atol=1e-8)


def test_a_hypothesis_away_from_the_label_is_charged_for_all_its_pixels(observed):
    """The sum covers the whole sampled image, not only the label's box."""
    camera, depth, mask, seg, rad = observed
    likelihood = Likelihood(camera, depth, mask)
    away = seg + [1.2, 0.0, 0.0]
    drawn = render(likelihood.rois[0], away, rad) > 0
    r0, r1, c0, c1 = likelihood.rois[0].box
    assert not drawn[r0:r1, c0:c1].any() and drawn.sum() > 500  # wholly outside the label's box
    observed_pixels = likelihood.rois[0].silhouette.sum()
    assert likelihood.sigma(away[None], rad)[0] == observed_pixels + drawn.sum()


def test_several_cameras_add_their_sigmas(observed):
    camera, depth, mask, seg, rad = observed
    side = Camera.look_at("side", KINECT, (3.0, 0.0, 1.2), TARGET)
    side_depth = full_render(side, seg, rad)
    segs = np.stack([seg, seg + [0.1, 0, 0], seg + [0, 0.1, 0]])
    both = Likelihood.from_cameras([camera, side], [depth, side_depth], [mask, side_depth > 0]).sigma(segs, rad)
    expected = Likelihood(camera, depth, mask).sigma(segs, rad) + Likelihood(side, side_depth, side_depth > 0).sigma(segs, rad)
    np.testing.assert_allclose(both, expected)
    assert both[0] == 0 and both[2] > Likelihood(camera, depth, mask).sigma(segs, rad)[2]  # the side camera sees y


def test_log_likelihood_is_minus_beta_sigma(observed):
    camera, depth, mask, seg, rad = observed
    np.testing.assert_array_equal(log_likelihood(np.array([0.0, 2.0, 5.0]), beta=0.5), [0.0, -1.0, -2.5])
    likelihood = Likelihood(camera, depth, mask)
    segs = np.stack([seg, seg + [0.05, 0, 0]])
    np.testing.assert_array_equal(likelihood.log_likelihood(segs, rad, beta=2.0), -2.0 * likelihood.sigma(segs, rad))


def test_inputs_are_not_mutated(observed):
    camera, depth, mask, seg, rad = observed
    copies = [a.copy() for a in (depth, mask, seg, rad)]
    likelihood = Likelihood(camera, depth, mask)
    likelihood.sigma(seg[None], rad)
    for original, copy in zip((depth, mask, seg, rad), copies):
        np.testing.assert_array_equal(original, copy)
    assert not likelihood.rois[0].depth_m.flags.writeable


def test_the_region_of_interest_is_the_masks_box_on_the_sampled_grid(observed):
    camera, depth, mask, _, _ = observed
    roi = RegionOfInterest.from_observation(camera, depth, mask, 4)
    assert roi.shape == (120, 160) and roi.stride == 4
    rows, cols = np.nonzero(mask[::4, ::4])
    assert tuple(roi.box) == (rows.min(), rows.max() + 1, cols.min(), cols.max() + 1)
    np.testing.assert_array_equal(roi.u_px[:3], [0, 4, 8])
    empty = RegionOfInterest.from_observation(camera, depth, np.zeros_like(mask), 4)
    assert tuple(empty.box) == (0, 0, 0, 0)


# --------------------------------------------------------------------------------------------
# bad inputs


def test_bad_hypotheses_are_rejected_with_the_expected_and_the_received(observed):
    camera, depth, mask, seg, rad = observed
    roi = RegionOfInterest.from_observation(camera, depth, mask, 4)
    with pytest.raises(ValueError, match=r"segments with shape \(N, P, 2, 3\).*got shape \(10, 2, 3\)"):
        sigma(roi, seg, rad)
    with pytest.raises(ValueError, match=r"segments with shape \(P, 2, 3\).*got shape \(1, 10, 2, 3\)"):
        render(roi, seg[None], rad)
    with pytest.raises(ValueError, match=r"segments with shape .*got shape \(1, 10, 2, 2\)"):
        sigma(roi, seg[None, :, :, :2], rad)
    with pytest.raises(ValueError, match=r"radii with shape \(10, 2\) for 10 parts, got shape \(9, 2\)"):
        sigma(roi, seg[None], rad[:9])
    bad = seg.copy()
    bad[3, 1, 2] = np.nan
    with pytest.raises(ValueError, match="Expected finite segments, got 1 NaN"):
        sigma(roi, bad[None], rad)
    with pytest.raises(ValueError, match=r"radii > 0"):
        sigma(roi, seg[None], -rad)
    with pytest.raises(ValueError, match=r"radii > 0"):
        sigma(roi, seg[None], np.where(rad > 0.1, np.nan, rad))
    with pytest.raises(ValueError, match=r"active_parts as a bool array with shape \(10,\), got int64 with shape \(10,\)"):
        sigma(roi, seg[None], rad, np.ones(10, dtype=np.int64))
    with pytest.raises(ValueError, match=r"active_parts .*got bool with shape \(9,\)"):
        sigma(roi, seg[None], rad, np.ones(9, bool))
    with pytest.raises(ValueError, match="roi of type RegionOfInterest, got Camera"):
        sigma(camera, seg[None], rad)


def test_bad_observations_and_parameters_are_rejected(observed):
    camera, depth, mask, _, _ = observed
    with pytest.raises(ValueError, match=r"depth_m as a float array of shape \(480, 640\).*got float64 with shape \(480, 639\)"):
        Likelihood(camera, depth[:, 1:], mask)
    with pytest.raises(ValueError, match=r"depth_m as a float array.*got uint16"):
        Likelihood(camera, (depth * 1000).astype(np.uint16), mask)
    nan_depth = depth.copy()
    nan_depth[10, 20] = np.nan
    with pytest.raises(ValueError, match=r"finite depth_m.*\(10, 20\)"):
        Likelihood(camera, nan_depth, mask)
    with pytest.raises(ValueError, match=r"non-negative depth_m"):
        Likelihood(camera, -depth, mask)
    with pytest.raises(ValueError, match=r"mask as a bool array of shape \(480, 640\).*got int32"):
        Likelihood(camera, depth, mask.astype(np.int32))
    with pytest.raises(ValueError, match="as many depth images and masks as cameras"):
        Likelihood.from_cameras([camera, camera], [depth], [mask])
    with pytest.raises(ValueError, match="D_m > 0"):
        LikelihoodParams(D_m=0.0)
    with pytest.raises(ValueError, match="f_mismatch a finite number >= 0, got nan"):
        LikelihoodParams(f_mismatch=float("nan"))
    with pytest.raises(ValueError, match="subsample an integer in 1..64"):
        LikelihoodParams(subsample=0)
    with pytest.raises(ValueError, match="subsample an integer"):
        LikelihoodParams(subsample=2.0)
    with pytest.raises(ValueError, match="params of type LikelihoodParams"):
        Likelihood(camera, depth, mask, params={"D_m": 0.1})


@pytest.mark.parametrize("wall_m, charged", [(2.0, False), (2.95, True), (4.0, True)])
def test_occlusion_aware_pixels_behind_a_nearer_surface_cost_nothing(wall_m, charged):
    """A part rendered where the measured surface lies more than D in front of it is hidden there."""
    camera = kinect()
    seg = np.array([[[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]])  # one sphere, 3 m from the camera
    rad = np.array([[0.1, 0.1]])
    depth = np.full(camera.shape, wall_m)
    mask = np.zeros(camera.shape, bool)  # the person's label holds none of it
    paper = sigma(RegionOfInterest.from_observation(camera, depth, mask, 4), seg[None], rad)[0]
    ours = sigma(RegionOfInterest.from_observation(camera, depth, mask, 4), seg[None], rad,
                 params=LikelihoodParams(occlusion_aware=True))[0]
    assert paper > 50  # every rendered pixel is a mismatch in the paper's function
    assert ours == (paper if charged else 0.0)
