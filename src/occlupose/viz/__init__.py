"""The viewer's shared pieces: the poses a viewer draws, read from ``poses.jsonl`` or taken from the
tracker, and the colours of people and labels.

The 3D viewer (rerun, the ``viz`` extra) is :mod:`occlupose.viz.rerun_log`; the video fallback (MP4
or GIF with OpenCV and Pillow, no extra) is :mod:`occlupose.viz.video`. Neither is imported here,
so importing this package never needs rerun.
"""

from __future__ import annotations

import colorsys
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..body import N_PARTS
from ..errors import OcclusionPoseError
from ..joints import JOINT_INDEX, N_JOINTS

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


@dataclass(frozen=True, eq=False)
class PersonPose:
    """What a viewer draws of one person in one frame.

    joints_m : (15, 3) world metres; joints_visible : (15,) bool; parts_visible : (10,) bool;
    segments_m : (10, 2, 3) part axis end points (world metres) or None; radii_m : (10, 2) or None.
    """

    id: int
    joints_m: np.ndarray
    joints_visible: np.ndarray
    parts_visible: np.ndarray
    segments_m: np.ndarray | None = None
    radii_m: np.ndarray | None = None

    @classmethod
    def from_estimate(cls, person) -> "PersonPose":
        """From a :class:`~occlupose.tracker.PersonEstimate`."""
        return cls(int(person.id), np.asarray(person.joints_m, dtype=float), np.asarray(person.joints_visible, dtype=bool),
                   np.asarray(person.parts_visible, dtype=bool), person.segments_m, person.radii_m)

    @classmethod
    def from_dict(cls, person: dict, where: str) -> "PersonPose":
        """From one person of a ``poses.jsonl`` line; ``where`` names the file and line in errors."""
        if not isinstance(person, dict) or not isinstance(person.get("id"), int):
            raise ViewerError(f"{where}: expected a person object with an integer 'id', got {str(person)[:80]}")
        joints = _array(person, "joints", (N_JOINTS, 3), where)
        joints_visible = _array(person, "joints_visible", (N_JOINTS,), where).astype(bool)
        parts_visible = _array(person, "parts_visible", (N_PARTS,), where).astype(bool)
        segments = radii = None
        if "segments" in person and "radii" in person:
            segments = _array(person, "segments", (N_PARTS, 2, 3), where)
            radii = _array(person, "radii", (N_PARTS, 2), where)
        return cls(person["id"], joints, joints_visible, parts_visible, segments, radii)


def _array(person: dict, key: str, shape: tuple, where: str) -> np.ndarray:
    if key not in person:
        raise ViewerError(f"{where}: person {person['id']} has no field {key!r}")
    try:
        value = np.asarray(person[key], dtype=float)
    except (TypeError, ValueError):
        raise ViewerError(f"{where}: expected {key!r} of person {person['id']} as numbers with shape {shape}, "
                          f"got {str(person[key])[:60]}") from None
    if value.shape != shape or not np.isfinite(value).all():
        raise ViewerError(f"{where}: expected {key!r} of person {person['id']} as finite numbers with shape {shape}, "
                          f"got shape {value.shape}")
    return value


def read_poses(path) -> dict[int, tuple[PersonPose, ...]]:
    """Read ``poses.jsonl`` (what ``occlupose track`` writes): frame index -> the people of that frame.

    Raises :class:`ViewerError` naming the file and line when a line is not a pose line.
    """
    path = Path(path)
    if not path.is_file():
        raise ViewerError(f"Expected a poses file (occlupose track --out), got {path}: no such file")
    poses = {}
    for number, text in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not text.strip():
            continue
        where = f"{path}:{number}"
        try:
            line = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ViewerError(f"{where}: expected a JSON object per line, got invalid JSON ({exc.msg})") from None
        if not isinstance(line, dict) or not isinstance(line.get("frame"), int) or not isinstance(line.get("people"), list):
            raise ViewerError(f"{where}: expected an object with an integer 'frame' and a list 'people', got {text[:80]}")
        poses[line["frame"]] = tuple(PersonPose.from_dict(p, where) for p in line["people"])
    return poses


def people_of(estimate) -> tuple[PersonPose, ...]:
    """The people of a :class:`~occlupose.tracker.FrameEstimate`, as viewers draw them."""
    return tuple(PersonPose.from_estimate(p) for p in estimate.people)
