"""The Azure Kinect's recording conventions (k4arecorder, also written by Orbbec Femto cameras through
Orbbec's K4A wrapper): its depth modes, the depth camera's intrinsics in ``calibration.json``, the
device's tags, and a writer of such files for tests and benchmarks. Read by :mod:`occlupose.io.mkv`.
PyAV (``av``) is imported only when a file is opened or written."""

from __future__ import annotations

import json
import logging
import math
import struct
import warnings
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..camera import Intrinsics
from ..errors import SequenceFormatError
from .depth_png import depth_units_from_metres

__all__ = ["MkvError", "MkvDevice", "DepthMode", "DEPTH_MODES", "DEPTH_PIXEL_FORMATS", "DEPTH_SCALE", "intrinsics_from_k4a",
           "k4a_from_intrinsics", "depth_intrinsics", "write_mkv"]

log = logging.getLogger(__name__)

#: The depth pixel formats read (16-bit millimetres) and their numpy types.
DEPTH_PIXEL_FORMATS = {"gray16be": ">u2", "gray16le": "<u2"}
#: Metres per depth unit.
DEPTH_SCALE = 0.001
#: ``info.fps`` when neither the frame times nor the track give one.
SINGLE_FRAME_FPS = 30.0
_DEPTH_LOCATION = "CALIBRATION_CameraLocationD0"
_BROWN_CONRADY = "CALIBRATION_LensDistortionModelBrownConrady"
_RATIONAL_6KT = "CALIBRATION_LensDistortionModelRational6KT"
_FOURCC_GRAY16BE = b"b16g"  # k4arecorder's depth FOURCC


class MkvError(SequenceFormatError):
    """An MKV file (or a folder of them) cannot be read as a depth recording (or PyAV is not installed)."""


@dataclass(frozen=True)
class DepthMode:
    """How an Azure Kinect depth mode maps the depth sensor's 1024x1024 calibration: the sensor image
    binned to ``binned`` (W, H) pixels, cropped at ``crop`` (x, y), giving ``size`` (W, H) pixels."""

    name: str
    binned: tuple[int, int]
    crop: tuple[int, int]
    size: tuple[int, int]


# The Sensor SDK's table (microsoft/Azure-Kinect-Sensor-SDK, src/transformation/mode_specific_calibration.c,
# transformation_get_mode_specific_depth_camera_calibration); PASSIVE_IR has no depth.
DEPTH_MODES = {mode.name: mode for mode in (
    DepthMode("NFOV_2X2BINNED", (512, 512), (96, 90), (320, 288)),
    DepthMode("NFOV_UNBINNED", (1024, 1024), (192, 180), (640, 576)),
    DepthMode("WFOV_2X2BINNED", (512, 512), (0, 0), (512, 512)),
    DepthMode("WFOV_UNBINNED", (1024, 1024), (0, 0), (1024, 1024)))}


@dataclass(frozen=True)
class MkvDevice:
    """What a recording says about its device (k4arecorder's tags; empty or 0 when absent)."""

    serial: str
    sync_mode: str  # STANDALONE, MASTER or SUBORDINATE
    depth_mode: str
    start_offset_ns: int
    subordinate_delay_ns: int


# ----------------------------------------------------------------------------------- calibration
def intrinsics_from_k4a(parameters, mode: DepthMode) -> Intrinsics:
    """The 14 normalised parameters of an Azure Kinect camera (``cx cy fx fy k1 k2 k3 k4 k5 k6 codx
    cody p2 p1``: principal point and focal length divided by the sensor's size, (0, 0) the top-left
    pixel's corner) to the pixel intrinsics of ``mode``, as the Sensor SDK converts them
    (``transformation_get_mode_specific_camera_calibration``, same file as :data:`DEPTH_MODES`):
    times the binned size, minus the crop, minus half a pixel (OpenCV's pixel centres)."""
    cx, cy, fx, fy, k1, k2, k3, k4, k5, k6, _, _, p2, p1 = (float(v) for v in parameters[:14])
    (bw, bh), (ox, oy), (width, height) = mode.binned, mode.crop, mode.size
    return Intrinsics(fx * bw, fy * bh, cx * bw - ox - 0.5, cy * bh - oy - 0.5, width, height,
                      (k1, k2, p1, p2, k3, k4, k5, k6))


def k4a_from_intrinsics(intrinsics: Intrinsics, mode: DepthMode) -> list[float]:
    """The inverse of :func:`intrinsics_from_k4a`: the 14 normalised parameters of ``intrinsics``."""
    k1, k2, p1, p2, k3, k4, k5, k6 = (tuple(intrinsics.distortion) + (0.0,) * 3)[:8]
    (bw, bh), (ox, oy) = mode.binned, mode.crop
    return [(intrinsics.cx + 0.5 + ox) / bw, (intrinsics.cy + 0.5 + oy) / bh, intrinsics.fx / bw, intrinsics.fy / bh,
            k1, k2, k3, k4, k5, k6, 0.0, 0.0, p2, p1]


def _item(table, key: str, kind, where: str, path: Path):
    if not isinstance(table, dict) or key not in table:
        raise MkvError(f"{path}: calibration.json: expected {where}.{key}, it is missing")
    value = table[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        raise MkvError(f"{path}: calibration.json: expected {where}.{key} a {kind.__name__}, got {value!r}")
    return value


def _calibration_json(container, path: Path) -> dict:
    found = [a for a in container.streams.attachments if str(a.name or "").lower() == "calibration.json"]
    if not found:
        raise MkvError(f"{path}: no calibration.json attachment (k4arecorder stores the device calibration there): "
                       "the depth camera's intrinsics are unknown")
    try:
        document = json.loads(bytes(found[0].data or b"").decode("utf-8-sig"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise MkvError(f"{path}: calibration.json is not valid JSON ({exc})") from None
    return document


def depth_intrinsics(document: dict, mode: DepthMode, path: Path) -> Intrinsics:
    """The depth camera's intrinsics in ``mode`` from a parsed ``calibration.json``."""
    information = _item(document, "CalibrationInformation", dict, "the document", path)
    cameras = _item(information, "Cameras", list, "CalibrationInformation", path)
    depth = [c for c in cameras if isinstance(c, dict) and c.get("Location") == _DEPTH_LOCATION]
    if len(depth) != 1:
        raise MkvError(f"{path}: calibration.json: expected one camera with Location {_DEPTH_LOCATION}, "
                       f"got {len(depth)}")
    where = f"the {_DEPTH_LOCATION} camera"
    sensor = (_item(depth[0], "SensorWidth", int, where, path), _item(depth[0], "SensorHeight", int, where, path))
    if sensor != (1024, 1024):
        raise MkvError(f"{path}: calibration.json: expected a 1024x1024 depth sensor (the depth modes are defined "
                       f"on it), got {sensor[0]}x{sensor[1]}")
    intrinsics = _item(depth[0], "Intrinsics", dict, where, path)
    model = _item(intrinsics, "ModelType", str, f"{where}'s Intrinsics", path)
    parameters = _item(intrinsics, "ModelParameters", list, f"{where}'s Intrinsics", path)
    if model not in (_BROWN_CONRADY, _RATIONAL_6KT):
        raise MkvError(f"{path}: calibration.json: expected the depth lens model {_BROWN_CONRADY} or {_RATIONAL_6KT}, "
                       f"got {model!r}")
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in parameters)
    if len(parameters) < 14 or not numbers:
        raise MkvError(f"{path}: calibration.json: expected at least 14 finite ModelParameters "
                       f"(cx cy fx fy k1-k6 codx cody p2 p1), got {parameters!r}")
    if model == _RATIONAL_6KT and any(parameters[10:14]):
        warnings.warn(f"{path}: lens model Rational6KT (pre-retail devices) has a centre of distortion and "
                      "tangential terms OpenCV's model lacks: the centre is ignored, the tangential terms read as "
                      "Brown-Conrady's", stacklevel=4)
    try:
        return intrinsics_from_k4a(parameters, mode)
    except ValueError as exc:
        raise MkvError(f"{path}: calibration.json: {exc}") from None


def _import_av():
    try:
        import av
    except ImportError:
        raise MkvError("reading MKV recordings needs PyAV: pip install 'occlupose[mkv]'") from None
    return av


# ----------------------------------------------------------------------------------- writing (tests, benchmarks)
def write_mkv(path, depth_m, intrinsics: Intrinsics, fps: float = 30.0, *, start_offset_ns: int = 0,
              sync_mode: str = "STANDALONE", subordinate_delay_ns: int = 0, serial: str = "000000000000",
              with_ir: bool = False, calibration: bool = True) -> Path:
    """Write depth frames as an MKV file in k4arecorder's layout, for tests and benchmarks.

    ``depth_m`` is an iterable of ``(H, W)`` float metres (0 = no reading); ``intrinsics`` (of a
    depth mode's size) go into ``calibration.json`` (left out when ``calibration`` is False). The
    DEPTH track is raw big-endian millimetres (FOURCC b16g), preceded by an IR track when
    ``with_ir``; frame ``i`` is at ``i / fps`` s (Matroska's millisecond ticks, as FFmpeg writes).
    """
    av = _import_av()
    mode = next((m for m in DEPTH_MODES.values() if m.size == (intrinsics.width, intrinsics.height)), None)
    if mode is None:
        sizes = ", ".join(f"{m.size[0]}x{m.size[1]}" for m in DEPTH_MODES.values())
        raise ValueError(f"Expected intrinsics of a depth mode's size ({sizes}), "
                         f"got {intrinsics.width}x{intrinsics.height}")
    path, tick = Path(path), Fraction(1, 1_000_000)
    tags = {"K4A_START_OFFSET_NS": str(start_offset_ns), "K4A_WIRED_SYNC_MODE": sync_mode, "K4A_DEPTH_DELAY_NS": "0",
            "K4A_DEVICE_SERIAL_NUMBER": serial}
    if sync_mode == "SUBORDINATE":
        tags["K4A_SUBORDINATE_DELAY_NS"] = str(subordinate_delay_ns)
    with av.open(str(path), "w", format="matroska", options={"allow_raw_vfw": "1"}) as container:
        container.metadata.update(tags)
        streams = []
        for title in ("IR", "DEPTH") if with_ir else ("DEPTH",):
            stream = container.add_stream("rawvideo", rate=round(fps))
            stream.width, stream.height, stream.pix_fmt, stream.time_base = *mode.size, "gray16be", tick
            stream.metadata.update({"title": title, f"K4A_{title}_TRACK": str(len(streams) + 1),
                                    f"K4A_{title}_MODE": mode.name if title == "DEPTH" else "ACTIVE"})
            streams.append(stream)
        if calibration:
            container.add_attachment("calibration.json", "application/octet-stream",
                                     _calibration_document(intrinsics, mode, serial))
        for index, depth in enumerate(depth_m):
            units = depth_units_from_metres(np.asarray(depth), DEPTH_SCALE, f"depth frame {index}")
            for stream, values in zip(streams, (units // 2, units) if with_ir else (units,)):
                packet = av.Packet(values.astype(">u2").tobytes())
                packet.stream, packet.time_base = stream, tick
                packet.pts = packet.dts = round(index * 1_000_000 / fps)
                packet.duration = round(1_000_000 / fps)
                container.mux(packet)
    _mark_gray16be(path, mode.size)
    return path


def _calibration_document(intrinsics: Intrinsics, mode: DepthMode, serial: str) -> bytes:
    model = {"ModelParameterCount": 14, "ModelParameters": k4a_from_intrinsics(intrinsics, mode),
             "ModelType": _BROWN_CONRADY}
    depth = {"Intrinsics": model, "Location": _DEPTH_LOCATION, "Purpose": "CALIBRATION_CameraPurposeDepth",
             "MetricRadius": 1.74, "Rt": {"Rotation": [1, 0, 0, 0, 1, 0, 0, 0, 1], "Translation": [0, 0, 0]},
             "SensorHeight": 1024, "SensorWidth": 1024}
    return json.dumps({"CalibrationInformation": {"Cameras": [depth], "InertialSensors": [],
                                                  "Metadata": {"SerialId": serial}}}).encode()


def _mark_gray16be(path: Path, size: tuple[int, int]) -> None:
    """FFmpeg's Matroska muxer stores raw 16-bit video with no FOURCC (read back as RGB555) and a
    top-down (negative) height; k4arecorder's header says b16g with a positive height. Write that."""
    width, height = size
    data = path.read_bytes()
    written = struct.pack("<IiiHHI", 40, width, -height, 1, 16, 0)  # size, width, height, planes, bits, FOURCC
    wanted = struct.pack("<IiiHH", 40, width, height, 1, 16) + _FOURCC_GRAY16BE
    header = data.find(b"\x1f\x43\xb6\x75")  # the first Cluster: the track headers are before it
    header = len(data) if header < 0 else header
    if written not in data[:header]:
        raise MkvError(f"{path}: FFmpeg did not write the expected video header; cannot mark the depth as b16g")
    path.write_bytes(bytes(data[:header]).replace(written, wanted) + bytes(data[header:]))
