"""Reading and writing depth recordings (the edge of the package: kernels never import it).

:func:`open_recording` is the one place that tells the formats apart; each reader (``sequence``,
``inria``, ``rosbag``, ``mkv``) builds on :mod:`occlupose.io.recording` and imports no other reader.
"""

from pathlib import Path

from ..errors import SequenceFormatError
from .depth_png import read_depth_png, write_depth_png
from .inria import InriaSequenceReader
from .mkv import CAMERAS_TOML, MkvReader, MkvRigReader, is_mkv, is_mkv_rig
from .recording import DepthRecording, Frame, GroundTruth, SequenceInfo, SkippedFrameWarning
from .rosbag import RosbagReader, is_rosbag
from .sequence import SequenceReader, SequenceWriter, read_groundtruth, read_sequence_info


def open_recording(path, strict: bool = False, topic: str | None = None, info_topic: str | None = None,
                   camera_pose=None) -> DepthRecording:
    """Open a recording: a native sequence folder (``sequence.toml``), a folder in the paper's (Inria)
    dataset layout (``rgb_depth_pos.txt``), a ROS bag (``topic`` and ``info_topic`` are for bags only,
    see :class:`~occlupose.io.rosbag.RosbagReader`), an Azure Kinect / Orbbec ``.mkv`` file, or a
    folder of synchronised ``.mkv`` files with their ``cameras.toml`` (see :mod:`occlupose.io.mkv`).
    ``camera_pose`` places the camera of a bag or of one ``.mkv`` file. A folder that is none of
    these is read as a native sequence, whose reader says what is missing."""
    path = Path(path)
    if is_rosbag(path):
        return RosbagReader(path, topic, info_topic, camera_pose, strict=strict)
    if topic or info_topic:
        raise SequenceFormatError(f"Expected a ROS bag with --topic or --info-topic; {path} is not one")
    if is_mkv(path):
        return MkvReader(path, camera_pose, strict=strict)
    if camera_pose:
        rig = f" (the poses of its cameras are in its {CAMERAS_TOML})" if is_mkv_rig(path) else ""
        raise SequenceFormatError(f"Expected a ROS bag or an .mkv file with --camera-pose; {path} is neither{rig}")
    if is_mkv_rig(path):
        return MkvRigReader(path, strict=strict)
    if (path / "sequence.toml").exists() or not (path / "rgb_depth_pos.txt").exists():
        return SequenceReader(path, strict=strict)
    return InriaSequenceReader(path, strict=strict)


__all__ = ["read_depth_png", "write_depth_png", "DepthRecording", "Frame", "GroundTruth", "SequenceInfo",
           "SequenceReader", "SequenceWriter", "SkippedFrameWarning", "open_recording", "read_groundtruth",
           "read_sequence_info"]
