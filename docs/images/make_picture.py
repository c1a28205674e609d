"""The README's picture: one frame of `make demo`'s scene (a person seated behind a desk) with the
tracked skeleton drawn on the depth image (filled joints: seen; hollow: hidden behind the desk) and the
ground truth in white. Run after `make demo`:

    .venv/bin/python docs/images/make_picture.py demo_output docs/images/demo_frame.png
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from occlupose.io import open_recording
from occlupose.viz import read_poses
from occlupose.viz.video import draw_frame


def main(demo: Path, out: Path) -> None:
    recording = open_recording(demo / "scene")
    poses = read_poses(demo / "poses.jsonl")
    truth = recording.groundtruth()
    # the frame with the most hidden joints among the tracked ones: the person seated behind the desk
    index = max(poses, key=lambda f: (sum(int((~p.joints_visible).sum()) for p in poses[f]), -f) if poses[f] else (-1, 0))
    frame = recording.frame(index)
    camera = recording.cameras[0]
    image = draw_frame(frame.depth_m[camera.name], camera, poses[index], truth.positions_m[index],
                       f"frame {index}: filled joints seen, hollow hidden, white the truth")
    from PIL import Image

    rgb = Image.fromarray(np.ascontiguousarray(image[:, :, ::-1]))  # a 256-colour palette: a third of the bytes
    rgb.convert("P", palette=Image.Palette.ADAPTIVE, colors=256).save(out, optimize=True)
    hidden = sum(int((~p.joints_visible).sum()) for p in poses[index])
    print(f"{out}: frame {index} of {len(recording)}, {hidden} hidden joints, {image.shape[1]}x{image.shape[0]}")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
