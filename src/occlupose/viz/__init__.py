"""The viewer's shared pieces: the poses a viewer draws, read from ``poses.jsonl`` or taken from the
tracker, and the colours of people and labels.

The 3D viewer (rerun, the ``viz`` extra) is :mod:`occlupose.viz.rerun_log`; the video fallback (MP4
or GIF with OpenCV and Pillow, no extra) is :mod:`occlupose.viz.video`. Neither is imported here,
so importing this package never needs rerun.
"""

from __future__ import annotations

import colorsys


from ..errors import OcclusionPoseError
from ..io.export import ExportError
from ..pose import PersonPose
from ..io.export import read_poses as _read_poses
from ..joints import JOINT_INDEX

__all__ = ["ViewerError", "PersonPose", "read_poses", "people_of", "label_colour", "BONE_INDEX", "TRUTH_COLOUR",
           "HIDDEN_COLOUR"]

#: The skeleton's 14 bones as pairs of joint indices (:data:`~occlupose.joints.JOINT_NAMES` order).
BONE_INDEX: tuple[tuple[int, int], ...] = tuple((JOINT_INDEX[a], JOINT_INDEX[b]) for a, b in (
    ("head", "neck"), ("neck", "torso"), ("neck", "left_shoulder"), ("neck", "right_shoulder"),
    ("left_shoulder", "left_elbow"), ("left_elbow", "left_hand"), ("right_shoulder", "right_elbow"),
    ("right_elbow", "right_hand"), ("torso", "left_hip"), ("torso", "right_hip"), ("left_hip", "left_knee"),
    ("left_knee", "left_foot"), ("right_hip", "right_knee"), ("right_knee", "right_foot")))
#: RGB of the ground truth's skeleton (white) and of hidden joints and parts (grey).
TRUTH_COLOUR = (255, 255, 255)
HIDDEN_COLOUR = (150, 150, 150)


class ViewerError(OcclusionPoseError):
    """A viewer's input is unusable, or its optional dependency is missing."""


def label_colour(label_id: int) -> tuple[int, int, int]:
    """RGB of a label or person ID: saturated hues spread by the golden ratio (0 is black: no label)."""
    if label_id == 0:
        return (0, 0, 0)
    hue = (label_id * 0.618033988749895) % 1.0
    return tuple(int(round(255 * c)) for c in colorsys.hsv_to_rgb(hue, 0.85, 1.0))


def read_poses(path) -> dict[int, tuple[PersonPose, ...]]:
    """Read ``poses.jsonl`` (what ``occlupose track`` writes) with :func:`occlupose.io.export.read_poses`:
    frame index -> the people of that frame. Its errors (naming the file and line) are raised as
    :class:`ViewerError`."""
    try:
        poses = _read_poses(path)
    except ExportError as exc:
        raise ViewerError(str(exc)) from None
    return {frame.index: frame.people for frame in poses.frames}


def people_of(estimate) -> tuple[PersonPose, ...]:
    """The people of a :class:`~occlupose.tracker.FrameEstimate`, as :func:`read_poses` gives them."""
    return tuple(estimate.people)
