"""Pictures of a recording: one depth frame with the ground-truth skeleton drawn on it.

Visible joints are filled green dots, hidden joints hollow red circles; bones are drawn between
the 15 joints. Used for the suite's pictures in ``docs/suite.md``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..io import open_recording
from ..joints import JOINT_INDEX

__all__ = ["draw_skeletons", "preview_frame", "save_preview", "BONES"]

BONES = [("head", "neck"), ("neck", "torso"), ("neck", "left_shoulder"), ("neck", "right_shoulder"),
         ("left_shoulder", "left_elbow"), ("left_elbow", "left_hand"), ("right_shoulder", "right_elbow"),
         ("right_elbow", "right_hand"), ("torso", "left_hip"), ("torso", "right_hip"), ("left_hip", "left_knee"),
         ("left_knee", "left_foot"), ("right_hip", "right_knee"), ("right_knee", "right_foot")]


def _colourise(depth_m: np.ndarray, near=0.5, far=5.0) -> np.ndarray:
    scaled = np.clip((depth_m - near) / (far - near), 0, 1)
    image = cv2.applyColorMap((255 * (1 - scaled)).astype(np.uint8), cv2.COLORMAP_BONE)
    image[depth_m <= 0] = (40, 0, 40)  # no reading: dark purple
    return image


def draw_skeletons(depth_m: np.ndarray, camera, positions_m: np.ndarray, visible: np.ndarray, title: str | None = None) -> np.ndarray:
    """``(H, W, 3)`` uint8 BGR: the depth image with people's joints ``(P, 15, 3)`` drawn on it;
    ``visible : (P, 15)`` bool marks which joints the camera sees (the others are hollow red)."""
    image = _colourise(depth_m)
    for points, seen in zip(positions_m, visible):
        if np.isnan(points).all():
            continue
        uv, z = camera.project(points)
        ok = np.isfinite(uv).all(axis=1) & (z > 0)
        pix = {name: tuple(int(round(c)) for c in uv[i]) for name, i in JOINT_INDEX.items() if ok[i]}
        for a, b in BONES:
            if a in pix and b in pix:
                cv2.line(image, pix[a], pix[b], (0, 200, 255), 2, cv2.LINE_AA)
        for name, i in JOINT_INDEX.items():
            if name in pix:
                if seen[i]:
                    cv2.circle(image, pix[name], 5, (0, 220, 0), -1, cv2.LINE_AA)
                else:
                    cv2.circle(image, pix[name], 6, (0, 0, 255), 2, cv2.LINE_AA)
    if title:
        cv2.putText(image, title, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
    return image


def preview_frame(sequence_dir, frame: int, camera: str | None = None, title: str | None = None) -> np.ndarray:
    """``(H, W, 3)`` uint8 BGR picture of ``frame`` of a recording with its ground truth drawn."""
    reader = open_recording(sequence_dir)
    cam = reader.cameras[0] if camera is None else reader.info.camera(camera)
    truth = reader.groundtruth()
    positions = truth.positions_m[frame] if truth is not None else np.zeros((0, 15, 3))
    visible = truth.visible[frame] if truth is not None else np.zeros((0, 15), bool)
    return draw_skeletons(reader.frame(frame).depth_m[cam.name], cam, positions, visible, title)


def save_preview(sequence_dir, frame: int, path, camera: str | None = None, title: str | None = None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), preview_frame(sequence_dir, frame, camera, title))
    return path
