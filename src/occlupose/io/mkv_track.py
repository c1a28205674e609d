"""One MKV file's depth track (:mod:`occlupose.io.mkv`): its camera at the origin, its frame times,
and its frames decoded lazily, in one pass or by seeking."""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import numpy as np

from ..camera import Camera
from ..errors import DepthImageError
from .depth_png import metres_from_depth_units
from .k4a import (DEPTH_MODES, DEPTH_PIXEL_FORMATS, DEPTH_SCALE, SINGLE_FRAME_FPS, DepthMode, MkvDevice, MkvError,
                  _calibration_json, _import_av, depth_intrinsics)
from .recording import SkippedFrameWarning

log = logging.getLogger(__name__)


def _tags(metadata) -> dict:
    return {str(key).upper(): str(value) for key, value in dict(metadata or {}).items()}


def _codec_name(stream) -> str:
    return stream.codec_context.name if stream.codec_context is not None else "an unknown codec"


def _int_tag(tags: dict, key: str, path: Path) -> int:
    try:
        return int(tags.get(key, "0"))
    except ValueError:
        raise MkvError(f"{path}: expected the tag {key} an integer (nanoseconds), got {tags[key]!r}") from None


class _DepthTrack:
    """One MKV file's depth track: its camera (at the origin), frame times, lazy decoding."""

    def __init__(self, path: Path, name: str):
        self.av = _import_av()
        self.path = path
        try:
            self._container = self.av.open(str(path), metadata_errors="replace")
        except (self.av.FFmpegError, OSError, ValueError) as exc:
            raise MkvError(f"{path}: cannot be read as a Matroska file ({type(exc).__name__}: {exc})") from None
        try:
            self._open(name)
        except BaseException:
            self._container.close()
            raise
        self._reading = None  # (next index, packets) of frame()'s last read, to go on without a seek

    def _open(self, name: str) -> None:
        try:
            stream = self._depth_stream()
            tags, stream_tags = _tags(self._container.metadata), _tags(stream.metadata)
            mode = self._mode(stream, stream_tags)
            intrinsics = depth_intrinsics(_calibration_json(self._container, self.path), mode, self.path)
        except (self.av.FFmpegError, OSError) as exc:
            raise MkvError(f"{self.path}: cannot be read ({type(exc).__name__}: {exc})") from None
        self.stream_index, self.time_base = stream.index, stream.time_base
        self.raw = stream.codec_context.name == "rawvideo"
        self.dtype = np.dtype(DEPTH_PIXEL_FORMATS[stream.codec_context.pix_fmt])
        self.camera = Camera(name, intrinsics, depth_scale=DEPTH_SCALE)
        self.device = MkvDevice(tags.get("K4A_DEVICE_SERIAL_NUMBER", ""), tags.get("K4A_WIRED_SYNC_MODE", ""),
                                mode.name, _int_tag(tags, "K4A_START_OFFSET_NS", self.path),
                                _int_tag(tags, "K4A_SUBORDINATE_DELAY_NS", self.path))
        self._index(stream)

    def _depth_stream(self):
        videos = list(self._container.streams.video)
        depth = [s for s in videos if _tags(s.metadata).get("TITLE") == "DEPTH"
                 or "K4A_DEPTH_TRACK" in _tags(s.metadata)]
        if len(depth) != 1:
            tracks = [f"{_tags(s.metadata).get('TITLE', f'#{s.index}')} ({_codec_name(s)})" for s in videos]
            what = "no depth track" if not depth else f"{len(depth)} depth tracks"
            raise MkvError(f"{self.path}: {what} (expected one video track titled DEPTH or tagged K4A_DEPTH_TRACK, "
                           f"as k4arecorder writes); its video tracks: {', '.join(tracks) or 'none'}")
        stream = depth[0]
        pix_fmt = stream.codec_context.pix_fmt if stream.codec_context is not None else None
        if pix_fmt not in DEPTH_PIXEL_FORMATS:
            raise MkvError(f"{self.path}: expected depth pixels of 16-bit millimetres "
                           f"({', '.join(DEPTH_PIXEL_FORMATS)}), got {pix_fmt or 'an unknown pixel format'} "
                           f"({_codec_name(stream)})")
        return stream

    def _mode(self, stream, tags: dict) -> DepthMode:
        size = (stream.codec_context.width, stream.codec_context.height)
        name = tags.get("K4A_DEPTH_MODE")
        if name == "PASSIVE_IR":
            raise MkvError(f"{self.path}: depth mode PASSIVE_IR records no depth (infrared only)")
        if name is None:  # a writer without k4arecorder's tags: the mode from the image size
            name = next((m.name for m in DEPTH_MODES.values() if m.size == size), None)
            if name is None:
                raise MkvError(f"{self.path}: a depth track of {size[0]}x{size[1]} pixels is none of the depth modes "
                               f"({', '.join(f'{m.name} {m.size[0]}x{m.size[1]}' for m in DEPTH_MODES.values())})")
        if name not in DEPTH_MODES:
            raise MkvError(f"{self.path}: expected K4A_DEPTH_MODE among {', '.join(DEPTH_MODES)}, got {name!r}")
        mode = DEPTH_MODES[name]
        if size != mode.size:
            raise MkvError(f"{self.path}: depth mode {name} has {mode.size[0]}x{mode.size[1]} pixels, "
                           f"the depth track {size[0]}x{size[1]}")
        return mode

    def _index(self, stream) -> None:
        """One pass over the depth packets: their timestamps (nothing else is kept)."""
        pts, duration = [], 0
        try:
            for packet in self._container.demux(stream):
                if packet.pts is not None and packet.size:
                    pts.append(int(packet.pts))
                    duration = duration or int(packet.duration or 0)
        except (self.av.FFmpegError, OSError) as exc:  # a damaged file: the frames before the damage are read
            if not pts:
                raise MkvError(f"{self.path}: no depth frame can be read ({type(exc).__name__}: {exc})") from None
            message = f"{self.path}: unreadable after depth frame {len(pts)} ({exc}); the frames before it are read"
            log.warning("%s", message)
            warnings.warn(message, SkippedFrameWarning, stacklevel=5)
        if not pts:
            raise MkvError(f"{self.path}: the depth track has no frames")
        self.pts = np.array(pts, dtype=np.int64)
        self._index_of = {p: i for i, p in enumerate(pts)}
        steps = np.diff(self.pts)
        if (steps <= 0).any():
            bad = int(np.argmax(steps <= 0)) + 1
            raise MkvError(f"{self.path}: expected increasing depth frame times, frame {bad} is at pts {pts[bad]} "
                           f"after {pts[bad - 1]}")
        if self.time_base is None or self.time_base <= 0:
            raise MkvError(f"{self.path}: the depth track has no time base")
        seconds = float(self.time_base)
        self.times_s = (self.pts - self.pts[0]) * seconds
        offset_ns = self.device.start_offset_ns - self.device.subordinate_delay_ns
        self.device_times_s = self.pts * seconds + offset_ns * 1e-9
        if len(steps):  # the mean step, dropped frames left out (the mean undoes FFmpeg's millisecond rounding)
            self.fps = 1.0 / (float(steps[steps <= 1.5 * np.median(steps)].mean()) * seconds)
        else:  # one frame: its duration (k4arecorder's 1/fps), else the track's rate
            self.fps = 1.0 / (duration * seconds) if duration > 0 else float(stream.average_rate or SINGLE_FRAME_FPS)

    def __len__(self) -> int:
        return len(self.pts)

    # --------------------------------------------------------------- decoding
    def depth(self, packet, codec, index: int) -> np.ndarray:
        """``(H, W)`` float32 metres of depth packet ``index``; raises :class:`DepthImageError`."""
        height, width = self.camera.shape
        if self.raw:
            data = bytes(packet)
            if len(data) != width * height * 2:
                raise DepthImageError(f"{self.path}: depth frame {index}: expected {width}x{height} 16-bit pixels "
                                      f"({width * height * 2} bytes), got {len(data)} bytes")
            return metres_from_depth_units(np.frombuffer(data, dtype=self.dtype).reshape(height, width), DEPTH_SCALE)
        try:
            frames = codec.decode(packet)
        except (self.av.FFmpegError, ValueError) as exc:
            raise DepthImageError(f"{self.path}: depth frame {index} cannot be decoded ({exc})") from None
        got = f"{frames[0].format.name} {frames[0].width}x{frames[0].height}" if frames else "no image"
        if got not in (f"{name} {width}x{height}" for name in DEPTH_PIXEL_FORMATS):
            raise DepthImageError(f"{self.path}: depth frame {index}: expected a {width}x{height} 16-bit image, "
                                  f"got {got}")
        return metres_from_depth_units(frames[0].to_ndarray(), DEPTH_SCALE)

    def feed(self, packet, codec) -> None:
        """A frame before the one wanted: a codec that codes frames from earlier ones must decode it."""
        if not self.raw:
            try:
                codec.decode(packet)
            except (self.av.FFmpegError, ValueError):
                pass  # the frame wanted says so, if it depends on this one

    def _packets(self, container):
        """``(index, packet, codec)`` of the depth frames from ``container``'s position on, in one pass."""
        stream = container.streams[self.stream_index]
        index_of = self._index_of
        try:
            for packet in container.demux(stream):
                if packet.pts is not None and packet.size and int(packet.pts) in index_of:
                    yield index_of[int(packet.pts)], packet, stream.codec_context
        except (self.av.FFmpegError, OSError) as exc:
            raise DepthImageError(f"{self.path}: the depth track cannot be read on ({exc})") from None

    def packets(self):
        """All depth frames in order, from a container of their own (so that :meth:`read` may be called meanwhile)."""
        try:
            container = self.av.open(str(self.path), metadata_errors="replace")
        except (self.av.FFmpegError, OSError, ValueError) as exc:
            raise DepthImageError(f"{self.path}: cannot be opened again ({exc})") from None
        with container:
            yield from self._packets(container)

    def read(self, index: int) -> np.ndarray:
        """Depth frame ``index``, by seeking (or reading on, after frame ``index - 1``)."""
        if self._reading is None or self._reading[0] != index:
            try:
                self._container.seek(int(self.pts[index]), stream=self._container.streams[self.stream_index],
                                     backward=True, any_frame=False)
            except (self.av.FFmpegError, OSError) as exc:
                raise DepthImageError(f"{self.path}: cannot seek to depth frame {index} ({exc})") from None
            if not self.raw:
                self._container.streams[self.stream_index].codec_context.flush_buffers()
            self._reading = (index, self._packets(self._container))
        packets = self._reading[1]
        self._reading = None
        for found, packet, codec in packets:
            if found < index:  # from the key frame the seek found on
                self.feed(packet, codec)
                continue
            if found == index:
                self._reading = (index + 1, packets)
                return self.depth(packet, codec, index)
            break
        raise DepthImageError(f"{self.path}: depth frame {index} (pts {int(self.pts[index])}) is no longer in "
                              "the file")

    def close(self) -> None:
        self._reading = None
        self._container.close()


class _Cursor:
    """One pass over a track's frames, asked for increasing indices (unused frames are not decoded)."""

    def __init__(self, track: _DepthTrack):
        self._track, self._packets, self._held = track, track.packets(), None

    def depth(self, index: int) -> np.ndarray:
        while True:
            if self._held is None:
                self._held = next(self._packets, None)
                if self._held is None:
                    raise DepthImageError(f"{self._track.path}: depth frame {index} cannot be read (the file "
                                          "ends before it)")
            found, packet, codec = self._held
            if found > index:
                raise DepthImageError(f"{self._track.path}: depth frame {index} is missing in the file")
            self._held = None
            if found == index:
                return self._track.depth(packet, codec, index)
            self._track.feed(packet, codec)

    def close(self) -> None:
        self._packets.close()


