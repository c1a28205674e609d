"""The video fallback of the viewer: one camera's depth images with the tracked skeletons drawn on
them, as an MP4 (OpenCV, 'mp4v') or a GIF (Pillow); no extra needed.

Each person's skeleton is projected through the camera (:meth:`~occlupose.camera.Camera.project`)
in the person's colour (the colour the 3D viewer gives the ID): visible joints filled, hidden joints
(``joints_visible`` 0) hollow circles, the ID written by the head; the ground truth, when asked
for, in thin white lines under it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from . import BONE_INDEX, TRUTH_COLOUR, ViewerError, label_colour, read_poses

__all__ = ["VideoOptions", "colourise_depth", "draw_skeleton", "draw_frame", "render_video", "VIDEO_SUFFIXES"]

VIDEO_SUFFIXES = (".mp4", ".gif")
#: Pixel coordinates are clipped to this many pixels outside the image before drawing.
_MARGIN_PX = 4096


@dataclass(frozen=True)
class VideoOptions:
    """``near_m``, ``far_m``: the depth range of the colour map (metres); ``fps``: frames per second
    of the video (None: the recording's); ``joint_radius_px``: the joints' circles."""

    near_m: float = 0.5
    far_m: float = 6.0
    fps: float | None = None
    joint_radius_px: int = 5

    def __post_init__(self):
        if not (isinstance(self.near_m, (int, float)) and isinstance(self.far_m, (int, float)) and 0 <= self.near_m < self.far_m):
            raise ValueError(f"Expected 0 <= near_m < far_m (metres), got near_m {self.near_m!r} and far_m {self.far_m!r}")
        if self.fps is not None and not (isinstance(self.fps, (int, float)) and 0 < self.fps <= 1000):
            raise ValueError(f"Expected fps in (0, 1000] or None, got {self.fps!r}")
        if isinstance(self.joint_radius_px, bool) or not isinstance(self.joint_radius_px, int) or not 1 <= self.joint_radius_px <= 50:
            raise ValueError(f"Expected joint_radius_px an integer in 1..50, got {self.joint_radius_px!r}")


def _bgr(rgb) -> tuple[int, int, int]:
    return (int(rgb[2]), int(rgb[1]), int(rgb[0]))


def colourise_depth(depth_m: np.ndarray, near_m: float = 0.5, far_m: float = 6.0) -> np.ndarray:
    """``(H, W, 3)`` uint8 BGR of a depth image ``(H, W)`` metres: near bright, far dark (OpenCV's
    BONE map, so coloured skeletons stand out); no reading (0) is black."""
    depth = np.asarray(depth_m, dtype=np.float32)
    scaled = np.clip((depth - near_m) / (far_m - near_m), 0.0, 1.0)
    image = cv2.applyColorMap((255 * (1.0 - scaled)).astype(np.uint8), cv2.COLORMAP_BONE)
    image[depth <= 0] = 0
    return image


def _pixels(camera, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Integer pixels ``(N, 2)`` of world points ``(N, 3)`` and ``(N,)`` bool: in front of the camera."""
    uv, z = camera.project(points_m)
    ok = np.isfinite(uv).all(axis=1) & (z > 0)
    limit = np.array([camera.intrinsics.width, camera.intrinsics.height]) + _MARGIN_PX
    return np.clip(np.nan_to_num(np.round(uv)), -_MARGIN_PX, limit).astype(int), ok


def draw_skeleton(image: np.ndarray, camera, joints_m: np.ndarray, visible: np.ndarray, rgb, label: str | None = None,
                  joint_radius_px: int = 5, thickness: int = 2) -> np.ndarray:
    """Draw one skeleton (``joints_m : (15, 3)`` world metres, ``visible : (15,)`` bool) on the BGR
    ``image`` in place and return it: bones and joints in ``rgb``, visible joints filled, hidden ones hollow."""
    uv, ok = _pixels(camera, np.asarray(joints_m, dtype=float))
    colour = _bgr(rgb)
    for a, b in BONE_INDEX:
        if ok[a] and ok[b]:
            cv2.line(image, tuple(uv[a]), tuple(uv[b]), colour, thickness, cv2.LINE_AA)
    for j in np.flatnonzero(ok):
        if visible[j]:
            cv2.circle(image, tuple(uv[j]), joint_radius_px, colour, -1, cv2.LINE_AA)
        else:
            cv2.circle(image, tuple(uv[j]), joint_radius_px + 1, colour, 2, cv2.LINE_AA)
    if label and ok[0]:
        cv2.putText(image, label, (int(uv[0, 0]) + 8, int(uv[0, 1]) - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
    return image


def draw_frame(depth_m: np.ndarray, camera, people=(), truth_m=None, title: str | None = None,
               options: VideoOptions = VideoOptions()) -> np.ndarray:
    """``(H, W, 3)`` uint8 BGR: the colour-mapped depth image with ``truth_m`` (``(P, 15, 3)`` world
    metres, NaN where absent, or None) and the :class:`~occlupose.viz.PersonPose` list drawn on it."""
    image = colourise_depth(depth_m, options.near_m, options.far_m)
    for joints in (() if truth_m is None else truth_m):
        if np.isfinite(joints).all():
            draw_skeleton(image, camera, joints, np.ones(len(joints), bool), TRUTH_COLOUR, None, 2, 1)
    for person in people:
        draw_skeleton(image, camera, person.joints_m, person.joints_visible, label_colour(person.id), f"ID {person.id}",
                      options.joint_radius_px)
    if title:
        cv2.putText(image, title, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return image


class _Mp4:
    def __init__(self, path: Path, fps: float, size: tuple[int, int]):
        self.writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
        if not self.writer.isOpened():
            raise ViewerError(f"OpenCV could not open {path} for writing an MP4 ('mp4v') video")

    def write(self, bgr: np.ndarray) -> None:
        self.writer.write(bgr)

    def close(self) -> None:
        self.writer.release()


class _Gif:
    def __init__(self, path: Path, fps: float, size: tuple[int, int]):
        self.path, self.duration_ms, self.frames = path, max(20, int(round(1000.0 / fps))), []

    def write(self, bgr: np.ndarray) -> None:
        from PIL import Image

        rgb = Image.fromarray(np.ascontiguousarray(bgr[:, :, ::-1]))
        self.frames.append(rgb.convert("P", palette=Image.Palette.ADAPTIVE, colors=256))

    def close(self) -> None:
        if self.frames:
            first, *rest = self.frames
            first.save(self.path, save_all=True, append_images=rest, duration=self.duration_ms, loop=0)


def _check_out(out) -> Path:
    out = Path(out)
    if out.suffix.lower() not in VIDEO_SUFFIXES:
        raise ViewerError(f"Expected the video file to end in .mp4 or .gif, got {out.name!r}")
    if not out.parent.is_dir():
        raise ViewerError(f"Expected the video file in an existing folder, got {out}: no folder {out.parent}")
    return out


def render_video(sequence_dir, poses, out, camera: str | None = None, truth: bool = False,
                 options: VideoOptions = VideoOptions()) -> int:
    """Write ``out`` (.mp4 or .gif): camera ``camera``'s depth (None: the first camera) with the
    people of ``poses`` (a ``poses.jsonl``) and, with ``truth``, the ground truth; returns the frames written."""
    from ..io import open_recording

    out = _check_out(out)
    people = read_poses(poses)
    reader = open_recording(sequence_dir)
    names = [c.name for c in reader.cameras]
    if camera is not None and camera not in names:
        raise ViewerError(f"Expected --camera among {names}, got {camera!r}")
    cam = reader.cameras[0] if camera is None else reader.info.camera(camera)
    groundtruth = reader.groundtruth() if truth else None
    if truth and groundtruth is None:
        raise ViewerError(f"Expected ground truth for --truth, got none in {sequence_dir} (no groundtruth/joints.csv)")
    fps = options.fps or reader.info.fps
    writer = (_Gif if out.suffix.lower() == ".gif" else _Mp4)(out, fps, (cam.intrinsics.width, cam.intrinsics.height))
    n = 0
    try:
        for frame in reader:
            truth_m = None
            if groundtruth is not None and frame.index < groundtruth.positions_m.shape[0]:
                truth_m = groundtruth.positions_m[frame.index]
            title = f"frame {frame.index}  {frame.timestamp_s:.2f} s"
            writer.write(draw_frame(frame.depth_m[cam.name], cam, people.get(frame.index, ()), truth_m, title, options))
            n += 1
    finally:
        writer.close()
    return n
