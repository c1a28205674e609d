"""Real depth images from ../shared/data (skipped with a reason where it is absent, as on a user's machine)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from occlupose.camera import Camera, Intrinsics
from occlupose.grid import MOVING, OccupancyGrid
from occlupose.io import read_depth_png
from occlupose.pipeline import grid_box_from_depth

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "depth"
pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason=f"real depth data not found at {DATA} (../shared/data is a developer resource)")
TUM_K = Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)


def test_redwood_depth_pngs_read_as_16_bit_millimetres():
    for path in sorted((DATA / "open3d_testdata_rgbd" / "depth").glob("*.png")):
        units = read_depth_png(path, (480, 640))
        metres = units[units > 0] / 1000.0
        assert units.dtype == np.uint16 and 0.9 < metres.min() and metres.max() < 2.8


def test_a_real_static_room_gives_no_moving_cells():
    """The TUM office frame held still: after the first frame, no cell may be classified MOVING."""
    units = read_depth_png(DATA / "open3d_testdata_rgbd" / "other_formats" / "TUM_depth.png", (480, 640))
    depth = (units / 5000.0).astype(np.float32)
    camera = Camera("tum", TUM_K)
    box = grid_box_from_depth([camera], {"tum": depth}, 0.05)
    grid = OccupancyGrid(box, [camera])
    counts = []
    for _ in range(40):
        grid.update(depth)
        counts.append(grid.moving_count)
    assert max(counts[1:]) == 0
    assert (grid.state != MOVING).all()


def test_real_kinect_person_frames_moving_between_frames_light_up_moving_cells():
    """Skeltrack's real Kinect frames of a person moving the arms: cells that change become MOVING."""
    files = sorted((DATA / "skeltrack_kinect_person_frames").glob("*.u16le"))[:10]
    frames = [(np.fromfile(f, "<u2").reshape(480, 640) / 1000.0).astype(np.float32) for f in files]
    camera = Camera("kinect", Intrinsics(580.0, 580.0, 319.5, 239.5, 640, 480))
    grid = OccupancyGrid(grid_box_from_depth([camera], {"kinect": frames[0]}, 0.05, margin_m=0.6), [camera])
    for _ in range(5):
        grid.update(frames[0])
    assert grid.moving_count == 0
    grid.update(frames[5])
    assert grid.moving_count > 20
