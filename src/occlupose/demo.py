"""``occlupose demo``: stages 1-2 on the built-in scene, end to end through the sequence format.

The scene (a room, a table, a box moved at 1/3 of the sequence, a person-sized blob walking across
in the second half) is rendered, written as a native sequence, read back like any recording, and
segmented. Results: ``labels.csv`` (one row per frame and label) and ``summary.json``.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .grid import GridBox
from .io import SequenceWriter, open_sequence
from .pipeline import Segmenter
from .scene import demo_scene

__all__ = ["run_demo", "write_labels_csv"]

_MARKER = ".occlupose-demo"


def _fresh_output(out: Path) -> Path:
    """The demo's own folder: replaced when it holds an earlier demo's output, refused otherwise."""
    if out.exists() and any(out.iterdir()):
        if not (out / _MARKER).exists():
            raise FileExistsError(f"{out}: not empty and not an earlier demo's output; choose another --out")
        shutil.rmtree(out)
    out.mkdir(parents=True)
    (out / _MARKER).write_text("written by occlupose demo; replaced by the next run\n")
    return out


def write_labels_csv(path: Path, segmented) -> None:
    rows = ["frame,timestamp_s,label,n_cells,x,y,z,min_x,min_y,min_z,max_x,max_y,max_z"]
    for seg in segmented:
        for label in seg.labels.labels:
            values = [*label.centre_m, *label.bbox_min_m, *label.bbox_max_m]
            rows.append(f"{seg.index},{seg.timestamp_s:.6f},{label.id},{label.n_cells}," + ",".join(f"{v:.4f}" for v in values))
    path.write_text("\n".join(rows) + "\n")


def _describe(label_id, frames, centres, scene) -> dict:
    """Name what a label most likely is, by its distance to the scene's moving things."""
    mid = frames[len(frames) // 2]
    candidates = {}
    for blob in scene.blobs:
        truth = np.array([blob.centre_at(f) for f in frames])
        candidates[blob.name] = float(np.median(np.linalg.norm(centres[:, :2] - truth[:, :2], axis=1)))
    for box in scene.boxes:
        if box.move_frame is not None:
            low, high = box.at(mid)
            candidates[f"{box.name} (moved at frame {box.move_frame})"] = float(np.median(np.linalg.norm(centres[:, :2] - ((low + high) / 2)[:2], axis=1)))
    what, distance = min(candidates.items(), key=lambda kv: kv[1]) if candidates else ("?", np.inf)
    return {"label": label_id, "first_frame": frames[0], "last_frame": frames[-1], "frames_seen": len(frames),
            "median_centre_m": np.round(np.median(centres, axis=0), 3).tolist(),
            "matches": what if distance < 0.5 else "unexplained", "median_distance_m": round(distance, 3)}


def run_demo(out_dir="demo_output", n_frames: int = 150, progress: bool = True) -> dict:
    out = _fresh_output(Path(out_dir))
    scene = demo_scene(n_frames=n_frames)
    box = GridBox(scene.grid_min_m, scene.grid_max_m, 0.05)
    with SequenceWriter(out / "scene", scene.fps, scene.cameras, box) as writer:
        for frame in tqdm(range(n_frames), desc="rendering the built-in scene", disable=not progress):
            writer.write_frame(scene.render(frame))
    reader = open_sequence(out / "scene")
    segmenter = Segmenter(reader.cameras, reader.info.grid)
    segmented = []
    started = time.perf_counter()
    for seg in tqdm(segmenter.run(reader), total=len(reader), desc="stages 1-2", disable=not progress):
        segmented.append(seg)
    elapsed = time.perf_counter() - started
    write_labels_csv(out / "labels.csv", segmented)
    tracks: dict[int, list] = {}
    for seg in segmented:
        for label in seg.labels.labels:
            tracks.setdefault(label.id, []).append((seg.index, label.centre_m))
    labels = [_describe(i, [f for f, _ in t], np.array([c for _, c in t]), scene) for i, t in sorted(tracks.items())]
    stage1 = np.array([s.stage1_s for s in segmented[1:]]) * 1e3
    stage2 = np.array([s.stage2_s for s in segmented[1:]]) * 1e3
    summary = {"frames": n_frames, "grid_cells": box.n_cells, "skipped_frames": len(reader.skipped), "labels": labels,
               "median_stage1_ms": round(float(np.median(stage1)), 2), "median_stage2_ms": round(float(np.median(stage2)), 2),
               "wall_time_s": round(elapsed, 2)}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def print_summary(summary: dict, out_dir) -> None:
    print(f"occlupose demo: {summary['frames']} frames, grid of {summary['grid_cells']:,} cells (5 cm), "
          f"{summary['skipped_frames']} frames skipped")
    print(f"stage 1 median {summary['median_stage1_ms']} ms, stage 2 median {summary['median_stage2_ms']} ms per frame "
          f"(numba compilation included in the wall time of {summary['wall_time_s']} s)")
    print(f"{len(summary['labels'])} labels found:")
    for label in summary["labels"]:
        print(f"  label {label['label']:>2}: frames {label['first_frame']:>3}-{label['last_frame']:<3} "
              f"({label['frames_seen']:>3} frames), centre {label['median_centre_m']} m -> {label['matches']}")
    print(f"results written to {out_dir}/labels.csv and {out_dir}/summary.json; the rendered sequence is in {out_dir}/scene")
