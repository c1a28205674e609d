"""Live depth from an Intel RealSense camera (``pyrealsense2``, the optional extra ``occlupose[realsense]``).

:class:`RealSenseSource` streams z16 depth frames (metres per unit: the device's depth scale) with the
stream's intrinsics, and is a :class:`occlupose.live.LiveSource`. The conversions from pyrealsense2's
objects are pure functions (:func:`camera_from_intrinsics`, :func:`frame_from_depth_frame`) that only
read attributes, so they are tested without the library or a device.

Distortion models (``rs.intrinsics.model``): ``none`` and any model with all-zero coefficients are
a pinhole; ``brown_conrady`` is OpenCV's (k1, k2, p1, p2, k3), taken as is; ``modified_brown_conrady``
(radial then tangential terms on the radially distorted point) is approximated by Brown-Conrady with
the same coefficients; ``inverse_brown_conrady``, ``ftheta`` and ``kannala_brandt4`` with non-zero
coefficients cannot be represented and are dropped with a warning (D4xx depth streams report zero
coefficients: their depth is rectified).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Iterator

import numpy as np

from ..camera import Camera, Intrinsics
from ..errors import OcclusionPoseError
from .placement import CameraPose, place_camera
from .recording import Frame

__all__ = ["RealSenseError", "RealSenseSource", "camera_from_intrinsics", "depth_from_depth_frame", "frame_from_depth_frame",
           "import_pyrealsense2", "NO_DEVICE"]

NO_DEVICE = "no RealSense device found (is it plugged in? `rs-enumerate-devices` lists them)"
_HINT = "live RealSense needs pyrealsense2: pip install 'occlupose[realsense]'"
_EXACT, _APPROXIMATE = {"brown_conrady"}, {"modified_brown_conrady"}


class RealSenseError(OcclusionPoseError, RuntimeError):
    """pyrealsense2 is missing, no device is found, or the device stops sending frames."""


def import_pyrealsense2():
    """The ``pyrealsense2`` module, or :class:`RealSenseError` with the install hint (missing
    library, or a library that cannot load, e.g. without the system's libusb)."""
    try:
        import pyrealsense2
    except ImportError as exc:  # ModuleNotFoundError, or "libusb-1.0.so.0: cannot open shared object file"
        reason = "" if isinstance(exc, ModuleNotFoundError) else f" (it does not load: {exc})"
        raise RealSenseError(_HINT + reason) from None
    except OSError as exc:
        raise RealSenseError(f"{_HINT} (it does not load: {exc})") from None
    return pyrealsense2


def _model_name(model) -> str:
    """``rs.distortion.brown_conrady`` (a pybind11 enum, or its text) to ``"brown_conrady"``."""
    return str(getattr(model, "name", model)).rsplit(".", 1)[-1]


def camera_from_intrinsics(intrinsics, depth_scale: float, name: str = "realsense") -> Camera:
    """An ``rs.intrinsics`` (``width``, ``height``, ``ppx``, ``ppy``, ``fx``, ``fy``, ``model``,
    ``coeffs``) and the device's depth scale (metres per unit) to a :class:`Camera` at the origin."""
    coeffs = [float(c) for c in intrinsics.coeffs]
    if len(coeffs) < 5:
        raise RealSenseError(f"expected 5 distortion coefficients in the intrinsics, got {coeffs}")
    model, distortion = _model_name(intrinsics.model), tuple(coeffs[:5])
    if any(distortion) and model not in _EXACT:
        if model in _APPROXIMATE:
            warnings.warn(f"RealSense distortion model {model} is approximated by Brown-Conrady", stacklevel=2)
        else:
            warnings.warn(f"RealSense distortion model {model} with coefficients {coeffs} cannot be represented; "
                          "an ideal pinhole is used", stacklevel=2)
            distortion = (0.0,) * 5
    intr = Intrinsics(float(intrinsics.fx), float(intrinsics.fy), float(intrinsics.ppx), float(intrinsics.ppy),
                      int(intrinsics.width), int(intrinsics.height), distortion)
    return Camera(name, intr, depth_scale=float(depth_scale))


def depth_from_depth_frame(depth_frame, camera: Camera) -> np.ndarray:
    """A z16 ``rs.depth_frame`` (``get_data()``: a buffer of uint16, ``get_width()``, ``get_height()``)
    to ``(H, W)`` float32 metres (0 = no reading), with the camera's depth scale."""
    width, height = int(depth_frame.get_width()), int(depth_frame.get_height())
    if (height, width) != camera.shape:
        raise RealSenseError(f"expected a depth frame of {camera.shape[1]}x{camera.shape[0]}, got {width}x{height}")
    units = np.frombuffer(depth_frame.get_data(), dtype=np.uint16)
    if units.size != width * height:
        raise RealSenseError(f"expected {width * height} z16 depth values, got {units.size}")
    return units.reshape(height, width).astype(np.float32) * np.float32(camera.depth_scale)


def frame_from_depth_frame(depth_frame, camera: Camera, index: int, first_ms: float) -> Frame:
    """A :class:`Frame` of ``camera`` at ``(get_timestamp() - first_ms) / 1000`` seconds."""
    timestamp_s = (float(depth_frame.get_timestamp()) - first_ms) / 1000.0
    return Frame(index, timestamp_s, {camera.name: depth_from_depth_frame(depth_frame, camera)})


class RealSenseSource:
    """The depth stream of a RealSense device (the first, or ``serial``), ``width`` x ``height`` at ``fps``.

    Its camera is placed by ``camera_pose``, else by the floor in the first frame
    (:func:`occlupose.io.rosbag.place_camera`; ``placement`` says how). Frame times are the device's
    timestamps, in seconds from the first frame.
    """

    grid = None

    def __init__(self, serial: str | None = None, width: int = 640, height: int = 480, fps: int = 30,
                 camera_pose: CameraPose | None = None, timeout_s: float = 5.0):
        rs = import_pyrealsense2()
        if len(rs.context().query_devices()) == 0:
            raise RealSenseError(NO_DEVICE)
        config = rs.config()
        if serial:
            config.enable_device(serial)
        config.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        self._pipeline, self.fps, self.timeout_s, self._closed = rs.pipeline(), float(fps), timeout_s, False
        try:
            profile = self._pipeline.start(config)
        except RuntimeError as exc:
            raise RealSenseError(f"cannot start the RealSense depth stream ({width}x{height} z16 at {fps} fps"
                                 f"{', serial ' + serial if serial else ''}): {exc}") from None
        scale = profile.get_device().first_depth_sensor().get_depth_scale()
        intrinsics = profile.get_stream(rs.stream.depth).as_video_stream_profile().get_intrinsics()
        camera = camera_from_intrinsics(intrinsics, scale)
        first = self._next_depth_frame()
        self._first_ms = float(first.get_timestamp())
        placed, self.placement = place_camera(camera, depth_from_depth_frame(first, camera), camera_pose)
        self.cameras = (placed,)

    def _next_depth_frame(self):
        deadline = time.monotonic() + self.timeout_s
        while not self._closed:
            try:
                frames = self._pipeline.wait_for_frames(250)
            except RuntimeError as exc:  # a timeout, or the device gone
                if time.monotonic() > deadline:
                    raise RealSenseError(f"no depth frame from the RealSense for {self.timeout_s:g} s ({exc})") from None
                continue
            depth = frames.get_depth_frame()
            if depth:
                return depth
        return None

    def frames(self) -> Iterator[Frame]:
        index = 0
        while (depth := self._next_depth_frame()) is not None:
            yield frame_from_depth_frame(depth, self.cameras[0], index, self._first_ms)
            index += 1

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self._pipeline.stop()
            except RuntimeError:
                pass  # already stopped
