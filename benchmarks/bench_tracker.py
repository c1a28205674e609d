"""Tracker speed end to end, against an earlier version of the code in the same run (issue 20).

Run: ``cd benchmarks && ../.venv/bin/python bench_tracker.py [--quick] [--baseline REV]``. It renders the
quick ``seq12_no_occlusion`` (one person, 640x480) and ``seq14_two_people_crossing`` (two people) of
the paper suite into ``--cache`` (reused), reads all frames into memory, and times ``Tracker.step`` per
frame (stages 1, 2 and 3 separately) after a warm-up that compiles the kernels:

1. OURS, APF and PS at the paper's settings (200 x 5, 200 x 10, 2000), one person (seq12);
2. OURS with two people (seq14);
3. OURS with ``examples/fast.toml`` (the likelihood's pixels every 8), one person;
4. without ``--quick``: OURS with 50, 100 and 400 particles; with ``--strides F ...``: pixels every F.

Every row is run by a fresh process (``--repeats`` times), with this checkout's code and, with ``--baseline REV``
(default: the last commit before issue 20's compiled stage), once with that commit's code, checked out
into a git worktree under ``--cache``: the two alternate row by row, so both see the same machine. The
ratio is the baseline's median total time over this code's. ``--baseline none`` skips it.

Times are medians and 90th percentiles over the frames in which every person of the scene is tracked.
``NUMBA_NUM_THREADS=1`` runs it on one thread.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: The last commit before the compiled stage of issue 20 (the Python filter engine).
PREVIOUS = "f3fc4f5"
STAGES = ("stage1", "stage2", "stage3", "total")


def sequence(name: str, cache: Path) -> Path:
    from occlupose.sim.simulate import simulate
    from occlupose.sim.suite import suite_scenarios

    folder = cache / name
    if not (folder / "sequence.toml").exists():
        scenario = {s.name: s for s in suite_scenarios("paper", quick=True)}[name]
        simulate(scenario, folder, progress=False)
    return folder


def worker(spec: dict) -> dict:
    """Time one row in this process: the code importable as ``occlupose`` (this checkout's or the baseline's)."""
    import dataclasses
    import resource
    import time

    import numpy as np

    from occlupose.io import open_recording
    from occlupose.tracker import Tracker, TrackerConfig

    reader = open_recording(spec["sequence"])
    frames = list(reader)
    config = TrackerConfig()
    if spec.get("config"):
        from occlupose.config import load_config

        config = load_config(spec["config"])
    changes = {"method": spec["method"]}
    if spec.get("particles"):
        changes["n_particles"] = spec["particles"]
    config = dataclasses.replace(config, **changes)
    if spec.get("stride"):
        config = dataclasses.replace(config, likelihood=dataclasses.replace(config.likelihood, subsample=spec["stride"]))
    warm = Tracker(reader.cameras, reader.info.grid, config, seed=0, fps=reader.info.fps)
    for frame in frames[:40]:
        warm.step(frame.depth_m, frame.index)
    tracker = Tracker(reader.cameras, reader.info.grid, config, seed=0, fps=reader.info.fps)
    rows = []
    for frame in frames:
        t0 = time.perf_counter()
        out = tracker.step(frame.depth_m, frame.index)
        total = time.perf_counter() - t0
        if len(out.people) >= spec["people"]:
            rows.append([out.seconds["stage1"], out.seconds["stage2"], out.seconds["stage3"], total])
    ms = np.array(rows) * 1e3
    return {"median": np.median(ms, axis=0).tolist(), "p90": np.percentile(ms, 90, axis=0).tolist(), "frames": len(rows),
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def run_row(spec: dict, src: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src))
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", json.dumps(spec)], env=env, cwd=HERE,
                         capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"the row {spec} failed with {src}:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _median_of(runs: list[dict]) -> dict:
    """The median over repeats of each stage's median and p90, the largest peak memory."""
    import numpy as np

    return {"median": np.median([r["median"] for r in runs], axis=0).tolist(), "p90": np.median([r["p90"] for r in runs], axis=0).tolist(),
            "frames": runs[0]["frames"], "peak_mb": max(r["peak_mb"] for r in runs)}


def baseline_tree(rev: str, cache: Path) -> Path:
    """A worktree of ``rev`` under ``cache`` (made once); returns its ``src``."""
    tree = cache / f"baseline-{rev}"
    if not (tree / "src" / "occlupose").exists():
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), rev], check=True, capture_output=True)
    return tree / "src"


def rows(args, cache: Path) -> list[tuple[str, dict]]:
    one, two = str(sequence("seq12_no_occlusion", cache)), str(sequence("seq14_two_people_crossing", cache))
    out = [(f"{m}, paper settings, 1 person (seq12)", {"method": m, "sequence": one, "people": 1}) for m in args.methods]
    out.append(("ours, paper settings, 2 people (seq14)", {"method": "ours", "sequence": two, "people": 2}))
    out.append(("ours, examples/fast.toml, 1 person (seq12)",
                {"method": "ours", "sequence": one, "people": 1, "config": str(ROOT / "examples" / "fast.toml")}))
    for stride in args.strides:
        out.append((f"ours, pixels every {stride}, 1 person (seq12)", {"method": "ours", "sequence": one, "people": 1, "stride": stride}))
    if not args.quick:
        for particles in (50, 100, 400):
            out.append((f"ours, {particles} particles x 5 layers, 1 person (seq12)",
                        {"method": "ours", "sequence": one, "people": 1, "particles": particles}))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, default=Path("/tmp/occlupose-quick-suite"))
    parser.add_argument("--quick", action="store_true", help="no particle sweep")
    parser.add_argument("--methods", nargs="+", default=["ours", "apf", "ps"])
    parser.add_argument("--strides", nargs="*", default=[], metavar="F", type=int, help="OURS with the likelihood's pixels every F")
    parser.add_argument("--baseline", default=PREVIOUS, help=f"a git revision to time in the same run (default {PREVIOUS}), or none")
    parser.add_argument("--repeats", type=int, default=1, help="run each row this many times, alternating the two codes; "
                        "the table gives the median of the repeats' medians (and p90s)")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))))
        return
    import numba

    from bench_stages12 import cpu_name

    args.cache.mkdir(parents=True, exist_ok=True)
    base_src = None if args.baseline == "none" else baseline_tree(args.baseline, args.cache)
    print(f"machine: {cpu_name()}, {os.cpu_count()} cores, numba {numba.__version__} with "
          f"{os.environ.get('NUMBA_NUM_THREADS', numba.config.NUMBA_NUM_THREADS)} threads; 640x480; medians (p90) in ms")
    head = "| run | stage 1 | stage 2 | stage 3 | total | fps | frames | peak MB |"
    if base_src is not None:
        head += f" {args.baseline} total | {args.baseline} fps | speed-up |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for label, spec in rows(args, args.cache):
        bases, news = [], []
        for _ in range(args.repeats):
            if base_src is not None:
                bases.append(run_row(spec, base_src))
            news.append(run_row(spec, ROOT / "src"))
        base = _median_of(bases) if bases else None
        new = _median_of(news)
        cells = [f"{m:.1f} ({p:.1f})" for m, p in zip(new["median"], new["p90"])]
        line = (f"| {label} | " + " | ".join(cells) + f" | {1000 / new['median'][3]:.1f} | {new['frames']} |"
                f" {new['peak_mb']:.0f} |")
        if base is not None:
            line += (f" {base['median'][3]:.1f} ({base['p90'][3]:.1f}) | {1000 / base['median'][3]:.1f} |"
                     f" {base['median'][3] / new['median'][3]:.2f}x |")
        print(line, flush=True)
    print("peak MB: the resident memory of the row's process (this code), warm-up and frames in memory included")


if __name__ == "__main__":
    main()
