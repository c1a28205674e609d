"""One method's mean joint error on quick-suite sequences at several diffusion scales (docs/decisions.md, "Diffusion").

Run: ``cd benchmarks && ../.venv/bin/python diffusion_sweep.py --scales 1.0 0.5 [--method ours]
[--sequences seq02_walk_behind_couch ...] [--seeds 1 2 3] [--jobs 2] [--suite /tmp/occlupose-quick-suite]``.

Each (sequence, scale, seed) is tracked with ``TrackerConfig(method, diffusion_scale=scale)`` by
``occlupose.evaluation.runner.track_job`` (one numba thread per worker); the error per frame is the
mean over the 15 joints (paper IV) of the matched person, averaged over the tracked frames. The suite
is rendered with ``occlupose simulate --suite paper --quick`` when missing. Prints one line per
sequence: the mean over seeds and their range, per scale.
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np


def run(sequence: str, method: str, scale: float, seed: int) -> float:
    from occlupose.evaluation.runner import EvalJob, track_job
    from occlupose.tracker import TrackerConfig

    job = EvalJob(sequence, seed - 1, seed, TrackerConfig(method=method, diffusion_scale=scale))
    return 100 * float(np.nanmean(track_job(job)["errors_m"].mean(axis=-1)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scales", type=float, nargs="+", default=[1.0, 0.5])
    parser.add_argument("--method", default="ours", choices=("ours", "apf", "ps"))
    parser.add_argument("--sequences", nargs="+", default=None, help="default: every sequence of the suite folder")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--suite", type=Path, default=Path("/tmp/occlupose-quick-suite"))
    args = parser.parse_args()
    if not args.suite.exists():
        from occlupose.sim.suite import render_suite

        render_suite("paper", args.suite, quick=True, progress=True)
    names = args.sequences or sorted(p.name for p in args.suite.iterdir() if (p / "sequence.toml").exists())
    jobs = [(str(args.suite / n), args.method, k, seed) for n in names for k in args.scales for seed in args.seeds]
    started = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as pool:
        errors = list(pool.map(run, *zip(*jobs)))
    table = {}
    for (sequence, _, scale, _), error in zip(jobs, errors):
        table.setdefault(Path(sequence).name, {}).setdefault(scale, []).append(error)
    print(f"{args.method}, mean joint error cm (min-max over seeds {args.seeds}) at diffusion scales {args.scales}")
    for name, by_scale in table.items():
        print(f"{name}: " + " | ".join(f"{k:g}: {np.mean(v):.2f} ({min(v):.1f}-{max(v):.1f})" for k, v in by_scale.items()))
    print(f"{len(jobs)} runs in {time.perf_counter() - started:.0f} s with {args.jobs} worker(s)")


if __name__ == "__main__":
    main()
