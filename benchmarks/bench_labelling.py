"""Stage 2's cost with and without the stacked-label test (``LabellingParams.stack_gap_m``).

Usage: ``python benchmarks/bench_labelling.py SEQUENCE_DIR`` (e.g. ``demo_output/scene`` after
``make demo``). Runs stage 1 over every frame once, and times ``find_components`` on each frame's
MOVING cells with the test off (0) and on (the default 0.3 m), three times each; prints the mean
milliseconds per frame and the number of raw components per frame (before ``min_cells``).
"""

from __future__ import annotations

import sys
import time

import numba
import numpy as np
from scipy import ndimage

from occlupose.grid import MOVING
from occlupose.io import open_recording
from occlupose.labelling import LabellingParams, find_components
from occlupose.pipeline import Segmenter


def main(path: str) -> None:
    numba.set_num_threads(1)
    reader = open_recording(path)
    seg = Segmenter(reader.cameras, reader.info.grid)
    gaps = (0.0, LabellingParams().stack_gap_m)
    seconds, counts = dict.fromkeys(gaps, 0.0), []
    for frame in reader:
        seg.step(frame.depth_m, frame.index, frame.timestamp_s)
        bounds = seg.grid.moving_bounds()
        if bounds is None:
            continue
        moving = seg.grid.state[bounds] == MOVING
        offset = tuple(s.start for s in bounds)
        counts.append(ndimage.label(moving, structure=ndimage.generate_binary_structure(3, 3))[1])
        for gap in gaps:
            params = LabellingParams(stack_gap_m=gap)
            t0 = time.perf_counter()
            for _ in range(3):
                find_components(moving, seg.grid.box, offset, params)
            seconds[gap] += (time.perf_counter() - t0) / 3
    n = max(len(counts), 1)
    print(f"{len(counts)} frames with moving cells; raw components per frame: median {np.median(counts):.0f}, max {max(counts)}")
    for gap in gaps:
        print(f"find_components, stack_gap_m = {gap}: {1000 * seconds[gap] / n:.2f} ms per frame")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python benchmarks/bench_labelling.py SEQUENCE_DIR")
    main(sys.argv[1])
