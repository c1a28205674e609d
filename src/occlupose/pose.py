"""One person's pose in one frame: the record the tracker writes and ``poses.jsonl``'s readers read.

:class:`PersonPose` is both: :class:`~occlupose.tracker.Tracker` returns it in each
:class:`~occlupose.tracker.FrameEstimate`, :meth:`PersonPose.as_dict` is the line ``occlupose track``
writes (:mod:`occlupose.io.results`), and :meth:`PersonPose.from_dict` reads it back
(:func:`occlupose.io.export.read_poses`, the viewers), so a pose read back is the pose written, to
the file's rounding (4 decimals for metres, 5 for the pose's radians).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .body import N_DOF, N_PARTS
from .joints import N_JOINTS

__all__ = ["PersonPose"]


@dataclass(frozen=True, eq=False)
class PersonPose:
    """One person in one frame: ``joints_m (15, 3)`` world metres (z up), ``joints_visible (15,)`` bool,
    ``pose (25,)`` (:data:`occlupose.body.DOF_NAMES`), ``confidence`` in [0, 1] (how well the estimated
    body explains the person's depth pixels, :meth:`~occlupose.hypotheses.Likelihood.agreement`; 0 while
    paused), ``paused`` (the torso is hidden and the pose held), ``parts_visible (10,)`` bool, and the
    fitted body's parts: ``segments_m (10, 2, 3)`` axis end points (world metres, proximal then distal,
    :data:`~occlupose.body.PART_NAMES` order) and ``radii_m (10, 2)`` (what the renderer draws).
    ``parts_visible``, ``segments_m`` and ``radii_m`` are None when read from a line without them."""

    id: int
    joints_m: np.ndarray
    joints_visible: np.ndarray
    pose: np.ndarray
    confidence: float
    paused: bool
    parts_visible: np.ndarray | None = None
    segments_m: np.ndarray | None = None
    radii_m: np.ndarray | None = None

    def as_dict(self) -> dict:
        """The JSON object of one person on a line of ``poses.jsonl``."""
        out = {"id": int(self.id), "joints": np.round(self.joints_m, 4).tolist(),
               "joints_visible": np.asarray(self.joints_visible).astype(int).tolist()}
        if self.parts_visible is not None:
            out["parts_visible"] = np.asarray(self.parts_visible).astype(int).tolist()
        out.update({"pose": np.round(self.pose, 5).tolist(), "confidence": round(float(self.confidence), 4),
                    "paused": bool(self.paused)})
        if self.segments_m is not None and self.radii_m is not None:
            out["segments"] = np.round(self.segments_m, 4).tolist()
            out["radii"] = np.round(self.radii_m, 4).tolist()
        return out

    @classmethod
    def from_dict(cls, data) -> "PersonPose":
        """Read :meth:`as_dict`'s object back; raises ValueError saying which field is wrong and how."""
        if not isinstance(data, dict):
            raise ValueError(f"expected each person a JSON object, got {type(data).__name__}")
        paused = data.get("paused", False)
        if not isinstance(paused, bool):
            raise ValueError(f"expected 'paused' true or false, got {paused!r}")
        parts_visible = _array(data, "parts_visible", (N_PARTS,)) != 0 if "parts_visible" in data else None
        segments = radii = None
        if "segments" in data and "radii" in data:
            segments, radii = _array(data, "segments", (N_PARTS, 2, 3)), _array(data, "radii", (N_PARTS, 2))
        return cls(int(number(data, "id", int)), _array(data, "joints", (N_JOINTS, 3)),
                   _array(data, "joints_visible", (N_JOINTS,)) != 0, _array(data, "pose", (N_DOF,)),
                   float(number(data, "confidence")), paused, parts_visible, segments, radii)


def _array(data: dict, key: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        value = np.asarray(data[key], dtype=np.float64)
    except KeyError:
        raise ValueError(f"expected a person with {key!r}, got the fields {sorted(data)}") from None
    except (TypeError, ValueError):
        raise ValueError(f"expected {key!r} a {'x'.join(map(str, shape))} array of numbers") from None
    if value.shape != shape or not np.isfinite(value).all():
        raise ValueError(f"expected {key!r} a finite {'x'.join(map(str, shape))} array, got shape {value.shape}")
    return value


def number(data: dict, key: str, kind=(int, float)) -> float:
    """``data[key]``, a finite number (an integer when ``kind`` is int; JSON's true/false are not numbers)."""
    value = data.get(key)
    if isinstance(value, bool) or not isinstance(value, kind) or not math.isfinite(value):
        raise ValueError(f"expected {key!r} a finite {'integer' if kind is int else 'number'}, got {value!r}")
    return value
