"""Exports of poses.jsonl to CSV, BVH and C3D (issue 6), read back with independent readers:
the csv module, bvhio (its forward kinematics must put the joints where the jsonl has them) and ezc3d."""

from __future__ import annotations

import csv
import dataclasses
import json
import re
import struct
import sys
import warnings

import numpy as np
import pytest

from occlupose.body import DOF_LIMITS, BodyShape, clip_to_limits, forward_kinematics
from occlupose.cli import main
from occlupose.io.bvh import BVH_JOINTS, BVH_PARENTS, C_BVH_WORLD, bvh_channels
from occlupose.io.export import CSV_HEADER, ExportError, IncompleteLineWarning, export_poses, read_poses
from occlupose.joints import JOINT_NAMES

bvhio = pytest.importorskip("bvhio")
FPS = 25.0
N_FRAMES = 10
#: person 1 is absent in frames 3-4 and paused in frame 7; person 2 appears in frame 5
ABSENT = {1: {3, 4}, 2: {0, 1, 2, 3, 4}}
PAUSED = {1: {7}, 2: set()}
SHAPES = {1: BodyShape.from_dimensions(1.8), 2: BodyShape.from_dimensions(1.6, 0.45)}


def _random_poses(rng, n: int) -> np.ndarray:
    """``(n, 25)`` random poses within the limits, standing somewhere in a 4 m room."""
    poses = rng.uniform(DOF_LIMITS[:, 0], DOF_LIMITS[:, 1], (n, 25))
    poses[:, :2] = rng.uniform(-2.0, 2.0, (n, 2))
    poses[:, 2] = rng.uniform(0.8, 1.1, n)
    return clip_to_limits(poses)


def _person(pid: int, joints, pose, paused=False, confidence=0.5, visible=None) -> dict:
    visible = [1] * 15 if visible is None else visible
    return {"id": pid, "joints": np.round(joints, 4).tolist(), "joints_visible": visible, "parts_visible": [1] * 10,
            "pose": np.round(pose, 5).tolist(), "confidence": confidence, "paused": paused}


def _write(path, lines) -> None:
    path.write_text("".join(json.dumps(line) + "\n" for line in lines))


@pytest.fixture
def synthetic(tmp_path):
    """A poses.jsonl of two people made by forward kinematics from seeded random in-limit poses."""
    rng = np.random.default_rng(6)
    poses = {pid: _random_poses(rng, N_FRAMES) for pid in SHAPES}
    joints = {pid: forward_kinematics(poses[pid], SHAPES[pid]).joints for pid in SHAPES}
    lines = []
    for f in range(N_FRAMES):
        people = [_person(pid, joints[pid][f], poses[pid][f], paused=f in PAUSED[pid], confidence=round(0.1 * f, 4),
                          visible=rng.integers(0, 2, 15).tolist()) for pid in SHAPES if f not in ABSENT[pid]]
        lines.append({"frame": f, "timestamp_s": round(f / FPS, 6), "people": people})
    path = tmp_path / "poses.jsonl"
    _write(path, lines)
    return path, lines, joints


def _expected_held(joints: np.ndarray, absent: set) -> np.ndarray:
    """``joints (F, 15, 3)`` with each absent frame replaced by the last present one (the first before it), by loops."""
    present = [f for f in range(len(joints)) if f not in absent]
    out = np.empty_like(joints)
    for f in range(len(joints)):
        earlier = [p for p in present if p <= f]
        out[f] = joints[earlier[-1] if earlier else present[0]]
    return out


def _bvhio_joints(path) -> np.ndarray:
    """``(F, 15, 3)``: bvhio's world positions of the joints named as occlupose's, per frame (BVH frame)."""
    root = bvhio.readAsHierarchy(str(path))
    n = bvhio.readAsBvh(str(path)).FrameCount
    out = np.empty((n, len(JOINT_NAMES), 3))
    for f in range(n):
        root.loadPose(f)
        world = {joint.Name: np.array(joint.PositionWorld) for joint, _, _ in root.layout()}
        out[f] = [world[name] for name in JOINT_NAMES]
    return out


# ---- reading ---------------------------------------------------------------------------------

def test_read_poses_reads_every_field_and_the_frame_rate(synthetic):
    path, lines, _ = synthetic
    poses = read_poses(path)
    assert poses.skipped_line is None and poses.person_ids() == (1, 2) and len(poses.frames) == N_FRAMES
    for frame, line in zip(poses.frames, lines):
        assert (frame.index, frame.timestamp_s) == (line["frame"], line["timestamp_s"])
        for person, data in zip(frame.people, line["people"], strict=True):
            assert person.id == data["id"] and person.paused == data["paused"] and person.confidence == data["confidence"]
            assert np.array_equal(person.joints_m, data["joints"]) and np.array_equal(person.pose, data["pose"])
            assert np.array_equal(person.joints_visible, np.array(data["joints_visible"], bool))
            assert np.array_equal(person.parts_visible, np.ones(10, bool))
            assert person.segments_m is None and person.radii_m is None  # the lines hold no parts
    assert poses.frame_rate() == pytest.approx(FPS, rel=1e-6)
    track = poses.track(2)
    assert track.present.tolist() == [f not in ABSENT[2] for f in range(N_FRAMES)]
    assert np.isnan(track.joints_m[~track.present]).all() and np.isfinite(track.joints_m[track.present]).all()


def test_read_poses_reads_the_bodys_parts_when_a_line_holds_them(synthetic):
    path, lines, _ = synthetic
    rng = np.random.default_rng(2)
    segments, radii = np.round(rng.normal(size=(10, 2, 3)), 4), np.round(rng.uniform(0.03, 0.2, (10, 2)), 4)
    parts_visible = rng.integers(0, 2, 10)
    person = dict(lines[5]["people"][0], segments=segments.tolist(), radii=radii.tolist(), parts_visible=parts_visible.tolist())
    _write(path, [{**lines[5], "people": [person]}])
    read = read_poses(path).frames[0].people[0]
    assert np.array_equal(read.segments_m, segments) and np.array_equal(read.radii_m, radii)
    assert np.array_equal(read.parts_visible, parts_visible.astype(bool))
    _write(path, [{**lines[5], "people": [dict(person, radii=radii[:9].tolist())]}])
    with pytest.raises(ExportError, match=r"line 1: expected 'radii' a finite 10x2 array, got shape \(9, 2\)"):
        read_poses(path)


def test_read_poses_skips_an_incomplete_last_line_with_a_warning(synthetic):
    path, lines, _ = synthetic
    path.write_text(path.read_text() + '{"frame": 10, "timestamp_s": 0.4, "people": [{"id": 1, "joi')
    with pytest.warns(IncompleteLineWarning, match=r"poses.jsonl: skipped the incomplete last line 11"):
        poses = read_poses(path)
    assert poses.skipped_line == 11 and [f.index for f in poses.frames] == list(range(N_FRAMES))


@pytest.mark.parametrize("bad, match", [
    ('{"frame": 2, "timestamp_s": 0.08, "people": [', r"line 3: expected a JSON object, got invalid JSON"),
    ('{"frame": 2, "timestamp_s": 0.08}', r"line 3: expected a JSON object with 'frame', 'timestamp_s' and a list 'people'"),
    ('{"frame": 1, "timestamp_s": 0.08, "people": []}', r"line 3: expected frame numbers to increase, got 1 after 1"),
    ('{"frame": 2.5, "timestamp_s": 0.08, "people": []}', r"line 3: expected 'frame' a finite integer, got 2.5"),
    ('{"frame": 2, "timestamp_s": 0.08, "people": [{"id": 1, "joints": [[0, 0, 0]]}]}',
     r"line 3: expected 'joints' a finite 15x3 array, got shape \(1, 3\)"),
])
def test_read_poses_names_the_file_and_line_of_a_bad_line(synthetic, bad, match):
    path, _, _ = synthetic
    rows = path.read_text().splitlines()
    rows[2] = bad
    path.write_text("\n".join(rows) + "\n")
    with pytest.raises(ExportError, match=r"poses.jsonl, " + match):
        read_poses(path)


def test_a_bad_last_line_that_ends_with_a_newline_is_an_error_not_a_cut(synthetic):
    path, _, _ = synthetic
    path.write_text(path.read_text() + '{"frame": 10, "timest\n')
    with pytest.raises(ExportError, match=r"poses.jsonl, line 11: expected a JSON object"):
        read_poses(path)


def test_read_poses_rejects_missing_and_empty_files(tmp_path):
    with pytest.raises(ExportError, match=r"cannot read .*nope.jsonl: No such file"):
        read_poses(tmp_path / "nope.jsonl")
    (tmp_path / "empty.jsonl").write_text("\n")
    with pytest.raises(ExportError, match=r"empty.jsonl holds no frames"):
        read_poses(tmp_path / "empty.jsonl")


def test_the_frame_rate_counts_frame_numbers_across_a_gap_and_needs_two_frames(tmp_path):
    path = tmp_path / "p.jsonl"
    _write(path, [{"frame": f, "timestamp_s": f / 20, "people": []} for f in (4, 5, 8, 9)])
    poses = read_poses(path)
    assert poses.frame_rate() == pytest.approx(20.0) and poses.frame_numbers().tolist() == [4, 5, 6, 7, 8, 9]
    _write(path, [{"frame": 0, "timestamp_s": 0.0, "people": []}])
    with pytest.raises(ExportError, match=r"from a single frame: pass --fps"):
        read_poses(path).frame_rate()


# ---- CSV -------------------------------------------------------------------------------------

def test_csv_has_one_row_per_frame_person_and_joint_with_the_jsonl_values(synthetic, tmp_path):
    path, lines, _ = synthetic
    out = export_poses(read_poses(path), "csv", tmp_path / "poses.csv")[0]
    with out.open(newline="") as handle:
        rows = list(csv.reader(handle))
    assert tuple(rows[0]) == CSV_HEADER
    expected = [[line["frame"], line["timestamp_s"], p["id"], name, *p["joints"][j], p["joints_visible"][j], p["confidence"],
                 int(p["paused"])]
                for line in lines for p in line["people"] for j, name in enumerate(JOINT_NAMES)]
    assert len(rows) - 1 == len(expected) == 15 * sum(len(line["people"]) for line in lines)
    for row, want in zip(rows[1:], expected):
        assert int(row[0]) == want[0] and float(row[1]) == want[1] and int(row[2]) == want[2] and row[3] == want[3]
        assert [float(v) for v in row[4:7]] == want[4:7] and int(row[7]) == want[7] and float(row[8]) == want[8]
        assert int(row[9]) == want[9]
    assert any(int(row[9]) == 1 for row in rows[1:])  # the synthetic file has a paused person


# ---- BVH -------------------------------------------------------------------------------------

def test_bvh_writes_one_skeleton_per_person_that_bvhio_reads_as_the_body_tree(synthetic, tmp_path):
    path, _, _ = synthetic
    written = export_poses(read_poses(path), "bvh", tmp_path / "out.bvh")
    assert [p.name for p in written] == ["out_person1.bvh", "out_person2.bvh"] and not (tmp_path / "out.bvh").exists()
    bvh = bvhio.readAsBvh(str(written[0]))
    assert bvh.FrameCount == N_FRAMES and bvh.FrameTime == pytest.approx(1 / FPS)
    channels = {joint.Name: joint.Channels for joint, _, _ in bvh.Root.layout()}
    assert list(channels) == list(BVH_JOINTS) and set(JOINT_NAMES) < set(channels)
    assert channels["pelvis"] == ["Xposition", "Yposition", "Zposition", "Yrotation", "Zrotation", "Xrotation"]
    counts = {name: len(c) for name, c in channels.items()}
    assert counts == {"pelvis": 6, "torso": 0, "neck": 3, "head": 0, **{f"{s}_{j}": n for s in ("left", "right")
                      for j, n in (("shoulder", 3), ("elbow", 3), ("hand", 0), ("hip", 3), ("knee", 3), ("foot", 0))}}
    root = bvhio.readAsHierarchy(str(written[0]))
    parents = {joint.Name: (joint.Parent.Name if joint.Parent else None) for joint, _, _ in root.layout()}
    assert parents == BVH_PARENTS and parents["left_elbow"] == "left_shoulder" and parents["right_shoulder"] == "torso"


def test_bvhio_forward_kinematics_puts_the_joints_where_the_jsonl_has_them(synthetic, tmp_path):
    """The real test: random in-limit poses, absent frames held (before the first appearance: the first pose)."""
    path, _, joints = synthetic
    written = export_poses(read_poses(path), "bvh", tmp_path / "out.bvh")
    for pid, file in zip((1, 2), written):
        want = np.round(_expected_held(joints[pid], ABSENT[pid]), 4) @ C_BVH_WORLD.T
        error = np.linalg.norm(_bvhio_joints(file) - want, axis=-1)
        assert error.max() < 1e-3, (pid, error.max())


def test_the_zero_pose_is_the_rest_pose_with_arms_hanging_down(tmp_path):
    """By hand: at zero angles every OFFSET is a bone of the body along the BVH axes (Y up, left -Z)."""
    shape = BodyShape()
    pose = np.zeros(25)
    pose[:3] = (0.5, -0.25, 1.0)
    joints = forward_kinematics(pose[None], shape).joints[0]
    path = tmp_path / "zero.jsonl"
    _write(path, [{"frame": f, "timestamp_s": f / 30, "people": [_person(7, joints, pose)]} for f in range(2)])
    out = export_poses(read_poses(path), "bvh", tmp_path / "zero.bvh")[0]
    assert out.name == "zero.bvh"  # one person: OUT itself
    offsets = {joint.Name: np.array(joint.Offset) for joint, _, _ in bvhio.readAsBvh(str(out)).Root.layout()}
    half, ws, wh = shape.torso.length_m / 2, shape.shoulder_half_width_m, shape.hip_half_width_m
    expected = {"pelvis": (0, 0, 0), "torso": (0, half, 0), "neck": (0, half, 0),
                "head": (0, shape.neck_length_m + shape.head.length_m / 2, 0),
                "left_shoulder": (0, half, -ws), "right_shoulder": (0, half, ws), "left_hip": (0, 0, -wh), "right_hip": (0, 0, wh),
                **{f"{s}_{j}": (0, -length, 0) for s in ("left", "right") for j, length in
                   (("elbow", shape.upper_arm.length_m), ("hand", shape.forearm.length_m),
                    ("knee", shape.thigh.length_m), ("foot", shape.shin.length_m))}}
    for name, want in expected.items():
        assert np.allclose(offsets[name], want, atol=1e-4), (name, offsets[name], want)
    motion = out.read_text().splitlines()[-1].split()
    assert [float(v) for v in motion[:3]] == [0.5, 1.0, 0.25] and all(float(v) == 0 for v in motion[3:])
    assert len(motion) == 6 + 3 * 9 and "-0.000000" not in motion  # the root's 6 channels, 3 for neck, shoulders, elbows, hips, knees


def test_torso_yaw_is_unwrapped_so_the_channel_does_not_jump():
    pose = np.zeros((3, 25))
    pose[:, 3] = (3.0, -3.1, -2.9)  # turning on through +-180 degrees
    yaw = bvh_channels(pose)["pelvis"][:, 0]
    assert np.allclose(yaw, np.degrees([3.0, 2 * np.pi - 3.1, 2 * np.pi - 2.9]))


# ---- C3D -------------------------------------------------------------------------------------

def test_c3d_points_in_millimetres_with_absent_and_paused_people_invalid(synthetic, tmp_path):
    ezc3d = pytest.importorskip("ezc3d")
    path, lines, joints = synthetic
    out = export_poses(read_poses(path), "c3d", tmp_path / "poses.c3d")[0]
    c3d = ezc3d.c3d(str(out))
    point = c3d["parameters"]["POINT"]
    labels = [f"P{pid}_{name}" for pid in (1, 2) for name in JOINT_NAMES]
    assert point["LABELS"]["value"] == labels and "P1_left_elbow" in labels
    assert point["UNITS"]["value"] == ["mm"] and point["RATE"]["value"][0] == pytest.approx(FPS)
    assert c3d["header"]["points"]["first_frame"] == 0  # ezc3d counts from 0 ...
    assert struct.unpack("<H", out.read_bytes()[6:8])[0] == 1  # ... the file's header word 4 says frame 1
    points, residuals = c3d["data"]["points"], c3d["data"]["meta_points"]["residuals"][0]
    assert points.shape == (4, 30, N_FRAMES)
    for k, pid in enumerate((1, 2)):
        rows = slice(15 * k, 15 * (k + 1))
        for f in range(N_FRAMES):
            if f in ABSENT[pid] or f in PAUSED[pid]:
                assert np.isnan(points[:3, rows, f]).all() and (residuals[rows, f] == -1).all(), (pid, f)
            else:
                want = 1000 * np.round(joints[pid][f], 4)
                assert np.allclose(points[:3, rows, f].T, want, atol=1e-3) and (residuals[rows, f] >= 0).all()


def test_c3d_without_ezc3d_says_which_extra_to_install(synthetic, tmp_path, monkeypatch):
    path, _, _ = synthetic
    monkeypatch.setitem(sys.modules, "ezc3d", None)  # `import ezc3d` raises ImportError
    with pytest.raises(ExportError, match=r"needs ezc3d: pip install 'occlupose\[c3d\]'"):
        export_poses(read_poses(path), "c3d", tmp_path / "poses.c3d")
    assert not (tmp_path / "poses.c3d").exists()


# ---- the command line ------------------------------------------------------------------------

@pytest.mark.parametrize("to", ["csv", "bvh", "c3d"])
def test_cli_export_writes_and_refuses_to_replace_without_force(synthetic, tmp_path, capsys, to):
    path, _, _ = synthetic
    out = tmp_path / f"one.{to}"
    assert main(["export", str(path), "--to", to, str(out)]) == 0
    names = [f"one_person{i}.bvh" for i in (1, 2)] if to == "bvh" else [out.name]
    assert all((tmp_path / name).stat().st_size > 0 for name in names)
    assert names[-1] in capsys.readouterr().out
    assert main(["export", str(path), "--to", to, str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.endswith("exists; pass --force to replace it") and names[0] in err
    assert main(["export", str(path), "--to", to, str(out), "--force"]) == 0


def test_cli_export_fps_overrides_the_timestamps(synthetic, tmp_path):
    path, _, _ = synthetic
    assert main(["export", str(path), "--to", "bvh", str(tmp_path / "x.bvh"), "--fps", "10"]) == 0
    assert bvhio.readAsBvh(str(tmp_path / "x_person1.bvh")).FrameTime == pytest.approx(0.1)


def test_cli_export_errors_are_one_line(synthetic, tmp_path, capsys):
    path, lines, _ = synthetic
    nobody = tmp_path / "nobody.jsonl"
    _write(nobody, [dict(line, people=[]) for line in lines])
    cases = [([str(path), "--to", "fbx", str(tmp_path / "a.fbx")], r"expected an export format among csv, bvh, c3d, got 'fbx'"),
             ([str(tmp_path / "missing.jsonl"), "--to", "csv", str(tmp_path / "a.csv")], r"cannot read .*missing.jsonl"),
             ([str(tmp_path), "--to", "csv", str(tmp_path / "a.csv")], r"cannot read "),
             ([str(nobody), "--to", "csv", str(tmp_path / "a.csv")], r"holds no person in its 10 frames: nothing to export")]
    for argv, match in cases:
        assert main(["export", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and err.startswith("occlupose: "), err
        assert re.search(match, err), (match, err)
    assert not (tmp_path / "a.csv").exists()


def test_cli_export_reports_an_incomplete_last_line_in_one_line(synthetic, tmp_path, capsys):
    path, lines, _ = synthetic
    path.write_text(path.read_text() + '{"frame": 10, "timest')
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the CLI prints it, it does not leak a warning
        assert main(["export", str(path), "--to", "csv", str(tmp_path / "p.csv")]) == 0
    err = capsys.readouterr().err.strip()
    assert err == f"occlupose: {path}: skipped the incomplete last line 11 (a killed run?)"
    assert len((tmp_path / "p.csv").read_text().splitlines()) == 1 + 15 * sum(len(line["people"]) for line in lines)


@pytest.fixture(scope="module")
def tracked(tmp_path_factory):
    """A 1 s simulated sequence (the person is tracked in its last frames), tracked with --format bvh."""
    from occlupose.sim.simulate import simulate
    from occlupose.sim.suite import suite_scenarios

    root = tmp_path_factory.mktemp("tracked")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # no motion files: procedural motion
        scenario = {s.name: s for s in suite_scenarios("paper", quick=True, motion_dir=root / "none")}["seq11_walk_past_low_box"]
    simulate(dataclasses.replace(scenario, duration_s=1.0), root / "seq", progress=False)
    code = main(["track", str(root / "seq"), "--out", str(root / "poses.jsonl"), "--particles", "20", "--layers", "1",
                 "--quiet", "--format", "bvh"])
    return root, code


def test_track_format_writes_the_export_next_to_the_poses(tracked, capsys):
    root, code = tracked
    assert code == 0 and (root / "poses.jsonl").exists()
    poses = read_poses(root / "poses.jsonl")
    (pid,) = poses.person_ids()
    track = poses.track(pid)
    want = _expected_held(track.joints_m, {i for i in range(len(track.present)) if not track.present[i]}) @ C_BVH_WORLD.T
    error = np.linalg.norm(_bvhio_joints(root / "poses.bvh") - want, axis=-1)
    assert error.max() < 1e-3 and len(error) == len(poses.frames) == 30


def test_track_format_refuses_an_existing_export_before_tracking(tracked, capsys):
    root, _ = tracked
    (root / "again.csv").write_text("keep")
    argv = ["track", str(root / "seq"), "--out", str(root / "again.jsonl"), "--quiet"]
    assert main([*argv, "--format", "csv"]) == 2
    assert capsys.readouterr().err.strip() == f"occlupose: {root / 'again.csv'} exists; pass --force to replace it"
    assert main([*argv, "--format", "xml"]) == 2
    assert "expected an export format among csv, bvh, c3d, got 'xml'" in capsys.readouterr().err
    assert not (root / "again.jsonl").exists() and (root / "again.csv").read_text() == "keep"


def test_one_pose_record_written_by_the_tracker_and_read_back(tmp_path):
    """The tracker's PersonPose, written by PosesWriter and read by read_poses, is the same record to the
    file's rounding (4 decimals for metres, 5 for radians): one record for both directions."""
    from occlupose.io.results import PosesWriter
    from occlupose.pose import PersonPose
    from occlupose.tracker import FrameEstimate

    rng = np.random.default_rng(3)
    shape = SHAPES[1]
    pose = _random_poses(rng, 1)[0]
    body = forward_kinematics(pose[None], shape)
    written = PersonPose(4, body.joints[0], rng.random(15) < 0.5, pose, 0.73125, False, rng.random(10) < 0.5,
                         body.segments[0], shape.radii())
    path = tmp_path / "poses.jsonl"
    with PosesWriter(path) as out:
        out.write(FrameEstimate(12, 0.4, (written,), {}))
    (read,) = read_poses(path).frames[0].people
    assert type(read) is PersonPose and read.id == 4 and read.paused is False
    for name, tol in (("joints_m", 5e-5), ("segments_m", 5e-5), ("radii_m", 5e-5), ("pose", 5e-6)):
        np.testing.assert_allclose(getattr(read, name), getattr(written, name), atol=tol, err_msg=name)
    np.testing.assert_array_equal(read.joints_visible, written.joints_visible)
    np.testing.assert_array_equal(read.parts_visible, written.parts_visible)
    assert read.confidence == pytest.approx(0.7312, abs=1e-4)
    assert PersonPose.from_dict(read.as_dict()).as_dict() == read.as_dict()
