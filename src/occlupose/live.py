"""Live depth: sources that stream frames as they are captured, and the loop that feeds the tracker.

A :class:`LiveSource` yields frames at its own pace: a RealSense camera
(:class:`occlupose.io.realsense.RealSenseSource`), or a recording replayed at its real frame rate
(:class:`ReplaySource`, for tests and demos). :class:`LiveLoop` reads the source in a capture thread
into a bounded queue of ``queue_size`` frames (1 or 2 for tracking): when the consumer falls behind,
the oldest waiting frame is dropped, so the tracker always works on the latest frames and no backlog
builds up. It counts the dropped frames and measures the latency from capture (the moment the
capture thread got the frame) to the end of processing (the estimate): mean, median and 95th percentile.

:func:`record` saves a live source to the native sequence format; Ctrl-C ends it cleanly.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from .camera import Camera
from .errors import OcclusionPoseError
from .io import Frame, SequenceWriter, open_recording, read_sequence_info

__all__ = ["LiveError", "LiveSource", "ReplaySource", "open_live_source", "BoundedFrameQueue", "LiveConfig", "LiveReport",
           "LiveLoop", "LiveTracker", "record", "SOURCE_SPECS"]

SOURCE_SPECS = "realsense, realsense:SERIAL or replay:RECORDING"
_JOIN_S = 5.0  # how long stopping waits for the capture thread (it is a daemon: it never blocks the exit)


class LiveError(OcclusionPoseError, RuntimeError):
    """A live source cannot be opened or stopped delivering frames."""


@runtime_checkable
class LiveSource(Protocol):
    """What :class:`LiveLoop` reads: calibrated cameras and a stream of frames.

    ``frames()`` blocks until each frame is captured and ends when the source does (the end of a
    replayed recording); ``close()`` may be called from another thread and makes ``frames()`` end
    soon. ``grid`` is the recording's grid box, or None.
    """

    cameras: tuple[Camera, ...]
    fps: float
    grid: object

    def frames(self) -> Iterator[Frame]: ...

    def close(self) -> None: ...


class ReplaySource:
    """Plays a recording (anything :func:`open_recording` opens) at its real frame rate times ``speed``."""

    def __init__(self, path, speed: float = 1.0, camera_pose=None):
        if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not 0 < speed <= 1000:
            raise ValueError(f"Expected speed in (0, 1000] (1: real time), got {speed!r}")
        self.reader = open_recording(path, camera_pose=camera_pose)
        self.placement = getattr(self.reader, "placement", None)  # a bag's: given, from the floor, or unknown
        self.cameras, self.fps, self.grid = self.reader.cameras, self.reader.info.fps, self.reader.info.grid
        self.speed = float(speed)
        self._closed = threading.Event()

    def frames(self) -> Iterator[Frame]:
        started, first = time.monotonic(), None
        for frame in self.reader:
            first = frame.timestamp_s if first is None else first
            due = started + (frame.timestamp_s - first) / self.speed
            if self._closed.wait(max(0.0, due - time.monotonic())):
                return
            yield frame

    def close(self) -> None:
        self._closed.set()


def open_live_source(spec: str, camera_pose=None, speed: float = 1.0) -> LiveSource:
    """``realsense`` (the first device), ``realsense:SERIAL`` or ``replay:RECORDING``.

    ``camera_pose`` (an :class:`occlupose.io.rosbag.CameraPose`) places a RealSense camera or a
    replayed bag's; without it the floor does (see :func:`occlupose.io.placement.place_camera`). A
    replayed sequence folder keeps its recording's cameras.
    """
    kind, _, argument = spec.partition(":")
    if kind == "replay" and argument:
        return ReplaySource(argument, speed, camera_pose)
    if kind == "realsense":
        from .io.realsense import RealSenseSource

        return RealSenseSource(serial=argument or None, camera_pose=camera_pose)
    raise LiveError(f"expected a live source among {SOURCE_SPECS}, got {spec!r}")


# ----------------------------------------------------------------------------------- the queue
class BoundedFrameQueue:
    """A queue of at most ``size`` items: :meth:`put` never blocks, it drops the oldest item when full."""

    def __init__(self, size: int):
        if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= 64:
            raise ValueError(f"Expected a queue size in 1..64 frames, got {size!r}")
        self._items: collections.deque = collections.deque()
        self._size, self._closed = size, False
        self._ready = threading.Condition()
        self.high_water = 0  # the most items it ever held

    def put(self, item) -> bool:
        """Append ``item``; returns True when the oldest item was dropped to make room."""
        with self._ready:
            dropped = len(self._items) == self._size
            if dropped:
                self._items.popleft()
            self._items.append(item)
            self.high_water = max(self.high_water, len(self._items))
            self._ready.notify()
            return dropped

    def get(self, timeout_s: float):
        """The oldest item; None once closed and empty. Raises :class:`TimeoutError` after ``timeout_s``."""
        with self._ready:
            if not self._ready.wait_for(lambda: self._items or self._closed, timeout=timeout_s):
                raise TimeoutError(f"no frame for {timeout_s:g} s")
            return self._items.popleft() if self._items else None

    def close(self) -> None:
        with self._ready:
            self._closed = True
            self._ready.notify_all()

    def __len__(self) -> int:
        with self._ready:
            return len(self._items)


# ----------------------------------------------------------------------------------- the loop
@dataclass(frozen=True)
class LiveConfig:
    """``queue_size`` frames wait at most (1-2 to track: more only adds latency); the loop ends after
    ``max_frames`` processed frames or ``max_seconds``, if given, or when the source ends; a source
    silent for ``stall_s`` is an error."""

    queue_size: int = 2
    max_frames: int | None = None
    max_seconds: float | None = None
    stall_s: float = 10.0

    def __post_init__(self):
        BoundedFrameQueue(self.queue_size)  # validates the size
        if self.max_frames is not None and (isinstance(self.max_frames, bool) or not isinstance(self.max_frames, int)
                                            or self.max_frames < 1):
            raise ValueError(f"Expected max_frames a positive integer or None, got {self.max_frames!r}")
        for name in ("max_seconds", "stall_s"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"Expected {name} > 0 seconds, got {value!r}")


@dataclass(frozen=True)
class LiveReport:
    """What a live run did: frames captured, processed and dropped, the longest queue, and the
    latency from capture to estimate (seconds; NaN when nothing was processed)."""

    captured: int
    processed: int
    dropped: int
    max_queued: int
    latency_mean_s: float
    latency_p50_s: float
    latency_p95_s: float
    seconds: float

    def summary(self) -> str:
        return (f"{self.processed} of {self.captured} captured frames processed in {self.seconds:.1f} s, {self.dropped} dropped; "
                f"latency capture to estimate: p50 {1000 * self.latency_p50_s:.0f} ms, p95 {1000 * self.latency_p95_s:.0f} ms, "
                f"mean {1000 * self.latency_mean_s:.0f} ms")


class LiveLoop:
    """Feeds the frames of a :class:`LiveSource` to a consumer, dropping frames when it falls behind.

    Use as a context manager (leaving it stops the source)::

        with LiveLoop(source, LiveConfig(queue_size=1)) as loop:
            for frame, estimate in loop.run(process):  # process(frame) -> estimate
                ...
        print(loop.report().summary())
    """

    def __init__(self, source: LiveSource, config: LiveConfig = LiveConfig()):
        self.source, self.config = source, config
        self._queue = BoundedFrameQueue(config.queue_size)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._captured = self._dropped = 0
        self._latencies: list[float] = []
        self._started = self._ended = None

    def _capture(self) -> None:
        try:
            for frame in self.source.frames():
                if self._stop.is_set():
                    break
                self._captured += 1
                self._dropped += self._queue.put((time.monotonic(), frame))
        except BaseException as exc:  # handed to the consumer's thread
            self._error = exc
        finally:
            self._queue.close()

    def run(self, process: Callable[[Frame], object]) -> Iterator[tuple[Frame, object]]:
        """Yield ``(frame, process(frame))`` for the frames the consumer keeps up with."""
        if self._thread is not None:
            raise LiveError("a LiveLoop runs once; make a new one")
        self._started = time.monotonic()
        self._thread = threading.Thread(target=self._capture, name="occlupose-capture", daemon=True)
        self._thread.start()
        try:
            while not self._done():
                try:
                    item = self._queue.get(self.config.stall_s)
                except TimeoutError:
                    raise LiveError(f"the live source sent no frame for {self.config.stall_s:g} s") from None
                if item is None:
                    break
                captured_at, frame = item
                result = process(frame)
                self._latencies.append(time.monotonic() - captured_at)
                yield frame, result
            if self._error is not None:
                raise self._error
        finally:
            self.stop()

    def _done(self) -> bool:
        limit_s, limit_n = self.config.max_seconds, self.config.max_frames
        return ((limit_n is not None and len(self._latencies) >= limit_n)
                or (limit_s is not None and time.monotonic() - self._started >= limit_s))

    def stop(self) -> None:
        """Stop the source and the capture thread (idempotent)."""
        self._stop.set()
        self.source.close()
        if self._thread is not None:
            self._thread.join(_JOIN_S)
        if self._ended is None and self._started is not None:
            self._ended = time.monotonic()

    def report(self) -> LiveReport:
        latencies = np.array(self._latencies)
        mean, p50, p95 = ((float(latencies.mean()), float(np.percentile(latencies, 50)), float(np.percentile(latencies, 95)))
                          if len(latencies) else (math.nan, math.nan, math.nan))
        end = self._ended if self._ended is not None else time.monotonic()
        seconds = 0.0 if self._started is None else end - self._started
        return LiveReport(self._captured, len(latencies), self._dropped, self._queue.high_water, mean, p50, p95, seconds)

    def __enter__(self) -> "LiveLoop":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


class LiveTracker:
    """``process`` for :class:`LiveLoop`: tracks each frame; the :class:`~occlupose.tracker.Tracker` is
    made on the first frame (its grid box: the source's, else around what that frame sees)."""

    def __init__(self, source: LiveSource, config, seed: int = 0):
        self.source, self.config, self.seed = source, config, seed
        self.tracker = None

    def __call__(self, frame: Frame):
        if self.tracker is None:
            from .pipeline import grid_box_from_depth
            from .tracker import Tracker

            box = self.source.grid or grid_box_from_depth(self.source.cameras, frame.depth_m)
            self.tracker = Tracker(self.source.cameras, box, self.config, seed=self.seed, fps=self.source.fps)
        return self.tracker.step(frame.depth_m, frame.index, frame.timestamp_s)


# ----------------------------------------------------------------------------------- recording
def record(source: LiveSource, out_dir, seconds: float | None = None, queue_size: int = 8,
           on_frame: Callable[[int], None] | None = None) -> tuple[int, LiveReport]:
    """Save ``source`` to the native sequence folder ``out_dir`` (new or empty) with the source's
    frame times, for ``seconds`` or until it ends or Ctrl-C; ``sequence.toml`` is written in every
    case. ``on_frame(index)`` is called after each frame written. Returns the number of frames
    written and the loop's report (a frame is dropped only when the disk falls behind)."""
    out_dir = Path(out_dir)
    writer = SequenceWriter(out_dir, source.fps, source.cameras, getattr(source, "grid", None))
    loop = LiveLoop(source, LiveConfig(queue_size=queue_size, max_seconds=seconds))
    try:
        for _, index in loop.run(lambda frame: writer.write_frame(frame.depth_m, frame.timestamp_s)):
            if on_frame is not None:
                on_frame(index)
    except KeyboardInterrupt:
        pass  # Ctrl-C ends the recording; what was captured is kept
    finally:
        loop.stop()
        writer.close()
    written = read_sequence_info(out_dir).frame_count  # what the writer holds, wherever Ctrl-C fell
    if written == 0:
        raise LiveError(f"{out_dir}: no frame was recorded")
    return written, loop.report()
