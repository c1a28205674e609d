"""Occlusion handling (paper III-D, Fig. 7): which body parts the cameras see, through the grid.

Each part is approximated by ``n`` spheres (Fig. 6b). A sphere is *seen* when one of the grid cells
of its centre, its surface point facing a camera (centre moved ``surface_offset`` x radius towards
the camera) or twice as far is VISIBLE from that camera; a part with more than ``hidden_fraction`` of its spheres unseen is hidden.
Testing the surface point, not the centre, is our departure from the paper: the centre of a limb
lies behind the person's own measured surface, so its cell reads HIDDEN even when the limb is in
plain view (the paper notes such false "hidden" parts).

The state machine keeps, for each part, the configuration it had when last visible (the memory
M); a hidden part is tested again at that configuration; a part's hidden state is passed to its
children; a hidden torso pauses the tracking.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .body import N_PARTS, PART_DOFS, PART_PARENT, BodyShape, forward_kinematics, part_spheres
from .grid import VISIBLE, OccupancyGrid
from .joints import JOINT_NAMES

__all__ = ["OcclusionParams", "VisibilityState", "PartVisibility", "spheres_seen", "spheres_read", "JOINT_PART",
           "joint_visibility"]

#: Points tested along each sphere's line of sight, in units of ``surface_offset * radius``.
SURFACE_STEPS = (0.0, 1.0, 2.0)

#: The part whose visibility a joint takes (the part the joint belongs to, or ends).
JOINT_PART: tuple[int, ...] = tuple({
    "head": 1, "neck": 0, "torso": 0, "left_shoulder": 0, "left_elbow": 2, "left_hand": 3, "right_shoulder": 0,
    "right_elbow": 4, "right_hand": 5, "left_hip": 0, "left_knee": 6, "left_foot": 7, "right_hip": 0,
    "right_knee": 8, "right_foot": 9}[name] for name in JOINT_NAMES)


@dataclass(frozen=True)
class OcclusionParams:
    spheres_per_part: int = 5
    hidden_fraction: float = 0.5  # the paper: "more than the half of the n spheres"
    surface_offset: float = 0.8
    widen: float = 3.0  # diffusion factor for the DOFs of a part that is visible again

    def __post_init__(self):
        if not isinstance(self.spheres_per_part, int) or self.spheres_per_part < 1:
            raise ValueError(f"Expected spheres_per_part an integer >= 1, got {self.spheres_per_part!r}")
        if not 0.0 <= self.hidden_fraction < 1.0:
            raise ValueError(f"Expected hidden_fraction in [0, 1), got {self.hidden_fraction!r}")
        if not 0.0 <= self.surface_offset <= 1.5 or not self.widen >= 1.0:
            raise ValueError(f"Expected surface_offset in [0, 1.5] and widen >= 1, got {self.surface_offset}, {self.widen}")


@dataclass(frozen=True, eq=False)
class VisibilityState:
    visible: np.ndarray  # (10,) bool, per part
    reappeared: np.ndarray  # (10,) bool: hidden last frame, visible now
    paused: bool  # the torso is hidden: tracking stops

    @property
    def joints(self) -> np.ndarray:
        """(15,) bool per evaluation joint."""
        return joint_visibility(self.visible)


def joint_visibility(parts_visible: np.ndarray) -> np.ndarray:
    return np.asarray(parts_visible)[list(JOINT_PART)]


def _image_pixels(camera, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``points (N, 3)`` world -> ``(ok, pix, z)``: ``ok (N,)`` in front of the camera and inside its
    image, ``pix (ok.sum(), 2)`` the nearest pixel (column, row) of those, ``z (N,)`` their depths."""
    uv, z = camera.project(points)
    h, w = camera.shape
    ok = (z > 0) & np.isfinite(uv).all(axis=1) & (uv[:, 0] > -0.5) & (uv[:, 1] > -0.5) & (uv[:, 0] < w - 0.5) & (uv[:, 1] < h - 0.5)
    return ok, np.rint(uv[ok]).astype(int), z


def spheres_seen(spheres: np.ndarray, grid: OccupancyGrid, surface_offset: float = 0.8, masks: dict | None = None,
                 label_id: int | None = None, unknown: dict | None = None) -> np.ndarray:
    """``spheres : (P, n, 4)`` centres and radii -> ``(P, n)`` bool: seen by at least one camera.

    With the label images of stage 2 (``masks``: camera name -> (H, W) label IDs) a sphere whose
    pixel shows the person's own label also counts as seen: a limb behind the person's other limbs
    is hidden by the person, not by the scene, and the hypothesis renderer's z-buffer handles that
    case (our departure from the paper, which would freeze self-occluded limbs). With ``unknown``
    (camera name -> (H, W) bool: pixels with no reading where a static surface was measured before,
    see ``Tracker._unknown``) a sphere whose pixel is unknown counts as seen too: no measured surface
    stands in front of it, so it is not hidden; the sensor just read nothing from it (dark clothing)."""
    centres, radii = spheres[..., :3].reshape(-1, 3), spheres[..., 3].reshape(-1, 1)
    seen = np.zeros(len(centres), dtype=bool)
    for camera in grid.cameras:
        towards = camera.T_world_camera[:3, 3] - centres
        towards /= np.maximum(np.linalg.norm(towards, axis=1, keepdims=True), 1e-9)
        visibility = grid.visibility_of(camera.name)
        for k in SURFACE_STEPS:  # from the centre out past the surface: lenient to a pose a little off
            cells = grid.box.index_of(centres + k * surface_offset * radii * towards)
            inside = cells[:, 0] >= 0
            codes = np.zeros(len(centres), dtype=np.uint8)
            codes[inside] = visibility[cells[inside, 0], cells[inside, 1], cells[inside, 2]]
            seen |= codes == VISIBLE
        own_mask = masks is not None and label_id is not None and camera.name in masks
        blank = unknown is not None and camera.name in unknown
        if own_mask or blank:
            ok, pix, _ = _image_pixels(camera, centres + surface_offset * radii * towards)
            own = np.zeros(len(centres), dtype=bool)
            if own_mask:
                own[ok] = masks[camera.name][pix[:, 1], pix[:, 0]] == label_id
            if blank:
                own[ok] |= unknown[camera.name][pix[:, 1], pix[:, 0]]
            seen |= own
    return seen.reshape(spheres.shape[:2])


def spheres_read(spheres: np.ndarray, cameras, depth_m: dict) -> tuple[np.ndarray, np.ndarray]:
    """``spheres : (P, n, 4)`` -> ``(read, unread)``, each ``(P, n)`` bool. Our addition, for a body
    part that nothing hides but that the sensor may not read (dark or shiny clothing). Per sphere
    centre's pixel in each camera whose image holds it: *read* when the pixel measured a surface no
    farther than the sphere's back (the sphere's own surface, or something in front of it), in some
    camera; *unread* when the pixel has no reading (``depth_m`` <= 0) in every camera whose image
    holds it. A pixel that measured a surface behind the sphere says neither: the sensor saw past
    where the sphere is drawn (the estimate is beside the limb)."""
    centres, radii = spheres[..., :3].reshape(-1, 3), spheres[..., 3].reshape(-1)
    inside_any = np.zeros(len(centres), dtype=bool)
    read = np.zeros(len(centres), dtype=bool)
    reading = np.zeros(len(centres), dtype=bool)
    for camera in cameras:
        ok, pix, z = _image_pixels(camera, centres)
        measured = np.asarray(depth_m[camera.name])[pix[:, 1], pix[:, 0]]
        inside_any |= ok
        reading[ok] |= measured > 0
        read[ok] |= (measured > 0) & (measured <= z[ok] + radii[ok])
    unread = inside_any & ~reading
    return read.reshape(spheres.shape[:2]), unread.reshape(spheres.shape[:2])


class PartVisibility:
    """The visible/hidden state machine of Fig. 7, for one person."""

    def __init__(self, params: OcclusionParams = OcclusionParams()):
        self.params = params
        self.visible = np.ones(N_PARTS, dtype=bool)
        self.memory: np.ndarray | None = None

    def update(self, pose: np.ndarray, shape: BodyShape, grid: OccupancyGrid, masks: dict | None = None,
               label_id: int | None = None, unknown: dict | None = None) -> VisibilityState:
        """Test every part of ``pose (25,)`` (hidden parts at their remembered configuration)."""
        pose = np.asarray(pose, dtype=np.float64)
        if self.memory is None:
            self.memory = pose.copy()
        test = pose.copy()
        for part in np.flatnonzero(~self.visible):
            test[list(PART_DOFS[part])] = self.memory[list(PART_DOFS[part])]
        segments = forward_kinematics(test[None], shape).segments
        spheres = part_spheres(segments, shape.radii(), self.params.spheres_per_part)[0]
        seen = spheres_seen(spheres, grid, self.params.surface_offset, masks, label_id, unknown)
        visible = (~seen).sum(axis=1) <= self.params.hidden_fraction * self.params.spheres_per_part
        for part in range(N_PARTS):  # kinematic order: parents come first
            if PART_PARENT[part] >= 0 and not visible[PART_PARENT[part]]:
                visible[part] = False
        reappeared = visible & ~self.visible
        for part in np.flatnonzero(visible):
            self.memory[list(PART_DOFS[part])] = pose[list(PART_DOFS[part])]
        self.visible = visible
        return VisibilityState(visible.copy(), reappeared, not bool(visible[0]))
