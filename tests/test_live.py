"""Live sources and the frame-dropping loop (issue 6): the bounded queue, a replayed recording fed
to a deliberately slow consumer (frames dropped, the queue within its bound, latency reported, no
deadlock), `occlupose record` and `occlupose track --live replay:...`, and the RealSense conversions
on fake pyrealsense2 objects (the library cannot load on this machine)."""

from __future__ import annotations

import json
import math
import sys
import threading
import types

import numpy as np
import pytest

from occlupose.cli import main
from occlupose.io import open_recording
from occlupose.io.realsense import (NO_DEVICE, RealSenseError, RealSenseSource, camera_from_intrinsics,
                                    depth_from_depth_frame, frame_from_depth_frame)
from occlupose.io.rosbag import CameraPose
from occlupose.live import (BoundedFrameQueue, LiveConfig, LiveError, LiveLoop, ReplaySource, open_live_source,
                            record)

FAST = 50.0  # replay speed: the 1 s recording plays in 20 ms
TIMEOUT_S = 30.0  # every loop below must end well within this (a deadlock fails the test instead of hanging)


@pytest.fixture(scope="module")
def sequence_dir(small_demo_dir):
    """The demo scene's first second at 10 fps through a 160 x 120 camera (10 frames; tests/conftest.py)."""
    return small_demo_dir


def _within(function, timeout_s=TIMEOUT_S):
    """Run ``function()`` in a thread; fail if it has not returned after ``timeout_s``."""
    result, error = [], []

    def target():
        try:
            result.append(function())
        except BaseException as exc:
            error.append(exc)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(timeout_s)
    assert not thread.is_alive(), f"did not return within {timeout_s} s (deadlock?)"
    if error:
        raise error[0]
    return result[0]


class _Tracked(ReplaySource):
    """A fast replay that waits for its first frame to be taken before sending the others, says when
    its last frame has been captured, and remembers being closed."""

    def __init__(self, path):
        super().__init__(path, speed=FAST)
        self.taken, self.exhausted, self.closed = threading.Event(), threading.Event(), False

    def frames(self):
        for frame in super().frames():
            yield frame
            assert self.taken.wait(TIMEOUT_S)
        self.exhausted.set()

    def close(self):
        self.closed = True
        super().close()


# ----------------------------------------------------------------------------------- the queue
def test_the_queue_drops_the_oldest_and_never_grows_past_its_size():
    queue = BoundedFrameQueue(2)
    assert [queue.put(i) for i in range(5)] == [False, False, True, True, True]
    assert len(queue) == 2 and queue.high_water == 2
    assert queue.get(1.0) == 3 and queue.get(1.0) == 4
    with pytest.raises(TimeoutError, match="no frame for 0.01 s"):
        queue.get(0.01)
    queue.put(5)
    queue.close()
    assert queue.get(1.0) == 5 and queue.get(1.0) is None  # what was queued, then the end
    for size in (0, 65, 1.5, True):
        with pytest.raises(ValueError, match=r"Expected a queue size in 1\.\.64 frames, got"):
            BoundedFrameQueue(size)
    with pytest.raises(ValueError, match="Expected max_seconds > 0 seconds, got -1"):
        LiveConfig(max_seconds=-1)


# ----------------------------------------------------------------------------------- the loop
@pytest.mark.parametrize("queue_size", [1, 2])
def test_a_slow_consumer_gets_the_latest_frames_and_the_rest_are_dropped(sequence_dir, queue_size):
    """The consumer holds its first frame until the source has sent all ten: of the frames captured
    meanwhile, only the last ``queue_size`` wait for it."""
    source = _Tracked(sequence_dir)
    seen = []

    def slow(frame):
        if not seen:
            source.taken.set()
            assert source.exhausted.wait(TIMEOUT_S)
        seen.append(frame.index)
        return frame.index * 10

    def run():
        with LiveLoop(source, LiveConfig(queue_size=queue_size)) as loop:
            results = [(frame.index, result) for frame, result in loop.run(slow)]
        return loop, results

    loop, results = _within(run)
    report = loop.report()
    assert seen == [0, *range(10 - queue_size, 10)] and [r for _, r in results] == [10 * i for i in seen]
    assert (report.captured, report.processed, report.dropped) == (10, 1 + queue_size, 9 - queue_size)
    assert report.max_queued == queue_size  # the bound was reached and never passed
    assert 0 < report.latency_p50_s <= report.latency_p95_s and math.isfinite(report.latency_p95_s)
    assert 0 < report.latency_mean_s <= report.latency_p95_s
    assert "p50" in report.summary() and "p95" in report.summary()
    assert f"{1 + queue_size} of 10 captured frames processed" in report.summary() and "p95" in report.summary()
    assert source.closed and not loop._thread.is_alive()


def test_the_loop_stops_cleanly_on_an_error_an_early_end_or_a_silent_source(sequence_dir):
    source = _Tracked(sequence_dir)
    source.taken.set()

    def failing(frame):
        raise ValueError("consumer broke")

    loop = LiveLoop(source)
    with pytest.raises(ValueError, match="consumer broke"):
        _within(lambda: list(loop.run(failing)))
    assert source.closed and not loop._thread.is_alive()
    loop = LiveLoop(ReplaySource(sequence_dir, speed=FAST), LiveConfig(max_frames=2))
    assert len(_within(lambda: list(loop.run(lambda frame: None)))) == 2 and not loop._thread.is_alive()
    with pytest.raises(LiveError, match="a LiveLoop runs once"):
        list(loop.run(lambda frame: None))

    class Silent(ReplaySource):
        def frames(self):
            self._closed.wait()  # never sends a frame until closed
            return iter(())

    silent = LiveLoop(Silent(sequence_dir), LiveConfig(stall_s=0.2))
    with pytest.raises(LiveError, match="the live source sent no frame for 0.2 s"):
        _within(lambda: list(silent.run(lambda frame: None)))
    assert not silent._thread.is_alive() and math.isnan(silent.report().latency_mean_s)

    class Broken(ReplaySource):
        def frames(self):
            raise OSError("device unplugged")
            yield

    with pytest.raises(OSError, match="device unplugged"):
        _within(lambda: list(LiveLoop(Broken(sequence_dir)).run(lambda frame: None)))


def test_replay_plays_the_recording_at_its_frame_rate(sequence_dir):
    import time

    reader = open_recording(sequence_dir)
    started = time.monotonic()
    frames = list(ReplaySource(sequence_dir, speed=4.0).frames())
    assert time.monotonic() - started >= 0.9 * 0.9 / 4.0  # waits at least the recording's 0.9 s, sped up 4 times
    assert [f.timestamp_s for f in frames] == list(reader.timestamps_s)
    np.testing.assert_array_equal(frames[3].depth_m["kinect"], reader.frame(3).depth_m["kinect"])
    with pytest.raises(ValueError, match=r"Expected speed in \(0, 1000\]"):
        ReplaySource(sequence_dir, speed=0)
    with pytest.raises(LiveError, match="expected a live source among realsense, realsense:SERIAL or replay:RECORDING, got 'webcam'"):
        open_live_source("webcam")


# ----------------------------------------------------------------------------------- record
def _same_frames(recorded_dir, original_dir):
    recorded, original = open_recording(recorded_dir), open_recording(original_dir)
    by_time = {round(t, 6): i for i, t in enumerate(original.timestamps_s)}
    assert recorded.cameras[0].T_world_camera.tolist() == original.cameras[0].T_world_camera.tolist()
    assert recorded.cameras[0].intrinsics == original.cameras[0].intrinsics and recorded.info.fps == original.info.fps
    for frame in recorded:
        expected = original.frame(by_time[round(frame.timestamp_s, 6)])
        np.testing.assert_array_equal(frame.depth_m["kinect"], expected.depth_m["kinect"])
    return recorded


def test_record_saves_a_replayed_recording_frame_for_frame(sequence_dir, tmp_path):
    written, report = _within(lambda: record(ReplaySource(sequence_dir, speed=FAST), tmp_path / "rec", queue_size=16))
    assert written == 10 and report.dropped == 0  # the queue holds the whole recording: nothing can be dropped
    assert len(_same_frames(tmp_path / "rec", sequence_dir)) == 10


def test_ctrl_c_ends_a_recording_with_its_sequence_toml(sequence_dir, tmp_path):
    def interrupt_after_four(index):
        if index == 3:
            raise KeyboardInterrupt

    source = ReplaySource(sequence_dir, speed=FAST)
    written, _ = _within(lambda: record(source, tmp_path / "rec", queue_size=16, on_frame=interrupt_after_four))
    assert written == 4 and (tmp_path / "rec" / "sequence.toml").exists()
    assert [f.index for f in _same_frames(tmp_path / "rec", sequence_dir)] == [0, 1, 2, 3]
    assert source._closed.is_set()


def test_sigint_ends_occlupose_record_cleanly(sequence_dir, tmp_path):
    """A real Ctrl-C (SIGINT) to `occlupose record`, replaying ten times slower than real time (10 s).
    The child restores Python's Ctrl-C handler: a test run started in the background of a shell
    inherits SIGINT ignored, and Python then installs none (the recording ran to its end, unstopped)."""
    import os
    import signal
    import subprocess
    import time

    slow = ("import signal, sys, occlupose.live as live; signal.signal(signal.SIGINT, signal.default_int_handler); "
            "live.open_live_source.__defaults__ = (None, 0.1); "
            "from occlupose.cli import main; sys.exit(main(sys.argv[1:]))")
    out = tmp_path / "rec"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    process = subprocess.Popen([sys.executable, "-c", slow, "record", f"replay:{sequence_dir}", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 4 * TIMEOUT_S  # the subprocess may need long to start on a busy machine
    written = lambda: len(list(out.glob("depth/kinect/0*.png")))  # noqa: E731 (not the writer's .tmp-*.png files)
    while written() < 2 and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=TIMEOUT_S)
    assert process.returncode == 0, stderr
    recorded = _same_frames(out, sequence_dir)
    assert 2 <= len(recorded) < 10 and f"{len(recorded)} frames written to {out}" in stdout


def test_occlupose_record_and_track_live_replay(sequence_dir, tmp_path, capsys):
    assert main(["record", f"replay:{sequence_dir}", str(tmp_path / "rec"), "--seconds", "30"]) == 0
    text = capsys.readouterr().out
    assert "frames written to" in text and "dropped" in text
    _same_frames(tmp_path / "rec", sequence_dir)
    out = tmp_path / "poses.jsonl"
    assert main(["track", "--live", f"replay:{sequence_dir}", "--out", str(out), "--particles", "20", "--layers", "1",
                 "--queue", "1", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "captured frames processed" in text and "dropped; latency capture to estimate: p50" in text and "p95" in text
    frames = [json.loads(line)["frame"] for line in out.read_text().splitlines()]
    assert frames and frames == sorted(set(frames)) and set(frames) <= set(range(10))
    assert main(["track", "--out", str(tmp_path / "x.jsonl")]) == 2
    assert "usage: occlupose track RECORDING, or occlupose track --live SOURCE" in capsys.readouterr().err


# ----------------------------------------------------------------------------------- RealSense
class _Intrinsics:
    """The attributes of pyrealsense2's rs.intrinsics."""

    def __init__(self, model="distortion.brown_conrady", coeffs=(0.0,) * 5, width=8, height=6):
        self.width, self.height, self.ppx, self.ppy, self.fx, self.fy = width, height, 3.6, 2.4, 6.5, 6.6
        # the model as pybind11 shows it: an enum with a name ("brown_conrady"), whose text is "distortion.brown_conrady"
        self.model = model if "." in model else types.SimpleNamespace(name=model)
        self.coeffs = list(coeffs)


class _DepthFrame:
    """The attributes of pyrealsense2's depth_frame: a z16 buffer and a timestamp in milliseconds."""

    def __init__(self, units: np.ndarray, timestamp_ms: float):
        self.units, self.timestamp_ms = np.ascontiguousarray(units, dtype=np.uint16), timestamp_ms

    def get_data(self):
        return memoryview(self.units.tobytes())

    def get_width(self):
        return self.units.shape[1]

    def get_height(self):
        return self.units.shape[0]

    def get_timestamp(self):
        return self.timestamp_ms


def test_realsense_intrinsics_and_depth_frames_convert_without_the_library():
    coeffs = (0.1, -0.05, 0.001, 0.002, 0.01)
    camera = camera_from_intrinsics(_Intrinsics("distortion.brown_conrady", coeffs), 0.00025)
    k = camera.intrinsics
    assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height, k.distortion) == (6.5, 6.6, 3.6, 2.4, 8, 6, coeffs)
    assert camera.depth_scale == 0.00025 and camera.name == "realsense"
    assert camera_from_intrinsics(_Intrinsics("none"), 0.001).intrinsics.has_distortion is False
    with pytest.warns(UserWarning, match="modified_brown_conrady is approximated by Brown-Conrady"):
        assert camera_from_intrinsics(_Intrinsics("modified_brown_conrady", coeffs), 0.001).intrinsics.distortion == coeffs
    with pytest.warns(UserWarning, match="inverse_brown_conrady with coefficients .* cannot be represented"):
        assert not camera_from_intrinsics(_Intrinsics("inverse_brown_conrady", coeffs), 0.001).intrinsics.has_distortion
    units = np.arange(48, dtype=np.uint16).reshape(6, 8) * 1000
    frame = frame_from_depth_frame(_DepthFrame(units, 5_250.0), camera, 7, first_ms=5_000.0)
    assert frame.index == 7 and frame.timestamp_s == 0.25
    depth = frame.depth_m["realsense"]
    assert depth.dtype == np.float32 and depth[0, 0] == 0.0  # no reading stays 0
    np.testing.assert_allclose(depth, units * 0.00025, rtol=1e-6)
    with pytest.raises(RealSenseError, match="expected a depth frame of 8x6, got 7x6"):
        depth_from_depth_frame(_DepthFrame(units[:, :7], 0.0), camera)


def _fake_pyrealsense2(n_devices: int, frames: list):
    """A stand-in for pyrealsense2 with ``n_devices`` devices streaming ``frames`` (then nothing)."""
    rs = types.ModuleType("pyrealsense2")
    rs.stream, rs.format = types.SimpleNamespace(depth="depth"), types.SimpleNamespace(z16="z16")
    rs.context = lambda: types.SimpleNamespace(query_devices=lambda: [object()] * n_devices)
    intrinsics = _Intrinsics(width=frames[0].get_width(), height=frames[0].get_height()) if frames else _Intrinsics()

    class Pipeline:
        def __init__(self):
            self.queue = list(frames)

        def start(self, config):
            sensor = types.SimpleNamespace(get_depth_scale=lambda: 0.001)
            stream = types.SimpleNamespace(as_video_stream_profile=lambda: types.SimpleNamespace(get_intrinsics=lambda: intrinsics))
            return types.SimpleNamespace(get_device=lambda: types.SimpleNamespace(first_depth_sensor=lambda: sensor),
                                         get_stream=lambda kind: stream)

        def wait_for_frames(self, timeout_ms):
            if not self.queue:
                raise RuntimeError(f"Frame didn't arrive within {timeout_ms}")
            depth = self.queue.pop(0)
            return types.SimpleNamespace(get_depth_frame=lambda: depth)

        def stop(self):
            pass

    rs.pipeline = Pipeline
    rs.config = lambda: types.SimpleNamespace(enable_device=lambda serial: None, enable_stream=lambda *a: None)
    return rs


def test_realsense_source_errors_and_stream_with_a_fake_library(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # not installed
    with pytest.raises(RealSenseError, match=r"^live RealSense needs pyrealsense2: pip install 'occlupose\[realsense\]'$"):
        open_live_source("realsense")

    class NoLibusb:
        def find_spec(self, name, path=None, target=None):
            if name == "pyrealsense2":
                raise ImportError("libusb-1.0.so.0: cannot open shared object file: No such file or directory")

    monkeypatch.delitem(sys.modules, "pyrealsense2")
    monkeypatch.setattr(sys, "meta_path", [NoLibusb(), *sys.meta_path])
    with pytest.raises(RealSenseError, match=r"pip install 'occlupose\[realsense\]' \(it does not load: libusb-1.0.so.0"):
        RealSenseSource()
    monkeypatch.setattr(sys, "meta_path", sys.meta_path[1:])
    monkeypatch.setitem(sys.modules, "pyrealsense2", _fake_pyrealsense2(0, []))
    with pytest.raises(RealSenseError, match=r"^no RealSense device found \(is it plugged in\? `rs-enumerate-devices` lists them\)$"):
        RealSenseSource()
    assert NO_DEVICE.startswith("no RealSense device found")
    units = [np.full((6, 8), 1500 + i, dtype=np.uint16) for i in range(4)]
    stream = [_DepthFrame(u, 1000.0 + 33.0 * i) for i, u in enumerate(units)]
    monkeypatch.setitem(sys.modules, "pyrealsense2", _fake_pyrealsense2(1, stream))
    source = open_live_source("realsense:123", camera_pose=CameraPose(0, 0, 1.2, 0, 10, 0))
    assert str(source.placement).startswith("given:") and source.cameras[0].T_world_camera[2, 3] == 1.2
    source.timeout_s = 0.3  # the fake device sends nothing after its frames: the stream then fails
    got = []
    with pytest.raises(RealSenseError, match="no depth frame from the RealSense for 0.3 s"):
        for frame in source.frames():
            got.append(frame)
    assert [f.timestamp_s for f in got] == pytest.approx([0.033, 0.066, 0.099]) and got[0].depth_m["realsense"][0, 0] == np.float32(1.501)


def test_track_live_refuses_the_viewer_with_one_line(tmp_path, capsys):
    from occlupose.cli import main

    assert main(["track", "--live", "replay:nowhere", "--viz", "--out", str(tmp_path / "p.jsonl"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "not available with --live" in err and err.count("\n") == 1
