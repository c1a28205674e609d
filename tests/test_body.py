"""Stage 3's body model (paper III-C, Fig. 6): layout, limits, forward kinematics, spheres, inverse."""

from __future__ import annotations

import math

import numpy as np
import pytest

from occlupose import body as b
from occlupose.body import (DOF_LIMITS, DOF_NAMES, N_DOF, PART_DOFS, PART_NAMES, PART_PARENT, PARTITION_DOFS,
                            PARTITION_PARTS, BodyShape, Cone, clip_to_limits, forward_kinematics, neutral_pose,
                            part_spheres)
from occlupose.joints import JOINT_INDEX as J
from occlupose.pose_fit import pose_from_joints
from occlupose.sim.skeleton import BodyDimensions

from naive import naive_fk, rz

SHAPE = BodyShape()


def random_poses(rng, n, margin=0.0):
    """Uniform within the limits (shrunk by ``margin`` rad), root within 2 m of the origin."""
    lo, hi = DOF_LIMITS[:, 0] + margin, DOF_LIMITS[:, 1] - margin
    poses = rng.uniform(lo, hi, (n, N_DOF))
    poses[:, :3] = rng.uniform(-2.0, 2.0, (n, 3))
    return poses


# ---- layout, partitions, shape -----------------------------------------------------------------

def test_layout_and_partitions_cover_every_dof_and_part_once_in_kinematic_order():
    assert N_DOF == len(DOF_NAMES) == 25 and DOF_LIMITS.shape == (25, 2) and len(PART_NAMES) == 10
    assert (DOF_LIMITS[:, 0] < DOF_LIMITS[:, 1]).all()
    assert list(PARTITION_PARTS) == ["torso", "head", "left_arm", "right_arm", "left_leg", "right_leg"]
    assert [d for dofs in PARTITION_DOFS.values() for d in dofs] == list(range(25))
    assert [p for parts in PARTITION_PARTS.values() for p in parts] == list(range(10))
    assert [d for dofs in PART_DOFS for d in dofs] == list(range(25))
    assert all(parent < child for child, parent in enumerate(PART_PARENT))
    assert PARTITION_DOFS["left_arm"] == (9, 10, 11, 12) and DOF_NAMES[12] == "left_elbow_flexion"
    assert DOF_NAMES[24] == "right_knee_flexion" and DOF_NAMES[3:6] == ("torso_yaw", "torso_pitch", "torso_roll")
    np.testing.assert_allclose(np.degrees(DOF_LIMITS[b.DOF_INDEX["left_elbow_flexion"]]), [0, 150])
    np.testing.assert_allclose(np.degrees(DOF_LIMITS[b.DOF_INDEX["right_knee_flexion"]]), [0, 150])
    np.testing.assert_allclose(np.degrees(DOF_LIMITS[b.DOF_INDEX["head_yaw"]]), [-70, 70])
    with pytest.raises(ValueError):
        DOF_LIMITS[0, 0] = 1.0


def test_default_shape_is_from_dimensions_of_175_and_lengths_follow_bone_lengths():
    assert BodyShape() == BodyShape.from_dimensions(1.75)
    for height in (1.55, 1.9):
        shape, bones = BodyShape.from_dimensions(height), BodyDimensions(height).bone_lengths()
        joints = forward_kinematics(neutral_pose()[None], shape).joints[0]
        for child, parent in [("neck", None), ("head", "neck"), ("left_shoulder", "neck"), ("left_elbow", "left_shoulder"),
                              ("right_hand", "right_elbow"), ("left_knee", "left_hip"), ("right_foot", "right_knee")]:
            start = joints[J[parent]] if parent else (joints[J["left_hip"]] + joints[J["right_hip"]]) / 2
            assert np.linalg.norm(joints[J[child]] - start) == pytest.approx(bones[child])
        assert shape.hip_half_width_m == pytest.approx(bones["left_hip"])
        assert shape.ankle_height_m == pytest.approx(BodyDimensions(height).ankle_height_m)
    tall = BodyShape.from_dimensions(1.9)
    np.testing.assert_allclose(tall.radii(), SHAPE.radii() * 1.9 / 1.75)


def test_width_scales_radii_and_spacing_but_not_lengths_and_is_clipped():
    ref = BodyShape.from_dimensions(1.75, width_m=0.259 * 1.75)
    assert ref == SHAPE
    wide = BodyShape.from_dimensions(1.75, width_m=0.259 * 1.75 * 1.2)
    np.testing.assert_allclose(wide.radii(), SHAPE.radii() * 1.2)
    cone_lengths = lambda shape: [c.length_m for c in shape.part_cones()]
    np.testing.assert_allclose(cone_lengths(wide), cone_lengths(SHAPE))  # the head's axis alone is inset by its radii
    assert wide.shoulder_half_width_m == pytest.approx(1.2 * SHAPE.shoulder_half_width_m)
    assert wide.hip_half_width_m == pytest.approx(1.2 * SHAPE.hip_half_width_m)
    huge = BodyShape.from_dimensions(1.75, width_m=3.0)
    np.testing.assert_allclose(huge.radii(), SHAPE.radii() * b.WIDTH_SCALE_RANGE[1])


@pytest.mark.parametrize("kwargs, match", [
    (dict(height_m=0.5), "height_m between 1.0 and 2.3"),
    (dict(height_m=float("nan")), "height_m between"),
    (dict(height_m=1.7, width_m=-0.1), "positive finite width_m"),
])
def test_from_dimensions_rejects_bad_sizes(kwargs, match):
    with pytest.raises(ValueError, match=match):
        BodyShape.from_dimensions(**kwargs)


def test_shape_rejects_bad_cones_and_offsets():
    with pytest.raises(ValueError, match="positive finite length_m"):
        Cone(0.0, 0.1, 0.1)
    with pytest.raises(ValueError, match="positive finite distal_radius_m"):
        Cone(0.3, 0.1, -0.1)
    with pytest.raises(ValueError, match="Expected a Cone for thigh"):
        BodyShape(thigh=(0.4, 0.08, 0.05))
    with pytest.raises(ValueError, match="non-negative finite hip_half_width_m"):
        BodyShape(hip_half_width_m=-0.01)


# ---- limits ----------------------------------------------------------------------------------

def test_clip_to_limits_respects_limits_wraps_yaw_and_does_not_mutate():
    rng = np.random.default_rng(0)
    wild = rng.uniform(-8, 8, (500, N_DOF))
    before = wild.copy()
    clipped = clip_to_limits(wild)
    np.testing.assert_array_equal(wild, before)
    assert (clipped >= DOF_LIMITS[:, 0]).all() and (clipped <= DOF_LIMITS[:, 1]).all()
    assert (clipped[:, 3] < math.pi).all()
    np.testing.assert_allclose(np.exp(1j * clipped[:, 3]), np.exp(1j * wild[:, 3]))  # same heading
    inside = random_poses(rng, 200)
    np.testing.assert_allclose(clip_to_limits(inside), inside)
    assert clip_to_limits(inside[0]).shape == (25,)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 25\), got \(3, 24\)"):
        clip_to_limits(np.zeros((3, 24)))


# ---- forward kinematics ----------------------------------------------------------------------

def test_neutral_pose_is_upright_with_feet_near_the_floor():
    pose = neutral_pose((1.0, -0.5, SHAPE.standing_pelvis_height_m), yaw=0.3)
    assert pose.shape == (25,)
    fk = forward_kinematics(pose[None])
    joints, segments = fk.joints[0], fk.segments[0]
    for name in ("left_foot", "right_foot"):
        assert 0.0 < joints[J[name], 2] < 0.1
        np.testing.assert_allclose(joints[J[name], :2] - joints[J[name.replace("foot", "hip")], :2], 0, atol=1e-12)
    for name in ("left_hand", "right_hand"):  # arms hang straight below the shoulders
        np.testing.assert_allclose(joints[J[name], :2], joints[J[name.replace("hand", "shoulder")], :2], atol=1e-12)
    spine = joints[[J["torso"], J["neck"], J["head"]]]
    np.testing.assert_allclose(spine[:, :2], [[1.0, -0.5]] * 3, atol=1e-12)
    assert np.all(np.diff(spine[:, 2]) > 0) and spine[0, 2] > SHAPE.standing_pelvis_height_m
    crown = segments[PART_NAMES.index("head"), 1, 2] + SHAPE.head.distal_radius_m  # the top of the distal cap
    assert crown == pytest.approx(1.75, abs=0.03)
    left = joints[J["left_shoulder"]] - joints[J["right_shoulder"]]  # the person's left is +y turned by yaw
    np.testing.assert_allclose(left / np.linalg.norm(left), [-math.sin(0.3), math.cos(0.3), 0], atol=1e-12)
    with pytest.raises(ValueError, match="root_xyz as 3 finite metres"):
        neutral_pose((0.0, 1.0))


def test_fk_matches_the_naive_twin_on_random_poses():
    rng = np.random.default_rng(1)
    poses = rng.uniform(-3, 3, (40, N_DOF))  # beyond the limits too: FK does not clip
    shape = BodyShape.from_dimensions(1.62, width_m=0.5)
    fk = forward_kinematics(poses, shape)
    assert fk.segments.shape == (40, 10, 2, 3) and fk.joints.shape == (40, 15, 3)
    for pose, segments, joints in zip(poses, fk.segments, fk.joints):
        want_segments, want_joints = naive_fk(pose, shape)
        np.testing.assert_allclose(segments, want_segments, atol=1e-12)
        np.testing.assert_allclose(joints, want_joints, atol=1e-12)


def test_parallel_and_serial_kernels_agree_and_inputs_are_not_mutated():
    rng = np.random.default_rng(2)
    poses = random_poses(rng, b._PARALLEL_MIN_POSES + 7)
    before = poses.copy()
    big = forward_kinematics(poses)
    np.testing.assert_array_equal(poses, before)
    small = [forward_kinematics(chunk) for chunk in np.array_split(poses, 5)]
    np.testing.assert_allclose(big.joints, np.concatenate([s.joints for s in small]), atol=1e-14)
    np.testing.assert_allclose(big.segments, np.concatenate([s.segments for s in small]), atol=1e-14)
    assert forward_kinematics(np.zeros((0, N_DOF))).joints.shape == (0, 15, 3)


def test_fk_bone_lengths_equal_the_shape_for_random_poses():
    rng = np.random.default_rng(3)
    fk = forward_kinematics(random_poses(rng, 300))
    j, seg = fk.joints, fk.segments
    np.testing.assert_allclose(np.linalg.norm(seg[:, :, 1] - seg[:, :, 0], axis=-1), np.tile(SHAPE.lengths(), (300, 1)))
    length = lambda a, c: np.linalg.norm(j[:, J[a]] - j[:, J[c]], axis=-1)
    pelvis = (j[:, J["left_hip"]] + j[:, J["right_hip"]]) / 2
    np.testing.assert_allclose(pelvis, seg[:, 0, 0], atol=1e-12)
    np.testing.assert_allclose(j[:, J["torso"]], (pelvis + j[:, J["neck"]]) / 2, atol=1e-12)
    axis = seg[:, 1, 1] - seg[:, 1, 0]
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    head_from_start = SHAPE.head.length_m / 2 - SHAPE.head.proximal_radius_m  # the head centre: the middle from chin to crown
    np.testing.assert_allclose(j[:, J["head"]], seg[:, 1, 0] + head_from_start * axis, atol=1e-12)
    np.testing.assert_allclose(length("head", "neck"), SHAPE.neck_length_m + SHAPE.head.length_m / 2)
    np.testing.assert_allclose(length("left_shoulder", "right_shoulder"), 2 * SHAPE.shoulder_half_width_m)
    np.testing.assert_allclose(length("left_hip", "right_hip"), 2 * SHAPE.hip_half_width_m)
    for side in ("left", "right"):
        np.testing.assert_allclose(length(f"{side}_shoulder", f"{side}_elbow"), SHAPE.upper_arm.length_m)
        np.testing.assert_allclose(length(f"{side}_elbow", f"{side}_hand"), SHAPE.forearm.length_m)
        np.testing.assert_allclose(length(f"{side}_hip", f"{side}_knee"), SHAPE.thigh.length_m)
        np.testing.assert_allclose(length(f"{side}_knee", f"{side}_foot"), SHAPE.shin.length_m)


def test_root_yaw_rotates_every_joint_about_the_vertical():
    rng = np.random.default_rng(4)
    poses = random_poses(rng, 50)
    turned = poses.copy()
    turned[:, 3] += 0.9
    a, c = forward_kinematics(poses).joints, forward_kinematics(turned).joints
    root = poses[:, None, :3]
    np.testing.assert_allclose(c - root, (a - root) @ rz(0.9).T, atol=1e-12)


def _bent(dof: str, degrees: float, yaw: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    pose = neutral_pose((0.0, 0.0, 1.0), yaw)
    moved = pose.copy()
    moved[b.DOF_INDEX[dof]] = math.radians(degrees)
    return forward_kinematics(np.stack([pose, moved])).joints


@pytest.mark.parametrize("side", ["left", "right"])
def test_limbs_bend_the_anatomical_way(side):
    forward, left = np.array([math.cos(0.8), math.sin(0.8), 0]), np.array([-math.sin(0.8), math.cos(0.8), 0])
    outward = left if side == "left" else -left
    rest, elbow = _bent(f"{side}_elbow_flexion", 90)
    move = elbow[J[f"{side}_hand"]] - rest[J[f"{side}_hand"]]  # forearm forward and up
    assert move @ forward == pytest.approx(SHAPE.forearm.length_m) and move[2] == pytest.approx(SHAPE.forearm.length_m)
    rest, knee = _bent(f"{side}_knee_flexion", 90)
    move = knee[J[f"{side}_foot"]] - rest[J[f"{side}_foot"]]  # shin backward and up
    assert move @ forward == pytest.approx(-SHAPE.shin.length_m) and move[2] == pytest.approx(SHAPE.shin.length_m)
    for dof, joint, length in [("shoulder_flexion", "elbow", SHAPE.upper_arm.length_m), ("hip_flexion", "knee", SHAPE.thigh.length_m)]:
        rest, raised = _bent(f"{side}_{dof}", 90)
        assert (raised[J[f"{side}_{joint}"]] - rest[J[f"{side}_{joint}"]]) @ forward == pytest.approx(length)
    for dof, joint in [("shoulder_abduction", "elbow"), ("hip_abduction", "knee")]:
        rest, out = _bent(f"{side}_{dof}", 30)
        assert (out[J[f"{side}_{joint}"]] - rest[J[f"{side}_{joint}"]]) @ outward > 0.05
    pose = neutral_pose((0.0, 0.0, 1.0), 0.8)  # internal rotation turns a flexed forearm medially
    pose[b.DOF_INDEX[f"{side}_elbow_flexion"]] = math.pi / 2
    turned = pose.copy()
    turned[b.DOF_INDEX[f"{side}_shoulder_rotation"]] = math.radians(45)
    a, c = forward_kinematics(np.stack([pose, turned])).joints
    assert (c[J[f"{side}_hand"]] - a[J[f"{side}_hand"]]) @ outward < -0.05


def test_torso_pitch_leans_forward_and_roll_leans_right():
    pose = neutral_pose((0.0, 0.0, 1.0), 0.0)
    for dof, direction in [(4, np.array([1.0, 0, 0])), (5, np.array([0, -1.0, 0]))]:
        moved = pose.copy()
        moved[dof] = 0.3
        neck = forward_kinematics(moved[None]).joints[0, J["neck"]]
        assert (neck - moved[:3]) @ direction == pytest.approx(SHAPE.torso.length_m * math.sin(0.3))


@pytest.mark.parametrize("poses, match", [
    (np.zeros(25), r"shape \(N, 25\), got \(25,\)"),
    (np.zeros((2, 26)), r"shape \(N, 25\), got \(2, 26\)"),
    (np.full((2, 25), np.nan), "finite poses"),
])
def test_fk_rejects_bad_poses(poses, match):
    with pytest.raises(ValueError, match=match):
        forward_kinematics(poses)


# ---- spheres ---------------------------------------------------------------------------------

@pytest.mark.parametrize("n", [1, 5, 8])
def test_spheres_lie_on_the_axes_with_interpolated_radii(n):
    rng = np.random.default_rng(5)
    shape = BodyShape.from_dimensions(1.8, width_m=0.5)
    seg = forward_kinematics(random_poses(rng, 20), shape).segments
    spheres = part_spheres(seg, shape.radii(), n=n)
    assert spheres.shape == (20, 10, n, 4)
    start, axis = seg[:, :, None, 0], seg[:, :, None, 1] - seg[:, :, None, 0]
    t = np.sum((spheres[..., :3] - start) * axis, axis=-1) / np.sum(axis * axis, axis=-1)
    np.testing.assert_allclose(spheres[..., :3], start + t[..., None] * axis, atol=1e-12)  # on the axis
    np.testing.assert_allclose(t, np.broadcast_to((np.arange(n) + 0.5) / n, t.shape), atol=1e-12)
    radii = shape.radii()
    np.testing.assert_allclose(spheres[..., 3], radii[None, :, None, 0] + t * (radii[None, :, None, 1] - radii[None, :, None, 0]))


def test_default_spheres_and_their_errors():
    seg = forward_kinematics(neutral_pose()[None]).segments
    assert part_spheres(seg, SHAPE.radii()).shape == (1, 10, b.DEFAULT_SPHERES_PER_PART, 4)
    with pytest.raises(ValueError, match=r"segments with shape \(N, 10, 2, 3\), got \(10, 2, 3\)"):
        part_spheres(seg[0], SHAPE.radii())
    with pytest.raises(ValueError, match=r"radii with shape \(10, 2\)"):
        part_spheres(seg, SHAPE.radii()[:9])
    with pytest.raises(ValueError, match="positive integer number of spheres"):
        part_spheres(seg, SHAPE.radii(), n=0)


# ---- inverse ---------------------------------------------------------------------------------

@pytest.mark.parametrize("refine", [False, True])
def test_pose_from_joints_reproduces_the_joints_of_random_poses(refine):
    rng = np.random.default_rng(6)
    shape = BodyShape.from_dimensions(1.68)
    poses = random_poses(rng, 60 if not refine else 15)
    joints = forward_kinematics(poses, shape).joints
    fitted = np.array([pose_from_joints(j, shape, refine=refine) for j in joints])
    assert (fitted >= DOF_LIMITS[:, 0]).all() and (fitted <= DOF_LIMITS[:, 1]).all()
    error = np.linalg.norm(forward_kinematics(fitted, shape).joints - joints, axis=-1)
    assert error.max() < 0.02
    np.testing.assert_allclose(fitted[:, :3], poses[:, :3], atol=1e-6)  # the root is observed exactly


def test_pose_from_joints_of_noisy_or_mismatched_joints_and_refinement_helps():
    rng = np.random.default_rng(7)
    truth = forward_kinematics(random_poses(rng, 5, margin=0.2), BodyShape.from_dimensions(1.8)).joints
    seen = truth + rng.normal(0, 0.01, truth.shape)
    before = seen.copy()
    for joints in seen:
        rough, fine = pose_from_joints(joints, SHAPE, refine=False), pose_from_joints(joints, SHAPE)
        cost = lambda p: np.sum((forward_kinematics(p[None]).joints[0] - joints) ** 2)
        assert cost(fine) <= cost(rough) + 1e-12
        assert np.sqrt(cost(fine) / 15) < 0.06  # rms error over the joints of a 5 cm taller body
    np.testing.assert_array_equal(seen, before)


def test_pose_from_joints_rejects_bad_joints():
    with pytest.raises(ValueError, match=r"joints with shape \(15, 3\), got shape \(14, 3\)"):
        pose_from_joints(np.zeros((14, 3)))
    with pytest.raises(ValueError, match="finite joints"):
        pose_from_joints(np.full((15, 3), np.inf))
