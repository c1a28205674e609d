"""The native sequence format (occlupose.io.sequence) and its 16-bit depth PNGs (occlupose.io.depth_png).

Round trips through SequenceWriter / SequenceReader, every documented error path with a message
naming the file and the field, skipping of bad frames, and "nothing written over an input".
"""

from __future__ import annotations

import math
import os
import struct
import warnings
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import tomli_w

from occlupose.camera import Camera, Intrinsics
from occlupose.errors import DepthImageError, SequenceFormatError
from occlupose.grid import GridBox
from occlupose.io import (
    GroundTruth,
    SequenceReader,
    SequenceWriter,
    SkippedFrameWarning,
    read_depth_png,
    read_groundtruth,
    read_sequence_info,
    write_depth_png,
)
from occlupose.io.depth_png import depth_units_from_metres, metres_from_depth_units
from occlupose.joints import JOINT_INDEX, JOINT_NAMES, N_JOINTS
from occlupose.scene import demo_scene

HALF_MM = 0.5e-3 + 1e-6  # rounding to whole millimetres, plus float32 slack


# ----------------------------------------------------------------------------------- helpers
def small_camera(name="cam", width=8, height=6, distortion=(0.0,) * 5, T_world_camera=None, depth_scale=0.001):
    intrinsics = Intrinsics(fx=10.0, fy=11.0, cx=3.5, cy=2.5, width=width, height=height, distortion=distortion)
    return Camera(name, intrinsics, np.eye(4) if T_world_camera is None else T_world_camera, depth_scale)


def random_depth(rng, shape, max_m=8.0, holes=True):
    depth = rng.uniform(0.3, max_m, size=shape).astype(np.float32)
    if holes:
        depth[rng.random(shape) < 0.2] = 0.0  # "no reading"
    return depth


def write_sequence(folder, cameras, n_frames=3, seed=0, timestamps=None, groundtruth=None, grid=None, fps=30.0):
    """Write a sequence of random depth frames; returns the list of {camera: depth_m} written."""
    rng = np.random.default_rng(seed)
    frames = []
    with SequenceWriter(folder, fps, cameras, grid) as writer:
        for i in range(n_frames):
            depth = {c.name: random_depth(rng, c.shape) for c in cameras}
            writer.write_frame(depth, None if timestamps is None else timestamps[i])
            frames.append(depth)
        if groundtruth is not None:
            writer.write_groundtruth(groundtruth)
    return frames


def camera_table(name="cam", **overrides):
    table = {"name": name, "width": 8, "height": 6, "fx": 10.0, "fy": 11.0, "cx": 3.5, "cy": 2.5,
             "depth_scale": 0.001, "T_world_camera": np.eye(4).tolist()}
    table.update(overrides)
    return table


def valid_doc():
    return {"format": "occlupose-sequence", "version": 1, "fps": 30.0, "frame_count": 3, "cameras": [camera_table()],
            "grid": {"min_m": [-1.0, -1.0, 0.0], "max_m": [1.0, 1.0, 2.0], "resolution_m": 0.1}}


def write_toml(folder: Path, doc) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "sequence.toml").write_text(tomli_w.dumps(doc), encoding="utf-8")
    return folder


def png_chunk(kind: bytes, payload: bytes) -> bytes:
    return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", zlib.crc32(kind + payload) & 0xFFFFFFFF)


def hand_made_png(width, height, idat_payload: bytes, bit_depth=16, colour_type=0) -> bytes:
    """A structurally valid PNG (right CRCs, IEND) whose pixel data is whatever ``idat_payload`` holds."""
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, colour_type, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", ihdr) + png_chunk(b"IDAT", idat_payload) + png_chunk(b"IEND", b"")


def valid_png_bytes(shape=(6, 8), seed=0) -> bytes:
    image = np.random.default_rng(seed).integers(0, 65536, size=shape, dtype=np.uint16)
    ok, encoded = cv2.imencode(".png", image)
    assert ok
    return encoded.tobytes()


def snapshot(folder: Path) -> dict:
    """Bytes and modification time of every file under ``folder``."""
    return {p.relative_to(folder): (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(folder.rglob("*")) if p.is_file()}


def make_groundtruth(n_frames=3, person_ids=(3, 7), seed=1) -> GroundTruth:
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-2.0, 2.0, size=(n_frames, len(person_ids), N_JOINTS, 3))
    absent = rng.random((n_frames, len(person_ids), N_JOINTS)) < 0.3
    absent[0, 0, :] = False  # person 3 fully present in frame 0
    absent[1, 1, :] = True  # person 7 absent from frame 1
    positions[absent] = np.nan
    visible = (rng.random((n_frames, len(person_ids), N_JOINTS)) < 0.6) & ~absent
    return GroundTruth(tuple(person_ids), positions, visible)


@pytest.fixture
def seq(tmp_path):
    """A 3-frame, one-camera sequence folder."""
    folder = tmp_path / "seq"
    write_sequence(folder, (small_camera(),))
    return folder


# ----------------------------------------------------------------------------------- round trips
def test_round_trip_of_demo_scene_depth_grid_and_timestamps(tmp_path):
    scene = demo_scene(n_frames=6)
    grid = GridBox(scene.grid_min_m, scene.grid_max_m, 0.05)
    written = []
    with SequenceWriter(tmp_path / "seq", scene.fps, scene.cameras, grid) as writer:
        for frame in (0, 2, 5):  # the box has moved and the blob walks by frame 5
            written.append(scene.render(frame))
            writer.write_frame(written[-1])

    reader = SequenceReader(tmp_path / "seq")
    frames = list(reader)
    assert len(reader) == 3 and [f.index for f in frames] == [0, 1, 2]
    assert not (tmp_path / "seq" / "timestamps.csv").exists()  # regular timestamps need no file
    np.testing.assert_allclose([f.timestamp_s for f in frames], np.arange(3) / scene.fps, rtol=0, atol=1e-12)
    assert reader.info.grid == grid
    for frame, depth in zip(frames, written):
        read = frame.depth_m["kinect"]
        assert read.dtype == np.float32 and read.shape == (480, 640)
        np.testing.assert_allclose(read, depth["kinect"], rtol=0, atol=HALF_MM)
        np.testing.assert_array_equal(read == 0, depth["kinect"] < 0.0005)
    assert not np.allclose(frames[0].depth_m["kinect"], frames[2].depth_m["kinect"], atol=0.01)  # frames differ


def test_round_trip_of_cameras_with_distortion_pose_and_depth_scale(tmp_path):
    front = small_camera("front")
    side = Camera.look_at("side", Intrinsics(520.5, 519.25, 4.1, 2.9, 9, 7, (0.12, -0.25, 0.001, -0.002, 0.05)),
                          eye=(2.0, -1.5, 1.8), target=(0.0, 0.5, 0.9), depth_scale=0.0005)
    written = write_sequence(tmp_path / "seq", (front, side))
    info = read_sequence_info(tmp_path / "seq")
    assert [c.name for c in info.cameras] == ["front", "side"]
    for original, read in zip((front, side), info.cameras):
        assert read.intrinsics == original.intrinsics  # floats survive TOML exactly, distortion included
        np.testing.assert_array_equal(read.T_world_camera, original.T_world_camera)
        assert read.depth_scale == original.depth_scale
    assert info.camera("side").intrinsics.has_distortion and not info.camera("front").intrinsics.has_distortion
    frames = list(SequenceReader(tmp_path / "seq"))
    for frame, depth in zip(frames, written):
        assert frame.depth_m["side"].shape == (7, 9)
        np.testing.assert_allclose(frame.depth_m["front"], depth["front"], rtol=0, atol=HALF_MM)
        np.testing.assert_allclose(frame.depth_m["side"], depth["side"], rtol=0, atol=0.25e-3 + 1e-6)


def test_info_camera_with_unknown_name_names_the_known_ones(seq):
    with pytest.raises(ValueError, match=r"camera name among \['cam'\], got 'nope'"):
        read_sequence_info(seq).camera("nope")


def test_round_trip_of_groundtruth_with_two_persons_absent_joints_and_visible_flags(tmp_path):
    groundtruth = make_groundtruth()
    positions_before, visible_before = groundtruth.positions_m.copy(), groundtruth.visible.copy()
    write_sequence(tmp_path / "seq", (small_camera(),), groundtruth=groundtruth)
    np.testing.assert_array_equal(groundtruth.positions_m, positions_before)  # input not mutated
    np.testing.assert_array_equal(groundtruth.visible, visible_before)

    read = SequenceReader(tmp_path / "seq").groundtruth()
    assert read.person_ids == (3, 7)
    assert read.positions_m.shape == (3, 2, N_JOINTS, 3) and read.visible.shape == (3, 2, N_JOINTS)
    np.testing.assert_array_equal(np.isnan(read.positions_m), np.isnan(positions_before))
    assert np.isnan(read.positions_m[1, 1]).all()
    np.testing.assert_allclose(read.positions_m, positions_before, rtol=0, atol=1e-6, equal_nan=True)
    np.testing.assert_array_equal(read.visible, visible_before)
    assert read.visible.any() and not read.visible.all()


def test_sequence_without_groundtruth_gives_none(seq):
    assert SequenceReader(seq).groundtruth() is None


def test_groundtruth_rejects_arrays_of_the_wrong_shape():
    with pytest.raises(ValueError, match=r"positions_m with shape \(2, 1, 15, 3\), got \(2, 1, 14, 3\)"):
        GroundTruth((1,), np.zeros((2, 1, 14, 3)), np.zeros((2, 1, 15), bool))
    with pytest.raises(ValueError, match=r"visible with shape \(2, 1, 15\), got \(2, 15\)"):
        GroundTruth((1,), np.zeros((2, 1, 15, 3)), np.zeros((2, 15), bool))


def test_irregular_timestamps_are_written_to_csv_and_read_back(tmp_path):
    stamps = [0.0, 0.031, 0.0705, 0.25]
    write_sequence(tmp_path / "seq", (small_camera(),), n_frames=4, timestamps=stamps)
    lines = (tmp_path / "seq" / "timestamps.csv").read_text().splitlines()
    assert lines[0] == "frame,timestamp_s" and len(lines) == 5
    reader = SequenceReader(tmp_path / "seq")
    np.testing.assert_allclose(reader.timestamps_s, stamps, rtol=0, atol=1e-9)
    np.testing.assert_allclose([f.timestamp_s for f in reader], stamps, rtol=0, atol=1e-9)


def test_frames_are_read_lazily(tmp_path):
    folder = tmp_path / "seq"
    write_sequence(folder, (small_camera(),))
    reader = SequenceReader(folder)
    (folder / "depth" / "cam" / "000001.png").unlink()  # gone after opening: only frame 1 can notice
    new_depth = np.full((6, 8), 1234, np.uint16)
    write_depth_png(folder / "depth" / "cam" / "000002.png", new_depth, overwrite=True)

    assert reader.frame(0).index == 0
    with pytest.raises(DepthImageError, match=r"000001\.png: cannot read the depth image"):
        reader.frame(1)
    np.testing.assert_allclose(reader.frame(2).depth_m["cam"], 1.234, rtol=0, atol=1e-6)  # read now, not at open
    with pytest.warns(SkippedFrameWarning, match="skipping frame 1"):
        assert [f.index for f in reader] == [0, 2]
    assert [i for i, _ in reader.skipped] == [1]


def test_a_recording_without_depth_images_is_an_error_at_opening(tmp_path):
    """Issue 21: a missing depth folder (or one with no image) named at opening, not a run of zero frames."""
    folder = tmp_path / "seq"
    write_sequence(folder, (small_camera(),))
    for png in (folder / "depth" / "cam").iterdir():
        png.unlink()
    with pytest.raises(SequenceFormatError, match=r"none of the 3 depth images of camera 'cam' is in .*depth/cam "
                                                   r"\(expected 000000\.png"):
        SequenceReader(folder)
    (folder / "depth" / "cam").rmdir()
    with pytest.raises(SequenceFormatError, match=r"the depth images of camera 'cam' are missing: expected a folder "
                                                   r".*depth/cam with one image per frame"):
        SequenceReader(folder)


def test_a_recording_of_bad_frames_only_is_an_error_after_the_pass(tmp_path):
    """Issue 21: one bad frame is skipped and counted; every frame bad raises, naming the folder and the first reason."""
    folder = tmp_path / "seq"
    write_sequence(folder, (small_camera(),))
    (folder / "depth" / "cam" / "000001.png").unlink()
    reader = SequenceReader(folder)
    with pytest.warns(SkippedFrameWarning):
        assert [f.index for f in reader] == [0, 2]
    assert [index for index, _ in reader.skipped] == [1]
    for png in (folder / "depth" / "cam").iterdir():
        png.write_bytes(b"not a png")
    reader = SequenceReader(folder)
    with pytest.warns(SkippedFrameWarning), pytest.raises(SequenceFormatError, match=r"seq: none of the 3 frames could "
                                                                                     r"be read \(frame 0: "):
        list(reader)
    with pytest.raises(DepthImageError, match=r"000000\.png"):
        next(iter(SequenceReader(folder, strict=True)))


@pytest.mark.parametrize("index", [-1, 3])
def test_frame_index_out_of_range(seq, index):
    with pytest.raises(IndexError, match=rf"frame index in 0\.\.2, got {index}"):
        SequenceReader(seq).frame(index)


def test_reader_needs_an_existing_folder(tmp_path):
    with pytest.raises(SequenceFormatError, match=r"nowhere: expected a sequence folder"):
        SequenceReader(tmp_path / "nowhere")


# ----------------------------------------------------------------------------------- sequence.toml errors
def test_missing_sequence_toml(tmp_path):
    with pytest.raises(SequenceFormatError, match=r"sequence\.toml: missing; a sequence folder needs a sequence\.toml"):
        read_sequence_info(tmp_path)


def test_invalid_toml(tmp_path):
    (tmp_path / "sequence.toml").write_text("fps = 30\ncameras = [\n", encoding="utf-8")
    with pytest.raises(SequenceFormatError, match=r"sequence\.toml: not valid TOML"):
        read_sequence_info(tmp_path)


def test_sequence_toml_not_utf8(tmp_path):
    (tmp_path / "sequence.toml").write_bytes(b"fps = 30\nname = '\xff\xfe'\n")
    with pytest.raises(SequenceFormatError, match=r"sequence\.toml: cannot be read as UTF-8"):
        read_sequence_info(tmp_path)


def test_toml_integer_beyond_the_digit_limit_is_a_format_error(tmp_path):
    # regression: tomllib raises a plain ValueError (not TOMLDecodeError) for > 4300-digit integers
    (tmp_path / "sequence.toml").write_text("fps = " + "9" * 5000 + "\n", encoding="utf-8")
    with pytest.raises(SequenceFormatError, match=r"sequence\.toml: not valid TOML \(Exceeds the limit"):
        read_sequence_info(tmp_path)


def _pop(*keys):
    def mutate(doc):
        table = doc
        for key in keys[:-1]:
            table = table[key]
        del table[keys[-1]]
    return mutate


def _set(value, *keys):
    def mutate(doc):
        table = doc
        for key in keys[:-1]:
            table = table[key]
        table[keys[-1]] = value
    return mutate


CAM = r"\[\[cameras\]\] entry 0"
ROTATION_BY_90 = [[0.0, -1.0, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 2.0], [0.0, 0.0, 0.0, 1.0]]
BAD_TOML = [
    # missing fields
    ("no fps", _pop("fps"), r"missing field 'fps' in the top level"),
    ("no frame_count", _pop("frame_count"), r"missing field 'frame_count' in the top level"),
    ("no cameras", _pop("cameras"), r"missing field 'cameras' in the top level"),
    ("no fx", _pop("cameras", 0, "fx"), rf"missing field 'fx' in {CAM}"),
    ("no height", _pop("cameras", 0, "height"), rf"missing field 'height' in {CAM}"),
    ("no name", _pop("cameras", 0, "name"), rf"missing field 'name' in {CAM}"),
    ("no depth_scale", _pop("cameras", 0, "depth_scale"), rf"missing field 'depth_scale' in {CAM}"),
    ("no T_world_camera", _pop("cameras", 0, "T_world_camera"), rf"missing field 'T_world_camera' in {CAM}"),
    ("no grid max_m", _pop("grid", "max_m"), r"missing field 'max_m' in \[grid\]"),
    # wrong types
    ("fps as text", _set("30", "fps"), r"field 'fps' in the top level must be int or float, got str '30'"),
    ("fps as bool", _set(True, "fps"), r"field 'fps' in the top level must be int or float, got bool True"),
    ("frame_count as float", _set(3.0, "frame_count"), r"field 'frame_count' in the top level must be int, got float 3\.0"),
    ("cameras as table", _set({"name": "cam"}, "cameras"), r"field 'cameras' in the top level must be list, got dict"),
    ("camera as number", _set([1], "cameras"), rf"{CAM} must be a table, got int"),
    ("fx as text", _set("ten", "cameras", 0, "fx"), rf"field 'fx' in {CAM} must be int or float, got str 'ten'"),
    ("width as float", _set(8.0, "cameras", 0, "width"), rf"field 'width' in {CAM} must be int, got float 8\.0"),
    ("name as number", _set(3, "cameras", 0, "name"), rf"field 'name' in {CAM} must be str, got int 3"),
    ("T as text", _set("eye", "cameras", 0, "T_world_camera"), rf"field 'T_world_camera' in {CAM} must be list, got str"),
    ("grid as list", _set([1, 2], "grid"), r"field 'grid' in the top level must be dict, got list"),
    ("huge fps", _set(10**400, "fps"), r"field 'fps' in the top level must be a number within float range"),
    ("huge fx", _set(10**400, "cameras", 0, "fx"), rf"field 'fx' in {CAM} must be a number within float range"),
    # bad values
    ("wrong format", _set("other-format", "format"), r"field 'format' must be 'occlupose-sequence', got 'other-format'"),
    ("version 2", _set(2, "version"), r"field 'version' must be 1, got 2"),
    ("fps zero", _set(0.0, "fps"), r"field 'fps' must be in \(0, 10000\], got 0\.0"),
    ("fps nan", _set(math.nan, "fps"), r"field 'fps' must be in \(0, 10000\], got nan"),
    ("frame_count negative", _set(-1, "frame_count"), r"field 'frame_count' must be in 0\.\.100,000,000, got -1"),
    ("frame_count absurd", _set(10**12, "frame_count"), r"field 'frame_count' must be in 0\.\.100,000,000, got 1000000000000"),
    ("no camera listed", _set([], "cameras"), r"field 'cameras' must list at least one camera"),
    ("fx negative", _set(-10.0, "cameras", 0, "fx"), rf"{CAM}: Expected fx > 0 \(pixels\), got -10\.0"),
    ("width zero", _set(0, "cameras", 0, "width"), rf"{CAM}: Expected width an integer in 1\.\.16384"),
    ("empty name", _set("", "cameras", 0, "name"), rf"{CAM}: Expected a camera name usable as a folder name, got ''"),
    ("name with slash", _set("a/b", "cameras", 0, "name"), rf"{CAM}: Expected a camera name usable as a folder name"),
    ("depth_scale zero", _set(0.0, "cameras", 0, "depth_scale"), rf"{CAM}: Expected depth_scale > 0"),
    ("distortion of 4", _set([0.1, 0.0, 0.0, 0.0], "cameras", 0, "distortion"),
     rf"field 'distortion' in {CAM} must be finite numbers with shape \(5,\)"),
    ("distortion nan", _set([math.nan, 0.0, 0.0, 0.0, 0.0], "cameras", 0, "distortion"),
     rf"field 'distortion' in {CAM} must be finite numbers with shape \(5,\)"),
    # T_world_camera
    ("T 3x4", _set(np.eye(4)[:3].tolist(), "cameras", 0, "T_world_camera"),
     rf"field 'T_world_camera' in {CAM} must be finite numbers with shape \(4, 4\)"),
    ("T ragged", _set([[1.0, 0.0], [0.0, 1.0, 0.0]], "cameras", 0, "T_world_camera"),
     rf"field 'T_world_camera' in {CAM} must be numbers with shape \(4, 4\)"),
    ("T of text", _set([["a"] * 4] * 4, "cameras", 0, "T_world_camera"),
     rf"field 'T_world_camera' in {CAM} must be numbers with shape \(4, 4\)"),
    ("T scaled", _set((2.0 * np.eye(4) - np.diag([0, 0, 0, 1.0])).tolist(), "cameras", 0, "T_world_camera"),
     rf"{CAM}: Expected the upper-left 3x3 block of T_world_camera to be a rotation matrix"),
    ("T mirrored", _set(np.diag([1.0, 1.0, -1.0, 1.0]).tolist(), "cameras", 0, "T_world_camera"),
     rf"{CAM}: .*T_world_camera to be a rotation matrix \(orthonormal, determinant \+1\), got determinant -1\.0"),
    ("T last row", _set(ROTATION_BY_90[:3] + [[0.0, 0.0, 0.1, 1.0]], "cameras", 0, "T_world_camera"),
     rf"{CAM}: Expected the last row of T_world_camera to be \[0, 0, 0, 1\]"),
    ("duplicate names", lambda doc: doc["cameras"].append(camera_table("cam", width=4)),
     r"camera names must be distinct, got \['cam', 'cam'\]"),
    # grid
    ("grid min above max", _set([1.0, -1.0, 0.0], "grid", "max_m"), r"\[grid\]: Expected grid max_m > min_m on every axis"),
    ("grid resolution zero", _set(0.0, "grid", "resolution_m"), r"\[grid\]: Expected resolution_m between 0\.001 and 10"),
    ("grid min of 2", _set([0.0, 0.0], "grid", "min_m"), r"field 'min_m' in \[grid\] must be finite numbers with shape \(3,\)"),
    ("grid resolution text", _set("fine", "grid", "resolution_m"), r"field 'resolution_m' in \[grid\] must be int or float"),
]


def test_valid_doc_is_valid(tmp_path):
    """The documents of BAD_TOML differ from this one by their mutation only."""
    info = read_sequence_info(write_toml(tmp_path, valid_doc()))
    assert info.fps == 30.0 and info.frame_count == 3 and info.cameras[0].name == "cam"
    assert info.grid == GridBox((-1.0, -1.0, 0.0), (1.0, 1.0, 2.0), 0.1)


def test_rotated_pose_is_accepted(tmp_path):
    doc = valid_doc()
    doc["cameras"][0]["T_world_camera"] = ROTATION_BY_90
    np.testing.assert_array_equal(read_sequence_info(write_toml(tmp_path, doc)).cameras[0].T_world_camera, ROTATION_BY_90)


@pytest.mark.parametrize("mutate, match", [case[1:] for case in BAD_TOML], ids=[case[0] for case in BAD_TOML])
def test_bad_sequence_toml(tmp_path, mutate, match):
    doc = valid_doc()
    mutate(doc)
    write_toml(tmp_path, doc)
    with pytest.raises(SequenceFormatError, match=r"sequence\.toml: .*" + match):
        read_sequence_info(tmp_path)
    with pytest.raises(SequenceFormatError, match=match):
        SequenceReader(tmp_path)


# ----------------------------------------------------------------------------------- depth PNG errors
def test_depth_png_round_trip(tmp_path):
    image = np.random.default_rng(3).integers(0, 65536, size=(6, 8), dtype=np.uint16)
    before = image.copy()
    write_depth_png(tmp_path / "d.png", image)
    np.testing.assert_array_equal(image, before)  # input not mutated
    read = read_depth_png(tmp_path / "d.png", (6, 8))
    assert read.dtype == np.uint16
    np.testing.assert_array_equal(read, image)
    assert not list(tmp_path.glob(".tmp-*"))  # the temporary file was renamed away


def _bad_png(kind: str, tmp_path: Path) -> Path:
    good = valid_png_bytes()
    contents = {
        "truncated half": good[: len(good) // 2],
        "truncated before IEND": good[:-1],
        "truncated in header": good[:20],
        "empty": b"",
        "8-bit": cv2.imencode(".png", np.zeros((6, 8), np.uint8))[1].tobytes(),
        "RGB": cv2.imencode(".png", np.zeros((6, 8, 3), np.uint16))[1].tobytes(),
        "wrong size": valid_png_bytes((3, 4)),
        "JPEG": cv2.imencode(".jpg", np.zeros((6, 8), np.uint8))[1].tobytes(),
        "text": b"depth,values\n1,2\n",
        "bad IHDR checksum": good[:29] + bytes([good[29] ^ 0xFF]) + good[30:],
        "undecodable data": hand_made_png(8, 6, zlib.compress(b"\x00" * 10)),
        "huge dimensions": hand_made_png(100_000, 100_000, zlib.compress(b"\x00" * 10)),
    }[kind]
    path = tmp_path / "000000.png"
    path.write_bytes(contents)
    return path


BAD_PNG = [
    ("truncated half", r"expected the PNG to end with an IEND chunk, the file is truncated"),
    ("truncated before IEND", r"expected the PNG to end with an IEND chunk, the file is truncated"),
    ("truncated in header", r"expected an IHDR chunk after the PNG signature, file is truncated or corrupt"),
    ("empty", r"expected a PNG file \(signature 89 50 4E 47\), got b''"),
    ("8-bit", r"expected a 16-bit single-channel \(greyscale\) depth PNG, got 8-bit greyscale"),
    ("RGB", r"expected a 16-bit single-channel \(greyscale\) depth PNG, got 16-bit RGB"),
    ("wrong size", r"expected a depth image of 8x6 \(width x height\) as the camera says, got 4x3"),
    ("JPEG", r"expected a PNG file \(signature"),
    ("text", r"expected a PNG file \(signature"),
    ("bad IHDR checksum", r"the PNG header \(IHDR\) checksum does not match"),
    ("undecodable data", r"the PNG data cannot be decoded as a 8x6 16-bit image"),
]


@pytest.mark.parametrize("kind, match", BAD_PNG, ids=[k for k, _ in BAD_PNG])
def test_bad_depth_png(tmp_path, kind, match):
    path = _bad_png(kind, tmp_path)
    with pytest.raises(DepthImageError, match=r"000000\.png: " + match):
        read_depth_png(path, (6, 8))


@pytest.mark.parametrize("kind, match", BAD_PNG, ids=[k for k, _ in BAD_PNG])
def test_bad_depth_png_in_a_sequence_names_the_frame_file(tmp_path, kind, match):
    folder = tmp_path / "seq"
    write_sequence(folder, (small_camera(),), n_frames=1)
    _bad_png(kind, folder / "depth" / "cam")
    with pytest.raises(DepthImageError, match=r"depth/cam/000000\.png: " + match):
        SequenceReader(folder).frame(0)


def test_header_with_more_pixels_than_opencv_accepts_is_a_depth_image_error(tmp_path):
    # regression: cv2.imdecode raised cv2.error (validateInputImageSize) instead of DepthImageError
    path = _bad_png("huge dimensions", tmp_path)
    with pytest.raises(DepthImageError, match=r"000000\.png: the PNG data cannot be decoded as a 100000x100000"):
        read_depth_png(path)


def test_missing_depth_png(tmp_path):
    with pytest.raises(DepthImageError, match=r"absent\.png: cannot read the depth image \(No such file"):
        read_depth_png(tmp_path / "absent.png")


def test_depth_path_with_a_nul_is_a_depth_image_error(tmp_path):
    # regression: a camera name with a NUL passes sequence.toml; reading its frames raised a bare ValueError
    with pytest.raises(DepthImageError, match=r"cannot read the depth image"):
        read_depth_png(tmp_path / "a\x00b" / "000000.png")


@pytest.mark.parametrize("image, match", [
    (np.zeros((6, 8), np.uint8), r"Expected a \(H, W\) uint16 depth image, got uint8 with shape \(6, 8\)"),
    (np.zeros((6, 8), np.float32), r"Expected a \(H, W\) uint16 depth image, got float32"),
    (np.zeros((6, 8, 1), np.uint16), r"Expected a \(H, W\) uint16 depth image, got uint16 with shape \(6, 8, 1\)"),
])
def test_write_depth_png_rejects_non_uint16_images(tmp_path, image, match):
    with pytest.raises(ValueError, match=match):
        write_depth_png(tmp_path / "d.png", image)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("depth, match", [
    (np.array([[0.0, 1.0], [np.nan, 2.0]]), r"Expected finite depth \(0 = no reading\), got nan at pixel \(row, col\) \(1, 0\)"),
    (np.array([[0.0, np.inf]]), r"Expected finite depth .*got inf at pixel \(row, col\) \(0, 1\)"),
    (np.array([[0.5, -0.1]]), r"Expected non-negative depth in metres .*got -0\.1 at pixel \(row, col\) \(0, 1\)"),
    (np.array([[1.0, 65.6]]), r"Expected depth below 65\.535 m to fit 16-bit units of 0\.001 m, got a maximum of 65\.600 m"),
    (np.array([[1, 2]]), r"Expected depth as floating-point metres, got dtype int64"),
    (np.zeros(4), r"Expected depth as a \(H, W\) array, got shape \(4,\)"),
])
def test_depth_units_from_metres_rejects_bad_depth(depth, match):
    with pytest.raises(ValueError, match=match):
        depth_units_from_metres(depth, 0.001)


def test_depth_units_from_metres_rounds_to_the_nearest_unit():
    depth = np.array([[0.0, 0.0004, 0.0006, 1.2344, 1.2346, 65.535]])
    np.testing.assert_array_equal(depth_units_from_metres(depth, 0.001), [[0, 0, 1, 1234, 1235, 65535]])
    np.testing.assert_allclose(metres_from_depth_units(np.array([[0, 1500]], np.uint16), 0.001), [[0.0, 1.5]], atol=1e-7)


def test_float16_depth_is_converted_in_double_precision():
    # regression: float16 / depth_scale was computed in float16, off by up to 16 units beyond 32.768 m
    depth = np.array([[32.78125, 40.03125, 1.234375]], np.float16)  # all exact in float16
    np.testing.assert_array_equal(depth_units_from_metres(depth, 0.001), [[32781, 40031, 1234]])


# ----------------------------------------------------------------------------------- writer errors
@pytest.mark.parametrize("value, match", [
    (np.nan, r"Expected finite depth of camera 'cam' \(0 = no reading\), got nan at pixel \(row, col\) \(2, 3\)"),
    (-0.5, r"Expected non-negative depth of camera 'cam' in metres .*got -0\.5 at pixel \(row, col\) \(2, 3\)"),
    (70.0, r"Expected depth of camera 'cam' below 65\.535 m to fit 16-bit units of 0\.001 m, got a maximum of 70\.000 m"),
])
def test_writer_rejects_bad_float_depth_and_writes_nothing(tmp_path, value, match):
    writer = SequenceWriter(tmp_path / "seq", 30.0, (small_camera(),))
    depth = np.ones((6, 8))
    depth[2, 3] = value
    before = depth.copy()
    with pytest.raises(ValueError, match=match):
        writer.write_frame(depth)
    np.testing.assert_array_equal(depth, before)  # input not mutated
    assert not list((tmp_path / "seq" / "depth" / "cam").iterdir())


def test_writer_rejects_wrong_shape_missing_camera_and_non_mapping(tmp_path):
    cameras = (small_camera("a"), small_camera("b", width=4, height=3))
    writer = SequenceWriter(tmp_path / "seq", 30.0, cameras)
    with pytest.raises(ValueError, match=r"Expected depth of shape \(3, 4\) for camera 'b', got \(6, 8\)"):
        writer.write_frame({"a": np.ones((6, 8)), "b": np.ones((6, 8))})
    with pytest.raises(ValueError, match=r"Expected a depth image for camera 'b', got images for \['a'\]"):
        writer.write_frame({"a": np.ones((6, 8))})
    with pytest.raises(ValueError, match=r"Expected a dict of camera name -> depth image, got ndarray"):
        writer.write_frame(np.ones((6, 8)))
    with pytest.raises(ValueError, match=r"Expected depth of camera 'a' as floating-point metres, got dtype int64"):
        writer.write_frame({"a": np.ones((6, 8), np.int64), "b": np.ones((3, 4))})


def test_rejected_frame_leaves_no_file_and_the_next_frame_takes_its_index(tmp_path):
    # regression: camera 'a' was written before camera 'b' was checked, so the retry hit FileExistsError
    cameras = (small_camera("a"), small_camera("b", width=4, height=3))
    writer = SequenceWriter(tmp_path / "seq", 30.0, cameras)
    with pytest.raises(ValueError, match=r"Expected finite depth of camera 'b'"):
        writer.write_frame({"a": np.ones((6, 8)), "b": np.full((3, 4), np.nan)})
    assert not list((tmp_path / "seq" / "depth" / "a").iterdir())
    assert writer.write_frame({"a": np.ones((6, 8)), "b": np.ones((3, 4))}) == 0
    writer.close()
    assert len(SequenceReader(tmp_path / "seq")) == 1


def test_writer_rejects_non_increasing_timestamps_and_can_go_on(tmp_path):
    writer = SequenceWriter(tmp_path / "seq", 30.0, (small_camera(),))
    writer.write_frame(np.ones((6, 8)), 1.0)
    for stamp in (1.0, 0.5):
        with pytest.raises(ValueError, match=rf"Expected timestamps to increase, got {stamp} after 1\.0"):
            writer.write_frame(np.ones((6, 8)), stamp)
    assert len(list((tmp_path / "seq" / "depth" / "cam").iterdir())) == 1  # nothing written for the rejected ones
    assert writer.write_frame(np.ones((6, 8)), 1.5) == 1
    writer.close()
    np.testing.assert_allclose(SequenceReader(tmp_path / "seq").timestamps_s, [1.0, 1.5])


@pytest.mark.parametrize("stamp", [math.nan, math.inf])
def test_writer_rejects_a_non_finite_first_timestamp(tmp_path, stamp):
    # regression: a NaN first timestamp was accepted and written to a timestamps.csv the reader rejects
    writer = SequenceWriter(tmp_path / "seq", 30.0, (small_camera(),))
    with pytest.raises(ValueError, match=rf"Expected a finite timestamp in seconds, got {stamp}"):
        writer.write_frame(np.ones((6, 8)), stamp)


@pytest.mark.parametrize("fps", [0, -1.0, math.nan, 20000, "30"])
def test_writer_rejects_bad_fps(tmp_path, fps):
    with pytest.raises(ValueError, match=r"Expected fps in \(0, 10000\]"):
        SequenceWriter(tmp_path / "seq", fps, (small_camera(),))


def test_writer_rejects_no_cameras_and_duplicate_names(tmp_path):
    with pytest.raises(ValueError, match=r"Expected at least one camera"):
        SequenceWriter(tmp_path / "seq", 30.0, ())
    # regression: duplicate names wrote both cameras into one folder and then failed with FileExistsError
    with pytest.raises(ValueError, match=r"Expected distinct camera names, got \['cam', 'cam'\]"):
        SequenceWriter(tmp_path / "seq", 30.0, (small_camera(), small_camera(width=4, height=3)))


# ----------------------------------------------------------------------------------- timestamps.csv errors
BAD_TIMESTAMPS = [
    ("non-increasing", "frame,timestamp_s\n0,0.0\n1,0.5\n2,0.5\n",
     r"timestamps must be strictly increasing, frame 2 has 0\.5 after 0\.5"),
    ("decreasing", "frame,timestamp_s\n0,1.0\n1,0.5\n2,2.0\n", r"timestamps must be strictly increasing, frame 1 has 0\.5 after 1\.0"),
    ("bad header", "frame,time\n0,0.0\n1,0.1\n2,0.2\n", r"first line must be 'frame,timestamp_s', got \['frame', 'time'\]"),
    ("empty", "", r"first line must be 'frame,timestamp_s', got an empty file"),
    ("frame out of range", "frame,timestamp_s\n0,0.0\n1,0.1\n3,0.2\n", r"line 4: expected a frame in 0\.\.2 and a finite time"),
    ("nan", "frame,timestamp_s\n0,0.0\n1,nan\n2,0.2\n", r"line 3: expected a frame in 0\.\.2 and a finite time"),
    ("missing frame", "frame,timestamp_s\n0,0.0\n2,0.2\n", r"expected a timestamp for each of the 3 frames, frame 1 has none"),
    ("not a number", "frame,timestamp_s\n0,0.0\n1,soon\n2,0.2\n", r"line 3: expected 'frame,timestamp_s' as an integer and a number"),
    ("short row", "frame,timestamp_s\n0,0.0\n1\n2,0.2\n", r"line 3: expected 'frame,timestamp_s'"),
]


@pytest.mark.parametrize("text, match", [c[1:] for c in BAD_TIMESTAMPS], ids=[c[0] for c in BAD_TIMESTAMPS])
def test_bad_timestamps_csv(seq, text, match):
    (seq / "timestamps.csv").write_text(text, encoding="utf-8")
    with pytest.raises(SequenceFormatError, match=r"timestamps\.csv: " + match):
        SequenceReader(seq)


def test_timestamps_csv_not_utf8(seq):
    (seq / "timestamps.csv").write_bytes(b"frame,timestamp_s\n0,\xff\n")
    with pytest.raises(SequenceFormatError, match=r"timestamps\.csv: cannot be read as CSV"):
        SequenceReader(seq)


# ----------------------------------------------------------------------------------- ground-truth CSV errors
GT_HEADER = "frame,person,joint,x,y,z,visible\n"
BAD_GROUNDTRUTH = [
    ("unknown joint", GT_HEADER + "0,1,head,0,0,1.7,1\n1,1,nose,0,0,1.6,1\n",
     r"line 3: unknown joint 'nose', expected one of head, neck, torso"),
    ("bad header", "frame,person,joint,x,y,z\n0,1,head,0,0,1.7\n",
     r"first line must be 'frame,person,joint,x,y,z,visible', got \['frame', 'person', 'joint', 'x', 'y', 'z'\]"),
    ("empty", "", r"first line must be 'frame,person,joint,x,y,z,visible', got an empty file"),
    ("frame out of range", GT_HEADER + "3,1,head,0,0,1.7,1\n", r"line 2: frame 3 outside 0\.\.2"),
    ("negative frame", GT_HEADER + "-1,1,head,0,0,1.7,1\n", r"line 2: frame -1 outside 0\.\.2"),
    ("six fields", GT_HEADER + "0,1,head,0,0,1\n", r"line 2: expected 7 fields, got 6"),
    ("x not a number", GT_HEADER + "0,1,head,left,0,1.7,1\n", r"line 2: expected integers frame, person, visible and numbers x, y, z"),
    ("visible 2", GT_HEADER + "0,1,head,0,0,1.7,2\n", r"line 2: expected finite x, y, z and visible 0 or 1"),
    ("z nan", GT_HEADER + "0,1,head,0,0,nan,1\n", r"line 2: expected finite x, y, z and visible 0 or 1"),
]


@pytest.mark.parametrize("text, match", [c[1:] for c in BAD_GROUNDTRUTH], ids=[c[0] for c in BAD_GROUNDTRUTH])
def test_bad_groundtruth_csv(seq, text, match):
    path = seq / "groundtruth" / "joints.csv"
    path.parent.mkdir()
    path.write_text(text, encoding="utf-8")
    with pytest.raises(SequenceFormatError, match=r"joints\.csv: " + match):
        read_groundtruth(path, 3)
    with pytest.raises(SequenceFormatError, match=r"joints\.csv: " + match):
        SequenceReader(seq).groundtruth()


def test_read_groundtruth_by_hand():
    """A two-row file read by hand: the joint goes where its name says, the rest stays absent."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "joints.csv"
        path.write_text(GT_HEADER + "1,5,left_knee,0.5,-0.25,0.5,1\n0,2, head ,1,2,3,0\n", encoding="utf-8")
        gt = read_groundtruth(path, 2)
    assert gt.person_ids == (2, 5)
    np.testing.assert_array_equal(gt.positions_m[1, 1, JOINT_INDEX["left_knee"]], [0.5, -0.25, 0.5])
    np.testing.assert_array_equal(gt.positions_m[0, 0, JOINT_INDEX["head"]], [1.0, 2.0, 3.0])
    assert np.isnan(gt.positions_m).sum() == 3 * (2 * 2 * N_JOINTS - 2)
    assert gt.visible.sum() == 1 and gt.visible[1, 1, JOINT_INDEX["left_knee"]]
    assert JOINT_NAMES[0] == "head"


# ----------------------------------------------------------------------------------- iteration with bad frames
def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def test_bad_frame_is_skipped_with_a_warning_and_counted(tmp_path):
    folder = tmp_path / "seq"
    cameras = (small_camera("a"), small_camera("b", width=4, height=3))
    write_sequence(folder, cameras, n_frames=4)
    _truncate(folder / "depth" / "b" / "000001.png")  # one camera bad: the whole frame goes
    _truncate(folder / "depth" / "a" / "000003.png")
    reader = SequenceReader(folder)
    with pytest.warns(SkippedFrameWarning) as record:
        indexes = [f.index for f in reader]
    assert indexes == [0, 2]
    assert [str(w.message).split(":")[0] for w in record] == ["skipping frame 1", "skipping frame 3"]
    assert [i for i, _ in reader.skipped] == [1, 3]
    assert "b/000001.png" in reader.skipped[0][1] and "truncated" in reader.skipped[0][1]
    assert "a/000003.png" in reader.skipped[1][1]


def test_good_sequence_iterates_without_warnings(seq):
    reader = SequenceReader(seq)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(list(reader)) == 3
    assert reader.skipped == []


def test_strict_reader_raises_on_the_bad_frame(tmp_path):
    folder = tmp_path / "seq"
    write_sequence(folder, (small_camera(),))
    _truncate(folder / "depth" / "cam" / "000002.png")
    reader = SequenceReader(folder, strict=True)
    seen = []
    with pytest.raises(DepthImageError, match=r"000002\.png: expected the PNG to end with an IEND chunk, the file is truncated"):
        for frame in reader:
            seen.append(frame.index)
    assert seen == [0, 1] and reader.skipped == []


# ----------------------------------------------------------------------------------- nothing written over an input
def test_writer_refuses_a_non_empty_folder_and_leaves_it_alone(tmp_path):
    folder = tmp_path / "seq"
    write_sequence(folder, (small_camera(),))
    before = snapshot(folder)
    with pytest.raises(FileExistsError, match=r"seq: refusing to write a sequence into a folder that is not empty"):
        SequenceWriter(folder, 30.0, (small_camera("other"),))
    assert snapshot(folder) == before
    assert not (folder / "depth" / "other").exists()


def test_writer_accepts_an_existing_empty_folder(tmp_path):
    (tmp_path / "seq").mkdir()
    write_sequence(tmp_path / "seq", (small_camera(),), n_frames=1)
    assert len(SequenceReader(tmp_path / "seq")) == 1


def test_write_depth_png_refuses_an_existing_file(tmp_path):
    path = tmp_path / "d.png"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match=r"d\.png: refusing to write over an existing file"):
        write_depth_png(path, np.zeros((6, 8), np.uint16))
    assert path.read_bytes() == b"precious"
    write_depth_png(path, np.full((6, 8), 7, np.uint16), overwrite=True)
    np.testing.assert_array_equal(read_depth_png(path), 7)


def test_reading_leaves_files_unchanged(tmp_path):
    folder = tmp_path / "seq"
    write_sequence(folder, (small_camera(),), n_frames=3, timestamps=[0.0, 0.1, 0.25], groundtruth=make_groundtruth())
    _truncate(folder / "depth" / "cam" / "000001.png")
    old = 1_000_000_000 * 10**9  # an mtime in 2001, so that a rewrite now cannot go unnoticed
    for path in folder.rglob("*"):
        os.utime(path, ns=(old, old))
    before = snapshot(folder)
    assert len(before) == 6  # sequence.toml, timestamps.csv, joints.csv and three PNGs

    read_sequence_info(folder)
    reader = SequenceReader(folder)
    with pytest.warns(SkippedFrameWarning):
        list(reader)
    reader.groundtruth()
    read_depth_png(folder / "depth" / "cam" / "000000.png")

    assert snapshot(folder) == before
    assert all(p.stat().st_mtime_ns == old for p in folder.rglob("*"))  # folders too: nothing created or removed
