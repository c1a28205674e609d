"""The wiring of stages 1-2: grid update, then labelling and tracking (stage 3 builds on it in
:mod:`occlupose.tracker`)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .grid import GridBox, GridConfig, OccupancyGrid
from .labelling import LabelFrame, Labeller, LabellingParams

__all__ = ["Segmenter", "SegmentedFrame", "grid_box_from_depth"]


@dataclass(frozen=True, eq=False)
class SegmentedFrame:
    """Stages 1-2 on one frame: the labels and masks, and the time each stage took (seconds)."""

    index: int
    timestamp_s: float
    labels: LabelFrame
    stage1_s: float
    stage2_s: float


class Segmenter:
    """Stages 1-2 of the paper on a stream of depth frames from fixed, calibrated cameras."""

    def __init__(self, cameras, box: GridBox, grid_config: GridConfig = GridConfig(),
                 labelling: LabellingParams = LabellingParams()):
        self.grid = OccupancyGrid(box, cameras, grid_config)
        self.labeller = Labeller(labelling)

    def step(self, depth_m, index: int = 0, timestamp_s: float = 0.0) -> SegmentedFrame:
        """Update the grid (III-A), then label and track the moving cells (III-B)."""
        t0 = time.perf_counter()
        self.grid.update(depth_m)
        t1 = time.perf_counter()
        labels = self.labeller.step(self.grid, depth_m)
        t2 = time.perf_counter()
        return SegmentedFrame(index, timestamp_s, labels, t1 - t0, t2 - t1)

    def run(self, frames):
        """Yield a :class:`SegmentedFrame` for each :class:`~occlupose.io.Frame` of ``frames``."""
        for frame in frames:
            yield self.step(frame.depth_m, frame.index, frame.timestamp_s)


def grid_box_from_depth(cameras, depth_m: dict, resolution_m: float = 0.05, margin_m: float = 0.25) -> GridBox:
    """A grid box around what the cameras see in one frame, for recordings that do not give one.

    The box spans the 1st-99th percentile of the back-projected points on each axis, grown by
    ``margin_m``; its floor side is the lowest seen point (the floor, in a room).
    """
    points = []
    for camera in cameras:
        depth = np.asarray(depth_m[camera.name])
        valid = depth > 0
        if valid.any():
            points.append(camera.backproject_image(depth)[valid])
    if not points:
        raise ValueError("Expected at least one depth reading to place the grid, got an image with no reading")
    points = np.concatenate(points)
    low = np.percentile(points, 1, axis=0) - margin_m
    high = np.percentile(points, 99, axis=0) + margin_m
    low[2] = points[:, 2].min() - resolution_m
    return GridBox(tuple(low), tuple(high), resolution_m)
