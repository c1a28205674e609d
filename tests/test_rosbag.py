"""ROS 1 and ROS 2 bags (issue 6): bags written with rosbags' own writers from a short simulated
sequence read back like the sequence folder (depth to the millimetre, intrinsics, timestamps), the
topic and CameraInfo choices and their errors, the camera pose given or found from the floor, and
`occlupose info` / `occlupose track` on a bag."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from occlupose.camera import Camera, Intrinsics
from occlupose.cli import main
from occlupose.errors import DepthImageError, SequenceFormatError
from occlupose.io import open_recording
from occlupose.io.rosbag import CameraPose, RosbagError, RosbagReader, fit_floor, FloorFit, is_rosbag, place_camera

pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

TOPIC = "/camera/depth/image_raw"
INFO = "/camera/depth/camera_info"
START_NS = 1_700_000_000_123_456_789  # the first image's header stamp
DISTORTION = (0.05, -0.01, 0.001, -0.002, 0.0005)


@pytest.fixture(scope="module")
def sequence(small_demo_dir):
    """The demo scene's first second at 10 fps through a 160 x 120 camera (10 frames; tests/conftest.py)."""
    return open_recording(small_demo_dir)


# ----------------------------------------------------------------------------------- writing bags
def _image(types, header, depth_m, encoding, big_endian=False):
    if encoding == "32FC1":
        values = depth_m.astype(np.float32)
    else:
        values = np.rint(depth_m * 1000).astype(np.uint16)
    values = values.astype(values.dtype.newbyteorder(">" if big_endian else "<"))
    height, width = depth_m.shape
    data = np.frombuffer(values.tobytes(), dtype=np.uint8)
    return types["sensor_msgs/msg/Image"](header, height, width, encoding, int(big_endian), width * values.itemsize, data)


def _info(types, header, camera: Camera):
    k = camera.intrinsics
    K = np.array([k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1], dtype=np.float64)
    P = np.array([k.fx, 0, k.cx, 0, 0, k.fy, k.cy, 0, 0, 0, 1, 0], dtype=np.float64)
    roi = types["sensor_msgs/msg/RegionOfInterest"](0, 0, 0, 0, False)
    return types["sensor_msgs/msg/CameraInfo"](header, k.height, k.width, "plumb_bob", np.array(DISTORTION), K,
                                               np.eye(3).ravel(), P, 0, 0, roi)


def _header(types, ros: int, stamp_ns: int, frame_id="camera_depth_optical_frame"):
    stamp = types["builtin_interfaces/msg/Time"](stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
    header = types["std_msgs/msg/Header"]
    return header(0, stamp, frame_id) if ros == 1 else header(stamp, frame_id)


def write_bag(path, sequence, ros=1, encoding="16UC1", topics=(TOPIC,), info=INFO, stamps_ns=None, bad=None,
              storage=None, big_endian=False):
    """Write ``sequence``'s frames as depth images on each of ``topics`` with a CameraInfo on ``info``
    (none when None); frame ``bad`` (an index) gets an ``rgb8`` image instead."""
    store = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    types = store.types
    serialise = store.serialize_ros1 if ros == 1 else store.serialize_cdr
    camera = sequence.cameras[0]
    stamps_ns = [START_NS + round(t * 1e9) for t in sequence.timestamps_s] if stamps_ns is None else stamps_ns
    writer = Writer1(path) if ros == 1 else Writer2(path, version=9, storage_plugin=storage or StoragePlugin.SQLITE3)
    with writer:
        images = [writer.add_connection(t, "sensor_msgs/msg/Image", typestore=store) for t in topics]
        infos = writer.add_connection(info, "sensor_msgs/msg/CameraInfo", typestore=store) if info else None
        for frame, stamp in zip(sequence, stamps_ns):
            logged = START_NS + 5_000_000 + frame.index * 100_000_000  # recorded 5 ms after the stamp
            header = _header(types, ros, stamp)
            if infos is not None:
                writer.write(infos, logged, serialise(_info(types, header, camera), "sensor_msgs/msg/CameraInfo"))
            for connection in images:
                message = _image(types, header, frame.depth_m[camera.name], encoding, big_endian)
                if frame.index == bad:
                    message = dataclasses.replace(message, encoding="rgb8")
                writer.write(connection, logged, serialise(message, "sensor_msgs/msg/Image"))
    return path


# ----------------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("ros, encoding, storage, big_endian", [
    (1, "16UC1", None, False), (1, "32FC1", None, True), (2, "16UC1", "sqlite3", False), (2, "32FC1", "mcap", False)])
def test_bags_read_back_like_the_sequence(sequence, tmp_path, ros, encoding, storage, big_endian):
    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}.get(storage)
    path = write_bag(tmp_path / ("depth.bag" if ros == 1 else "depth"), sequence, ros, encoding, storage=plugin,
                     big_endian=big_endian)
    reader = open_recording(path)
    assert isinstance(reader, RosbagReader) and reader.topic == TOPIC and reader.info_topic == INFO
    assert len(reader) == len(sequence) == 10 and reader.groundtruth() is None
    np.testing.assert_allclose(reader.timestamps_s, sequence.timestamps_s, rtol=0, atol=1e-9)
    assert reader.start_ns == START_NS and math.isclose(reader.info.fps, 10.0, rel_tol=1e-6)
    (camera,), original = reader.cameras, sequence.cameras[0]
    assert camera.name == "camera_depth" and camera.depth_scale == 0.001
    assert dataclasses.replace(camera.intrinsics, distortion=(0.0,) * 5) == original.intrinsics
    assert camera.intrinsics.distortion == DISTORTION
    frames = list(reader)
    assert [f.index for f in frames] == list(range(10)) and reader.skipped == []
    for frame, expected in zip(frames, sequence):
        depth, truth = frame.depth_m["camera_depth"], expected.depth_m[original.name]
        assert depth.dtype == np.float32 and depth.shape == (120, 160)
        np.testing.assert_allclose(depth, truth, rtol=0, atol=5e-4)  # to the millimetre
        assert frame.timestamp_s == reader.timestamps_s[frame.index]
    np.testing.assert_array_equal(reader.frame(7).depth_m["camera_depth"], frames[7].depth_m["camera_depth"])


def test_a_ros2_storage_file_opens_its_folder(sequence, tmp_path):
    path = write_bag(tmp_path / "bag2", sequence, ros=2)
    (storage,) = path.glob("*.db3")
    assert is_rosbag(storage) and is_rosbag(path) and not is_rosbag(tmp_path)
    assert len(open_recording(storage)) == 10


def test_record_times_replace_header_stamps_that_do_not_increase(sequence, tmp_path):
    path = write_bag(tmp_path / "zero.bag", sequence, stamps_ns=[0] * 10)
    reader = RosbagReader(path)
    np.testing.assert_allclose(reader.timestamps_s, np.arange(10) * 0.1, atol=1e-9)


# ----------------------------------------------------------------------------------- topics and errors
def test_several_depth_topics_need_topic(sequence, tmp_path):
    path = write_bag(tmp_path / "two.bag", sequence, topics=(TOPIC, "/camera/depth/image_rect_raw"))
    with pytest.raises(RosbagError, match=r"several depth topics, choose one with --topic: "
                                          r"/camera/depth/image_raw, /camera/depth/image_rect_raw"):
        open_recording(path)
    assert RosbagReader(path, topic="/camera/depth/image_rect_raw").topic == "/camera/depth/image_rect_raw"
    with pytest.raises(RosbagError, match=r"expected --topic among the image topics \[.*\], got '/nope'"):
        RosbagReader(path, topic="/nope")


def test_camera_info_is_the_sibling_topic_or_info_topic(sequence, tmp_path):
    path = write_bag(tmp_path / "info.bag", sequence, info="/calibration/depth")
    with pytest.raises(RosbagError, match=r"no CameraInfo on /camera/depth/camera_info .*--info-topic.*'/calibration/depth'"):
        RosbagReader(path)
    assert RosbagReader(path, info_topic="/calibration/depth").cameras[0].intrinsics.fx == 142.5
    with pytest.raises(RosbagError, match="no CameraInfo"):
        RosbagReader(write_bag(tmp_path / "none.bag", sequence, info=None))


def test_a_bad_image_is_skipped_and_counted_or_raises_when_strict(sequence, tmp_path):
    path = write_bag(tmp_path / "bad.bag", sequence, bad=4)
    reader = RosbagReader(path)
    with pytest.warns(UserWarning, match="skipping frame 4"):
        indices = [frame.index for frame in reader]
    assert indices == [0, 1, 2, 3, 5, 6, 7, 8, 9] and reader.skipped[0][0] == 4 and "got 'rgb8'" in reader.skipped[0][1]
    with pytest.raises(DepthImageError, match=r"frame 4: expected a depth encoding among 16UC1, mono16, 32FC1, got 'rgb8'"):
        list(RosbagReader(path, strict=True))


def test_not_a_bag_and_missing_rosbags_give_one_line_errors(sequence, tmp_path, monkeypatch):
    (tmp_path / "junk.bag").write_bytes(b"not a bag at all")
    with pytest.raises(RosbagError, match="junk.bag: cannot be read as a bag"):
        RosbagReader(tmp_path / "junk.bag")
    with pytest.raises(RosbagError, match="expected a ROS 1 .bag file or a ROS 2 bag folder"):
        RosbagReader(tmp_path)
    path = write_bag(tmp_path / "ok.bag", sequence)
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)  # import fails as if rosbags were not installed
    with pytest.raises(RosbagError, match=r"^reading ROS bags needs rosbags: pip install 'occlupose\[ros\]'$"):
        RosbagReader(path)


# ----------------------------------------------------------------------------------- camera pose
def test_camera_pose_angles():
    level = CameraPose(1.0, 2.0, 1.5).T_world_camera()
    np.testing.assert_allclose(level[:3, 2], [1, 0, 0], atol=1e-12)  # optical axis along +x
    np.testing.assert_allclose(level[:3, 0], [0, -1, 0], atol=1e-12)  # image right: -y
    np.testing.assert_allclose(level[:3, 3], [1, 2, 1.5])
    turned = CameraPose.from_text("0,0,1,90,30,0").T_world_camera()
    np.testing.assert_allclose(turned[:3, 2], [0, math.cos(math.radians(30)), -0.5], atol=1e-12)  # +y, 30 deg down
    rolled = CameraPose(0, 0, 1, 0, 0, 10).T_world_camera()
    assert rolled[2, 0] < 0 and math.isclose(rolled[2, 0], -math.sin(math.radians(10)))  # right side lowered
    Camera("c", Intrinsics(100, 100, 50, 50, 100, 100), turned)  # a valid rigid transform
    for text in ("1,2,3", "0,0,1,a,0,0", "0,0,1,0,0,nan"):
        with pytest.raises(ValueError, match=r"Expected the camera pose as x,y,z,yaw,pitch,roll .*got"):
            CameraPose.from_text(text)


def test_the_floor_places_a_camera_without_a_pose(sequence, tmp_path):
    """The simulated camera is 1.90 m high, pitched 19.25 deg down; its noise (up to 2 cm at 4 m) bends the far floor down."""
    true = sequence.cameras[0]
    depth = sequence.frame(0).depth_m[true.name]
    placed, how = place_camera(true, depth)
    height, pitch = placed.T_world_camera[2, 3], math.degrees(-math.asin(placed.T_world_camera[2, 2]))
    assert abs(height - 1.9) < 0.04 and abs(pitch - math.degrees(math.atan2(1.1, 3.15))) < 1.0
    assert abs(placed.T_world_camera[2, 0]) < 0.01  # no roll
    floor = true.backproject_image(depth)[..., 2] < 0.02
    assert np.median(np.abs(placed.backproject_image(depth)[floor & (depth > 0)][:, 2])) < 0.02
    assert how.known and how.source == "floor"
    pose = CameraPose.from_text(str(how).rsplit(" ", 1)[1])  # the sentence gives the same pose as --camera-pose
    np.testing.assert_allclose(pose.T_world_camera(), placed.T_world_camera, atol=2e-4)
    reader = RosbagReader(write_bag(tmp_path / "floor.bag", sequence))  # its camera has DISTORTION: other rays
    assert str(reader.placement).startswith("from the floor") and abs(reader.cameras[0].T_world_camera[2, 3] - 1.9) < 0.04
    given = RosbagReader(tmp_path / "floor.bag", camera_pose=CameraPose(3.0, 0.25, 1.9, 90.0, 19.25, 0.0))
    np.testing.assert_allclose(given.cameras[0].T_world_camera, true.T_world_camera, atol=2e-3)
    assert str(given.placement).startswith("given: CameraPose(x_m=3.0") and given.placement.known


def test_no_floor_in_view_leaves_the_pose_unknown_with_a_warning():
    camera = Camera("c", Intrinsics(80.0, 80.0, 39.5, 29.5, 80, 60))
    wall = np.full((60, 80), 2.0, dtype=np.float32)  # a wall facing the camera: not a floor
    with pytest.warns(UserWarning, match=r"no floor in view of the first frame \(no plane facing up \(within 70 deg.*pass --camera-pose"):
        placed, how = place_camera(camera, wall)
    np.testing.assert_allclose(placed.T_world_camera, CameraPose(0, 0, 1.0).T_world_camera())  # only to be shown
    assert not how.known and str(how).startswith("unknown: no floor in view")
    assert fit_floor(np.zeros((2, 3)), FloorFit(), np.random.default_rng(0)) is None
    with pytest.raises(ValueError, match=r"Expected a depth image of shape \(60, 80\) for camera 'c', got \(60, 79\)"):
        place_camera(camera, wall[:, 1:])


# ----------------------------------------------------------------------------------- command line
def test_occlupose_info_and_track_read_a_bag(sequence, tmp_path, capsys):
    path = write_bag(tmp_path / "cli.bag", sequence, topics=(TOPIC, "/other/depth"))
    assert main(["info", str(path), "--topic", TOPIC, "--camera-pose", "3,0.25,1.9,90,19.25,0"]) == 0
    text = capsys.readouterr().out
    assert "10 frames at 10 fps (RosbagReader)" in text
    assert "camera camera_depth: 160x120, fx 142.5 fy 142.5 cx 79.5 cy 59.5" in text and "at [3.0, 0.25, 1.9] m" in text
    assert "camera pose given: CameraPose(x_m=3.0, y_m=0.25, z_m=1.9, yaw_deg=90.0, pitch_deg=19.25" in text
    assert main(["info", str(path), "--topic", "/other/depth", "--info-topic", INFO]) == 0
    assert "camera pose from the floor" in capsys.readouterr().out
    assert main(["info", str(path)]) == 2
    assert "several depth topics, choose one with --topic: /camera/depth/image_raw, /other/depth" in capsys.readouterr().err
    out = tmp_path / "poses.jsonl"
    assert main(["track", str(path), "--topic", TOPIC, "--out", str(out), "--particles", "20", "--layers", "1", "--quiet"]) == 0
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert [line["frame"] for line in lines] == list(range(10))
    np.testing.assert_allclose([line["timestamp_s"] for line in lines], np.arange(10) * 0.1, atol=1e-6)


# ----------------------------------------------------------------------------------- real bags
REAL_BAGS = sorted((Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "tue_people_recognition").glob("*.bag"))


@pytest.mark.skipif(not REAL_BAGS, reason="the real ROS bags of ../shared/data/real are absent (a developer resource)")
@pytest.mark.parametrize("bag", REAL_BAGS, ids=[b.stem for b in REAL_BAGS])
def test_the_real_third_party_bags_read_as_documented(bag):
    """Issue 21, ../shared/data/real/README.md: a Toyota HSR's head camera, one 32FC1 frame in metres with about
    68 % of the pixels unread, its CameraInfo only on the rgb topic; a person about 1.9 m away."""
    with pytest.raises(RosbagError, match=r"no CameraInfo on /hero/head_rgbd_sensor/depth_registered/camera_info .*"
                                          r"pass --info-topic, CameraInfo topics: \['/hero/head_rgbd_sensor/rgb/camera_info'\]"):
        RosbagReader(bag)
    reader = RosbagReader(bag, info_topic="/hero/head_rgbd_sensor/rgb/camera_info",
                          camera_pose=CameraPose(0.0, 0.0, 1.2, 0.0, 10.0, 0.0))
    assert reader.topic == "/hero/head_rgbd_sensor/depth_registered/image" and len(reader) == 1
    k = reader.cameras[0].intrinsics
    assert (k.width, k.height) == (640, 480) and abs(k.fx - 537.03) < 0.01 and abs(k.cy - 227.70) < 0.01
    depth = next(iter(reader)).depth_m[reader.cameras[0].name]
    assert depth.dtype == np.float32 and 0.28 < (depth > 0).mean() < 0.38  # 62-72 % unread
    centre = depth[120:360, 240:400]
    assert 1.6 < np.median(centre[centre > 0]) < 2.1 and not reader.skipped  # the person in the middle


# ----------------------------------------------------------------------------------- hostile bags
@pytest.fixture(scope="module")
def bag_bytes(sequence, tmp_path_factory):
    """A valid ROS 1 bag of the 10 frames (with a fixed camera pose, so the floor plays no part)."""
    return write_bag(tmp_path_factory.mktemp("fuzz") / "ok.bag", sequence).read_bytes()


def _read_all_or_format_error(data: bytes, tmp_path, name: str):
    """Open and iterate a bag of ``data``: the frames read, or the SequenceFormatError raised (anything else propagates)."""
    path = tmp_path / name
    path.write_bytes(data)
    try:
        reader = RosbagReader(path, camera_pose=CameraPose(0.0, 0.0, 1.9, 0.0, 19.0, 0.0))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return [frame.index for frame in reader], reader.skipped
    except SequenceFormatError as exc:
        assert str(exc)
        return exc


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(cut=st.one_of(st.just(1.0), st.floats(0.0, 1.0)),
       flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(1, 255)), max_size=8))
def test_a_truncated_or_corrupted_bag_gives_a_clear_error_or_counted_skips(bag_bytes, tmp_path, cut, flips):
    """Issue 21: never a traceback from inside rosbags or numpy; a frame either read whole, skipped and counted,
    or the bag refused with a message."""
    data = bytearray(bag_bytes[: max(1, int(len(bag_bytes) * cut))] if cut < 1.0 else bag_bytes)
    for where, value in flips:
        data[int(where * (len(data) - 1))] ^= value
    result = _read_all_or_format_error(bytes(data), tmp_path, "fuzz.bag")
    event("refused" if isinstance(result, Exception) else f"read, {min(len(result[1]), 1)}+ skipped")
    if not isinstance(result, Exception):
        frames, skipped = result
        assert sorted(frames + [index for index, _ in skipped]) == list(range(len(frames) + len(skipped)))


_BROKEN = {  # a frame's image message made wrong in one way
    "encoding": lambda m, v: dataclasses.replace(m, encoding=["rgb8", "8UC1", "", "16SC1"][v % 4]),
    "height": lambda m, v: dataclasses.replace(m, height=int(m.height) + 1 + v % 5),
    "width": lambda m, v: dataclasses.replace(m, width=max(0, int(m.width) - 1 - v % 5)),
    "step": lambda m, v: dataclasses.replace(m, step=v % int(m.step)),
    "data": lambda m, v: dataclasses.replace(m, data=m.data[: v % len(m.data)]),
}


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(broken=st.dictionaries(st.integers(0, 9), st.tuples(st.sampled_from(sorted(_BROKEN)), st.integers(0, 10**6)),
                              max_size=10))
def test_frames_of_a_wrong_size_or_pixel_format_are_skipped_and_counted(sequence, tmp_path, monkeypatch, broken):
    """Issue 21: a frame with a wrong encoding, size, step or too little data is skipped and counted, whatever the
    others are; a bag of only such frames is refused with a message (its first frame decides the topic's kind)."""
    import importlib

    module = importlib.import_module(__name__)
    real_image = module._image

    def image(types, header, depth_m, encoding, big_endian=False):
        message = real_image(types, header, depth_m, encoding, big_endian)
        index = next(i for i, stamp in enumerate(STAMPS) if stamp == header.stamp.sec * 10**9 + header.stamp.nanosec)
        kind, value = broken.get(index, (None, 0))
        return _BROKEN[kind](message, value) if kind else message

    STAMPS = [START_NS + round(t * 1e9) for t in sequence.timestamps_s]
    monkeypatch.setattr(module, "_image", image)
    (tmp_path / "broken.bag").unlink(missing_ok=True)  # one tmp_path for all examples
    path = write_bag(tmp_path / "broken.bag", sequence)
    monkeypatch.setattr(module, "_image", real_image)
    result = _read_all_or_format_error(path.read_bytes(), tmp_path, "read.bag")
    if 0 in broken and broken[0][0] == "encoding" or len(broken) == 10:
        assert isinstance(result, SequenceFormatError), result  # no depth topic, or no frame read
        return
    frames, skipped = result
    assert {index for index, _ in skipped} == set(broken) and frames == sorted(set(range(10)) - set(broken))


def test_a_bag_of_a_wrong_pixel_format_is_refused(sequence, tmp_path):
    path = write_bag(tmp_path / "rgb.bag", sequence, bad=0)  # frame 0 rgb8: the topic is no depth topic
    with pytest.raises(RosbagError, match=r"no depth image topic \(encodings 16UC1, mono16, 32FC1\)"):
        RosbagReader(path)


def test_camera_info_keeps_a_rational_lens_and_ignores_an_unknown_model():
    """Issue 21: the 8 coefficients of ``rational_polynomial`` (an Azure Kinect's ROS driver) are kept; a fisheye's are not."""
    from types import SimpleNamespace

    from occlupose.io.rosbag import camera_from_info

    k = [500.0, 0, 320, 0, 500.0, 240, 0, 0, 1]
    rational = (0.5, -0.1, 0.001, -0.002, 0.01, 0.8, -0.05, 0.02)
    info = SimpleNamespace(k=k, d=list(rational), distortion_model="rational_polynomial", width=640, height=480)
    assert camera_from_info(info, "c", "/t").intrinsics.distortion == rational
    fisheye = SimpleNamespace(k=k, d=[0.1, 0.01, 0.0, 0.0], distortion_model="equidistant", width=640, height=480)
    with pytest.warns(UserWarning, match=r"'equidistant' .* is neither Brown-Conrady .* nor rational"):
        assert camera_from_info(fisheye, "c", "/t").intrinsics.distortion == (0.0,) * 5
