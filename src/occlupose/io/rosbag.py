"""ROS 1 and ROS 2 bags of depth images, read like a sequence folder.

A bag is a ROS 1 ``.bag`` file or a ROS 2 folder (``metadata.yaml`` with ``.db3`` or ``.mcap``
storage; a ``.db3``/``.mcap`` file stands for its folder). One depth topic is read
(``sensor_msgs/Image``, encodings ``16UC1``/``mono16`` in millimetres or ``32FC1`` in metres), with
the ``sensor_msgs/CameraInfo`` of the same camera (the image topic's sibling ``camera_info``, or
``info_topic``) for the intrinsics: K, and D for the ``plumb_bob`` (5) / ``rational_polynomial`` (8) models.
Frame times are the image header stamps (the bag's record times when the stamps do not increase),
in seconds from the first image; ``info.fps`` is one over their median step.

A bag has no world pose for the camera: it comes from a :class:`CameraPose` (``--camera-pose``), or
else from the floor (:func:`place_camera`). ``rosbags`` is imported only here, when a bag is opened.
"""

from __future__ import annotations

import warnings
from functools import partial
from pathlib import Path

import numpy as np

from ..camera import Camera, Intrinsics
from ..errors import DepthImageError, SequenceFormatError
from .depth_png import metres_from_depth_units
from .recording import DepthRecording, Frame, SequenceInfo

__all__ = ["RosbagReader", "RosbagError", "is_rosbag", "CameraPose", "FloorFit", "place_camera", "fit_floor",
           "T_world_camera_from_floor", "camera_from_info", "depth_from_image", "DEPTH_ENCODINGS"]

#: Depth encodings read, with their numpy type and metres per unit.
DEPTH_ENCODINGS = {"16UC1": ("u2", 0.001), "mono16": ("u2", 0.001), "32FC1": ("f4", 1.0)}
#: ``info.fps`` of a bag with a single image.
SINGLE_FRAME_FPS = 30.0
_IMAGE = "sensor_msgs/msg/Image"
_INFO = "sensor_msgs/msg/CameraInfo"
_ROS2_SUFFIXES = (".db3", ".mcap")


class RosbagError(SequenceFormatError):
    """A bag cannot be read as a depth recording (or rosbags is not installed)."""


def is_rosbag(path) -> bool:
    """Whether ``path`` looks like a bag: a ``.bag``/``.db3``/``.mcap`` file or a folder with ``metadata.yaml``."""
    path = Path(path)
    if path.is_file():
        return path.suffix in (".bag", *_ROS2_SUFFIXES)
    return path.is_dir() and (path / "metadata.yaml").is_file()


def _bag_path(path: Path) -> Path:
    if path.is_file() and path.suffix in _ROS2_SUFFIXES:
        if not (path.parent / "metadata.yaml").is_file():
            raise RosbagError(f"{path}: a ROS 2 storage file needs the metadata.yaml of its folder, {path.parent} has none")
        return path.parent
    if not is_rosbag(path):
        raise RosbagError(f"{path}: expected a ROS 1 .bag file or a ROS 2 bag folder (with metadata.yaml)")
    return path


def _open_bag(path: Path):
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise RosbagError("reading ROS bags needs rosbags: pip install 'occlupose[ros]'") from None
    bag = AnyReader([path], default_typestore=get_typestore(Stores.LATEST))  # for ROS 2 bags without type definitions
    try:
        bag.open()
    except Exception as exc:  # rosbags raises its own reader errors, KeyError and ValueError on corrupt files
        raise RosbagError(f"{path}: cannot be read as a bag ({type(exc).__name__}: {exc})") from None
    return bag


def _first_message(bag, connection):
    for _, _, raw in bag.messages(connections=[connection]):
        return bag.deserialize(raw, connection.msgtype)
    return None


def _choose_topic(bag, path: Path, topic: str | None) -> str:
    images = sorted({c.topic for c in bag.connections if c.msgtype == _IMAGE})
    if topic is not None:
        if topic not in images:
            raise RosbagError(f"{path}: expected --topic among the image topics {images}, got {topic!r}")
        return topic
    depth = [t for t in images if _is_depth_topic(bag, t)]
    if len(depth) == 1:
        return depth[0]
    if not depth:
        raise RosbagError(f"{path}: no depth image topic (encodings {', '.join(DEPTH_ENCODINGS)}); image topics: {images}")
    raise RosbagError(f"{path}: several depth topics, choose one with --topic: {', '.join(depth)}")


def _is_depth_topic(bag, topic: str) -> bool:
    connection = next(c for c in bag.connections if c.topic == topic)
    message = _first_message(bag, connection)
    return message is not None and message.encoding in DEPTH_ENCODINGS


def _stamp_ns(message) -> int:
    stamp = message.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _times_s(stamps_ns: np.ndarray, logged_ns: np.ndarray, path: Path) -> np.ndarray:
    """Seconds from the first frame: header stamps when they increase, else record times."""
    for times in (stamps_ns, logged_ns):
        if len(times) == 1 or (np.diff(times) > 0).all():
            return (times - times[0]) / 1e9
    raise RosbagError(f"{path}: neither the image header stamps nor the bag's record times increase from frame to frame")


from .placement import CameraPose, FloorFit, T_world_camera_from_floor, fit_floor, place_camera  # noqa: F401  (re-exported)


# ----------------------------------------------------------------------------------- messages
def camera_from_info(message, name: str, topic: str) -> Camera:
    """A ``sensor_msgs/CameraInfo`` (ROS 1 ``K``/``D`` or ROS 2 ``k``/``d``) to a :class:`Camera` at the origin.

    The camera's ``depth_scale`` is 0.001 (millimetres), the native format's, whatever the encoding.
    """
    k = np.asarray(getattr(message, "k", getattr(message, "K", None)), dtype=np.float64)
    d = [float(v) for v in getattr(message, "d", getattr(message, "D", []))]
    if k.shape != (9,) or not np.isfinite(k).all():
        raise RosbagError(f"{topic}: expected K as 9 finite numbers, got {k.tolist()}")
    model = message.distortion_model
    distortion = (d + [0.0] * 5)[:5]
    if model == "rational_polynomial" and len(d) >= 8 and not any(d[8:]):
        distortion = d[:8]  # k1 k2 p1 p2 k3 k4 k5 k6, OpenCV's rational model (an Azure Kinect's ROS driver)
    elif any(d) and (model not in ("plumb_bob", "rational_polynomial") or any(d[5:])):
        warnings.warn(f"{topic}: distortion model {model!r} with D={d} is neither Brown-Conrady (k1, k2, p1, p2, k3) "
                      "nor rational (k1 k2 p1 p2 k3 k4 k5 k6); it is ignored (an ideal pinhole is used)", stacklevel=3)
        distortion = [0.0] * 5
    try:
        intrinsics = Intrinsics(float(k[0]), float(k[4]), float(k[2]), float(k[5]), int(message.width),
                                int(message.height), tuple(distortion))
    except ValueError as exc:
        raise RosbagError(f"{topic}: {exc}") from None
    return Camera(name, intrinsics)


def depth_from_image(message, shape: tuple[int, int], topic: str) -> np.ndarray:
    """A depth ``sensor_msgs/Image`` to ``(H, W)`` float32 metres (0 = no reading: 0, NaN, inf, negative)."""
    if message.encoding not in DEPTH_ENCODINGS:
        raise DepthImageError(f"{topic}: expected a depth encoding among {', '.join(DEPTH_ENCODINGS)}, got {message.encoding!r}")
    kind, scale = DEPTH_ENCODINGS[message.encoding]
    height, width = int(message.height), int(message.width)
    if (height, width) != tuple(shape):
        raise DepthImageError(f"{topic}: expected an image of {shape[1]}x{shape[0]} (the CameraInfo's), got {width}x{height}")
    dtype = np.dtype((">" if message.is_bigendian else "<") + kind)
    data, step = np.asarray(message.data, dtype=np.uint8), int(message.step)
    if step < width * dtype.itemsize or data.size < step * height:
        raise DepthImageError(f"{topic}: expected {height} rows of at least {width * dtype.itemsize} bytes, "
                              f"got step {step} and {data.size} bytes")
    rows = data[: step * height].reshape(height, step)[:, : width * dtype.itemsize]
    values = np.ascontiguousarray(rows).view(dtype).reshape(height, width)
    if kind == "u2":
        return metres_from_depth_units(values, scale)
    depth = values.astype(np.float32)
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth


def _info_topic(bag, path: Path, topic: str, info_topic: str | None) -> str:
    infos = sorted({c.topic for c in bag.connections if c.msgtype == _INFO})
    wanted = info_topic or topic.rsplit("/", 1)[0] + "/camera_info"
    if wanted not in infos:
        raise RosbagError(f"{path}: no CameraInfo on {wanted} for {topic}; pass --info-topic, CameraInfo topics: {infos}")
    return wanted


def _camera_name(topic: str) -> str:
    parts = [p for p in topic.split("/") if p]
    return "_".join(parts[:-1] or parts) or "depth"


# ----------------------------------------------------------------------------------- the reader
class RosbagReader(DepthRecording):
    """One depth topic of a ROS 1 or ROS 2 bag, with :class:`SequenceReader`'s interface.

    ``cameras`` holds one :class:`Camera` placed by ``camera_pose`` or by the floor seen in the
    first frame (``placement`` says how); ``groundtruth()`` is None. Frames are read lazily; a bad
    image is skipped and counted (``skipped``), or raises with ``strict=True``.
    """

    def __init__(self, path, topic: str | None = None, info_topic: str | None = None,
                 camera_pose: CameraPose | None = None, strict: bool = False, seed: int = 0):
        self.folder = _bag_path(Path(path))
        self.strict = strict
        self.skipped: list[tuple[int, str]] = []
        self._bag = _open_bag(self.folder)
        self.topic = _choose_topic(self._bag, self.folder, topic)
        self.info_topic = _info_topic(self._bag, self.folder, self.topic, info_topic)
        self._connections = [c for c in self._bag.connections if c.topic == self.topic]
        self._index_frames()
        info = _first_message(self._bag, next(c for c in self._bag.connections if c.topic == self.info_topic))
        camera = camera_from_info(info, _camera_name(self.topic), self.info_topic)
        self._shape = camera.shape
        camera, self.placement = place_camera(camera, self._first_depth(), camera_pose, seed=seed)
        steps = np.diff(self.timestamps_s)
        fps = 1.0 / float(np.median(steps)) if len(steps) else SINGLE_FRAME_FPS
        self.info = SequenceInfo(fps, len(self.timestamps_s), (camera,), None)

    def _index_frames(self) -> None:
        """One pass over the images: record time, header stamp and rank among equal record times."""
        logged, stamps, self._rank = [], [], []
        for _, logged_ns, raw in self._bag.messages(connections=self._connections):
            message = self._bag.deserialize(raw, _IMAGE)
            self._rank.append(self._rank[-1] + 1 if logged and logged[-1] == logged_ns else 0)
            logged.append(logged_ns)
            stamps.append(_stamp_ns(message))
        if not logged:
            raise RosbagError(f"{self.folder}: topic {self.topic} has no messages")
        self._logged_ns = np.array(logged, dtype=np.int64)
        self.start_ns = int(stamps[0])  # header stamp of the first image (ns since the epoch)
        self.timestamps_s = _times_s(np.array(stamps, dtype=np.int64), self._logged_ns, self.folder)

    def _first_depth(self) -> np.ndarray:
        depth = self._first_readable(lambda i: self.frame(i).depth_m[_camera_name(self.topic)], len(self._logged_ns))
        if depth is None:
            raise RosbagError(f"{self.folder}: none of the first images of {self.topic} could be decoded as depth")
        return depth

    def _decode(self, index: int, raw) -> Frame:
        message = self._bag.deserialize(raw, _IMAGE)
        depth = depth_from_image(message, self._shape, f"{self.topic} frame {index}")
        return Frame(index, float(self.timestamps_s[index]), {_camera_name(self.topic): depth})

    def frame(self, index: int) -> Frame:
        """Read frame ``index``; raises :class:`DepthImageError` when its image is not a readable depth image."""
        if not 0 <= index < len(self._logged_ns):
            raise IndexError(f"Expected a frame index in 0..{len(self._logged_ns) - 1}, got {index}")
        logged_ns = int(self._logged_ns[index])
        found = self._bag.messages(connections=self._connections, start=logged_ns, stop=logged_ns + 1)
        for rank, (_, _, raw) in enumerate(found):
            if rank == self._rank[index]:
                return self._decode(index, raw)
        raise RosbagError(f"{self.folder}: frame {index} of {self.topic} is no longer in the bag")

    def __iter__(self):
        """Frames in order, in one pass over the bag (bad images skipped, see the class)."""
        messages = self._bag.messages(connections=self._connections)
        return self._counted((index, partial(self._decode, index, raw)) for index, (_, _, raw) in enumerate(messages))

    def groundtruth(self):
        return None

    def close(self) -> None:
        self._bag.close()
