"""Azure Kinect / Orbbec MKV recordings (the k4arecorder format): the real pyk4a test recording
(skipped where ../shared/data is absent), MKVs written here with PyAV from the simulated depth of a
walking person (read back to the millimetre, and tracked end to end with `occlupose track`), several
synchronised MKVs as one recording, and hostile files (hypothesis): a clear error or a skipped,
counted frame, never a traceback."""

from __future__ import annotations

import json
import math
import re
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from occlupose.camera import Camera
from occlupose.cli import main
from occlupose.demo import frame_joint_error
from occlupose.errors import DepthImageError, SequenceFormatError
from occlupose.io import SkippedFrameWarning, open_recording
from occlupose.io.depth_png import depth_units_from_metres
from occlupose.io.k4a import _calibration_document
from occlupose.io.mkv import (CAMERAS_TOML_EXAMPLE, DEPTH_MODES, DepthMode, MkvError, MkvReader, MkvRigReader,
                              intrinsics_from_k4a, is_mkv, is_mkv_rig, k4a_from_intrinsics, write_mkv)
from occlupose.io.placement import CameraPose

av = pytest.importorskip("av")

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "pyk4a" / "recording.mkv"
needs_real = pytest.mark.skipif(not REAL.is_file(), reason=f"Azure Kinect recording not found at {REAL} "
                                                          "(../shared/data is a developer resource)")
#: The depth camera's normalised parameters in pyk4a's test recording (its calibration.json; also in pyk4a's
#: tests/assets/calibration.json): cx cy fx fy k1-k6 codx cody p2 p1.
REAL_DEPTH = (0.5129697918891907, 0.5169235467910767, 0.4927808940410614, 0.49290284514427185, 0.5479397773742676,
              -0.020971370860934258, -0.002652231603860855, 0.8896790742874146, 0.08613020926713943,
              -0.013910384848713875, 0, 0, -7.210415787994862e-05, 2.0557534298859537e-05)
REAL_COLOUR = (0.49984714388847351, 0.50661760568618774, 0.47796511650085449, 0.63742393255233765, 0.33012130856513977,
               -2.4893965721130371, 1.453670859336853, 0.20891207456588745, -2.302915096282959, 1.3751275539398193,
               0, 0, -0.00012944525224156678, -0.00016178244550246745)
BINNED = DEPTH_MODES["NFOV_2X2BINNED"]
FPS = 15.0
#: The simulated camera (the demo's): at 3.0, 0.25, 1.9 m looking at (3.0, 3.4, 0.8): yaw 90, pitch atan(1.1 / 3.15).
POSITION, LOOK_AT = (3.0, 0.25, 1.9), (3.0, 3.4, 0.8)
POSE = CameraPose(*POSITION, 90.0, math.degrees(math.atan2(1.1, 3.15)), 0.0)


# ----------------------------------------------------------------------------------- the real recording
@needs_real
def test_the_real_recording_has_its_depth_frame_intrinsics_and_times():
    reader = open_recording(REAL, camera_pose=POSE)
    assert isinstance(reader, MkvReader) and len(reader) == 1 and reader.groundtruth() is None
    assert reader.device.serial == "001514394512" and reader.device.depth_mode == "NFOV_UNBINNED"
    assert reader.device.start_offset_ns == 336_277_000 and reader.device.sync_mode == "STANDALONE"
    (camera,) = reader.cameras
    k = camera.intrinsics
    assert camera.name == "recording" and k.shape == (576, 640) and camera.depth_scale == 0.001
    # what the Sensor SDK reports for this mode: normalised x 1024, minus the crop (192, 180) and half a pixel
    np.testing.assert_allclose((k.fx, k.fy, k.cx, k.cy), (504.6076, 504.7325, 332.7811, 348.8297), atol=1e-3)
    assert k.distortion == tuple(REAL_DEPTH[i] for i in (4, 5, 13, 12, 6, 7, 8, 9))  # OpenCV's order: p1 is the last
    assert reader.info.fps == pytest.approx(5.0) and list(reader.timestamps_s) == [0.0]  # k4arecorder's 200 ms frame
    np.testing.assert_allclose(camera.T_world_camera, POSE.T_world_camera(), atol=1e-12)
    (frame,) = list(reader)
    depth = frame.depth_m["recording"]
    assert depth.dtype == np.float32 and depth.shape == (576, 640) and reader.skipped == []
    assert 0.6 < (depth > 0).mean() < 0.95 and depth.max() < 4.0 and 1.0 < np.median(depth[depth > 0]) < 2.5  # a room
    np.testing.assert_array_equal(reader.frame(0).depth_m["recording"], depth)
    uv = np.array([[10.0, 10.0], [320.0, 288.0], [630.0, 570.0]])
    np.testing.assert_allclose(camera.project(camera.backproject(uv, np.full(3, 2.0)))[0], uv, atol=1e-6)
    reader.close()


@needs_real
def test_the_real_recording_sees_no_floor_and_says_so(tmp_path, capsys):
    """Issue 21: a mug on a desk before a wall, 0.2-2.1 m away: no floor in view. Without --camera-pose the
    pose is unknown (not a fitted guess), `info` says so, and `track` stops with exit status 2."""
    from occlupose.cli import main

    with pytest.warns(UserWarning, match="no floor in view"):
        reader = open_recording(REAL)
    assert not reader.placement.known
    assert main(["info", str(REAL)]) == 0
    out = capsys.readouterr().out
    assert "at an unknown place" in out and "camera pose unknown: no floor in view" in out
    assert "device: serial 001514394512, depth mode NFOV_UNBINNED, sync STANDALONE" in out
    assert main(["track", str(REAL), "--out", str(tmp_path / "poses.jsonl"), "--quiet"]) == 2
    assert "tracking needs the camera's pose, and it is unknown" in capsys.readouterr().err
    # nor is a pose nobody knows stored in a sequence folder; with one given, it is
    assert main(["record", f"replay:{REAL}", str(tmp_path / "rec")]) == 2
    assert "recording needs the camera's pose, and it is unknown" in capsys.readouterr().err
    assert main(["record", f"replay:{REAL}", str(tmp_path / "rec"), "--camera-pose", "0,0,1.2,0,30,0"]) == 0
    np.testing.assert_allclose(open_recording(tmp_path / "rec").cameras[0].T_world_camera,
                               CameraPose(0, 0, 1.2, 0, 30, 0).T_world_camera(), atol=1e-6)


@needs_real
def test_the_real_calibration_is_the_one_pyk4a_tests():
    with av.open(str(REAL)) as container:
        document = json.loads(container.streams.attachments[0].data)
    depth, colour = document["CalibrationInformation"]["Cameras"]
    assert depth["Intrinsics"]["ModelParameters"] == list(REAL_DEPTH)
    assert colour["Intrinsics"]["ModelParameters"] == list(REAL_COLOUR)


def test_the_sdk_conversion_reproduces_pyk4a_unprojection_expectations():
    """pyk4a's tests/unit/test_calibration.py (the SDK's numbers, for this device): colour pixel (250, 300)
    at 250 mm in 720P is (-154.5366, -26.1217, 250) mm. 720P is the 4:3 sensor calibration binned to
    1280x960 and cropped by 120 rows (the SDK's colour mode table): the same conversion and lens model."""
    camera = Camera("colour", intrinsics_from_k4a(REAL_COLOUR, DepthMode("720P", (1280, 960), (0, 120), (1280, 720))))
    point = camera.backproject(np.array([250.0, 300.0]), np.array(250.0))
    np.testing.assert_allclose(point, [-154.5365753173828, -26.12171173095703, 250.0], atol=1e-4)
    np.testing.assert_allclose(camera.project(point)[0], [250.0, 300.0], atol=1e-6)


@pytest.mark.parametrize("mode", list(DEPTH_MODES.values()), ids=list(DEPTH_MODES))
def test_every_depth_mode_crops_and_scales_the_sensor_calibration(mode):
    k = intrinsics_from_k4a(REAL_DEPTH, mode)
    scale = mode.binned[0] / 1024
    assert (k.width, k.height) == mode.size and k.fx == pytest.approx(504.6076 * scale, abs=1e-3)
    assert k.cx == pytest.approx(0.5129697918891907 * mode.binned[0] - mode.crop[0] - 0.5)
    assert k.cy == pytest.approx(0.5169235467910767 * mode.binned[1] - mode.crop[1] - 0.5)
    np.testing.assert_allclose(k4a_from_intrinsics(k, mode), REAL_DEPTH, rtol=0, atol=1e-12)
    assert np.isfinite(Camera("c", k).ray_map).all()  # the wide modes too: a fisheye beyond OpenCV's fixed point


# ----------------------------------------------------------------------------------- written MKVs
def _scene(cameras, seconds):
    from occlupose.sim.scenario import parse_scenario
    from occlupose.sim.simulate import Simulation

    k = intrinsics_from_k4a(REAL_DEPTH[:4] + (0.0,) * 10, BINNED)  # the device's pinhole (the simulator has no lens)
    specs = [{"name": name, "sensor": "azure_kinect_nfov_unbinned", "position_m": list(eye), "look_at_m": list(at),
              "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": k.width, "height": k.height}
             for name, eye, at in cameras]
    return Simulation(parse_scenario({
        "name": "walk", "duration_s": seconds, "fps": FPS, "seed": 5, "room": {"size_m": [6.0, 5.0, 2.8]},
        "cameras": specs,
        "people": [{"id": 1, "segments": [{"motion": "walk", "position_m": [1.8, 3.0],
                                           "params": {"path_m": [[0, 0], [2.4, 0]], "speed_m_s": 1.0}}]}]}))


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    """3 s at 15 fps of a person walking 2.4 m across the room, 320x288 (NFOV binned), as an MKV with an IR track."""
    sim = _scene([("azure", POSITION, LOOK_AT)], 3.0)
    frames = [sim.render_frame(f).depth_m["azure"] for f in range(sim.scenario.n_frames)]
    path = write_mkv(tmp_path_factory.mktemp("mkv") / "walk.mkv", frames, sim.cameras[0].intrinsics, FPS, with_ir=True)
    return sim, frames, path


def _millimetres(depth_m):
    return depth_units_from_metres(depth_m, 0.001).astype(np.float32) * np.float32(0.001)


def test_a_written_mkv_reads_back_to_the_millimetre(walk):
    sim, frames, path = walk
    reader = MkvReader(path, camera_pose=POSE)
    assert is_mkv(path) and len(reader) == 45 and reader.device.depth_mode == "NFOV_2X2BINNED"
    (camera,) = reader.cameras
    assert camera.name == "walk" and not camera.intrinsics.has_distortion
    k, true = camera.intrinsics, sim.cameras[0].intrinsics
    np.testing.assert_allclose([k.fx, k.fy, k.cx, k.cy], [true.fx, true.fy, true.cx, true.cy], rtol=0, atol=1e-9)
    np.testing.assert_allclose(camera.T_world_camera, sim.cameras[0].T_world_camera, atol=1e-9)  # POSE is the camera's
    np.testing.assert_allclose(reader.timestamps_s, np.arange(45) / FPS, atol=5e-4)  # FFmpeg writes millisecond ticks
    assert reader.info.fps == pytest.approx(FPS, rel=1e-3)
    read = list(reader)
    assert [f.index for f in read] == list(range(45)) and reader.skipped == []
    for frame, depth in zip(read, frames):  # the DEPTH track, not the IR track before it (half the values)
        np.testing.assert_array_equal(frame.depth_m["walk"], _millimetres(depth))
    for index in (30, 3, 4, 44, 0, 1):  # seeking, and reading on after the frame before
        np.testing.assert_array_equal(reader.frame(index).depth_m["walk"], read[index].depth_m["walk"])
    with pytest.raises(IndexError, match=r"Expected a frame index in 0..44, got 45"):
        reader.frame(45)
    reader.close()


def test_occlupose_track_follows_the_person_in_an_mkv(walk, tmp_path, capsys):
    sim, _, path = walk
    pose = f"{POSE.x_m},{POSE.y_m},{POSE.z_m},{POSE.yaw_deg},{POSE.pitch_deg},{POSE.roll_deg}"
    assert main(["info", str(path), "--camera-pose", pose]) == 0
    text = capsys.readouterr().out
    assert re.search(r"45 frames at 15(\.00\d*)? fps \(MkvReader\)", text), text  # millisecond ticks: 15.0017
    assert "camera walk: 320x288, fx 252.304 fy 252.366" in text
    out = tmp_path / "poses.jsonl"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["track", str(path), "--camera-pose", pose, "--out", str(out), "--quiet"]) == 0
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert [line["frame"] for line in lines] == list(range(45))
    truth = sim.positions[:, 0, :15]
    errors = np.array([frame_joint_error([p["joints"] for p in line["people"]], truth[line["frame"]])
                       for line in lines])
    last_second = errors[30:]
    assert np.isfinite(errors).sum() >= 25 and np.isfinite(last_second).all()  # found within 2 s, then kept
    assert np.nanmean(last_second) < 0.2  # a pose that only sits on the person's blob is 30 cm off and more


def test_an_mkv_of_a_rational_lens_can_be_tracked(walk, tmp_path):
    """A real device's calibration.json has the rational model (k4-k6): tracking must take it."""
    from occlupose.pipeline import grid_box_from_depth
    from occlupose.tracker import Tracker, TrackerConfig

    path = write_mkv(tmp_path / "lens.mkv", walk[1][:3], intrinsics_from_k4a(REAL_DEPTH, BINNED), FPS)
    reader = MkvReader(path, camera_pose=POSE)
    assert reader.cameras[0].intrinsics.is_rational
    box = grid_box_from_depth(reader.cameras, reader.frame(0).depth_m)
    tracker = Tracker(reader.cameras, box, TrackerConfig(n_particles=20, n_layers=1), seed=0, fps=reader.info.fps)
    steps = [tracker.step(frame.depth_m, frame.index, frame.timestamp_s) for frame in reader]
    assert len(steps) == 3 and not reader.skipped
    k = reader.cameras[0].intrinsics.distortion  # the grid projects with the lens's k4-k6, not a pinhole's
    np.testing.assert_array_equal(tracker.segmenter.grid._cams[0, 21:24], k[5:8])
    assert np.any(tracker.segmenter.grid._cams[0, 21:24] != 0)


def test_gray16le_of_another_codec_reads_the_same(walk, tmp_path):
    """FFV1 (lossless) codes a frame from the frames before it: seeking must decode from the key frame on."""
    _, frames, _ = walk
    units = [depth_units_from_metres(d, 0.001) for d in frames[:20]]
    path = _write(tmp_path / "ffv1.mkv", units, "ffv1", "gray16le")
    reader = MkvReader(path, camera_pose=POSE)
    read = list(reader)
    assert len(read) == 20 and reader.skipped == []
    for index in (17, 5, 6, 0, 19):
        np.testing.assert_array_equal(reader.frame(index).depth_m["ffv1"], units[index] * np.float32(0.001))
        np.testing.assert_array_equal(read[index].depth_m["ffv1"], units[index] * np.float32(0.001))


def _write(path, units, codec="ffv1", pix_fmt="gray16le", title="DEPTH", tags=None, calibration=True, size=(320, 288)):
    """An MKV of one video track through PyAV's encoders (any codec and pixel format k4arecorder would not write)."""
    with av.open(str(path), "w", format="matroska") as container:
        stream = container.add_stream(codec, rate=15)
        stream.width, stream.height, stream.pix_fmt = *size, pix_fmt
        stream.metadata.update({"title": title, **(tags or {})})
        if calibration is True:
            calibration = _calibration_document(intrinsics_from_k4a(REAL_DEPTH, BINNED), BINNED, "0")
        if calibration is not None:
            container.add_attachment("calibration.json", "application/octet-stream", calibration)
        for index, image in enumerate(units):
            if pix_fmt == "gray16le":
                frame = av.VideoFrame.from_ndarray(image, format=pix_fmt)
            else:
                black = np.zeros((size[1], size[0], 3), np.uint8)
                frame = av.VideoFrame.from_ndarray(black, format="rgb24").reformat(format=pix_fmt)
            frame.pts = index
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path


_BLANK = [np.zeros((288, 320), np.uint16)] * 2


def _document(**changes):
    document = json.loads(_calibration_document(intrinsics_from_k4a(REAL_DEPTH, BINNED), BINNED, "0"))
    camera = document["CalibrationInformation"]["Cameras"][0]
    for key, value in changes.items():
        target = camera["Intrinsics"] if key in ("ModelType", "ModelParameters") else camera
        target[key] = value
    return json.dumps(document).encode()


@pytest.mark.parametrize("kind, match", [
    (dict(calibration=None), r"no calibration.json attachment .*the depth camera's intrinsics are unknown"),
    (dict(pix_fmt="yuv420p"),
     r"expected depth pixels of 16-bit millimetres \(gray16be, gray16le\), got yuv420p \(ffv1\)"),
    (dict(title="COLOR", pix_fmt="gray"),
     r"no depth track \(expected one video track titled DEPTH .*: COLOR \(ffv1\)"),
    (dict(tags={"K4A_DEPTH_MODE": "PASSIVE_IR"}), r"depth mode PASSIVE_IR records no depth"),
    (dict(tags={"K4A_DEPTH_MODE": "NFOV_UNBINNED"}),
     r"depth mode NFOV_UNBINNED has 640x576 pixels, the depth track 320x288"),
    (dict(tags={"K4A_DEPTH_MODE": "FAST"}), r"expected K4A_DEPTH_MODE among NFOV_2X2BINNED, .*got 'FAST'"),
    (dict(size=(320, 240)), r"a depth track of 320x240 pixels is none of the depth modes"),
    (dict(calibration=b"{not json"), r"calibration.json is not valid JSON"),
    (dict(calibration=b'{"CalibrationInformation": {}}'), r"expected CalibrationInformation.Cameras, it is missing"),
    (dict(calibration=_document(Location="CALIBRATION_CameraLocationPV0")),
     r"expected one camera with Location .*D0, got 0"),
    (dict(calibration=_document(SensorWidth=512)), r"expected a 1024x1024 depth sensor .*got 512x1024"),
    (dict(calibration=_document(ModelType="CALIBRATION_LensDistortionModelTheta")),
     r"got 'CALIBRATION_LensDistortionModelTheta'"),
    (dict(calibration=_document(ModelParameters=[0.5, 0.5])), r"expected at least 14 finite ModelParameters"),
    (dict(calibration=_document(ModelParameters=[0.5, 0.5, -0.5, 0.5] + [0] * 10)),
     r"calibration.json: Expected fx > 0"),
])
def test_a_file_that_is_not_a_depth_recording_says_what_is_wrong(tmp_path, kind, match):
    path = _write(tmp_path / "bad.mkv", _BLANK, **kind)
    with pytest.raises(MkvError, match=match) as caught:
        MkvReader(path, camera_pose=POSE)
    assert str(caught.value).startswith(str(path))


def test_a_rational_6kt_lens_is_read_with_a_warning(tmp_path):
    early = _document(ModelType="CALIBRATION_LensDistortionModelRational6KT")
    path = _write(tmp_path / "early.mkv", _BLANK, calibration=early)
    with pytest.warns(UserWarning, match=r"Rational6KT .* the centre is ignored"):
        reader = MkvReader(path, camera_pose=POSE)
    assert reader.cameras[0].intrinsics == intrinsics_from_k4a(REAL_DEPTH, BINNED)


def test_not_an_mkv_and_missing_pyav_give_one_line_errors(walk, tmp_path, monkeypatch):
    (tmp_path / "junk.mkv").write_bytes(b"not a matroska file at all")
    with pytest.raises(MkvError, match=r"junk.mkv: cannot be read as a Matroska file"):
        MkvReader(tmp_path / "junk.mkv")
    with pytest.raises(MkvError, match=r"expected an existing .mkv file"):
        MkvReader(tmp_path / "absent.mkv")
    with pytest.raises(SequenceFormatError, match=r"Expected a ROS bag with --topic or --info-topic; .* is not one"):
        open_recording(walk[2], topic="/depth")
    monkeypatch.setitem(sys.modules, "av", None)  # the import fails as if PyAV were not installed
    with pytest.raises(MkvError, match=r"^reading MKV recordings needs PyAV: pip install 'occlupose\[mkv\]'$"):
        MkvReader(walk[2])


def _write_raw(path, images, size=(320, 288)):
    """Raw big-endian depth packets as k4arecorder writes them (``images``: bytes each, of any length)."""
    from fractions import Fraction

    from occlupose.io.k4a import _mark_gray16be

    tick = Fraction(1, 1_000_000)
    with av.open(str(path), "w", format="matroska", options={"allow_raw_vfw": "1"}) as container:
        stream = container.add_stream("rawvideo", rate=15)
        stream.width, stream.height, stream.pix_fmt, stream.time_base = *size, "gray16be", tick
        stream.metadata.update({"title": "DEPTH", "K4A_DEPTH_MODE": "NFOV_2X2BINNED"})
        container.add_attachment("calibration.json", "application/octet-stream",
                                 _calibration_document(intrinsics_from_k4a(REAL_DEPTH, BINNED), BINNED, "0"))
        for index, data in enumerate(images):
            packet = av.Packet(data)
            packet.stream, packet.time_base, packet.pts = stream, tick, round(index * 1e6 / 15)
            container.mux(packet)
    _mark_gray16be(path, size)
    return path


def test_a_bad_frame_is_skipped_and_counted_or_raises_when_strict(walk, tmp_path):
    units = [depth_units_from_metres(d, 0.001).astype(">u2").tobytes() for d in walk[1][:8]]
    units[4] = units[4][: len(units[4]) // 2]
    path = _write_raw(tmp_path / "short.mkv", units)
    reader = MkvReader(path, camera_pose=POSE)
    assert len(reader) == 8
    with pytest.warns(SkippedFrameWarning, match="skipping frame 4"):
        indices = [frame.index for frame in reader]
    assert indices == [0, 1, 2, 3, 5, 6, 7] and [i for i, _ in reader.skipped] == [4]
    assert reader.skipped[0][1] == (f"{path}: depth frame 4: expected 320x288 16-bit pixels (184320 bytes), "
                                    "got 92160 bytes")
    with pytest.raises(DepthImageError, match="depth frame 4: expected 320x288"):
        reader.frame(4)
    np.testing.assert_array_equal(reader.frame(5).depth_m["short"], _millimetres(walk[1][5]))
    with pytest.raises(DepthImageError, match="depth frame 4"):
        list(MkvReader(path, camera_pose=POSE, strict=True))


def test_an_mkv_of_bad_frames_only_is_an_error_not_a_run_of_zero_frames(walk, tmp_path):
    """Issue 21: every depth packet short: no frame can be decoded, and opening refuses the file with a message
    (a pass over frames that are all bad, once opened, raises too: DepthRecording._check_some_read)."""
    units = [depth_units_from_metres(d, 0.001).astype(">u2").tobytes()[:1000] for d in walk[1][:6]]
    with pytest.raises(MkvError, match="none of the first depth frames could be decoded"):
        MkvReader(_write_raw(tmp_path / "bad.mkv", units), camera_pose=POSE)


def test_a_truncated_file_reads_the_frames_before_the_cut(walk, tmp_path):
    data = walk[2].read_bytes()
    path = tmp_path / "cut.mkv"
    path.write_bytes(data[: int(0.6 * len(data))])  # 45 frames of two tracks: the cut is in frame 26 or 27
    reader = MkvReader(path, camera_pose=POSE)
    read = list(reader)
    assert 24 <= len(reader) <= 28 and len(read) == len(reader) and reader.skipped == []
    for frame in read:
        np.testing.assert_array_equal(frame.depth_m["cut"], _millimetres(walk[1][frame.index]))


# ----------------------------------------------------------------------------------- several MKVs
SIDE = ("side", (5.75, 3.2, 1.9), (2.5, 3.2, 0.6))
OFFSET_NS = 2_000_000_000  # the master's K4A_START_OFFSET_NS
DELAY_NS = 160_000  # the subordinate's capture delay


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """1 s at 15 fps seen by two synchronised cameras: the subordinate's recording starts 2 frames before
    the master's and ends 5 frames before it (14 frames against 15): 12 frames have both."""
    sim = _scene([("front", POSITION, LOOK_AT), SIDE], 1.0)
    rendered = [sim.render_frame(f).depth_m for f in range(15)]
    folder = tmp_path_factory.mktemp("rig")
    write_mkv(folder / "master.mkv", [r["front"] for r in rendered], sim.cameras[0].intrinsics, FPS,
              start_offset_ns=OFFSET_NS, sync_mode="MASTER", serial="000000000001")
    side = [rendered[max(j - 2, 0)]["side"] for j in range(14)]  # its frame j is the master's j - 2
    write_mkv(folder / "subordinate.mkv", side, sim.cameras[1].intrinsics, FPS, sync_mode="SUBORDINATE",
              start_offset_ns=OFFSET_NS - round(2e9 / FPS) + DELAY_NS, subordinate_delay_ns=DELAY_NS,
              serial="000000000002")
    side_T = [[round(v, 12) for v in row] for row in sim.cameras[1].T_world_camera.tolist()]
    (folder / "cameras.toml").write_text(
        f'[[cameras]]\nname = "side"\nfile = "subordinate.mkv"\nT_world_camera = {side_T}\n\n'
        f'[[cameras]]\nname = "front"\nfile = "master.mkv"\n'
        f"pose = [{POSE.x_m}, {POSE.y_m}, {POSE.z_m}, {POSE.yaw_deg}, {POSE.pitch_deg}, {POSE.roll_deg}]\n")
    return sim, rendered, folder


def test_synchronised_mkvs_open_as_one_recording_with_matched_frames(rig):
    sim, rendered, folder = rig
    assert is_mkv_rig(folder) and not is_mkv_rig(folder / "master.mkv")
    left_out = r"3 of the 15 frames of front left out, without a frame within 33.3 ms from side \(3\)"
    with pytest.warns(SkippedFrameWarning, match=left_out):
        reader = open_recording(folder)
    assert isinstance(reader, MkvRigReader) and len(reader) == 12 and reader.unmatched == {"side": 3}
    assert [c.name for c in reader.cameras] == ["side", "front"] and reader.devices["front"].sync_mode == "MASTER"
    for camera, true in zip(reader.cameras, sim.cameras[::-1]):
        np.testing.assert_allclose(camera.T_world_camera, true.T_world_camera, atol=1e-9)
    np.testing.assert_allclose(reader.timestamps_s, np.arange(12) / FPS, atol=5e-4)  # the master's times
    assert reader.info.fps == pytest.approx(FPS, rel=2e-3)
    read = list(reader)
    assert [f.index for f in read] == list(range(12)) and reader.skipped == []
    for frame in read:  # master frame k with subordinate frame k + 2
        for name in ("front", "side"):
            np.testing.assert_array_equal(frame.depth_m[name], _millimetres(rendered[frame.index][name]))
    for index in (9, 2, 3):
        for name in ("front", "side"):
            np.testing.assert_array_equal(reader.frame(index).depth_m[name], read[index].depth_m[name])
    refused = r"with --camera-pose; .* is neither \(the poses of its cameras are in its cameras.toml\)"
    with pytest.raises(SequenceFormatError, match=refused):
        open_recording(folder, camera_pose=POSE)
    reader.close()


def _rig_toml(folder, text):
    (folder / "cameras.toml").write_text(text)
    return folder


@pytest.mark.parametrize("text, match", [
    ('[[cameras]]\nname = "a"\nfile = "absent.mkv"\npose = [0, 0, 1, 0, 0, 0]\n',
     r"camera 'a': its file .*absent.mkv does not exist"),
    ('[[cameras]]\nname = "a"\nfile = "M"\n',
     r"camera 'a': expected its world pose, as 'pose' = \[x, y, z, yaw, pitch, roll\]"),
    ('[[cameras]]\nname = "a"\nfile = "M"\npose = [0, 0, 1, 0, 0, 0]\nT_world_camera = []\n', r"exactly one of them"),
    ('[[cameras]]\nname = "a"\nfile = "M"\npose = [0, 0, 1, 0, 0, 0]\n[[cameras]]\nname = "a"\nfile = "S"\n'
     'pose = [0, 0, 1, 0, 0, 0]\n', r"expected distinct camera names, got a more than once"),
    ('[[cameras]]\nname = "a"\nfile = "M"\npose = [0, 0, 1, 0, 0, 0]\n[[cameras]]\nname = "b"\nfile = "M"\n'
     'pose = [0, 0, 1, 0, 0, 0]\n', r"expected distinct files, got .*master.mkv more than once"),
    ('[[cameras]]\nname = "a"\nfile = "M"\nposee = [0, 0, 1, 0, 0, 0]\n', r"unknown key\(s\) posee"),
    ('[[cameras]]\nname = "a"\nfile = "M"\npose = [0, 0, 1]\n', r"camera 'a': Expected 'pose' as 6 numbers"),
    ('[[cameras]]\nname = "a"\nfile = "M"\nT_world_camera = [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]'
     '\n',
     r"camera 'a': Expected the upper-left 3x3 block of T_world_camera to be a rotation matrix"),
    ('[[cameras]]\nname = "a/b"\nfile = "M"\npose = [0, 0, 1, 0, 0, 0]\n',
     r"Expected a camera name usable as a folder name"),
    ('[[cameras]]\nname = "a"\nfile = "notes.txt"\npose = [0, 0, 1, 0, 0, 0]\n', r"expected 'file' an .mkv file name"),
    ('cameras = 3\n', r"expected \[\[cameras\]\] tables"),
    ('[[cameras]\n', r"not valid TOML"),
])
def test_a_bad_cameras_toml_says_what_is_wrong(rig, tmp_path, text, match):
    folder = rig[2]
    text = text.replace('"M"', f'"{folder / "master.mkv"}"').replace('"S"', f'"{folder / "subordinate.mkv"}"')
    with pytest.raises(MkvError, match=match) as caught:
        MkvRigReader(_rig_toml(tmp_path, text))
    assert str(caught.value).startswith(str(tmp_path / "cameras.toml"))


def test_two_masters_or_files_that_never_overlap_are_refused(rig, tmp_path):
    sim, rendered, folder = rig
    (tmp_path / "copy.mkv").write_bytes((folder / "master.mkv").read_bytes())
    entry = '[[cameras]]\nname = "{}"\nfile = "{}"\npose = [0, 0, 1, 0, 0, 0]\n'
    _rig_toml(tmp_path, entry.format("a", folder / "master.mkv") + entry.format("b", "copy.mkv"))
    with pytest.raises(MkvError, match=r"expected one master, got a, b \(K4A_WIRED_SYNC_MODE MASTER\)"):
        MkvRigReader(tmp_path)
    write_mkv(tmp_path / "later.mkv", [r["side"] for r in rendered[:3]], sim.cameras[1].intrinsics, FPS,
              start_offset_ns=OFFSET_NS + 10**10)
    _rig_toml(tmp_path, entry.format("a", folder / "master.mkv") + entry.format("b", "later.mkv"))
    with pytest.raises(MkvError, match=r"no frame of a has a frame of every other camera within half a frame period"):
        MkvRigReader(tmp_path)


def test_the_documented_cameras_toml_example_is_valid(rig, tmp_path):
    for name in ("master.mkv", "subordinate.mkv"):
        (tmp_path / name).write_bytes((rig[2] / name).read_bytes())
    from occlupose.io.mkv import read_cameras_toml

    (tmp_path / "cameras.toml").write_text(CAMERAS_TOML_EXAMPLE)
    master, side = read_cameras_toml(tmp_path)
    np.testing.assert_allclose(master.T_world_camera, POSE.T_world_camera(), atol=1e-3)
    assert side.file == tmp_path / "subordinate.mkv" and side.T_world_camera[2, 3] == 1.9


# ----------------------------------------------------------------------------------- hostile files (hypothesis)
FUZZ = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def variants(tmp_path_factory):
    """Small files to cut and mutate: k4arecorder's raw depth, without its calibration, FFV1 gray16le, and two
    wrong pixel formats."""
    folder = tmp_path_factory.mktemp("fuzz")
    rng = np.random.default_rng(3)
    units = [rng.integers(0, 4000, (288, 320)).astype(np.uint16) for _ in range(3)]
    k = intrinsics_from_k4a(REAL_DEPTH, BINNED)
    return [write_mkv(folder / "raw.mkv", [u * 0.001 for u in units], k, FPS, with_ir=True).read_bytes(),
            write_mkv(folder / "bare.mkv", [u * 0.001 for u in units], k, FPS, calibration=False).read_bytes(),
            _write(folder / "ffv1.mkv", units).read_bytes(),
            _write(folder / "yuv.mkv", units, pix_fmt="yuv420p").read_bytes(),
            _write(folder / "gray8.mkv", units, pix_fmt="gray").read_bytes()], folder


def _read_or_error(data: bytes, folder: Path, index: int):
    """Open ``data`` as an MKV, read every frame and frame ``index``: the reader, or the error it raised.
    Anything but SequenceFormatError propagates (a test failure)."""
    path = folder / "case.mkv"
    path.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            reader = MkvReader(path, camera_pose=POSE)
        except SequenceFormatError as exc:
            assert str(exc).startswith(str(path)), str(exc)  # the message names the file
            return exc
        try:
            read = list(reader)
            assert len(read) + len(reader.skipped) == len(reader)  # every frame read, or skipped and counted
            assert all(str(path) in message for _, message in reader.skipped)
            try:
                reader.frame(index % len(reader))
            except SequenceFormatError as exc:
                assert str(path) in str(exc)
        finally:
            reader.close()
    return reader


@FUZZ
@given(variant=st.integers(0, 4), cut=st.one_of(st.none(), st.floats(0.0, 1.0)),
       edits=st.lists(st.tuples(st.floats(0.0, 1.0), st.booleans(), st.integers(0, 255)), max_size=4),
       index=st.integers(0, 10))
def test_cut_and_mutated_mkvs_give_a_clear_error_or_frames_skipped_and_counted(variants, variant, cut, edits, index):
    files, folder = variants
    data = bytearray(files[variant])
    for where, in_header, value in edits:  # the track headers, tags and calibration are in the first 5 kB
        data[min(int(where * (5000 if in_header else len(data))), len(data) - 1)] = value
    result = _read_or_error(bytes(data if cut is None else data[: max(1, int(cut * len(data)))]), folder, index)
    event(f"{len(result)} frames, {len(result.skipped)} skipped" if isinstance(result, MkvReader)
          else str(result).split(": ", 1)[1][:40])
    if not edits and cut is None:  # the whole file: what it is
        assert isinstance(result, MkvReader) == (variant in (0, 2)), str(result)


@FUZZ
@given(data=st.binary(max_size=2000), with_header=st.booleans())
def test_random_bytes_as_mkv_give_only_mkv_error(variants, data, with_header):
    files, folder = variants
    result = _read_or_error(files[0][:200] + data if with_header else data, folder, 0)
    assert isinstance(result, SequenceFormatError)


def test_the_fuzzed_variants_are_what_they_say(variants):
    files, folder = variants
    outcomes = [_read_or_error(data, folder, 0) for data in files]
    assert isinstance(outcomes[0], MkvReader) and len(outcomes[0]) == 3 and isinstance(outcomes[2], MkvReader)
    assert "no calibration.json attachment" in str(outcomes[1])
    assert "got yuv420p" in str(outcomes[3]) and "got gray (ffv1)" in str(outcomes[4])
