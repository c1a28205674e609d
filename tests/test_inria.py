"""The Inria dataset layout reader (occlupose.io.inria)."""

from __future__ import annotations

import logging

import cv2
import numpy as np
import pytest

from occlupose.camera import Intrinsics, as_transform
from occlupose.errors import DepthImageError, SequenceFormatError
from occlupose.io.inria import (
    INRIA_JOINT_ORDER,
    KINECT_INTRINSICS,
    QUALISYS_TO_KINECT_MM,
    InriaSequenceReader,
    rigid_from_affine,
    world_from_qualisys_mm,
)
from occlupose.io import SkippedFrameWarning, open_recording
from occlupose.joints import JOINT_INDEX, JOINT_NAMES

H, W = 480, 640
T0 = 1305031102.175304
DT = 1 / 30


def _depth_units(index: int) -> np.ndarray:
    units = np.full((H, W), 1000 + 100 * index, dtype=np.uint16)
    units[0, 0] = 0
    units[10, 20] = 2345
    return units


def _sync_line(index: int, t_depth: float) -> str:
    pose = "1.1 2.2 3.3 0 0 0 1"
    return f"{t_depth:.6f} depth/{index:04d}.png {t_depth + 0.002:.6f} rgb/{index:04d}.png {t_depth:.6f} {pose}"


def _gt_line(index: int, points_mm: np.ndarray) -> str:
    """``points_mm : (15, 3)`` in the file's order."""
    return "\t".join([str(index), f"{index * DT:.6f}"] + [repr(float(v)) for v in points_mm.ravel()])


def _make_sequence(folder, frames: int = 3, gt_points_mm=None, header: bool = True):
    (folder / "depth").mkdir(parents=True)
    (folder / "rgb").mkdir()
    lines = ["# depth timestamp filename rgb timestamp filename pos timestamp tx ty tz qx qy qz qw"] if header else []
    for i in range(frames):
        assert cv2.imwrite(str(folder / "depth" / f"{i:04d}.png"), _depth_units(i))
        lines.append(_sync_line(i, T0 + i * DT))
        if i == 1:
            lines.append("")
    (folder / "rgb_depth_pos.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    if gt_points_mm is not None:
        rows = [_gt_line(i, p) for i, p in enumerate(gt_points_mm)]
        (folder / "groundTruth.txt").write_text("\n".join(rows) + "\n", encoding="utf-8")
    return folder


def _qualisys_mm_from_world(points_world: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    """The inverse of the viewer's chain: world m -> camera m -> camera mm -> Qualisys mm."""
    T_camera_world = np.linalg.inv(T_world_camera)
    camera_m = points_world @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
    homogeneous = np.concatenate([camera_m * 1000.0, np.ones((len(camera_m), 1))], axis=1)
    return (homogeneous @ np.linalg.inv(QUALISYS_TO_KINECT_MM).T)[:, :3]


@pytest.fixture
def sequence(tmp_path):
    return _make_sequence(tmp_path / "abdallah2BodyWalk1")


def _write_sync(folder, lines):
    (folder / "depth").mkdir(parents=True, exist_ok=True)
    (folder / "rgb_depth_pos.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return folder


# ----------------------------------------------------------------------------------- frames
def test_frames_are_read_in_metres(sequence):
    reader = InriaSequenceReader(sequence)
    assert len(reader) == 3 and reader.info.frame_count == 3
    frames = list(reader)
    assert [f.index for f in frames] == [0, 1, 2]
    for frame in frames:
        depth = frame.depth_m["kinect"]
        assert depth.shape == (H, W) and depth.dtype == np.float32
        assert depth[0, 0] == 0.0
        assert depth[10, 20] == pytest.approx(2.345, abs=1e-6)
        assert depth[100, 100] == pytest.approx(1.0 + 0.1 * frame.index, abs=1e-6)
    assert reader.skipped == []


def test_depth_scale_is_applied(sequence):
    reader = InriaSequenceReader(sequence, depth_scale=0.0002)
    assert reader.frame(0).depth_m["kinect"][10, 20] == pytest.approx(2345 * 0.0002, abs=1e-6)
    assert reader.cameras[0].depth_scale == 0.0002


def test_timestamps_and_fps(sequence):
    reader = InriaSequenceReader(sequence)
    np.testing.assert_allclose(reader.timestamps_s, T0 + np.arange(3) * DT, atol=1e-6)
    assert reader.frame(2).timestamp_s == pytest.approx(T0 + 2 * DT, abs=1e-6)
    assert reader.info.fps == pytest.approx(30.0, rel=1e-3)
    assert InriaSequenceReader(sequence, fps=25.0).info.fps == 25.0
    with pytest.raises(ValueError, match=r"Expected fps in \(0, 10000\]"):
        InriaSequenceReader(sequence, fps=-1.0)


def test_sync_columns_are_kept(sequence):
    reader = InriaSequenceReader(sequence)
    assert reader.sync.depth_files == ("depth/0000.png", "depth/0001.png", "depth/0002.png")
    assert reader.sync.rgb_files[1] == "rgb/0001.png"
    np.testing.assert_allclose(reader.sync.rgb_time_s - reader.timestamps_s, 0.002, atol=1e-6)
    assert reader.sync.pose.shape == (3, 7)
    np.testing.assert_allclose(reader.sync.pose[0], [1.1, 2.2, 3.3, 0, 0, 0, 1])


def test_camera_defaults_and_override(sequence):
    reader = InriaSequenceReader(sequence)
    (camera,) = reader.cameras
    assert camera.name == "kinect" and reader.info.grid is None
    assert camera.intrinsics == KINECT_INTRINSICS
    assert (camera.intrinsics.fx, camera.intrinsics.cy) == (521.179233, 259.055966)
    assert camera.intrinsics.distortion == (5.858325e-02, 3.856792e-02, 0.0, 0.0, 0.0)
    ideal = Intrinsics(fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=W, height=H)
    assert InriaSequenceReader(sequence, intrinsics=ideal).cameras[0].intrinsics == ideal
    with pytest.raises(ValueError, match="Expected intrinsics of type Intrinsics"):
        InriaSequenceReader(sequence, intrinsics={"fx": 500.0})


def test_truncated_png_is_skipped_with_a_warning(sequence, caplog):
    path = sequence / "depth" / "0001.png"
    path.write_bytes(path.read_bytes()[:200])
    reader = InriaSequenceReader(sequence)
    with caplog.at_level(logging.WARNING, logger="occlupose.io.inria"):
        with pytest.warns(SkippedFrameWarning, match="skipping frame 1"):
            frames = list(reader)
    assert [f.index for f in frames] == [0, 2]
    assert len(reader.skipped) == 1 and reader.skipped[0][0] == 1
    assert "0001.png" in reader.skipped[0][1]
    assert any("skipping frame 1" in r.getMessage() for r in caplog.records)


def test_truncated_png_raises_when_strict(sequence):
    path = sequence / "depth" / "0001.png"
    path.write_bytes(path.read_bytes()[:200])
    reader = InriaSequenceReader(sequence, strict=True)
    with pytest.raises(DepthImageError, match=r"0001\.png"):
        list(reader)


def test_missing_depth_file_is_skipped(sequence):
    (sequence / "depth" / "0002.png").unlink()
    reader = InriaSequenceReader(sequence)
    with pytest.warns(SkippedFrameWarning):
        assert [f.index for f in reader] == [0, 1]
    assert [i for i, _ in reader.skipped] == [2]


def test_frame_index_out_of_range(sequence):
    with pytest.raises(IndexError, match=r"Expected a frame index in 0\.\.2, got 3"):
        InriaSequenceReader(sequence).frame(3)


# ----------------------------------------------------------------------------------- errors
def test_malformed_sync_line_names_file_and_line(tmp_path):
    folder = _write_sync(tmp_path / "s", ["# comment", _sync_line(0, 1.0), "1.1 depth/0001.png 1.1 rgb/0001.png"])
    with pytest.raises(SequenceFormatError, match=r"rgb_depth_pos\.txt: line 3: expected 12 fields"):
        InriaSequenceReader(folder)


def test_non_numeric_sync_field(tmp_path):
    bad = _sync_line(1, 2.0).replace("2.000000 depth", "abc depth")
    folder = _write_sync(tmp_path / "s", [_sync_line(0, 1.0), bad])
    with pytest.raises(SequenceFormatError, match=r"rgb_depth_pos\.txt: line 2: expected numbers for t_depth"):
        InriaSequenceReader(folder)


def test_depth_file_outside_the_folder_is_rejected(tmp_path):
    bad = _sync_line(0, 1.0).replace("depth/0000.png", "../elsewhere.png")
    folder = _write_sync(tmp_path / "s", [bad])
    with pytest.raises(SequenceFormatError, match=r"line 1: expected the depth file as a path inside"):
        InriaSequenceReader(folder)


def test_non_increasing_timestamps(tmp_path):
    folder = _write_sync(tmp_path / "s", [_sync_line(0, 1.0), _sync_line(1, 1.5), _sync_line(2, 1.5)])
    with pytest.raises(SequenceFormatError, match=r"line 3: t_depth must be strictly increasing"):
        InriaSequenceReader(folder)


def test_missing_folder_and_sync_file(tmp_path):
    with pytest.raises(SequenceFormatError, match="expected a sequence folder"):
        InriaSequenceReader(tmp_path / "absent")
    with pytest.raises(SequenceFormatError, match=r"missing; an Inria sequence folder needs a rgb_depth_pos\.txt"):
        InriaSequenceReader(tmp_path)


def test_malformed_groundtruth_row(sequence):
    rows = [_gt_line(0, np.full((15, 3), 1000.0)), "1\t0.03\t1.0\t2.0"]
    (sequence / "groundTruth.txt").write_text("\n".join(rows) + "\n", encoding="utf-8")
    with pytest.raises(SequenceFormatError, match=r"groundTruth\.txt: line 2: expected 47 fields"):
        InriaSequenceReader(sequence).groundtruth()
    rows[1] = _gt_line(1, np.full((15, 3), 1000.0)).replace("1000.0", "x", 1)
    (sequence / "groundTruth.txt").write_text("\n".join(rows) + "\n", encoding="utf-8")
    with pytest.raises(SequenceFormatError, match=r"groundTruth\.txt: line 2: expected numbers for the 15 points"):
        InriaSequenceReader(sequence).groundtruth()


# ----------------------------------------------------------------------------------- ground truth
def _distinct_points_mm(frames: int) -> np.ndarray:
    """``(F, 15, 3)`` in file order: point k of frame f at (1000 + 10 k + f, 2000 + 10 k, 500 + k)."""
    k = np.arange(15)
    points = np.stack([1000.0 + 10 * k, 2000.0 + 10 * k, 500.0 + k], axis=-1)
    return np.stack([points + [f, 0, 0] for f in range(frames)])


def test_groundtruth_absent_is_none(sequence):
    assert InriaSequenceReader(sequence).groundtruth() is None


def test_groundtruth_joint_order_is_mapped(tmp_path):
    points = _distinct_points_mm(3)
    folder = _make_sequence(tmp_path / "s", gt_points_mm=points)
    gt = InriaSequenceReader(folder).groundtruth()
    assert gt.person_ids == (0,)
    assert gt.positions_m.shape == (3, 1, 15, 3) and gt.visible.shape == (3, 1, 15)
    assert gt.visible.all()
    expected_world = world_from_qualisys_mm(points)
    for k, name in enumerate(INRIA_JOINT_ORDER):
        np.testing.assert_allclose(gt.positions_m[:, 0, JOINT_INDEX[name]], expected_world[:, k], atol=1e-12)
    # hand-checked spots of the mapping: file point 7 is the neck, file point 1 the left shoulder
    np.testing.assert_allclose(gt.positions_m[0, 0, JOINT_NAMES.index("neck")], expected_world[0, 7])
    np.testing.assert_allclose(gt.positions_m[0, 0, JOINT_NAMES.index("left_shoulder")], expected_world[0, 1])
    np.testing.assert_allclose(gt.positions_m[0, 0, JOINT_NAMES.index("torso")], expected_world[0, 8])
    assert sorted(INRIA_JOINT_ORDER) == sorted(JOINT_NAMES)


def test_groundtruth_world_points_are_near_qualisys_metres(tmp_path):
    """The world frame is the Qualisys frame in metres, up to the affine's non-rigid part."""
    points = _distinct_points_mm(1)
    gt = InriaSequenceReader(_make_sequence(tmp_path / "s", frames=1, gt_points_mm=points)).groundtruth()
    order = [JOINT_INDEX[name] for name in INRIA_JOINT_ORDER]
    offsets = np.linalg.norm(gt.positions_m[0, 0, order] - points[0] / 1000.0, axis=-1)
    assert offsets.max() < 0.5


@pytest.mark.parametrize("value", [0.0, -12.5, float("nan")])
def test_missing_point_is_nan_and_invisible(tmp_path, value):
    points = _distinct_points_mm(2)
    points[1, 3, 2] = value  # file point 3 = left hand, z coordinate
    gt = InriaSequenceReader(_make_sequence(tmp_path / "s", frames=2, gt_points_mm=points)).groundtruth()
    hand = JOINT_INDEX["left_hand"]
    assert np.isnan(gt.positions_m[1, 0, hand]).all() and not gt.visible[1, 0, hand]
    assert gt.visible[0, 0, hand] and np.isfinite(gt.positions_m[0, 0, hand]).all()
    assert gt.visible[1].sum() == 14 and np.isfinite(gt.positions_m[1]).all(axis=-1).sum() == 14


def test_groundtruth_row_count_mismatch_uses_min(tmp_path, caplog):
    folder = _make_sequence(tmp_path / "s", frames=3, gt_points_mm=_distinct_points_mm(2))
    with caplog.at_level(logging.WARNING, logger="occlupose.io.inria"):
        gt = InriaSequenceReader(folder).groundtruth()
    assert gt.positions_m.shape[0] == 2
    assert any("2 ground-truth rows for 3 frames" in r.getMessage() for r in caplog.records)
    folder = _make_sequence(tmp_path / "t", frames=2, gt_points_mm=_distinct_points_mm(4))
    assert InriaSequenceReader(folder).groundtruth().positions_m.shape[0] == 2


def test_groundtruth_round_trip_through_the_affine(tmp_path):
    rng = np.random.default_rng(7)
    folder = _make_sequence(tmp_path / "s", frames=2)
    camera = InriaSequenceReader(folder).cameras[0]
    points_camera = np.column_stack([rng.uniform(-0.5, 0.5, 30), rng.uniform(-0.5, 0.5, 30), rng.uniform(2.5, 4.0, 30)])
    points_world = camera.world_from_camera(points_camera).reshape(2, 15, 3)
    file_mm = _qualisys_mm_from_world(points_world.reshape(-1, 3), camera.T_world_camera).reshape(2, 15, 3)
    assert (file_mm > 0).all(), "test points must be present under the viewer's exists() test"
    rows = [_gt_line(i, file_mm[i]) for i in range(2)]
    (folder / "groundTruth.txt").write_text("\n".join(rows) + "\n", encoding="utf-8")
    gt = InriaSequenceReader(folder).groundtruth()
    assert gt.visible.all()
    for k, name in enumerate(INRIA_JOINT_ORDER):
        np.testing.assert_allclose(gt.positions_m[:, 0, JOINT_INDEX[name]], points_world[:, k], atol=1e-6)
    # the round-tripped points are in front of the camera and project into the image
    uv, z = camera.project(gt.positions_m[:, 0].reshape(-1, 3))
    assert (z > 2.0).all() and (uv[:, 0] > 0).all() and (uv[:, 0] < W).all()


# ----------------------------------------------------------------------------------- camera pose
def test_camera_pose_is_a_proper_rotation(sequence):
    T = InriaSequenceReader(sequence).cameras[0].T_world_camera
    rotation = T[:3, :3]
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-12)
    as_transform(T)
    # it is the inverse of the nearest rigid transform to the affine, translation in metres
    T_camera_world = rigid_from_affine(QUALISYS_TO_KINECT_MM)
    np.testing.assert_allclose(T @ T_camera_world, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(T_camera_world[:3, 3], QUALISYS_TO_KINECT_MM[:3, 3] / 1000.0)
    # the camera's optical axis is roughly horizontal and its image "down" is world -z (z up)
    assert abs(rotation[2, 2]) < 0.2
    assert rotation[2, 1] < -0.9


def test_affine_constant_is_read_only_and_not_rigid():
    assert QUALISYS_TO_KINECT_MM.shape == (4, 4)
    assert not QUALISYS_TO_KINECT_MM.flags.writeable
    assert np.linalg.det(QUALISYS_TO_KINECT_MM[:3, :3]) == pytest.approx(1.1225, abs=1e-4)
    with pytest.raises(ValueError, match="rotation matrix"):
        as_transform(QUALISYS_TO_KINECT_MM)


def test_rigid_from_affine_rejects_bad_input():
    with pytest.raises(ValueError, match=r"shape \(4, 4\), got shape \(3, 3\)"):
        rigid_from_affine(np.eye(3))
    with pytest.raises(ValueError, match="without reflection"):
        rigid_from_affine(np.diag([1.0, 1.0, -1.0, 1.0]))


# ----------------------------------------------------------------------------------- integration
def test_open_recording_picks_the_inria_reader(sequence):
    reader = open_recording(sequence, strict=True)
    assert isinstance(reader, InriaSequenceReader)
    assert reader.strict and reader.folder == sequence


def test_nothing_is_written_into_the_folder(tmp_path):
    folder = _make_sequence(tmp_path / "s", gt_points_mm=_distinct_points_mm(3))

    def listing():
        return sorted((str(p.relative_to(folder)), p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*"))

    before = listing()
    reader = open_recording(folder)
    list(reader)
    reader.groundtruth()
    reader.frame(1)
    assert listing() == before
