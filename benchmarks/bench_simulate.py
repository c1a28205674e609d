"""Simulator speed: one 640x480 frame with noise (issue 3's target: <= 50 ms on this machine).

Run: ``.venv/bin/python benchmarks/bench_simulate.py``. For a few suite sequences it times, per
frame, the exact ray cast, the sensor model, and the whole ``Simulation.render_frame`` (ray cast,
sensor, masks, joint visibility; PNG writing excluded), and prints medians.
"""

from __future__ import annotations

import argparse
import os
import time

import numba
import numpy as np

from occlupose.sim.render import render
from occlupose.sim.sensor import apply_sensor
from occlupose.sim.simulate import Simulation
from occlupose.sim.suite import suite_scenarios

from bench_stages12 import cpu_name


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--sequences", nargs="+", default=["seq01_couch_behind_table", "seq07_jogging", "seq14_two_people_crossing"])
    args = parser.parse_args()
    print(f"machine: {cpu_name()}, {os.cpu_count()} cores, numba {numba.__version__} with {numba.get_num_threads()} threads")
    print("| sequence | people | ray cast | sensor | whole frame | frames |")
    print("|---|---|---|---|---|---|")
    scenarios = {s.name: s for s in suite_scenarios("paper")}
    worst = 0.0
    for name in args.sequences:
        sim = Simulation(scenarios[name])
        camera, sensor = sim.cameras[0], sim.sensors[0]
        sim.render_frame(0)  # compile
        frames = np.linspace(30, sim.scenario.n_frames - 1, args.frames).astype(int)
        cast, noise, whole = [], [], []
        for f in frames:
            prims = sim.primitives(f)
            t0 = time.perf_counter()
            clean = render(camera, prims)
            t1 = time.perf_counter()
            apply_sensor(clean.depth_m, sensor, np.random.default_rng(f), normals_camera=clean.normal_camera)
            t2 = time.perf_counter()
            sim.render_frame(f)
            t3 = time.perf_counter()
            cast.append(t1 - t0), noise.append(t2 - t1), whole.append((t3 - t2) / len(sim.cameras))
        med = lambda v: np.median(v) * 1e3
        worst = max(worst, med(whole))
        print(f"| {name} | {len(sim.people)} | {med(cast):.1f} ms | {med(noise):.1f} ms | {med(whole):.1f} ms | {len(frames)} |")
    print(f"target <= 50 ms per frame: {'met' if worst <= 50 else 'NOT met'} (worst median {worst:.1f} ms)")


if __name__ == "__main__":
    main()
