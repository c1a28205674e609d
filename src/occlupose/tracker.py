"""The tracker: the paper's three stages on every frame, one body per label.

Per frame (paper III): update the occupancy grid (III-A), label and track the moving cells (III-B),
then for each person: move the last pose to the label's new centre of mass, test which parts are
visible through the grid (III-D), run the particle filter over the visible tree (III-C), estimate, and keep the cells the body
explains "moving" so a person who keeps still is not absorbed into the background.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from .filters import make_filter
from .grid import STATIC, GridBox, GridConfig
from .hypotheses import LikelihoodParams
from .labelling import Label, LabelFrame, LabellingParams, label_image
from .lifecycle.acquisition import HISTORY_FRAMES, StillPeople, formed, label_cells, observe, walking_heading
from .lifecycle.reid import LostPeople
from .lifecycle.sizing import initial_body
from .occlusion import OcclusionParams
from .person import PersonTracker, surface_point
from .pipeline import Segmenter
from .pose import PersonPose
from .scoring import DIFFUSION

__all__ = ["TrackerConfig", "PersonPose", "FrameEstimate", "PersonTracker", "Tracker", "DIFFUSION"]

@dataclass(frozen=True)
class TrackerConfig:
    """Every parameter of the three stages; defaults are the paper's (section IV) where it gives them."""

    grid: GridConfig = field(default_factory=GridConfig)
    labelling: LabellingParams = field(default_factory=LabellingParams)
    # occlusion_aware: where the method handles occlusion, i.e. OURS; the baselines never (likelihood_params)
    likelihood: LikelihoodParams = field(default_factory=lambda: LikelihoodParams(soft_silhouette=True, occlusion_aware=True))
    occlusion: OcclusionParams = field(default_factory=OcclusionParams)
    method: str = "ours"
    n_particles: int | None = None
    n_layers: int | None = None
    survival: float | None = None  # annealing survival rate ESS/N per layer (APF and OURS); None: the method's preset
    min_person_cells: int = 150  # labels smaller than this are not taken for people
    reinit_after_frames: int = 10  # a paused person is started again from its label after this many frames
    hold_still_people: bool = True
    occlusion_handling: bool | None = None  # None: on for "ours", off for the baselines "apf" and "ps" (as in the paper)
    pose_prior: float = 5.0  # weight of the soft prior towards a rest pose on the limb angles (0 = the paper)
    heading_prior: float = 20.0  # weight of the prior that a walking person faces where they walk (0 = the paper)
    facing_prior: float = 5.0  # weight of the prior that a person who is not walking faces the cameras rather than away (0 = the paper)
    floor_prior: float = 50.0  # cost of a part 10 cm under the floor (quadratic in the depth; 0 = the paper)
    crown_prior: float = 50.0  # cost of a body whose top is 10 cm under the highest point its label measures above it (quadratic; 0 = the paper)
    body_height_m: float | None = None  # None: estimated from the label's top over the first frames
    body_width_m: float | None = None  # shoulder breadth; None: estimated from the label's width over the first frames
    floor_z_m: float = 0.0  # height of the floor in the world frame (the label's height is measured from it)
    grow_body: bool = True  # a body built smaller than the label shows above its head grows to it (first seen seated, cut labels)
    hidden_legs_on_floor: bool = True  # hidden legs stand on the floor under the pelvis (False: the paper's last visible configuration)
    reid_window_s: float = 3.0  # a person whose label is lost keeps their ID (and body) this long for a new label near them (0: off)
    reid_gate_m: float = 1.0  # how far from where a lost person was heading a new label may form and still be taken for them
    find_still_people: bool = True  # look for people standing or seated still (static, person-shaped clusters) every second

    def __post_init__(self):
        for name in ("min_person_cells", "reinit_after_frames"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"Expected {name} an integer >= 0, got {value!r}")
        for name in ("pose_prior", "heading_prior", "facing_prior", "floor_prior", "crown_prior", "floor_z_m", "reid_window_s", "reid_gate_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or (name != "floor_z_m" and value < 0):
                raise ValueError(f"Expected {name} a finite number{' >= 0' if name != 'floor_z_m' else ''}, got {value!r}")
        if self.body_height_m is not None and not (isinstance(self.body_height_m, (int, float)) and 1.0 <= self.body_height_m <= 2.3):
            raise ValueError(f"Expected body_height_m between 1.0 and 2.3 metres or None, got {self.body_height_m!r}")
        if self.body_width_m is not None and not (isinstance(self.body_width_m, (int, float)) and 0.2 <= self.body_width_m <= 0.8):
            raise ValueError(f"Expected body_width_m (shoulder breadth) between 0.2 and 0.8 metres or None, got {self.body_width_m!r}")
        if self.survival is not None and (isinstance(self.survival, bool) or not isinstance(self.survival, (int, float))
                                          or not 0 < self.survival < 1):
            raise ValueError(f"Expected survival in (0, 1) (the annealing's ESS / N per layer) or None, got {self.survival!r}")
        if self.method not in ("ours", "apf", "ps"):
            raise ValueError(f"Expected 'method' to be ours, apf or ps, got {self.method!r}")

    @property
    def handles_occlusion(self) -> bool:
        return self.method == "ours" if self.occlusion_handling is None else bool(self.occlusion_handling)

    @property
    def likelihood_params(self) -> LikelihoodParams:
        """The likelihood as the tracker uses it: the occlusion-aware pixels only where the method
        handles occlusion (:attr:`handles_occlusion`): they are occlusion handling, OURS has them
        (``occlusion_aware = false``: the paper's function), the paper's baselines APF and PS do not
        (``occlusion_handling = true`` gives a baseline both levels; docs/decisions.md)."""
        return replace(self.likelihood, occlusion_aware=self.likelihood.occlusion_aware and self.handles_occlusion)

    def filter_settings(self):
        return make_filter(self.method, self.n_particles, self.n_layers, self.survival)


@dataclass(frozen=True, eq=False)
class FrameEstimate:
    index: int
    timestamp_s: float
    people: tuple[PersonPose, ...]
    seconds: dict  # time per stage


class Tracker:
    """Stages 1-3 over a stream of frames from fixed, calibrated cameras."""

    def __init__(self, cameras, box: GridBox, config: TrackerConfig = TrackerConfig(), seed: int = 0, fps: float = 30.0):
        if not isinstance(config, TrackerConfig):
            raise ValueError(f"Expected config a TrackerConfig, got {type(config).__name__}")
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0 < fps <= 10000:
            raise ValueError(f"Expected fps in (0, 10000] (the recording's frame rate), got {fps!r}")
        self.config, self.fps = config, float(fps)
        self.segmenter = Segmenter(cameras, box, config.grid, config.labelling)
        self.rng = np.random.default_rng(seed)
        self.people: dict[int, PersonTracker] = {}
        self._centres: dict[int, list] = {}  # recent label centres, for the walking direction
        self.lost = LostPeople(config.reid_window_s, config.reid_gate_m, config.min_person_cells, self.fps)
        self._labels: LabelFrame | None = None
        self._frames = 0
        self.still = StillPeople(config.min_person_cells, config.floor_z_m, self.fps)
        self._background: dict[str, np.ndarray] = {}  # per camera, sampled pixels that have measured a static surface

    @property
    def last_labels(self) -> LabelFrame | None:
        """Stage 2's labels and masks of the last frame :meth:`step` ran on (None before the first; for viewers)."""
        return self._labels

    def step(self, depth_m: dict, index: int = 0, timestamp_s: float = 0.0) -> FrameEstimate:
        seg = self.segmenter.step(depth_m, index, timestamp_s)  # III-A and III-B
        self._labels = seg.labels
        grid, labels = self.segmenter.grid, seg.labels
        t0 = time.perf_counter()
        estimates, unknown, blank = [], None, None
        static = self._static_lookup(grid, depth_m)
        soft_ok = None if static is None or not self.config.likelihood.soft_silhouette else {
            name: ~lab for name, lab in static.items()}
        for label in labels.labels:
            history = self._centres.setdefault(label.id, [])
            history.append(observe(label, grid.cameras, timestamp_s))
            del history[:-HISTORY_FRAMES]
            if self.still.holds_back(label.id, timestamp_s) or (
                    label.id not in self.people and not formed(history, self.config.min_person_cells)):
                continue  # not a person (yet): too small, still forming, or not seen long enough to tell where it walks
            if label.id not in self.people:
                self.people[label.id] = self._new_person(label, history, grid, depth_m, labels, timestamp_s)
                self.still.claim(self.people[label.id], label, timestamp_s)
            person = self.people[label.id]
            person.last_seen_s = timestamp_s
            person.heading = walking_heading(history, self.config.min_person_cells, self.fps)
            if blank is None and (self.config.handles_occlusion or self.config.likelihood_params.occlusion_aware):
                blank = {c.name: np.asarray(depth_m[c.name]) <= 0 for c in grid.cameras}
                if self.config.likelihood_params.occlusion_aware:
                    unknown = {c.name: self._unknown(c, blank[c.name]) for c in grid.cameras}
            estimates.append(person.step(label, grid, depth_m, labels.masks, self.rng, soft_ok, unknown,
                                         blank if self.config.handles_occlusion else None))
            if self.still.judge(person, label, estimates[-1], timestamp_s):
                del self.people[label.id]  # not a person (a cupboard, a lamp): dropped, background again, now
                estimates.pop()
                grid.settle(label_cells(labels, label.id, grid.box))
                continue
            if self.config.body_height_m is None:
                person.size.resize(person, grid.cameras, depth_m, labels.masks, label.id, estimates[-1])
                if self.config.grow_body and not person.size.held:
                    person.size.grow(person, label.id, labels, grid.box, estimates[-1])
        for gone in set(self.people) - set(self.segmenter.labeller.tracker.active_ids):
            self.lost.remember(self.people.pop(gone), self._centres.get(gone, []))
        for gone in set(self._centres) - set(self.segmenter.labeller.tracker.active_ids):
            del self._centres[gone]
        if self.config.hold_still_people:
            for person in self.people.values():
                spheres = person.body_spheres()
                grid.hold_moving(spheres[:, :3], spheres[:, 3] + grid.box.resolution_m)
        period = max(1, int(round(self.fps)))
        if self.config.find_still_people and self.config.handles_occlusion and self._frames % period == period // 2:
            self.still.wake(grid, labels, self.people, timestamp_s)
        self._frames += 1
        seconds = {"stage1": seg.stage1_s, "stage2": seg.stage2_s, "stage3": time.perf_counter() - t0}
        return FrameEstimate(index, timestamp_s, tuple(estimates), seconds)

    def _new_person(self, label: Label, history, grid, depth_m, labels: LabelFrame, timestamp_s: float) -> PersonTracker:
        """A body for a label just taken for a person: a person lost nearby keeps their ID and body (lifecycle.reid)."""
        lost, key = self.lost.find(label, {other.id for other in labels.labels}, timestamp_s, self.people, self._centres)
        if key is not None:
            del self.people[key]  # a missing label's person, taken up by this label: that body ends
        shape = initial_body(history, self.config, grid.box.resolution_m) if lost is None else lost.shape
        person = PersonTracker(label, grid.cameras, self.config, self.rng,
                               walking_heading(history, self.config.min_person_cells, self.fps), shape,
                               surface_point(grid.cameras, depth_m, labels.masks, label.id), self.fps)
        if lost is not None:
            person.id = lost.person_id
        return person

    @property
    def _stride(self) -> int:
        """The pixels the likelihoods sample: every ``subsample``."""
        return self.config.likelihood.subsample

    def _static_lookup(self, grid, depth_m: dict) -> dict | None:
        """Camera name -> ``(H, W)`` bool: pixels whose measured point lies in a STATIC grid cell (or
        outside the grid), or that have no reading; only the pixels the likelihoods sample are looked
        up (:attr:`_stride`), the others are True and never read. Its complement is where our soft
        silhouette may count a depth match (a body must not be rewarded for lying on the couch).
        Also records, per sampled pixel, whether it has ever measured a static surface (see
        :meth:`_unknown`). None when neither extension is on (the baselines)."""
        if not (self.config.likelihood.soft_silhouette or self.config.likelihood_params.occlusion_aware):
            return None
        s, out = self._stride, {}
        for camera in grid.cameras:
            depth = depth_m[camera.name]
            lab = label_image(camera, depth, grid.box, grid.state, stride=s, outside=STATIC) == STATIC
            seen = self._background.setdefault(camera.name, np.zeros(lab[::s, ::s].shape, dtype=bool))
            seen |= lab[::s, ::s] & (np.asarray(depth)[::s, ::s] > 0)
            out[camera.name] = lab
        return out

    def _unknown(self, camera, blank) -> np.ndarray:
        """Our addition: ``(H, W)`` bool, of the pixels that read nothing now (``blank``), those that
        have measured a static surface before (the sampled pixel nearest to each). Nothing there is
        known to be in front of that surface, and the sensor reads the surface when nothing is:
        something it cannot read (dark or shiny clothing) may be there, so a part rendered on it costs
        nothing (hypotheses: it cannot tell); a pixel that has never read anything (space beyond the
        sensor's range) keeps the paper's mismatch."""
        s, seen = self._stride, self._background[camera.name]
        h, w = camera.shape
        return blank & seen.repeat(s, axis=0).repeat(s, axis=1)[:h, :w]

    def run(self, frames):
        for frame in frames:
            yield self.step(frame.depth_m, frame.index, frame.timestamp_s)
