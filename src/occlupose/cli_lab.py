"""The ``occlupose`` commands for the lab (issue 6): ROS bags and camera poses, live tracking,
``record``, ``export``, ``view`` and ``render-video``. :mod:`occlupose.cli` adds them to its parser."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_lab_commands", "add_recording_options", "recording_from_args", "require_camera_pose", "track_live",
           "track_export_path", "export", "track_viewer"]


def recording_from_args(args):
    """The recording named on the command line, with the ROS bag options (--topic / --info-topic /
    --camera-pose) where given."""
    from .io import open_recording

    return open_recording(args.sequence, strict=getattr(args, "strict", False), topic=args.topic,
                          info_topic=args.info_topic, camera_pose=args.camera_pose)


def require_camera_pose(recording, what: str = "tracking") -> None:
    """Raise :class:`CameraPoseError` when ``recording`` (a reader or a live source) placed its camera
    nowhere: no plausible floor in view and no --camera-pose (see :func:`occlupose.io.placement.place_camera`)."""
    from .errors import CameraPoseError

    placement = getattr(recording, "placement", None)
    if placement is not None and not placement.known:
        raise CameraPoseError(f"{what} needs the camera's pose, and it is {placement}")


def _camera_pose(text: str):
    from .io.rosbag import CameraPose

    try:
        return CameraPose.from_text(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_recording_options(parser) -> None:
    parser.add_argument("--topic", default=None, help="ROS bag: the depth image topic (default: the only one)")
    parser.add_argument("--info-topic", default=None, help="ROS bag: the CameraInfo topic (default: TOPIC's sibling camera_info)")
    parser.add_argument("--camera-pose", type=_camera_pose, default=None, metavar="X,Y,Z,YAW,PITCH,ROLL",
                        help="ROS bag, .mkv file or --live realsense: the camera's world pose (metres, degrees; world z up, floor "
                             "z = 0; pitch > 0 looks down); default: fitted to the floor in the first frame")


def track_live(args, out: Path, config) -> int:
    """``track --live``: track a live source with ``config`` into ``out`` until it ends or Ctrl-C."""
    from .io.results import PosesWriter
    from .live import LiveConfig, LiveLoop, LiveTracker, open_live_source

    source = open_live_source(args.live, camera_pose=args.camera_pose)
    if getattr(source, "placement", None) and not args.quiet:
        print(f"camera pose {source.placement}")
    require_camera_pose(source)
    with PosesWriter(out) as poses, LiveLoop(source, LiveConfig(queue_size=args.queue)) as loop:
        try:
            for _, estimate in loop.run(LiveTracker(source, config, args.seed)):
                poses.write(estimate)
        except KeyboardInterrupt:
            pass  # Ctrl-C ends live tracking; the poses so far are written
    print(f"{loop.report().summary()} (numba compilation included); poses written to {out}")
    return 0


def _cmd_record(args) -> int:
    from .live import open_live_source, record

    source = open_live_source(args.source, camera_pose=args.camera_pose)
    if getattr(source, "placement", None):
        print(f"camera pose {source.placement}")
    require_camera_pose(source, "recording")  # a sequence folder must not store a pose nobody knows
    print(f"recording {args.source} into {args.out_dir}" + (f" for {args.seconds:g} s" if args.seconds else "") + "; Ctrl-C stops")
    written, report = record(source, args.out_dir, seconds=args.seconds)
    print(f"{written} frames written to {args.out_dir} ({report.dropped} dropped); replay it with "
          f"`occlupose track --live replay:{args.out_dir}` or track it with `occlupose track {args.out_dir}`")
    return 0


def track_export_path(args, out: Path):
    """`track --format F`: the export's path (--out with F's suffix), refused early if it exists."""
    from .io.export import FORMATS, ExportError, check_format

    if args.format is None:
        return None
    to = check_format(args.format)
    path = out.with_suffix(FORMATS[to])
    if path == out:
        raise ExportError(f"--out {out} has the suffix of --format {to}: name the poses file *.jsonl")
    others = sorted(path.parent.glob(f"{path.stem}_person*{path.suffix}")) if to == "bvh" else []
    existing = [str(p) for p in [path, *others] if p.exists()]
    if existing and not args.force:
        raise ExportError(f"{', '.join(existing)} exists; pass --force to replace it")
    return path


def export(poses_path, to: str, out, fps, force: bool) -> int:
    """Read ``poses_path``, export it (:func:`occlupose.io.export.export_poses`) and say what was written."""
    import warnings

    from .io.export import export_poses, read_poses

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        poses = read_poses(poses_path)
    for warning in caught:
        print(f"occlupose: {warning.message}", file=sys.stderr)
    written = export_poses(poses, to, out, fps=fps, force=force)
    print(f"{len(poses.frames)} frames, person(s) {list(poses.person_ids())}; "
          f"{to.upper()} written to {', '.join(map(str, written))}")
    return 0


def _cmd_export(args) -> int:
    from .io.export import check_format

    return export(args.poses, check_format(args.to), Path(args.out), args.fps, args.force)


def track_viewer(args, reader, box):
    """``track --viz``: a rerun logger (a viewer spawned, or with ``--save`` an .rrd file), else None."""
    if not (args.viz or args.save):
        return None
    from .viz.rerun_log import RerunLogger

    return RerunLogger(reader.cameras, box, save=args.save, truth=reader.groundtruth())


def _cmd_view(args) -> int:
    from .config import load_config
    from .viz.rerun_log import ViewOptions, view_sequence

    from .viz import ViewerError

    try:
        options = ViewOptions(background_every=args.background_every)
    except ValueError as exc:
        raise ViewerError(f"--background-every: {exc}") from None
    config = load_config(args.config) if args.config else None
    n = view_sequence(args.sequence, args.poses, args.save, config, options, progress=not args.quiet)
    print(f"{n} frames logged" + (f" to {args.save}" if args.save else " to the rerun viewer"))
    return 0


def _cmd_render_video(args) -> int:
    from .viz import ViewerError
    from .viz.video import VideoOptions, render_video

    try:
        options = VideoOptions(fps=args.fps)
    except ValueError as exc:
        raise ViewerError(f"--fps: {exc}") from None
    n = render_video(args.sequence, args.poses, args.out, args.camera, args.truth, options)
    print(f"{n} frames written to {args.out}")
    return 0


def add_lab_commands(sub) -> None:
    """Add ``record``, ``export``, ``view`` and ``render-video`` to the subparsers ``sub``."""
    rec = sub.add_parser("record", help="save a live source (realsense, realsense:SERIAL, replay:RECORDING) as a "
                                        "sequence folder, for replaying and evaluating later; Ctrl-C stops")
    rec.add_argument("source", metavar="SOURCE")
    rec.add_argument("out_dir", metavar="OUT_DIR", help="new or empty folder")
    rec.add_argument("--seconds", type=float, default=None, help="stop after this long (default: until Ctrl-C or the source ends)")
    rec.add_argument("--camera-pose", type=_camera_pose, default=None, metavar="X,Y,Z,YAW,PITCH,ROLL",
                     help="realsense, or a replayed bag or .mkv: the camera's world pose (default: fitted to the floor in "
                          "the first frame)")
    rec.set_defaults(func=_cmd_record)
    exporter = sub.add_parser("export", help="convert poses.jsonl (from `occlupose track`) to CSV, BVH (one skeleton per "
                                           "person, Y up, metres: e.g. Blender) or C3D (points in mm, needs occlupose[c3d])")
    exporter.add_argument("poses", help="a poses.jsonl file")
    exporter.add_argument("out", help="output file; BVH of several people: one file per person, OUT stem + _person{id}")
    exporter.add_argument("--to", required=True, metavar="csv|bvh|c3d", help="the format")
    exporter.add_argument("--fps", type=float, default=None, help="frame rate in Hz (default: from the timestamps)")
    exporter.add_argument("--force", action="store_true", help="replace OUT if it exists")
    exporter.set_defaults(func=_cmd_export)
    view = sub.add_parser("view", help="show a recording in the rerun 3D viewer: depth, stages 1-2 (grid, labels, masks), "
                                       "the poses of a poses.jsonl and the ground truth (needs occlupose[viz])")
    view.add_argument("sequence")
    view.add_argument("--poses", default=None, help="a poses.jsonl (occlupose track --out) to draw; default: stages 1-2 only")
    view.add_argument("--save", default=None, metavar="FILE.rrd", help="write a rerun recording instead of spawning the viewer")
    view.add_argument("--config", default=None, help="a TOML configuration: its grid and labelling parameters")
    view.add_argument("--background-every", type=int, default=10, metavar="N",
                      help="log the static and hidden cells every N frames (default: 10; the moving cells: every frame)")
    view.add_argument("--quiet", action="store_true")
    view.set_defaults(func=_cmd_view)
    video = sub.add_parser("render-video", help="write an MP4 or GIF of one camera's depth with the tracked skeletons drawn on it")
    video.add_argument("sequence")
    video.add_argument("--poses", required=True, help="a poses.jsonl (occlupose track --out)")
    video.add_argument("--out", required=True, metavar="FILE.mp4|FILE.gif")
    video.add_argument("--camera", default=None, help="camera name (default: the first)")
    video.add_argument("--truth", action="store_true", help="also draw the ground truth (white)")
    video.add_argument("--fps", type=float, default=None, help="frames per second of the video (default: the recording's)")
    video.set_defaults(func=_cmd_render_video)
