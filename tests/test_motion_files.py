"""Motion files (BVH, ASF/AMC, UTKinect) and retargeting: hand-computed references, invariants, and
every clip of ../shared/data/motion (skipped with a reason where it is absent)."""

from __future__ import annotations

import csv
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

from occlupose.sim.motion_asf_amc import read_asf_amc, read_asf_amc_joints
from occlupose.sim.motion_bvh import read_bvh, read_bvh_joints
from occlupose.sim.motion_files import SourceMotion
from occlupose.sim.motion_utkinect import (
    KINECT_JOINTS, KINECT_LIMBS, read_utkinect, repair_bones, repair_glitches, segment_sit_stand,
)
from occlupose.sim.retarget import BONES, bone_length_report, bone_lengths_of, leg_length_m, lowest_foot_point_z, retarget
from occlupose.sim.skeleton import PARENT, SIM_INDEX, SIM_JOINTS, BodyDimensions, facing_of, pelvis_of

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "motion"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"motion data not found at {DATA} (../shared/data is a developer resource)")
BODY = BodyDimensions(1.75)
#: No body part moves faster than this, metres per 1/30 s (12 m/s: a running foot reaches about 9.5).
MAX_STEP_30 = 0.4
#: The tracker's glitches move joints 0.5-1 m in a frame; nothing in the repaired Kinect data moves
#: more than this in 1/30 s, nor changes a bone's length by more than the second.
KINECT_MAX_STEP, KINECT_MAX_BONE_CHANGE = 0.25, 0.12

TINY_BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
  JOINT Leg
  {
    OFFSET 2 0 0
    CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
    JOINT Shin
    {
      OFFSET 0 -4 0
      CHANNELS 3 Xrotation Yrotation Zrotation
      End Site
      {
        OFFSET 0 -4 0
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
1 2 3 0 0 0  0 0 0  2 0 0 0 0 0  0 0 0
0 0 0 90 90 0  0 90 0  2 1 0 90 0 90  90 0 0
"""

TINY_ASF = """:version 1.10
:name tiny
:units
  mass 1.0
  length 0.45
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name a
     direction 0 1 0
     length 4.5
     axis 0 0 90 XYZ
    dof rx ry rz
    limits (-180 180)
           (-180 180)
           (-180 180)
  end
  begin
     id 2
     name b
     direction 0 1 0
     length 9
     axis 0 0 0 XYZ
    dof rx
    limits (-180 180)
  end
:hierarchy
  begin
    root a
    a b
  end
"""
TINY_AMC = """:FULLY-SPECIFIED
:DEGREES
1
root 0 45 0 0 0 0
a 0 0 0
b 0
2
root 0 0 0 0 90 0
a 90 0 0
b 90
"""


# ----------------------------------------------------------------------------------------------- by hand


def test_tiny_bvh_forward_kinematics_by_hand(tmp_path):
    """ZXY root (R = Rz Rx), 6-channel joint whose positions replace its OFFSET (XYZ order),
    3-channel joints and End Sites, worked out on paper."""
    path = tmp_path / "tiny.bvh"
    path.write_text(TINY_BVH)
    tracks = read_bvh_joints(path)
    assert tracks.joint_names == ("Hips", "Chest", "Chest_End", "Leg", "Shin", "Shin_End")
    assert tracks.fps == 2.0
    expected = np.array([
        [[1, 2, 3], [1, 12, 3], [1, 17, 3], [3, 2, 3], [3, -2, 3], [3, -6, 3]],
        [[0, 0, 0], [0, 0, 10], [5, 0, 10], [0, 2, 1], [0, 6, 1], [0, 6, 5]],
    ], dtype=float)
    np.testing.assert_allclose(tracks.positions, expected, atol=1e-12)
    np.testing.assert_allclose(tracks.rotations[1, 3], [[1, 0, 0], [0, -1, 0], [0, 0, -1]], atol=1e-12)


@pytest.mark.parametrize("broken, message", [
    (TINY_BVH.replace("MOTION", "MOTON"), "expected a MOTION section"),
    (TINY_BVH.replace("Frames: 2", "Frames: 3"), "expected 3 frames x 18 channels"),
    (TINY_BVH.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 3 Zrotation Xrotation Wrotation"), "line 9: expected CHANNELS 3 or 6"),
    (TINY_BVH.replace("OFFSET 0 10 0", "OFFSET 0 ten 0"), "line 8: expected a number in OFFSET"),
    (TINY_BVH.replace("  }\n}\nMOTION", "  }\nMOTION"), "unclosed"),
])
def test_malformed_bvh_names_file_line_and_field(tmp_path, broken, message):
    path = tmp_path / "broken.bvh"
    path.write_text(broken)
    with pytest.raises(ValueError, match=message) as error:
        read_bvh_joints(path)
    assert "broken.bvh" in str(error.value)


def test_bvh_of_unknown_rig_is_refused(tmp_path):
    path = tmp_path / "tiny.bvh"
    path.write_text(TINY_BVH)
    with pytest.raises(ValueError, match="expected a rig with one of the joints"):
        read_bvh(path)


def test_tiny_asf_amc_forward_kinematics_by_hand(tmp_path):
    """Lengths in 1/0.45 inch, C = Rz(90) so rx about the bone's axis frame is a rotation about
    world y; frame 2: R_a = Ry(90) Ry(90), b turned by rx = 90 on top."""
    (tmp_path / "t.asf").write_text(TINY_ASF)
    (tmp_path / "t.amc").write_text(TINY_AMC)
    tracks = read_asf_amc_joints(tmp_path / "t.asf", tmp_path / "t.amc")
    unit = 0.0254 / 0.45
    expected = np.array([
        [[0, 45, 0], [0, 49.5, 0], [0, 58.5, 0]],
        [[0, 0, 0], [0, 4.5, 0], [0, 4.5, -9]],
    ]) * unit
    assert tracks.joint_names == ("root", "a", "b")
    np.testing.assert_allclose(tracks.positions, expected, atol=1e-12)


def test_asf_without_hierarchy_is_refused(tmp_path):
    (tmp_path / "t.asf").write_text(TINY_ASF.split(":hierarchy")[0])
    (tmp_path / "t.amc").write_text(TINY_AMC)
    with pytest.raises(ValueError, match=r"t.asf: expected a :hierarchy section"):
        read_asf_amc_joints(tmp_path / "t.asf", tmp_path / "t.amc")


def test_amc_with_a_missing_bone_line_is_refused(tmp_path):
    (tmp_path / "t.asf").write_text(TINY_ASF)
    (tmp_path / "t.amc").write_text(TINY_AMC.replace("b 90\n", ""))
    with pytest.raises(ValueError, match="t.amc: expected every bone in each of 2 frames"):
        read_asf_amc_joints(tmp_path / "t.asf", tmp_path / "t.amc")


# ----------------------------------------------------------------------------------------------- repair


def _walking_tracks(n=120, seed=0):
    """Joints moving smoothly at up to 5 m/s (0.16 m a frame) at 30 fps, with a little noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None, None] / 30.0
    base = rng.uniform(-1, 1, (1, 4, 3))
    return base + np.sin(2 * np.pi * 1.5 * t + rng.uniform(0, 6, (1, 4, 3))) * 0.3 + rng.normal(0, 0.005, (n, 4, 3))


def test_repair_glitches_removes_a_spike_and_ramps_a_relock_but_leaves_fast_smooth_motion():
    clean = _walking_tracks()
    repaired, glitched = repair_glitches(clean)
    assert not glitched.any() and np.array_equal(repaired, clean)
    dirty = clean.copy()
    dirty[40, 2] += [0.0, 0.7, 0.0]  # a single-frame jump away and back
    dirty[80:, 3] += [0.9, 0.0, 0.0]  # the tracker re-locks a limb 0.9 m away
    repaired, glitched = repair_glitches(dirty)
    assert glitched[40, 2] and glitched[40].sum() == 1
    np.testing.assert_allclose(repaired[40, 2], 0.5 * (dirty[39, 2] + dirty[41, 2]))
    assert np.linalg.norm(np.diff(repaired, axis=0), axis=2).max() <= 0.25 + 1e-12
    assert glitched[75:85, 3].any() and not glitched[:60, 3].any()
    assert dirty[40, 2, 1] - clean[40, 2, 1] == pytest.approx(0.7)  # input not mutated


def test_repair_bones_mends_a_short_collapse_and_keeps_a_long_one():
    rng = np.random.default_rng(1)
    n = 200
    elbow = rng.normal(0, 0.003, (n, 3)) + [0.0, 0.0, 1.2]
    angle = np.linspace(0, np.pi / 2, n)
    wrist = elbow + 0.25 * np.stack([np.sin(angle), np.zeros(n), -np.cos(angle)], axis=1)
    p = np.stack([elbow, wrist], axis=1)
    p[50:54, 1] = p[50:54, 0] + [0.02, 0.0, -0.02]  # wrist falls onto the elbow for 4 frames
    p[120:190, 1] = p[120:190, 0] + 0.4 * (p[120:190, 1] - p[120:190, 0])  # a long 70-frame guess
    fixed, mended = repair_bones(p, ("e", "w"), (("e", "w"),))
    lengths = np.linalg.norm(fixed[:, 1] - fixed[:, 0], axis=1)
    np.testing.assert_allclose(lengths[50:54], 0.25, atol=1e-6)
    assert mended[50:54, 1].all() and not mended[:, 0].any()
    np.testing.assert_allclose(lengths[130:180], 0.1, atol=1e-6)


# ----------------------------------------------------------------------------------------------- retarget


def _synthetic_motion(n=60, seed=2):
    """Points of BODY walking forward along +x at 1 m/s, feet on the floor at the first frame."""
    rng = np.random.default_rng(seed)
    lengths = BODY.bone_lengths()
    t = np.arange(n) / 30.0
    swing = 0.4 * np.sin(2 * np.pi * t)
    down = np.stack([np.sin(swing), np.zeros(n), -np.cos(swing)], axis=1)
    across = np.array([0.0, 1.0, 0.0])
    directions = {"left_hip": across, "right_hip": -across, "neck": [0.05, 0, 1.0], "head": [0.1, 0, 1.0],
                  "left_shoulder": across, "right_shoulder": -across, "left_elbow": down, "right_elbow": -down * [1, 1, -1],
                  "left_hand": down, "right_hand": [0.0, 0.0, -1.0], "left_knee": down, "right_knee": down * [-1, 1, 1],
                  "left_foot": [0.0, 0.0, -1.0], "right_foot": [0.0, 0.0, -1.0], "left_toe": [1.0, 0, -0.2], "right_toe": [1.0, 0, -0.2]}
    p = np.zeros((n, len(SIM_JOINTS), 3))
    pelvis = np.stack([t, 0.02 * np.sin(2 * np.pi * rng.uniform(0.5, 1.0) * t), np.full(n, 0.9)], axis=1)
    built = {"pelvis": pelvis}
    for bone in BONES:
        d = np.broadcast_to(np.asarray(directions[bone], float), (n, 3))
        built[bone] = built[PARENT[bone]] + lengths[bone] * d / np.linalg.norm(d, axis=1, keepdims=True)
        p[:, SIM_INDEX[bone]] = built[bone]
    p[:, SIM_INDEX["torso"]] = 0.5 * (built["neck"] + pelvis)
    return p


def test_retarget_keeps_directions_takes_the_body_lengths_and_moves_into_the_motion_frame():
    source = _synthetic_motion()
    yaw = 0.7
    c, s = np.cos(yaw), np.sin(yaw)
    turned = source @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + [3.0, -2.0, 0.4]
    before = turned.copy()
    body = BodyDimensions(1.5)
    motion = retarget(turned, 30.0, body, "walk")
    assert np.array_equal(turned, before)  # input not mutated
    lengths = bone_lengths_of(motion.positions_m)
    np.testing.assert_allclose(lengths, np.broadcast_to([body.bone_lengths()[b] for b in BONES], lengths.shape), atol=1e-12)
    np.testing.assert_allclose(pelvis_of(motion.positions_m[0])[:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(facing_of(motion.positions_m[0]), [1.0, 0.0, 0.0], atol=1e-12)
    unit = lambda v: v / np.linalg.norm(v, axis=-1, keepdims=True)
    for bone in BONES:
        parent = pelvis_of(motion.positions_m) if PARENT[bone] == "pelvis" else motion.positions_m[:, SIM_INDEX[PARENT[bone]]]
        parent_src = pelvis_of(source) if PARENT[bone] == "pelvis" else source[:, SIM_INDEX[PARENT[bone]]]
        np.testing.assert_allclose(unit(motion.positions_m[:, SIM_INDEX[bone]] - parent), unit(source[:, SIM_INDEX[bone]] - parent_src), atol=1e-9)
    np.testing.assert_allclose(motion.positions_m[:, SIM_INDEX["torso"]], 0.5 * (motion.positions_m[:, SIM_INDEX["neck"]] + pelvis_of(motion.positions_m)), atol=1e-12)
    travel = pelvis_of(motion.positions_m)[-1] - pelvis_of(motion.positions_m)[0]
    assert travel[0] == pytest.approx((60 - 1) / 30.0 * 1.5 / 1.75, rel=1e-3)  # leg ratio
    np.testing.assert_allclose(lowest_foot_point_z(motion.positions_m, body.ankle_height_m), 0.0, atol=0.005)  # smoothed


def test_retarget_onto_its_own_body_in_its_own_frame_is_the_identity():
    """Feet exactly on the floor, pelvis above the origin facing +x at frame 0: nothing to change."""
    source = _synthetic_motion()
    source[:, :, 2] -= lowest_foot_point_z(source, BODY.ankle_height_m)[:, None]
    np.testing.assert_allclose(retarget(source, 30.0, BODY, "walk").positions_m, source, atol=1e-9)


def test_retarget_holds_a_jump_in_the_air_and_floor_snap_off_keeps_the_first_offset():
    source = _synthetic_motion(90)
    hop = np.zeros(90)
    hop[40:56] = 0.3 * np.sin(np.linspace(0, np.pi, 16))  # 0.5 s in the air, 30 cm high
    source[:, :, 2] += hop[:, None]
    motion = retarget(source, 30.0, BODY, "hop")
    low = lowest_foot_point_z(motion.positions_m, BODY.ankle_height_m)
    assert low[48] == pytest.approx(0.3, abs=0.02)
    assert np.abs(low[:35]).max() < 0.005
    sunk = source.copy()
    sunk[30:, :, 2] -= 0.2
    held = retarget(sunk, 30.0, BODY, "seated", floor_snap=False)
    assert lowest_foot_point_z(held.positions_m, BODY.ankle_height_m)[60] == pytest.approx(-0.2, abs=1e-9)


def test_bone_length_report_names_every_bone():
    report = bone_length_report(retarget(_synthetic_motion(), 30.0, BODY, "walk"))
    assert set(report) == set(PARENT) - {"torso"} == set(BONES)
    assert all(lo == pytest.approx(hi) and std < 1e-12 for lo, hi, std in report.values())


@pytest.mark.parametrize("points, fps, message", [
    (np.zeros((5, 15, 3)), 30.0, r"shape \(F >= 1, 17, 3\)"),
    (np.full((5, 17, 3), np.nan), 30.0, "finite"),
    (_synthetic_motion(5), 0.0, "fps > 0"),
])
def test_retarget_validates_its_input(points, fps, message):
    with pytest.raises(ValueError, match=message):
        retarget(points, fps, BODY, "bad")


def test_retarget_refuses_a_zero_length_bone():
    points = _synthetic_motion(5)
    points[3, SIM_INDEX["left_hand"]] = points[3, SIM_INDEX["left_elbow"]]
    with pytest.raises(ValueError, match="left_hand of length 0 at frame 3"):
        retarget(points, 30.0, BODY, "bad")


def test_source_motion_validates_its_map():
    with pytest.raises(ValueError, match="Expected sim_map keys"):
        SourceMotion("x", 30.0, ("a",), np.zeros((2, 1, 3)), {"head": (("a", 1.0),)})
    sim_map = {name: (("a", 1.0),) for name in SIM_JOINTS} | {"head": (("a", 0.5),)}
    with pytest.raises(ValueError, match="weights summing to 1"):
        SourceMotion("x", 30.0, ("a",), np.zeros((2, 1, 3)), sim_map)


# ----------------------------------------------------------------------------------------------- real files


@lru_cache(maxsize=None)
def _sources() -> dict[str, SourceMotion]:
    out = {f"{p.parent.name}/{p.name}": read_bvh(p) for p in sorted(DATA.glob("*/*.bvh"))}
    for amc in sorted((DATA / "hdm05_asfamc").glob("*.amc")):
        out[f"hdm05/{amc.name}"] = read_asf_amc(amc.with_name(amc.name[:6] + ".asf"), amc)
    for txt in sorted((DATA / "skeleton_kinect").glob("joints_s*.txt")):
        out[f"utkinect/{txt.name}"] = read_utkinect(txt)
    return out


@lru_cache(maxsize=None)
def _raw_kinect() -> dict[str, SourceMotion]:
    return {p.name: read_utkinect(p, repair=False) for p in sorted((DATA / "skeleton_kinect").glob("joints_s*.txt"))}


WALKS = ("bandai_namco_ds1/dataset-1_walk_normal_001.bvh", "bandai_namco_ds1/dataset-1_walk_proud_001.bvh",
         "bandai_namco_ds1/dataset-1_walk-left_normal_001.bvh", "bandai_namco_ds2/dataset-2_walk_normal_002.bvh",
         "bandai_namco_ds2/dataset-2_walk-turn-left_normal_001.bvh", "cmu_iclone_retarget/002_01.bvh",
         "cmu_iclone_retarget/007_01.bvh", "cmu_iclone_retarget/007_04.bvh", "cmu_131_bvh11/scaled_131_01.bvh",
         "hdm05/HDM_bd_sneak2StepsLStart_001_120.amc", "hdm05/HDM_dg_sneak2StepsLStart_007_120.amc")


def _step_30(points: np.ndarray, fps: float) -> np.ndarray:
    lag = max(int(round(fps / 30.0)), 1)
    return np.linalg.norm(points[lag:] - points[:-lag], axis=-1)


def _height(points: np.ndarray) -> float:
    ankles = np.minimum(points[:, SIM_INDEX["left_foot"], 2], points[:, SIM_INDEX["right_foot"], 2])
    return float(np.percentile(points[:, SIM_INDEX["head"], 2] - ankles, 95)) / (0.936 - 0.039)


@needs_data
def test_every_clip_reads_into_plausible_people():
    sources = _sources()
    assert len(sources) == len(list(DATA.glob("*/*.bvh"))) + len(list(DATA.glob("hdm05_asfamc/*.amc"))) + 14
    for name, source in sources.items():
        points = source.to_sim_points()
        assert np.isfinite(points).all(), name
        assert 1.4 <= _height(points) <= 2.0, (name, _height(points))
        assert 0.4 <= leg_length_m(points) / _height(points) <= 0.6, name  # 0.491 in Drillis & Contini
        pelvis_height = pelvis_of(points)[:, 2] - np.minimum(points[:, SIM_INDEX["left_foot"], 2], points[:, SIM_INDEX["right_foot"], 2])
        assert 0.6 < np.percentile(pelvis_height, 90) < 1.1, name
    fps = {name.split("/")[0]: s.fps for name, s in sources.items()}
    assert fps == {"bandai_namco_ds1": 30.0, "bandai_namco_ds2": 30.0, "cmu_iclone_retarget": 60.0, "cmu_131_bvh11": 120.0,
                   "hdm05": 120.0, "utkinect": 30.0}


@needs_data
def test_iclone_t_pose_frame_is_dropped_where_there_is_one():
    manifest = {row["file"]: int(row["frames"]) for row in csv.DictReader((DATA / "MANIFEST.csv").open())}
    dropped = set()
    for name, source in _sources().items():
        if name.startswith("cmu_iclone"):
            raw = read_bvh_joints(DATA / name).positions
            assert len(raw) == manifest[f"motion/{name}"]
            if source.n_frames == len(raw) - 1:
                dropped.add(name)
                assert np.linalg.norm(raw[1] - raw[0], axis=1).max() > 100.0  # cm: out of the T-pose
            assert _step_30(source.to_sim_points()[:3], 30.0).max() < 0.1, name
    assert dropped == {"cmu_iclone_retarget/007_04.bvh"}


@needs_data
def test_the_left_is_on_the_left_when_walking():
    """Facing (perpendicular to the hip line, to the front of a right-handed z-up body) agrees
    with the direction of travel on walking clips; UTKinect also with its feet direction."""
    sources = _sources()
    for name in WALKS + tuple(n for n in sources if n.startswith("utkinect")):
        source = sources[name]
        points = source.to_sim_points()
        velocity = gaussian_filter1d(np.gradient(pelvis_of(points), axis=0) * source.fps, 0.2 * source.fps, axis=0)
        velocity[:, 2] = 0
        speed = np.linalg.norm(velocity, axis=1)
        moving = speed > 0.5
        cos = np.sum(facing_of(points) * velocity, axis=1)[moving] / speed[moving]
        assert moving.sum() > 0.5 * source.fps and (cos > 0).mean() > 0.8 and np.median(cos) > 0.6, (name, np.median(cos))
        if name.startswith("utkinect"):
            feet = points[:, [SIM_INDEX["left_toe"], SIM_INDEX["right_toe"]]].mean(1) - points[:, [SIM_INDEX["left_foot"], SIM_INDEX["right_foot"]]].mean(1)
            assert (np.sum(facing_of(points)[:, :2] * feet[:, :2], axis=1) > 0).mean() > 0.95, name


@needs_data
def test_source_joints_have_no_glitches():
    """Every source's 17 points move less than MAX_STEP_30 in 1/30 s and keep their bone lengths
    frame to frame (mocap bones are rigid up to the spine's bending; Kinect's after repair)."""
    for name, source in _sources().items():
        points = source.to_sim_points()
        lengths = bone_lengths_of(points)
        lag = max(int(round(source.fps / 30.0)), 1)
        change = np.abs(lengths[lag:] - lengths[:-lag]).max()
        if name.startswith("utkinect"):
            assert _step_30(points, 30.0).max() < KINECT_MAX_STEP and change < KINECT_MAX_BONE_CHANGE, name
        else:
            assert _step_30(points, source.fps).max() < MAX_STEP_30 and change < 0.03, (name, change)


@needs_data
def test_raw_kinect_has_the_glitches_the_repair_removes():
    raws = _raw_kinect()
    glitchy = 0
    for name, raw in raws.items():
        points = raw.to_sim_points()
        steps = _step_30(points, 30.0)
        change = np.abs(np.diff(bone_lengths_of(points), axis=0)).max()
        glitchy += steps.max() > 0.5 and change > KINECT_MAX_BONE_CHANGE
        _, glitched = repair_glitches(raw.positions_m)
        assert 10 <= glitched.any(axis=1).sum() <= 0.1 * raw.n_frames, name
    assert glitchy == len(raws)


@needs_data
def test_retargeted_motions_have_the_body_bone_lengths_and_no_jumps():
    expected = np.array([BODY.bone_lengths()[b] for b in BONES])
    for name, source in _sources().items():
        motion = retarget(source.to_sim_points(), source.fps, BODY, name)
        report = bone_length_report(motion)
        assert max(std for _, _, std in report.values()) < 1e-3, name
        np.testing.assert_allclose([report[b][0] for b in BONES], expected, atol=1e-9)
        np.testing.assert_allclose([report[b][1] for b in BONES], expected, atol=1e-9)
        assert _step_30(motion.positions_m, source.fps).max() < MAX_STEP_30, name
        np.testing.assert_allclose(pelvis_of(motion.positions_m[0])[:2], 0.0, atol=1e-9)
        np.testing.assert_allclose(facing_of(motion.positions_m[0]), [1.0, 0.0, 0.0], atol=1e-9)


@needs_data
def test_retargeted_walks_keep_their_feet_on_the_floor():
    sources = _sources()
    for name in WALKS:
        source = sources[name]
        motion = retarget(source.to_sim_points(), source.fps, BODY, name)
        low = lowest_foot_point_z(motion.positions_m, BODY.ankle_height_m)
        assert np.abs(low).max() < 0.02, (name, low.min(), low.max())


@needs_data
def test_retargeted_jump_leaves_the_floor():
    source = _sources()["cmu_iclone_retarget/002_04.bvh"]
    low = lowest_foot_point_z(retarget(source.to_sim_points(), source.fps, BODY, "jump").positions_m, BODY.ankle_height_m)
    assert low.max() > 0.25 and np.median(np.abs(low)) < 0.01


@needs_data
def test_utkinect_sit_down_is_found_between_the_other_hip_drops():
    sources = {n: s for n, s in _sources().items() if n.startswith("utkinect")}
    found = 0
    for name, source in sources.items():
        segments = segment_sit_stand(source)
        if not segments:
            continue
        (k1, a, b), (k2, b2, c), (k3, c2, d) = segments
        assert (k1, k2, k3) == ("sit_down", "seated", "stand_up") and a < b == b2 < c == c2 < d
        height = pelvis_of(source.to_sim_points())[:, 2]
        drop = np.median(height[max(a - 15, 0):a + 1]) - np.median(height[b:c])
        stood = np.median(height)
        others_before = (height[: max(a - 30, 0)] < stood - 0.2).any()
        others_after = (height[d + 30:] < stood - 0.2).any()
        found += drop > 0.2 and 1.0 <= (c - b) / 30.0 <= 5.0 and others_before and others_after
    assert found >= 10


@needs_data
def test_a_cut_sit_retargets_onto_a_seated_body():
    source = _sources()["utkinect/joints_s05_e01.txt"]
    sit_down, seated, stand_up = segment_sit_stand(source)
    clip = source.cut(sit_down.start_frame - 30, stand_up.end_frame + 30)
    assert clip.n_frames == stand_up.end_frame - sit_down.start_frame + 60
    motion = retarget(clip.to_sim_points(), clip.fps, BODY, clip.name, floor_snap=False)
    pelvis = pelvis_of(motion.positions_m)[:, 2]
    middle = (seated.start_frame + seated.end_frame) // 2 - sit_down.start_frame + 30
    assert pelvis[0] - pelvis[middle] > 0.2
    assert _step_30(motion.positions_m, 30.0).max() < KINECT_MAX_STEP
    with pytest.raises(ValueError, match="start_frame < end_frame"):
        source.cut(10, 10)


def test_kinect_limbs_are_kinect_joints():
    assert {j for limb in KINECT_LIMBS for j in limb} <= set(KINECT_JOINTS)
