"""Stage 1 + 2 time per 640x480 frame in a 6 m x 6 m x 3 m room (issue 2's target: <= 10 ms at 5 cm).

Run: ``.venv/bin/python benchmarks/bench_stages12.py`` (or ``make bench``). It renders the built-in
scene with the person walking (so stage 2 has a real label and mask to compute), warms the numba
kernels up, then times ``OccupancyGrid.update`` (stage 1) and ``Labeller.step`` with masks (stage 2)
on each frame, at 5 cm and at 2.5 cm, and prints medians and 90th percentiles.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numba
import numpy as np

from occlupose.grid import GridBox, OccupancyGrid
from occlupose.labelling import Labeller
from occlupose.scene import demo_scene


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def time_resolution(resolution: float, frames: list, scene, repeats: int) -> dict:
    box = GridBox(scene.grid_min_m, scene.grid_max_m, resolution)
    grid = OccupancyGrid(box, scene.cameras)
    labeller = Labeller()
    for depth in frames[:5]:  # compile and settle
        grid.update(depth)
        labeller.step(grid, depth)
    stage1, stage2, labels = [], [], []
    for _ in range(repeats):
        for depth in frames:
            t0 = time.perf_counter()
            grid.update(depth)
            t1 = time.perf_counter()
            out = labeller.step(grid, depth)
            t2 = time.perf_counter()
            stage1.append(t1 - t0)
            stage2.append(t2 - t1)
            labels.append(len(out.labels))
    s1, s2 = np.array(stage1) * 1e3, np.array(stage2) * 1e3
    total = s1 + s2
    return {"resolution_m": resolution, "cells": box.n_cells, "stage1_median_ms": np.median(s1), "stage2_median_ms": np.median(s2),
            "total_median_ms": np.median(total), "total_p90_ms": np.percentile(total, 90), "frames": len(total),
            "mean_labels": float(np.mean(labels))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60, help="distinct frames timed per pass (default 60)")
    parser.add_argument("--repeats", type=int, default=3, help="passes over the frames (default 3)")
    parser.add_argument("--resolutions", type=float, nargs="+", default=[0.05, 0.025])
    args = parser.parse_args()
    scene = demo_scene(n_frames=150)
    frames = [scene.render(f) for f in range(80, 80 + args.frames)]  # the person is walking
    print(f"machine: {cpu_name()}, {os.cpu_count()} cores, numba {numba.__version__} with {numba.get_num_threads()} threads "
          f"({numba.threading_layer() if hasattr(numba, 'threading_layer') else '?'})")
    print("| cell | cells | stage 1 median | stage 2 median | 1+2 median | 1+2 p90 | frames |")
    print("|---|---|---|---|---|---|---|")
    results = []
    for res in args.resolutions:
        r = time_resolution(res, frames, scene, args.repeats)
        results.append(r)
        print(f"| {res * 100:g} cm | {r['cells']:,} | {r['stage1_median_ms']:.2f} ms | {r['stage2_median_ms']:.2f} ms | "
              f"{r['total_median_ms']:.2f} ms | {r['total_p90_ms']:.2f} ms | {r['frames']} |")
    if len(results) >= 2:
        a, b = results[0], results[1]
        print(f"scaling: {b['cells'] / a['cells']:.1f}x the cells -> {b['total_median_ms'] / a['total_median_ms']:.2f}x the time")
    target = results[0]["total_median_ms"]
    print(f"target <= 10 ms at 5 cm: {'met' if target <= 10 else 'NOT met'} ({target:.2f} ms median)")


if __name__ == "__main__":
    main()
