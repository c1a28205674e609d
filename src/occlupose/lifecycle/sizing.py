"""The body's size (our additions: the paper gives the body's dimensions, a tracker in a home must
measure them): the body built from a label's first frames (:func:`initial_body`), grown when the
label shows more of the person above its head, and re-measured, up or down, on the depth pixels
while the person is upright, until settled (:class:`BodySize`).
"""

from __future__ import annotations

import math

import numpy as np

from ..body import HEAD_PART, PITCH, ROOT_Z, SHOULDER_BREADTH_FRACTION, BodyShape
from ..joints import JOINT_INDEX
from ..labelling import LabelFrame

__all__ = ["MIN_HEIGHT_M", "MAX_HEIGHT_M", "initial_body", "BodySize"]

#: The width one arm at the side adds to a label's width (m), for the shoulder breadth.
ARM_WIDTH_M = 0.05
#: Label cells within this horizontal distance (m) of the estimated head are the top of the head (see BodySize.grow).
GROW_RADIUS_M = 0.1
#: The body grows when the head's top stays this much (m) above the body's standing height for GROW_FRAMES frames
#: (as many as the label observations kept, acquisition.HISTORY_FRAMES).
GROW_MARGIN_M, GROW_FRAMES = 0.1, 15
#: The shortest and the tallest body built from a label (m; initial_body, BodySize.grow and resize).
MIN_HEIGHT_M, MAX_HEIGHT_M = 1.3, 2.1

#: Our addition, the body's size from what is seen (see BodySize.resize): while the person is
#: upright (torso pitched under UPRIGHT_PITCH_RAD, pelvis at least UPRIGHT_PELVIS of its standing
#: height, hands under the neck), the top of the head is the highest measured point of the person's
#: pixels within HEAD_REACH_M (horizontally) of the estimated head; over the last SIZE_WINDOW_S of
#: such frames their median is the standing height, held once their quartiles lie within SIZE_SPREAD_M.
UPRIGHT_PITCH_RAD, UPRIGHT_PELVIS, HEAD_REACH_M, SIZE_WINDOW_S, SIZE_SPREAD_M = math.radians(20.0), 0.8, 0.15, 2.0, 0.04


def initial_body(history, config, resolution_m: float) -> BodyShape:
    """The body: the configuration's dimensions, else the label's over the first frames in which it
    is big enough to be a person: the median top above the floor plus half a cell, and the
    narrowest width across the line of sight less the arms at the sides (2 x 5 cm), kept
    within 15 % of the average build for that height (a walking label is widened by the stride
    and the arms' swing, so its width is a loose cue)."""
    rows = np.array(history)
    rows = rows[rows[:, 4] >= config.min_person_cells]
    height = config.body_height_m
    if height is None:
        height = float(np.clip(np.median(rows[:, 2]) - config.floor_z_m + 0.5 * resolution_m,
                               MIN_HEIGHT_M, MAX_HEIGHT_M))
    width = config.body_width_m
    if width is None:
        average = SHOULDER_BREADTH_FRACTION * height
        width = float(np.clip(rows[:, 3].min() - 2 * ARM_WIDTH_M, 0.85 * average, 1.15 * average))
    return BodyShape.from_dimensions(height, width)


class BodySize:
    """One person's size measurements: the label's tops over the head (:meth:`grow`) and the measured
    standing heights of upright frames (:meth:`resize`; ``held`` once settled). The body itself is
    the person's (``person.shape``; ``person.rescale`` changes it)."""

    def __init__(self, floor_z_m: float, fps: float):
        self.floor_z_m = floor_z_m
        self.tops: list[float] = []  # the label's top over the estimated head, recent frames (see grow)
        self.heights: list[float] = []  # measured standing heights of upright frames (see resize)
        self.window = max(1, int(round(SIZE_WINDOW_S * fps)))
        self.held = False

    def grow(self, person, label_id: int, labels: LabelFrame, box, estimate) -> bool:
        """Our addition: a body built from a label that showed less than the person (they were seated,
        or cut in two) is too short for good; when the label's top over the estimated head (its
        cells within GROW_RADIUS_M of the head, horizontally: raised hands beside the head do not
        count) stays more than GROW_MARGIN_M above the body's standing height for GROW_FRAMES
        tracked frames, the body is scaled up to it (same build; at most MAX_HEIGHT_M) and the
        pelvis raised by its new leg length. Never shrinks. Returns whether it grew."""
        if estimate.paused or labels.volume.size == 0:
            self.tops.clear()
            return False
        cells = np.argwhere(labels.volume == label_id)
        res, origin = box.resolution_m, np.asarray(box.min_m)
        xy = origin[:2] + (cells[:, :2] + np.asarray(labels.offset[:2]) + 0.5) * res
        near = np.linalg.norm(xy - estimate.joints_m[0, :2], axis=1) <= GROW_RADIUS_M
        if not near.any():
            self.tops.clear()
            return False
        self.tops.append(float(origin[2] + (cells[near, 2].max() + labels.offset[2] + 1) * res))
        del self.tops[:-GROW_FRAMES]
        height = person.shape.standing_height_m
        shown = min(self.tops) - self.floor_z_m + 0.5 * res  # as initial_body measures a height
        if len(self.tops) < GROW_FRAMES or shown <= height + GROW_MARGIN_M or height >= MAX_HEIGHT_M:
            return False
        person.rescale(min(shown, MAX_HEIGHT_M))
        self.tops.clear()
        return True

    def resize(self, person, cameras, depth_m: dict, masks: dict, label_id: int, estimate) -> bool:
        """Our addition: the body's height re-estimated, up or down, from what is seen while the person
        is upright (see the UPRIGHT_* and SIZE_* constants), until it is settled, then held: the
        first estimate comes from the label's first frames (:func:`initial_body`), which show a
        fragment of a person who was still, seated or half hidden when first seen. The top of the
        head is measured on the depth pixels (the grid's cells would round it to 5 cm and widen it
        by their noise band). The build is kept (:meth:`BodyShape.scaled`) and the pelvis moved by
        the change of its standing height. Returns whether the body changed."""
        if self.held or estimate.paused or not estimate.parts_visible[HEAD_PART]:
            return False
        pose, joints = estimate.pose, estimate.joints_m
        floor = self.floor_z_m
        upright = (abs(pose[PITCH]) < UPRIGHT_PITCH_RAD
                   and pose[ROOT_Z] - floor >= UPRIGHT_PELVIS * person.shape.standing_pelvis_height_m
                   and max(joints[JOINT_INDEX["left_hand"], 2], joints[JOINT_INDEX["right_hand"], 2]) < joints[JOINT_INDEX["neck"], 2])
        if not upright:
            return False
        head = joints[JOINT_INDEX["head"]]
        tops = []
        for camera in cameras:
            h, w = camera.shape
            uv, z = camera.project(head[None])
            if not (z[0] > 0.1 and np.isfinite(uv).all()):
                continue
            reach = int(np.ceil(2.0 * (HEAD_REACH_M + 0.2) * max(camera.intrinsics.fx, camera.intrinsics.fy) / z[0]))
            r0, c0 = max(0, int(uv[0, 1]) - reach), max(0, int(uv[0, 0]) - reach)  # a window around the head
            r1, c1 = min(h, int(uv[0, 1]) + reach + 1), min(w, int(uv[0, 0]) + reach + 1)
            if r1 <= r0 or c1 <= c0:
                continue
            depth = np.asarray(depth_m[camera.name])[r0:r1, c0:c1]
            pick = (masks[camera.name][r0:r1, c0:c1] == label_id) & (depth > 0)
            if not pick.any():
                continue
            local = np.column_stack([camera.ray_map[r0:r1, c0:c1][pick] * depth[pick][:, None], depth[pick]])
            xyz = local @ camera.T_world_camera[:3, :3].T + camera.T_world_camera[:3, 3]
            near = np.linalg.norm(xyz[:, :2] - head[:2], axis=1) <= HEAD_REACH_M
            rows, cols = np.nonzero(pick)
            rows, cols = rows + r0, cols + c0
            cut = (rows[near].min(initial=h) <= 1 or rows[near].max(initial=0) >= h - 2
                   or cols[near].min(initial=w) <= 1 or cols[near].max(initial=0) >= w - 2)
            if np.count_nonzero(near) >= 5 and not cut:  # a head the image's edge cuts shows a lower top
                tops.append(float(xyz[near, 2].max()))  # the crown (a percentile of the head's points lies 2-3 cm under it)
        if not tops:
            return False
        self.heights.append(max(tops) - floor)
        del self.heights[:-self.window]
        if len(self.heights) < self.window:
            return False
        q1, measured, q3 = np.percentile(self.heights, [25, 50, 75])
        height = person.shape.standing_height_m
        target = float(np.clip(measured, MIN_HEIGHT_M, MAX_HEIGHT_M))
        changed = abs(target - height) > 0.01
        if changed:
            person.rescale(target)
        self.held = q3 - q1 <= SIZE_SPREAD_M
        return changed
