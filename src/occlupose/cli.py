"""The ``occlupose`` command line."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .cli_lab import (add_lab_commands, add_recording_options, export, recording_from_args, require_camera_pose,
                      track_export_path, track_live, track_viewer)

__all__ = ["main"]


def _cmd_demo(args) -> int:
    from .demo import print_summary, run_demo

    summary = run_demo(args.out, duration_s=args.seconds, progress=not args.quiet)
    print_summary(summary, args.out)
    return 0


def _cmd_info(args) -> int:
    reader = recording_from_args(args)
    info = reader.info
    print(f"{args.sequence}: {info.frame_count} frames at {info.fps:g} fps ({type(reader).__name__})")
    placement = getattr(reader, "placement", None)  # a bag's, an MKV's: given, from the floor, or unknown
    for camera in info.cameras:
        k = camera.intrinsics
        where = "at an unknown place" if placement is not None and not placement.known else \
            f"at {camera.T_world_camera[:3, 3].round(3).tolist()} m"
        print(f"  camera {camera.name}: {k.width}x{k.height}, fx {k.fx:g} fy {k.fy:g} cx {k.cx:g} cy {k.cy:g}, "
              f"depth scale {camera.depth_scale:g} m, {where}")
    if info.grid is not None:
        print(f"  grid: {info.grid.min_m} .. {info.grid.max_m} m at {info.grid.resolution_m} m ({info.grid.n_cells:,} cells)")
    if placement is not None:
        print(f"  camera pose {placement}")
    device = getattr(reader, "device", None)  # an MKV's
    if device is not None:
        print(f"  device: serial {device.serial or 'unknown'}, depth mode {device.depth_mode or 'unknown'}, "
              f"sync {device.sync_mode or 'unknown'}")
    if any(getattr(reader, "unmatched", {}).values()):  # a rig of MKVs: master frames left out
        print(f"  master frames without a frame of every camera (left out): {reader.unmatched}")
    truth = reader.groundtruth()
    print(f"  ground truth: {'none' if truth is None else f'{len(truth.person_ids)} person(s)'}")
    return 0


def _track_config(args):
    """`track`'s configuration: the --config file's (else the defaults), with --method, --particles, --layers."""
    import dataclasses

    from .config import load_config
    from .tracker import TrackerConfig

    config = load_config(args.config) if args.config else TrackerConfig()
    overrides = {k: v for k, v in (("method", args.method), ("n_particles", args.particles), ("n_layers", args.layers)) if v is not None}
    return dataclasses.replace(config, **overrides)


def _cmd_label(args) -> int:
    from .grid import GridBox
    from .io.results import write_labels_csv
    from .pipeline import Segmenter, grid_box_from_depth
    from .progress import progress

    reader = recording_from_args(args)
    require_camera_pose(reader, "labelling")
    box = reader.info.grid
    if box is None or args.resolution is not None:
        first = reader.frame(0)
        box = grid_box_from_depth(reader.cameras, first.depth_m, args.resolution or 0.05) if box is None else \
            GridBox(box.min_m, box.max_m, args.resolution)
    segmenter = Segmenter(reader.cameras, box)
    segmented = list(progress(segmenter.run(reader), total=len(reader), desc="stages 1-2", unit="frame", enabled=not args.quiet))
    out = Path(args.out)
    if out.exists() and not args.force:
        print(f"occlupose: {out} exists; pass --force to replace it", file=sys.stderr)
        return 2
    write_labels_csv(out, segmented)
    ids = sorted({label.id for seg in segmented for label in seg.labels.labels})
    print(f"{len(segmented)} frames ({len(reader.skipped)} skipped), {len(ids)} labels: {ids}; written to {out}")
    return 0


def _cmd_track(args) -> int:
    import time

    from .errors import SequenceFormatError
    from .io.results import PosesWriter
    from .pipeline import grid_box_from_depth
    from .progress import progress
    from .tracker import Tracker

    out = Path(args.out)
    if out.exists() and not args.force:
        print(f"occlupose: {out} exists; pass --force to replace it", file=sys.stderr)
        return 2
    if (args.live is None) == (args.sequence is None):
        print("occlupose: usage: occlupose track RECORDING, or occlupose track --live SOURCE", file=sys.stderr)
        return 2
    if args.threads is not None:
        import numba

        if not 1 <= args.threads <= numba.config.NUMBA_NUM_THREADS:
            print(f"occlupose: expected --threads in 1..{numba.config.NUMBA_NUM_THREADS} (this machine's cores), "
                  f"got {args.threads}", file=sys.stderr)
            return 2
        numba.set_num_threads(args.threads)  # the poses do not depend on it
    export_out = track_export_path(args, out)  # --format: checked before tracking, a refusal comes before the work
    if args.live is not None and (args.viz or args.save):
        print("occlupose: --viz / --save are not available with --live yet: record the session "
              "(occlupose record) and view it with occlupose view", file=sys.stderr)
        return 2
    if args.live is not None:
        code = track_live(args, out, _track_config(args))  # --format: the frame rate from the live timestamps
        return code if code or export_out is None else export(out, args.format, export_out, None, args.force)
    reader = recording_from_args(args)
    require_camera_pose(reader)
    box = reader.info.grid or grid_box_from_depth(reader.cameras, reader.frame(0).depth_m)
    config = _track_config(args)
    tracker = Tracker(reader.cameras, box, config, seed=args.seed, fps=reader.info.fps)
    viewer = track_viewer(args, reader, box)  # --viz / --save: rerun, fed as it tracks
    started = time.perf_counter()
    try:
        with PosesWriter(out) as poses:  # one complete line per frame, flushed: a killed run leaves valid lines
            for frame in progress(reader, total=len(reader), desc=f"tracking ({config.method})", unit="frame",
                                  enabled=not args.quiet):
                estimate = tracker.step(frame.depth_m, frame.index, frame.timestamp_s)
                poses.write(estimate)
                if viewer is not None:
                    viewer.log_tracked(frame, tracker, estimate)
    except SequenceFormatError:
        if poses.n_frames == 0:  # a recording of nothing but bad frames: no empty poses file is left behind
            out.unlink(missing_ok=True)
        raise
    if viewer is not None:
        viewer.close()
    elapsed, n = time.perf_counter() - started, poses.n_frames
    print(f"{n} frames in {elapsed:.1f} s ({n / max(elapsed, 1e-9):.1f} fps, numba compilation included), "
          f"{len(reader.skipped)} skipped; poses written to {out}")
    if export_out is not None:
        return export(out, args.format, export_out, reader.info.fps, args.force)
    return 0


def _cmd_config(args) -> int:
    from .config import defaults_toml

    print(defaults_toml(), end="")
    return 0


def _cmd_simulate(args) -> int:
    from .sim.scenario import load_scenario
    from .sim.simulate import simulate

    if args.suite is not None and args.out is None:  # `simulate --suite paper OUT_DIR`
        args.out, args.scenario = args.scenario, None
    if args.out is None or (args.suite is None) == (args.scenario is None):
        print("occlupose: usage: occlupose simulate SCENARIO.toml OUT_DIR, or occlupose simulate --suite paper OUT_DIR", file=sys.stderr)
        return 2
    jobs = args.jobs if args.jobs is not None else str(os.cpu_count() or 1)
    if not jobs.isdigit() or int(jobs) < 1:
        print(f"occlupose: --jobs must be an integer >= 1, got {jobs!r}", file=sys.stderr)
        return 2
    if args.jobs is not None and args.suite is None:
        print("occlupose: --jobs is for --suite", file=sys.stderr)
        return 2
    args.jobs = int(jobs)
    if args.suite == "varied":
        return _simulate_varied(args)
    if args.suite is not None and (args.count is not None or args.seed is not None or args.sensors is not None):
        print("occlupose: --count, --seed and --sensors are for --suite varied", file=sys.stderr)
        return 2
    if args.suite is not None:
        from .sim.suite import render_suite

        done = render_suite(args.suite, Path(args.out), quick=args.quick, progress=not args.quiet, motion_dir=args.motion_dir, jobs=args.jobs)
        print(f"rendered {len(done)} sequences of the {args.suite!r} suite into {args.out}")
        return 0
    scenario = load_scenario(args.scenario)
    out = simulate(scenario, args.out, progress=not args.quiet, max_frames=int(5 * scenario.fps) if args.quick else None)
    print(f"rendered {scenario.name!r} into {out}")
    return 0


def _simulate_varied(args) -> int:
    """`simulate --suite varied OUT --count N --seed S [--quick] [--sensors a,b]`: one line per bad flag."""
    from .sim.sensor_models import SENSOR_PRESETS
    from .sim.suite import default_motion_dir
    from .sim.varied import render_varied
    from .sim.varied_rooms import VariedDistribution

    def bad(message):
        print(f"occlupose: {message}", file=sys.stderr)
        return 2

    count, seed = args.count if args.count is not None else "40", args.seed if args.seed is not None else "1"
    if not count.isdigit() or int(count) < 1:
        return bad(f"--count must be an integer >= 1, got {count!r}")
    if not seed.isdigit():
        return bad(f"--seed must be an integer >= 0, got {seed!r}")
    sensors = tuple(SENSOR_PRESETS) if args.sensors is None else tuple(s.strip() for s in args.sensors.split(","))
    unknown = [s for s in sensors if s not in SENSOR_PRESETS]
    if unknown or not sensors:
        return bad(f"--sensors: unknown sensor {unknown[0] if unknown else '(none)'!r} (expected some of: {', '.join(SENSOR_PRESETS)})")
    motion_dir = args.motion_dir or default_motion_dir()
    done = render_varied(Path(args.out), int(count), int(seed), quick=args.quick, motion_dir=motion_dir, progress=not args.quiet,
                         dist=VariedDistribution(sensors=sensors), jobs=args.jobs)
    print(f"rendered {len(done)} scenes of the varied suite (seed {seed}) into {args.out}; tags and rejected draws in {Path(args.out) / 'suite.json'}")
    return 0


def _cmd_evaluate(args) -> int:
    import os
    import shlex
    import time

    from .config import load_config
    from .evaluation import EvaluationError, MetricParams, config_with, evaluate
    from .evaluation.report import summary_text
    from .evaluation.situations import tag_summary, tag_summary_text
    from .tracker import TrackerConfig

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    try:
        config = config_with(load_config(args.config) if args.config else TrackerConfig(), args.particles, args.layers)
        params = MetricParams(fail_error_m=args.fail_cm / 100.0, fail_duration_s=args.fail_s, recovery_s=args.recover_s)
    except EvaluationError:
        raise
    except ValueError as exc:
        raise EvaluationError(str(exc)) from None
    options = [("--methods", ",".join(methods)), ("--runs", args.runs), ("--out", args.out), ("--particles", args.particles),
               ("--layers", args.layers), ("--config", args.config), ("--seed-base", args.seed_base)]
    command = shlex.join(["occlupose", "evaluate", *args.dirs] + [str(v) for o in options if o[1] is not None for v in o]
                         + (["--background"] if args.background else []))
    started = time.perf_counter()
    done = evaluate(args.dirs, args.out, methods, args.runs, config, args.seed_base, args.jobs or os.cpu_count() or 1,
                    args.scheduler, not args.quiet, params, command=command, background=args.background)
    print(summary_text(done.rows))
    by_tag = (done.out_dir / "by_tag.md").is_file()  # written when some sequence has tags or there are two or more
    if by_tag:
        print(tag_summary_text(tag_summary(done.rows)))  # the ALL rows: the same whatever the tags
    print(f"{done.computed} jobs run, {done.reused} reused, in {time.perf_counter() - started:.1f} s; "
          f"report: {done.out_dir}/table1.md, table1.csv, per_joint.csv, timing.csv, report.html"
          + (", by_tag.md, by_tag.csv, worst.md" if by_tag else "")
          + (", background.md, background.csv" if args.background else ""))
    return 0


def _demo_seconds(text: str) -> float:
    from .demo import MAX_SECONDS, MIN_SECONDS

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not MIN_SECONDS <= value <= MAX_SECONDS:
        raise argparse.ArgumentTypeError(f"expected seconds in [{MIN_SECONDS:g}, {MAX_SECONDS:g}], got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="occlupose", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="simulate the built-in occlusion scene (a person sits down behind a table), track it "
                                       "with OURS and score the poses against the ground truth")
    demo.add_argument("--out", default="demo_output", help="output folder (default: demo_output; replaced when it holds an earlier demo's output)")
    demo.add_argument("--seconds", type=_demo_seconds, default=10.0,
                      help="length of the scene in seconds at 30 fps (default: 10: walk in, turn, sit down from 7.1 s, sit still from 9.2 s)")
    demo.add_argument("--quiet", action="store_true", help="no progress bars")
    demo.set_defaults(func=_cmd_demo)
    info = sub.add_parser("info", help="describe a recording (native sequence folder or the paper's dataset layout)")
    info.add_argument("sequence")
    add_recording_options(info)
    info.set_defaults(func=_cmd_info)
    label = sub.add_parser("label", help="run stages 1-2 on a recording and write the tracked labels as CSV")
    label.add_argument("sequence")
    label.add_argument("--out", default="labels.csv")
    label.add_argument("--resolution", type=float, default=None, help="grid cell size in metres (default: the sequence's, else 0.05)")
    label.add_argument("--strict", action="store_true", help="stop at the first bad frame instead of skipping it")
    label.add_argument("--force", action="store_true", help="replace --out if it exists")
    label.add_argument("--quiet", action="store_true")
    add_recording_options(label)
    label.set_defaults(func=_cmd_label)
    track = sub.add_parser("track", help="track the people of a recording or a live source (stages 1-3) and write poses as JSON lines")
    track.add_argument("sequence", nargs="?", help="a recording: sequence folder, the paper's layout, a ROS bag, an "
                       "Azure Kinect / Orbbec .mkv, or a folder of synchronised .mkv files with cameras.toml")
    add_recording_options(track)
    track.add_argument("--live", default=None, metavar="SOURCE", help="track a live source instead: realsense, "
                       "realsense:SERIAL or replay:RECORDING (played at its frame rate; frames are dropped when tracking lags)")
    track.add_argument("--queue", type=int, choices=(1, 2), default=2, help="with --live: frames waiting at most (default: 2)")
    track.add_argument("--method", choices=("ours", "apf", "ps"), default=None, help="default: ours (or the --config file's)")
    track.add_argument("--config", default=None, help="a TOML configuration (see `occlupose config --defaults`)")
    track.add_argument("--out", default="poses.jsonl")
    track.add_argument("--seed", type=int, default=0)
    track.add_argument("--threads", type=int, default=None,
                       help="numba threads (default: one per core); 1 is faster on a machine busy with other work")
    track.add_argument("--particles", type=int, default=None, help="particles (default: the method's paper setting)")
    track.add_argument("--layers", type=int, default=None, help="annealing layers (ours, apf)")
    track.add_argument("--strict", action="store_true")
    track.add_argument("--force", action="store_true", help="replace --out if it exists")
    track.add_argument("--quiet", action="store_true")
    track.add_argument("--viz", action="store_true", help="log to the rerun 3D viewer as it tracks (needs occlupose[viz])")
    track.add_argument("--save", default=None, metavar="FILE.rrd", help="with --viz (implied): write a rerun recording "
                                                                       "instead of spawning the viewer")
    track.add_argument("--format", default=None, metavar="csv|bvh|c3d",
                       help="also export the poses (see `occlupose export`) next to --out, with the format's suffix")
    track.set_defaults(func=_cmd_track)
    add_lab_commands(sub)
    config = sub.add_parser("config", help="print the configuration")
    config.add_argument("--defaults", action="store_true", help="every parameter with its default and a comment, as TOML")
    config.set_defaults(func=_cmd_config)
    simulate = sub.add_parser("simulate", help="render a scenario (or a built-in suite) into depth recordings with ground truth")
    simulate.add_argument("scenario", nargs="?", help="a scenario TOML file (see the README)")
    simulate.add_argument("out", nargs="?", help="output folder (new or empty)")
    simulate.add_argument("--suite", help="render a built-in suite instead: 'paper' (15 hand-made scenes) or 'varied' (drawn at random)")
    simulate.add_argument("--quick", action="store_true", help="short versions (5 s per sequence)")
    simulate.add_argument("--count", default=None, help="varied suite: how many scenes (default 40)")
    simulate.add_argument("--seed", default=None, help="varied suite: the seed that fixes the scenes (default 1)")
    simulate.add_argument("--sensors", default=None, help="varied suite: comma-separated sensor presets to draw from (default: all)")
    simulate.add_argument("--motion-dir", default=None, help="folder of the suite's motion files (default: ../shared/data/motion when present)")
    simulate.add_argument("--jobs", default=None, help="suites: worker processes rendering scenes side by side (default: the number of CPUs)")
    simulate.add_argument("--quiet", action="store_true")
    simulate.set_defaults(func=_cmd_simulate)
    evaluate = sub.add_parser("evaluate", help="track sequences with ground truth with several methods and runs and "
                                               "report the paper's Table I (Markdown, CSV, HTML with plots)")
    evaluate.add_argument("dirs", nargs="+", metavar="SUITE_OR_SEQUENCE_DIR",
                          help="a sequence folder (with sequence.toml) or a folder of them (e.g. occlupose simulate --suite paper)")
    evaluate.add_argument("--methods", default="ours,apf,ps", help="comma-separated, among ours, apf, ps (default: all three)")
    evaluate.add_argument("--runs", type=int, default=3, help="runs per sequence and method; run r uses seed SEED_BASE + r (default: 3)")
    evaluate.add_argument("--out", required=True, help="report folder; results are kept in OUT/runs and reused by a later call")
    evaluate.add_argument("--jobs", type=int, default=None, help="worker processes (default: the number of CPUs; 1: in this process)")
    evaluate.add_argument("--scheduler", default=None, help="address of a Dask distributed scheduler to run the jobs on "
                                                           "(needs occlupose[cluster])")
    evaluate.add_argument("--particles", type=int, default=None, help="particles (default: each method's paper setting)")
    evaluate.add_argument("--layers", type=int, default=None, help="annealing layers of ours and apf (ps has none; default: the paper's)")
    evaluate.add_argument("--config", default=None, help="a TOML configuration (see `occlupose config --defaults`); its method is replaced")
    evaluate.add_argument("--seed-base", type=int, default=0, help="seed of run 0 (default: 0)")
    evaluate.add_argument("--fail-cm", type=float, default=30.0, help="STATUS is FAIL when D stays above this (cm) ... (default: 30)")
    evaluate.add_argument("--fail-s", type=float, default=2.0, help="... for more than this many seconds in a row (default: 2)")
    evaluate.add_argument("--recover-s", type=float, default=0.5,
                          help="... where only this many seconds under it in a row end a bad run (default: 0.5)")
    evaluate.add_argument("--background", action="store_true",
                          help="also compare stage 1's person masks with OpenCV's MOG2 and KNN on the sequences with the "
                               "simulator's masks, and measure the moved-chair and empty-room behaviours (a few minutes more)")
    evaluate.add_argument("--quiet", action="store_true", help="no progress bar")
    evaluate.set_defaults(func=_cmd_evaluate)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    import warnings

    from .errors import OcclusionPoseError
    from .io import SkippedFrameWarning

    try:
        with warnings.catch_warnings():
            # a skipped frame is reported once, by its log line (the warning is for library users)
            warnings.simplefilter("ignore", SkippedFrameWarning)
            return args.func(args)
    except (OcclusionPoseError, FileExistsError) as exc:
        print(f"occlupose: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
