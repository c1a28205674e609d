"""Procedural motions: exact bone lengths, frame conventions, paths, planted feet, sitting, reaching, errors."""

from __future__ import annotations

import numpy as np
import pytest

from occlupose.sim.gait import jog, turn, walk
from occlupose.sim.kinematics import TOE_HEIGHT_M
from occlupose.sim.procedural import (
    PROCEDURAL_MOTIONS,
    SEAT_FRONT_X_M,
    SEAT_TO_HIP_M,
    bend,
    idle,
    make_procedural,
    reach,
    seated_ankle_x_m,
    sit_down,
    sit_still,
    stand_up,
)
from occlupose.sim.skeleton import PARENT, SIM_INDEX, BodyDimensions, Motion, facing_of, pelvis_of

BODY = BodyDimensions()
FEET = ("left", "right")

#: one scenario-style parameter set per registered motion
PARAMS = {
    "walk": {"path_m": [[0, 0], [3, 0], [3, 2]]},
    "jog": {"path_m": [[0, 0], [6, 0]]},
    "turn": {"angle_deg": 90},
    "sit_down": {"seat_height_m": 0.45},
    "stand_up": {"seat_height_m": 0.45},
    "sit_still": {"seat_height_m": 0.45, "duration_s": 2.0},
    "reach": {"target_m": [0.5, -0.3, 0.6]},
    "bend": {},
    "idle": {"duration_s": 3.0},
}


def make(name, body=BODY, seed=0, **overrides):
    return make_procedural(name, body, {**PARAMS[name], **overrides}, 30.0, np.random.default_rng(seed))


def point(motion: Motion, name: str) -> np.ndarray:
    return motion.positions_m[:, SIM_INDEX[name]]


def bone_length_errors(motion: Motion, body: BodyDimensions) -> np.ndarray:
    """Per bone the largest deviation (m) of its length from the body's over all frames."""
    p, pelvis, lengths = motion.positions_m, pelvis_of(motion.positions_m), body.bone_lengths()
    errors = []
    for child, parent in PARENT.items():
        if child == "torso":
            continue
        start = pelvis if parent == "pelvis" else p[:, SIM_INDEX[parent]]
        errors.append(np.abs(np.linalg.norm(p[:, SIM_INDEX[child]] - start, axis=1) - lengths[child]).max())
    return np.array(errors)


def runs(mask: np.ndarray):
    """(start, stop) of each run of True in a boolean array."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return list(zip(edges[::2], edges[1::2]))


def planted_slides(motion: Motion, body: BodyDimensions) -> list[float]:
    """For each stretch where an ankle (or a toe) rests on the floor (within 3 mm of its planted
    height), how far it moved horizontally, metres."""
    slides = []
    for side in FEET:
        for name, height in ((f"{side}_foot", body.ankle_height_m), (f"{side}_toe", TOE_HEIGHT_M)):
            p = point(motion, name)
            for a, b in runs(p[:, 2] < height + 0.003):
                slides.append(float(np.linalg.norm(p[a:b, :2] - p[a, :2], axis=1).max()))
    return slides


def max_joint_speed(motion: Motion) -> float:
    return float((np.linalg.norm(np.diff(motion.positions_m, axis=0), axis=2) * motion.fps).max())


def angle_deg(u, v):
    cos = np.sum(u * v, axis=-1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


# ----------------------------------------------------------------------------------- every motion
@pytest.mark.parametrize("name", sorted(PROCEDURAL_MOTIONS))
@pytest.mark.parametrize("body", [BODY, BodyDimensions(1.55, 1.4), BodyDimensions(1.95, 0.8)], ids=["175", "155", "195"])
def test_bone_lengths_are_exactly_the_bodys_in_every_frame(name, body):
    motion = make(name, body)
    assert motion.name == name and motion.n_frames > 30
    np.testing.assert_array_less(bone_length_errors(motion, body), 1e-9)


@pytest.mark.parametrize("name", sorted(PROCEDURAL_MOTIONS))
def test_frame_zero_pelvis_above_origin_facing_x_left_at_y(name):
    motion = make(name)
    p0 = motion.positions_m[0]
    # sit_down starts standing in front of the seat: the seat frame's origin is under the seated pelvis
    expected_x = seated_ankle_x_m(BODY, 0.45) if name == "sit_down" else 0.0
    np.testing.assert_allclose(pelvis_of(p0)[:2], [expected_x, 0.0], atol=1e-9)
    np.testing.assert_allclose(facing_of(p0), [1.0, 0.0, 0.0], atol=1e-9)
    assert p0[SIM_INDEX["left_hip"], 1] > p0[SIM_INDEX["right_hip"], 1]
    assert p0[SIM_INDEX["left_shoulder"], 1] > 0 > p0[SIM_INDEX["right_shoulder"], 1]
    np.testing.assert_allclose(p0[SIM_INDEX["torso"]], 0.5 * (p0[SIM_INDEX["neck"]] + pelvis_of(p0)), atol=1e-12)


@pytest.mark.parametrize("name", sorted(PROCEDURAL_MOTIONS))
def test_feet_never_go_below_the_floor_and_planted_feet_do_not_slide(name):
    motion = make(name)
    for side in FEET:
        assert point(motion, f"{side}_foot")[:, 2].min() >= BODY.ankle_height_m - 1e-9
        assert point(motion, f"{side}_toe")[:, 2].min() >= TOE_HEIGHT_M - 1e-9
    assert max(planted_slides(motion, BODY)) < 0.03


@pytest.mark.parametrize("name, limit", [("walk", 5.0), ("jog", 8.0), ("turn", 3.0), ("sit_down", 3.0), ("stand_up", 3.0),
                                         ("sit_still", 0.5), ("reach", 3.0), ("bend", 3.0), ("idle", 0.5)])
def test_no_joint_moves_faster_than_plausible(name, limit):
    assert max_joint_speed(make(name)) < limit


@pytest.mark.parametrize("name", sorted(PROCEDURAL_MOTIONS))
def test_the_same_seed_gives_the_same_motion_and_another_seed_another(name):
    a, b, c = make(name, seed=5), make(name, seed=5), make(name, seed=6)
    np.testing.assert_array_equal(a.positions_m, b.positions_m)
    assert a.positions_m.shape != c.positions_m.shape or not np.allclose(a.positions_m, c.positions_m)


# ----------------------------------------------------------------------------------- gait
def test_walk_follows_its_path_at_its_speed_and_ends_standing_at_the_last_waypoint():
    motion = walk(BODY, [(0, 0), (8, 0)], speed_m_s=1.2, rng=np.random.default_rng(1))
    pelvis = pelvis_of(motion.positions_m)
    assert np.linalg.norm(pelvis[-1, :2] - [8, 0]) < 0.2
    assert np.abs(pelvis[:, 1]).max() < 0.05  # sway only
    # cruise speed: time to cover the middle 4 m
    t = np.arange(motion.n_frames) / motion.fps
    t2, t6 = np.interp([2.0, 6.0], pelvis[:, 0], t)
    assert 4.0 / (t6 - t2) == pytest.approx(1.2, rel=0.1)
    # the walk ends standing: both feet flat, side by side at the end, pelvis still
    end = motion.positions_m[-1]
    for side in FEET:
        assert end[SIM_INDEX[f"{side}_foot"], 2] == pytest.approx(BODY.ankle_height_m, abs=1e-6)
        assert end[SIM_INDEX[f"{side}_foot"], 0] == pytest.approx(8.0, abs=0.01)
    assert np.linalg.norm(pelvis[-1] - pelvis[-2]) * motion.fps < 0.05


def test_walk_turns_at_waypoints_and_faces_along_the_path():
    waypoints = [(0, 0), (4, 0), (4, 3), (1, 3)]
    motion = walk(BODY, waypoints, rng=np.random.default_rng(2))
    pelvis, facing = pelvis_of(motion.positions_m), facing_of(motion.positions_m)
    assert np.linalg.norm(pelvis[-1, :2] - waypoints[-1]) < 0.2
    for corner in waypoints[1:-1]:
        assert np.linalg.norm(pelvis[:, :2] - corner, axis=1).min() < 0.3
    for (a, b) in zip(waypoints[:-1], waypoints[1:]):
        middle = np.argmin(np.linalg.norm(pelvis[:, :2] - 0.5 * (np.add(a, b)), axis=1))
        direction = np.subtract(b, a) / np.linalg.norm(np.subtract(b, a))
        assert angle_deg(facing[middle, :2], direction) < 15.0


@pytest.mark.parametrize("end", [(2.0, 1.5), (0.0, 3.0), (-3.0, 0.0)], ids=["37deg", "sideways", "backwards"])
@pytest.mark.parametrize("gait", [walk, jog])
def test_walk_starts_facing_x_even_when_the_path_leaves_sideways(end, gait):
    motion = gait(BODY, [(0, 0), end], rng=np.random.default_rng(3))
    facing = facing_of(motion.positions_m)
    np.testing.assert_allclose(facing[0], [1, 0, 0], atol=1e-9)
    assert angle_deg(facing[-1, :2], end) < 10.0
    assert np.linalg.norm(pelvis_of(motion.positions_m)[-1, :2] - end) < 0.2
    assert max_joint_speed(motion) < (5.0 if gait is walk else 8.0)
    assert max(planted_slides(motion, BODY)) < 0.03


def test_walk_has_a_natural_gait():
    motion = walk(BODY, [(0, 0), (8, 0)], rng=np.random.default_rng(4))
    p = motion.positions_m
    cruise = slice(int(2.5 * motion.fps), int(5.5 * motion.fps))
    for side in FEET:
        hip, knee, ankle = point(motion, f"{side}_hip"), point(motion, f"{side}_knee"), point(motion, f"{side}_foot")
        knee_flexion = angle_deg(knee - hip, ankle - knee)[cruise]
        assert 50.0 < knee_flexion.max() < 75.0
        thigh = (knee - hip)[cruise]
        hip_flexion = np.degrees(np.arctan2(thigh[:, 0], -thigh[:, 2]))
        assert 15.0 < hip_flexion.max() < 40.0 and -35.0 < hip_flexion.min() < -10.0
        # the foot is on the floor (heel or toe down) about 60 % of the time and steps regularly
        down = (ankle[:, 2] < BODY.ankle_height_m + 0.003) | (point(motion, f"{side}_toe")[:, 2] < TOE_HEIGHT_M + 0.003)
        assert 0.45 < down[cruise].mean() < 0.7
        assert len(runs(down)) >= 5
    bob = pelvis_of(p)[cruise, 2]
    assert 0.015 < bob.max() - bob.min() < 0.05
    # arms swing opposite to the legs: the left arm goes forward with the right thigh
    upper_arm = (point(motion, "left_elbow") - point(motion, "left_shoulder"))[cruise]
    right_thigh = (point(motion, "right_knee") - point(motion, "right_hip"))[cruise]
    arm_angle = np.degrees(np.arctan2(upper_arm[:, 0], -upper_arm[:, 2]))
    assert 25.0 < np.ptp(arm_angle) < 55.0
    assert np.corrcoef(arm_angle, right_thigh[:, 0])[0, 1] > 0.6


def test_jog_is_faster_with_flight_phases_and_more_knee_flexion():
    motion = jog(BODY, [(0, 0), (10, 0)], speed_m_s=2.5, rng=np.random.default_rng(5))
    t = np.arange(motion.n_frames) / motion.fps
    pelvis = pelvis_of(motion.positions_m)
    t3, t7 = np.interp([3.0, 7.0], pelvis[:, 0], t)
    assert 4.0 / (t7 - t3) == pytest.approx(2.5, rel=0.1)
    airborne = np.ones(motion.n_frames, bool)
    for side in FEET:
        airborne &= point(motion, f"{side}_foot")[:, 2] > BODY.ankle_height_m + 0.01
        airborne &= point(motion, f"{side}_toe")[:, 2] > TOE_HEIGHT_M + 0.005
    assert len(runs(airborne)) >= 4
    hip, knee, ankle = point(motion, "left_hip"), point(motion, "left_knee"), point(motion, "left_foot")
    assert angle_deg(knee - hip, ankle - knee).max() > 80.0
    shoulder, elbow, hand = point(motion, "left_shoulder"), point(motion, "left_elbow"), point(motion, "left_hand")
    elbow = angle_deg(elbow - shoulder, hand - elbow)
    assert np.median(elbow) > 60.0


@pytest.mark.parametrize("angle", [90.0, -135.0, 180.0])
def test_turn_in_place_ends_facing_the_new_direction_over_exactly_its_duration(angle):
    duration = 1.8 + abs(angle) / 70.0
    motion = turn(BODY, angle, duration, rng=np.random.default_rng(6))
    assert motion.n_frames == round(duration * 30) + 1
    pelvis, facing = pelvis_of(motion.positions_m), facing_of(motion.positions_m)
    assert np.linalg.norm(pelvis[:, :2], axis=1).max() < 0.05
    target = np.radians(angle)
    assert angle_deg(facing[-1, :2], [np.cos(target), np.sin(target)]) < 3.0
    for side in FEET:  # the feet stepped round too
        foot = point(motion, f"{side}_toe")[-1] - point(motion, f"{side}_foot")[-1]
        assert angle_deg(foot[:2], [np.cos(target), np.sin(target)]) < 5.0


# ----------------------------------------------------------------------------------- sitting
@pytest.mark.parametrize("seat, body", [(0.45, BODY), (0.40, BodyDimensions(1.6)), (0.50, BodyDimensions(1.9, 1.3))])
def test_the_seated_pose_sits_on_the_seat_with_thighs_level_and_feet_on_the_floor(seat, body):
    motion = sit_still(body, seat, 2.0, rng=np.random.default_rng(7))
    for frame in (0, -1):
        p = motion.positions_m[frame]
        for side in FEET:
            hip, knee, ankle, toe = (p[SIM_INDEX[f"{side}_{j}"]] for j in ("hip", "knee", "foot", "toe"))
            assert hip[2] == pytest.approx(seat + SEAT_TO_HIP_M, abs=1e-9)
            assert abs(knee[2] - hip[2]) < 0.06  # knees about level with the hips
            assert angle_deg(knee - hip, [knee[0] - hip[0], knee[1] - hip[1], 0.0]) < 10.0
            assert angle_deg(knee - ankle, [0.0, 0.0, 1.0]) < 15.0  # shank about vertical
            assert ankle[2] == pytest.approx(body.ankle_height_m, abs=1e-9)
            assert toe[2] == pytest.approx(TOE_HEIGHT_M, abs=1e-9)
            assert ankle[0] > SEAT_FRONT_X_M + 0.05 and knee[0] > SEAT_FRONT_X_M  # feet in front of the seat
        np.testing.assert_allclose(pelvis_of(p)[:2], [0.0, 0.0], atol=1e-12)
    assert np.ptp(pelvis_of(motion.positions_m), axis=0).max() < 1e-9  # nearly still: the pelvis does not move
    head = point(motion, "head")
    assert 0.002 < np.ptp(head, axis=0).max() < 0.1  # but the head does, a little


def test_sit_down_lowers_onto_the_seat_leaning_forward_and_stand_up_reverses_it():
    down = sit_down(BODY, 0.45, 2.0, rng=np.random.default_rng(8))
    still = sit_still(BODY, 0.45, 1.0, rng=np.random.default_rng(8))
    pelvis = pelvis_of(down.positions_m)
    assert pelvis[0, 2] > 0.9 and pelvis[-1, 2] == pytest.approx(0.45 + SEAT_TO_HIP_M, abs=1e-9)
    assert np.all(np.diff(pelvis[:, 2]) <= 1e-9) and np.all(np.diff(pelvis[:, 0]) <= 1e-9)  # down and back, smoothly
    legs = [SIM_INDEX[f"{s}_{j}"] for s in FEET for j in ("hip", "knee", "foot", "toe")]
    np.testing.assert_allclose(down.positions_m[-1, legs], still.positions_m[0, legs], atol=1e-9)
    trunk = point(down, "neck") - pelvis
    lean = np.degrees(np.arctan2(trunk[:, 0], trunk[:, 2]))
    assert 22.0 < lean[down.n_frames // 2] < 40.0 and abs(lean[0]) < 1.0
    for side in FEET:  # feet planted throughout
        assert np.ptp(point(down, f"{side}_foot"), axis=0).max() < 1e-9
    up = stand_up(BODY, 0.45, 2.0, rng=np.random.default_rng(8))
    np.testing.assert_allclose(up.positions_m, down.positions_m[::-1])


def test_sitting_rejects_a_seat_the_body_cannot_use():
    with pytest.raises(ValueError, match=r"Expected seat_height_m between 0\.2.* m for a 1\.10 m person"):
        sit_still(BodyDimensions(1.1), 0.6, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"Expected seat_height_m between 0.2 and 0.75 m, got 0.1"):
        sit_down(BODY, 0.1, rng=np.random.default_rng(0))


# ----------------------------------------------------------------------------------- reaching
@pytest.mark.parametrize("target, hand", [((0.5, -0.3, 1.1), "right"), ((0.45, 0.35, 1.5), "left"),
                                          ((0.6, -0.2, 0.3), "right"), ((0.75, 0.1, 0.75), "right"), ((0.3, -0.2, 1.8), "right")])
def test_reach_gets_the_hand_to_a_reachable_target_holds_it_and_returns(target, hand):
    motion = reach(BODY, target, hand=hand, duration_s=3.0, rng=np.random.default_rng(9))
    distance = np.linalg.norm(point(motion, f"{hand}_hand") - target, axis=1)
    assert distance.min() < 0.05
    assert (distance < 0.05).sum() >= 0.15 * motion.n_frames  # held
    np.testing.assert_allclose(motion.positions_m[-1], motion.positions_m[0], atol=0.01)  # back to the start


def test_reaching_low_bends_the_trunk_and_reaching_high_does_not():
    def peak_lean(target):
        motion = reach(BODY, target, rng=np.random.default_rng(10))
        trunk = point(motion, "neck") - pelvis_of(motion.positions_m)
        return np.degrees(np.arctan2(np.linalg.norm(trunk[:, :2], axis=1), trunk[:, 2])).max()

    assert peak_lean((0.6, -0.2, 0.3)) > 40.0  # something behind a low piece of furniture
    assert peak_lean((0.3, -0.25, 1.6)) < 15.0


def test_bend_picks_something_from_the_floor_with_both_hands():
    motion = bend(BODY, distance_m=0.35, height_m=0.1, rng=np.random.default_rng(11))
    for side, y in (("left", 0.08), ("right", -0.08)):
        assert np.linalg.norm(point(motion, f"{side}_hand") - [0.35, y, 0.1], axis=1).min() < 0.05
    trunk = point(motion, "neck") - pelvis_of(motion.positions_m)
    assert np.degrees(np.arctan2(trunk[:, 0], trunk[:, 2])).max() > 45.0


def test_idle_sways_the_pelvis_by_a_centimetre_or_two():
    motion = idle(BODY, 10.0, rng=np.random.default_rng(12))
    pelvis = pelvis_of(motion.positions_m)
    assert 0.005 < np.ptp(pelvis[:, 1]) < 0.04
    assert np.ptp(pelvis[:, 0]) < 0.03
    for side in FEET:
        assert np.ptp(point(motion, f"{side}_foot"), axis=0).max() < 1e-9


# ----------------------------------------------------------------------------------- parameters
def test_make_procedural_passes_params_and_accepts_placement_keys():
    motion = make_procedural("walk", BODY, {"path_m": [[0, 0], [2, 0]], "speed_m_s": 1}, 25.0, np.random.default_rng(0))
    assert motion.fps == 25.0 and motion.name == "walk"
    seated = make_procedural("sit_still", BODY, {"seat_height_m": 0.42, "seat_offset_m": 0.3}, 30.0, np.random.default_rng(0))
    assert pelvis_of(seated.positions_m)[0, 2] == pytest.approx(0.42 + SEAT_TO_HIP_M)


def test_make_procedural_does_not_mutate_its_params():
    params = {"path_m": [[0, 0], [2, 0]]}
    make_procedural("walk", BODY, params, 30.0, np.random.default_rng(0))
    assert params == {"path_m": [[0, 0], [2, 0]]}


@pytest.mark.parametrize("name, params, match", [
    ("dance", {}, r"Unknown procedural motion 'dance'; expected one of \['bend', "),
    ("walk", {"path_m": [[0, 0], [1, 0]], "sped_m_s": 1.0},
     r"Unknown parameter 'sped_m_s' for procedural motion 'walk'; expected some of \['path_m', 'speed_m_s'\]"),
    ("walk", {}, r"Missing parameter 'path_m' for procedural motion 'walk'"),
    ("walk", {"path_m": [[0, 0], [1, 0]], "speed_m_s": "fast"},
     r"Expected parameter 'speed_m_s' of motion 'walk' to be a number, got str 'fast'"),
    ("walk", {"path_m": [[0, 0], [1, 0]], "speed_m_s": True}, r"to be a number, got bool True"),
    ("walk", {"path_m": [0, 1]}, r"Expected parameter 'path_m' of motion 'walk' to be a list of \[x, y\] waypoints"),
    ("reach", {"target_m": [1, 2]}, r"Expected parameter 'target_m' of motion 'reach' to be \[x, y, z\] \(3 numbers\), got list"),
    ("reach", {"target_m": [0.5, 0, 1], "hand": 1}, r"Expected parameter 'hand' of motion 'reach' to be a string, got int 1"),
    ("reach", {"target_m": [0.5, 0, 1], "hand": "middle"}, r"Expected hand to be one of \['both', 'left', 'right'\], got 'middle'"),
    ("reach", {"target_m": [3.0, 0, 1]},
     r"Expected target_m with z between 0 and 2.5 m and within 1.5 m horizontally, got \(3.0, 0.0, 1.0\)"),
    ("walk", {"path_m": [[0, 0], [1, 0]], "speed_m_s": 5.0}, r"Expected speed_m_s between 0.3 and 2.0 m/s, got 5.0"),
    ("jog", {"path_m": [[0, 0], [1, 0]], "speed_m_s": 1.0}, r"Expected speed_m_s between 1.8 and 4.0 m/s, got 1.0"),
    ("walk", {"path_m": [[1, 0], [2, 0]]}, r"Expected path_m to start at \(0, 0\), the motion frame's origin, got \(1.0, 0.0\)"),
    ("walk", {"path_m": [[0, 0]]}, r"Expected path_m with shape \(n >= 2, 2\) \(x, y waypoints\), got shape \(1, 2\)"),
    ("walk", {"path_m": [[0, 0], [2, 0], [2.01, 0]]},
     r"Expected consecutive waypoints at least 0.05 m apart, got 0.010 m between waypoints 1 and 2"),
    ("walk", {"path_m": [[0, 0], [2, 0], [0, 0.01]]}, r"Expected turns of at most 175 deg at waypoints, got 179.7 deg at waypoint 1"),
    ("turn", {"angle_deg": 180, "duration_s": 1.0}, r"Expected duration_s between 3\.\d+ and 60.0 s \(to turn by 180 deg\), got 1.0"),
    ("turn", {"angle_deg": 400}, r"Expected angle_deg between -360.0 and 360.0 deg, got 400"),
    ("sit_down", {"duration_s": 0.2}, r"Expected duration_s between 1.0 and 10.0 s, got 0.2"),
    ("bend", {"distance_m": 2.0}, r"Expected distance_m between 0.1 and 0.8 m, got 2.0"),
    ("idle", {"duration_s": -1}, r"Expected duration_s between 0.1 and 3600.0 s, got -1"),
])
def test_bad_parameters_raise_value_errors_naming_expected_and_received(name, params, match):
    with pytest.raises(ValueError, match=match):
        make_procedural(name, BODY, params, 30.0, np.random.default_rng(0))


def test_bad_arguments_of_the_functions_raise_value_errors():
    with pytest.raises(ValueError, match=r"Expected rng to be a numpy.random.Generator, got int"):
        idle(BODY, rng=42)
    with pytest.raises(ValueError, match=r"Expected body to be a BodyDimensions, got float"):
        idle(1.75, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"Expected fps between 1.0 and 1000.0, got 0"):
        idle(BODY, fps=0, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"Expected params of motion 'idle' to be a dict, got list"):
        make_procedural("idle", BODY, [], 30.0, np.random.default_rng(0))
