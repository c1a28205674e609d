"""Result files written by the command line and the demo: labels as CSV, poses as JSON lines.

``labels.csv`` (stages 1-2): one row per frame and label, ``frame,timestamp_s,label,n_cells``, the
centre of mass and the bounding box (world metres). ``poses.jsonl`` (stages 1-3): one JSON object
per frame, ``{"frame", "timestamp_s", "people": [PersonPose.as_dict(), ...]}`` (each person: id,
joints, joints_visible, parts_visible, pose, confidence, paused, and the fitted parts: segments
(10 x 2 x 3 axis end points, world metres) and radii (10 x 2)), each line
complete and flushed as soon as its frame is tracked, so a killed run leaves valid lines.
"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["write_labels_csv", "pose_line", "PosesWriter"]

LABELS_HEADER = "frame,timestamp_s,label,n_cells,x,y,z,min_x,min_y,min_z,max_x,max_y,max_z"


def write_labels_csv(path, segmented) -> None:
    """Write the labels of ``segmented`` (an iterable of pipeline results with ``index``,
    ``timestamp_s`` and ``labels.labels``) to ``path``, one row per frame and label."""
    rows = [LABELS_HEADER]
    for seg in segmented:
        for label in seg.labels.labels:
            values = [*label.centre_m, *label.bbox_min_m, *label.bbox_max_m]
            rows.append(f"{seg.index},{seg.timestamp_s:.6f},{label.id},{label.n_cells}," + ",".join(f"{v:.4f}" for v in values))
    Path(path).write_text("\n".join(rows) + "\n")


def pose_line(estimate) -> str:
    """One frame's estimate (a :class:`~occlupose.tracker.FrameEstimate`) as a JSON line (with its newline)."""
    line = {"frame": estimate.index, "timestamp_s": round(estimate.timestamp_s, 6), "people": [p.as_dict() for p in estimate.people]}
    return json.dumps(line) + "\n"


class PosesWriter:
    """Writes ``poses.jsonl``: :meth:`write` appends one complete, flushed line per frame.

    Use as a context manager: ``with PosesWriter(path) as out: out.write(estimate)``.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.n_frames = 0
        self._handle = self.path.open("w", encoding="utf-8")

    def write(self, estimate) -> None:
        self._handle.write(pose_line(estimate))
        self._handle.flush()
        self.n_frames += 1

    def close(self) -> None:
        self._handle.close()

    def __enter__(self) -> "PosesWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
