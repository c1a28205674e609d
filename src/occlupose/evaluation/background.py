"""Stage 1 against the standard alternative: person masks of the HMM grid, OpenCV MOG2 and KNN.

Issue 5, "Stage 1 against the standard alternative". On a simulated depth recording (its
``masks/<camera>/<frame>.png`` hold the true person IDs, 0 = nobody), every method gives a
foreground mask per camera and frame, scored by pixel counts summed over the frames and cameras:

* ``hmm``: what a user of stages 1-2 gets, the labels of stage 2 of person size (at least
  ``min_person_cells`` cells, the tracker's rule) back-projected into the image
  (:func:`occlupose.labelling.label_image`): a pixel is foreground when its measured 3D point
  falls in a cell of such a label;
* ``hmm_cells``: stage 1 alone, every MOVING cell back-projected the same way;
* ``mog2`` / ``knn``: ``cv2.createBackgroundSubtractorMOG2`` / ``KNN`` on the depth image with
  OpenCV's documented defaults, shadows off; ``*_tuned``: with the settings of :data:`TUNED`
  (the best of a small grid search on :data:`TUNING_SEQUENCES`, see :func:`tune_subtractor`).

The depth image goes to OpenCV as 8 bits, ``1 + round(254 d / max_depth_m)`` with 0 for no
reading (3.15 cm per level over the Kinect v1's 8 m): OpenCV reads floating-point
frames as 0-255 intensities, and on millimetres in 16 bits MOG2's variance bounds (varMax 75)
are far below the Kinect's noise at 4 m (docs/decisions.md). Pixels without a reading are left
out of every count: no method can place them, and the simulator's masks never hold them.
The two behaviours (:mod:`occlupose.evaluation.behaviours`) run on an empty room whose chair is moved.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from ..grid import MOVING, GridConfig
from ..io import open_recording
from ..io.depth_png import read_depth_png
from ..labelling import LabellingParams, label_image
from ..pipeline import Segmenter, grid_box_from_depth

__all__ = ["SubtractorParams", "HMMMaskParams", "BackgroundRow", "TuningResult", "METHODS", "DEFAULT_METHODS", "TUNED",
           "TUNING_SEQUENCES", "SEARCH_SPACE", "mask_scores", "moving_cells_image", "encode_depth_u8",
           "compare_background", "tune_subtractor", "background_table_markdown"]

METHODS = ("hmm", "hmm_cells", "mog2", "knn", "mog2_tuned", "knn_tuned")
DEFAULT_METHODS = METHODS
_OPENCV_DEFAULT_THRESHOLD = {"mog2": 16.0, "knn": 400.0}  # varThreshold, dist2Threshold
_RELEASE_SHARE = 0.05  # the moved chair is released once under 5 % of its pixels are foreground for good


@dataclass(frozen=True)
class SubtractorParams:
    """One OpenCV background subtractor on the 8-bit depth image; the defaults are OpenCV's.

    ``threshold``: MOG2's ``varThreshold`` or KNN's ``dist2Threshold`` (None: 16 / 400);
    ``learning_rate``: passed to ``apply`` (-1: OpenCV's automatic rate); ``opening_px``: side
    of the elliptic kernel of a morphological opening of the mask (0: none); ``max_depth_m``:
    the depth of level 255.
    """

    kind: str = "mog2"
    history: int = 500
    threshold: float | None = None
    learning_rate: float = -1.0
    opening_px: int = 0
    max_depth_m: float = 8.0

    def __post_init__(self):
        if self.kind not in _OPENCV_DEFAULT_THRESHOLD:
            raise ValueError(f"Expected kind 'mog2' or 'knn', got {self.kind!r}")
        if isinstance(self.history, bool) or not isinstance(self.history, int) or self.history < 1:
            raise ValueError(f"Expected history an integer >= 1 (frames), got {self.history!r}")
        if self.threshold is not None and not self.threshold > 0:
            raise ValueError(f"Expected threshold > 0 or None (OpenCV's default), got {self.threshold!r}")
        if not (self.learning_rate == -1.0 or 0.0 <= self.learning_rate <= 1.0):
            raise ValueError(f"Expected learning_rate -1 (automatic) or in [0, 1], got {self.learning_rate!r}")
        if isinstance(self.opening_px, bool) or not isinstance(self.opening_px, int) or self.opening_px < 0:
            raise ValueError(f"Expected opening_px an integer >= 0 (pixels), got {self.opening_px!r}")
        if not 0.5 <= self.max_depth_m <= 100:
            raise ValueError(f"Expected max_depth_m between 0.5 and 100 metres, got {self.max_depth_m!r}")

    @property
    def threshold_value(self) -> float:
        return _OPENCV_DEFAULT_THRESHOLD[self.kind] if self.threshold is None else float(self.threshold)

    def describe(self) -> str:
        name = "varThreshold" if self.kind == "mog2" else "dist2Threshold"
        rate = "auto" if self.learning_rate < 0 else f"{self.learning_rate:g}"
        opening = f"{self.opening_px}x{self.opening_px} opening" if self.opening_px else "no opening"
        return f"history {self.history}, {name} {self.threshold_value:g}, learning rate {rate}, {opening}"

    def create(self):
        """A fresh OpenCV subtractor (shadows off) for one camera."""
        if self.kind == "mog2":
            return cv2.createBackgroundSubtractorMOG2(self.history, self.threshold_value, False)
        return cv2.createBackgroundSubtractorKNN(self.history, self.threshold_value, False)


@dataclass(frozen=True)
class HMMMaskParams:
    """Stages 1-2 as the comparison runs them (the paper's values; no stage 3 feedback)."""

    grid: GridConfig = field(default_factory=GridConfig)
    labelling: LabellingParams = field(default_factory=LabellingParams)
    min_person_cells: int = 150  # TrackerConfig.min_person_cells

    def __post_init__(self):
        if isinstance(self.min_person_cells, bool) or not isinstance(self.min_person_cells, int) or self.min_person_cells < 1:
            raise ValueError(f"Expected min_person_cells an integer >= 1, got {self.min_person_cells!r}")


#: The best settings of the search below on the tuning sequences, as found by
#: benchmarks/bench_background.py (MOG2 F1 0.710 against 0.531 with the defaults, KNN 0.602
#: against 0.472). Both thresholds are the smallest searched: see docs/decisions.md.
TUNED = {
    "mog2": SubtractorParams("mog2", history=500, threshold=2.0, learning_rate=-1.0, opening_px=3),
    "knn": SubtractorParams("knn", history=500, threshold=9.0, learning_rate=-1.0, opening_px=3),
}
#: The quick paper suite's sequences the search is run on; the others are held out.
TUNING_SEQUENCES = ("seq03_enter_leave_occlusion", "seq06_walk_among_chairs", "seq11_walk_past_low_box")
#: The grid searched per kind: history, threshold, learning rate, opening.
#: MOG2's history only sets its automatic rate, 1 / min(2 n, history) after n frames.
SEARCH_SPACE = {
    "mog2": {"history": (150, 500), "threshold": (2.0, 4.0, 9.0, 16.0), "learning_rate": (-1.0, 0.0005, 0.002, 0.01),
             "opening_px": (0, 3, 5)},
    "knn": {"history": (150, 500, 1500), "threshold": (9.0, 25.0, 100.0, 400.0), "learning_rate": (-1.0, 0.002, 0.01),
            "opening_px": (0, 3, 5)},
}


@dataclass(frozen=True)
class BackgroundRow:
    """One method on one sequence: pixel counts summed over frames and cameras, and the scores."""

    sequence: str
    method: str
    precision: float
    recall: float
    f1: float
    ms_per_frame: float
    frames: int
    true_positives: int
    false_positives: int
    false_negatives: int
    tuning: bool = False  # the sequence was in the tuning subset


@dataclass(frozen=True)
class TuningResult:
    best: SubtractorParams
    best_f1: float
    trials: tuple  # (SubtractorParams, F1) for every setting tried


# ----------------------------------------------------------------------------------- scores
def mask_scores(true_positives: int, false_positives: int, false_negatives: int) -> tuple[float, float, float]:
    """Precision, recall and F1 from pixel counts; NaN where a ratio is 0 / 0."""
    counts = (true_positives, false_positives, false_negatives)
    if any(c < 0 for c in counts):
        raise ValueError(f"Expected pixel counts >= 0, got {counts}")
    tp, fp, fn = counts
    precision = tp / (tp + fp) if tp + fp else math.nan
    recall = tp / (tp + fn) if tp + fn else math.nan
    f1 = 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else math.nan
    return precision, recall, f1


def _counts(mask: np.ndarray, truth: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``(3,)`` int64: true positives, false positives, false negatives over the valid pixels."""
    if not mask.shape == truth.shape == valid.shape:
        raise ValueError(f"Expected mask, truth and valid of one shape, got {mask.shape}, {truth.shape}, {valid.shape}")
    mask, truth = mask & valid, truth & valid
    tp = int(np.count_nonzero(mask & truth))
    return np.array([tp, int(np.count_nonzero(mask)) - tp, int(np.count_nonzero(truth)) - tp], dtype=np.int64)


# ----------------------------------------------------------------------------------- the methods
def encode_depth_u8(depth_m: np.ndarray, max_depth_m: float = 8.0) -> np.ndarray:
    """``(H, W)`` float metres to uint8: ``1 + round(254 d / max_depth_m)`` (clipped), 0 = no reading."""
    depth = np.asarray(depth_m, dtype=np.float32)
    valid = depth > 0  # NaN is no reading too
    levels = np.clip(np.rint(np.where(valid, depth, 0.0) * (254.0 / max_depth_m)) + 1.0, 1.0, 255.0).astype(np.uint8)
    levels[~valid] = 0
    return levels


def _open(mask: np.ndarray, opening_px: int) -> np.ndarray:
    if opening_px == 0:
        return mask
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (opening_px, opening_px))
    return cv2.morphologyEx(mask.view(np.uint8), cv2.MORPH_OPEN, kernel).view(bool)


def moving_cells_image(grid, camera, depth_m: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: pixels whose measured point lies in a MOVING cell of ``grid``."""
    bounds = grid.moving_bounds()
    if bounds is None:
        return np.zeros(camera.shape, dtype=bool)
    volume = (grid.state[bounds] == MOVING).astype(np.int32)
    return label_image(camera, depth_m, grid.box, volume, tuple(s.start for s in bounds)) > 0


class _Subtractor:
    def __init__(self, params: SubtractorParams, cameras):
        self.params = params
        self.models = {c.name: params.create() for c in cameras}

    def step(self, depth_m: dict) -> tuple[dict, None]:
        p = self.params
        return {name: _open(model.apply(encode_depth_u8(depth_m[name], p.max_depth_m), learningRate=p.learning_rate) > 0,
                            p.opening_px) for name, model in self.models.items()}, None


class _HMM:
    """Stages 1-2 once per frame; both HMM methods read it (each is timed with stage 1 in)."""

    def __init__(self, cameras, box, params: HMMMaskParams):
        self.params = params
        self.segmenter = Segmenter(cameras, box, params.grid, params.labelling)

    def step(self, depth_m: dict, wanted) -> dict:
        grid = self.segmenter.grid
        t0 = time.perf_counter()
        grid.update(depth_m)
        stage1 = time.perf_counter() - t0
        out = {}
        if "hmm_cells" in wanted:
            t0 = time.perf_counter()
            masks = {c.name: moving_cells_image(grid, c, depth_m[c.name]) for c in grid.cameras}
            out["hmm_cells"] = (masks, stage1 + time.perf_counter() - t0, grid.moving_count)
        if "hmm" in wanted:
            t0 = time.perf_counter()
            frame = self.segmenter.labeller.step(grid, depth_m)
            people = [label for label in frame.labels if label.n_cells >= self.params.min_person_cells]
            ids = np.array([label.id for label in people], dtype=np.int32)
            masks = {name: np.isin(image, ids) for name, image in frame.masks.items()}
            out["hmm"] = (masks, stage1 + time.perf_counter() - t0, sum(label.n_cells for label in people))
        return out


def _check_methods(methods) -> tuple[str, ...]:
    methods = tuple(methods)
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise ValueError(f"Expected methods among {METHODS}, got {methods!r}")
    return methods


def _subtractor_params(method: str, tuned) -> SubtractorParams:
    kind = method.removesuffix("_tuned")
    if method.endswith("_tuned"):
        if kind not in tuned or not isinstance(tuned[kind], SubtractorParams) or tuned[kind].kind != kind:
            raise ValueError(f"Expected tuned[{kind!r}] a SubtractorParams of kind {kind!r} for {method!r}, got {tuned.get(kind)!r}")
        return tuned[kind]
    return SubtractorParams(kind)


def _run(reader, methods, tuned, hmm: HMMMaskParams):
    """Yield ``(frame, {method: (masks, seconds, cells or None)})`` for every frame of ``reader``."""
    subtractors = None
    for frame in reader:
        if subtractors is None:  # the grid's box may need the first frame
            box = reader.info.grid or grid_box_from_depth(reader.cameras, frame.depth_m)
            hmm_model = _HMM(reader.cameras, box, hmm) if {"hmm", "hmm_cells"} & set(methods) else None
            subtractors = {m: _Subtractor(_subtractor_params(m, tuned), reader.cameras) for m in methods if not m.startswith("hmm")}
        out = hmm_model.step(frame.depth_m, methods) if hmm_model is not None else {}
        for method, model in subtractors.items():
            t0 = time.perf_counter()
            masks, _ = model.step(frame.depth_m)
            out[method] = (masks, time.perf_counter() - t0, None)
        yield frame, out


def _truth(folder: Path, camera, index: int) -> np.ndarray:
    path = folder / "masks" / camera.name / f"{index:06d}.png"
    if not path.exists():
        raise ValueError(f"{path}: expected the simulator's person mask (uint16 person ID, 0 = nobody), it does not exist")
    return read_depth_png(path, camera.shape) > 0


# ----------------------------------------------------------------------------------- comparison
def compare_background(sequence_dirs, methods=DEFAULT_METHODS, tuned=None, hmm: HMMMaskParams = HMMMaskParams(),
                       tuning_sequences=TUNING_SEQUENCES) -> list[BackgroundRow]:
    """Score each method's person masks against the simulator's on each sequence folder.

    ``tuned`` maps ``"mog2"`` / ``"knn"`` to the settings of the ``*_tuned`` methods (default
    :data:`TUNED`). Rows in sequence order, then ``methods`` order.
    """
    methods = _check_methods(methods)
    tuned = TUNED if tuned is None else dict(tuned)
    rows = []
    for folder in map(Path, sequence_dirs):
        reader = open_recording(folder)
        totals = {m: np.zeros(3, dtype=np.int64) for m in methods}
        seconds = dict.fromkeys(methods, 0.0)
        frames = 0
        for frame, out in _run(reader, methods, tuned, hmm):
            truths = {c.name: _truth(folder, c, frame.index) for c in reader.cameras}
            for method, (masks, dt, _) in out.items():
                seconds[method] += dt
                for name, mask in masks.items():
                    totals[method] += _counts(mask, truths[name], frame.depth_m[name] > 0)
            frames += 1
        if frames == 0:
            raise ValueError(f"{folder}: expected a sequence with at least one readable frame, got none")
        for method in methods:
            tp, fp, fn = (int(v) for v in totals[method])
            rows.append(BackgroundRow(folder.name, method, *mask_scores(tp, fp, fn), 1e3 * seconds[method] / frames, frames,
                                      tp, fp, fn, folder.name in tuning_sequences))
    return rows


def _encoded_frames(folder: Path, max_depth_m: float):
    reader = open_recording(folder)
    return [({c.name: encode_depth_u8(f.depth_m[c.name], max_depth_m) for c in reader.cameras},
             {c.name: _truth(folder, c, f.index) for c in reader.cameras}) for f in reader]


def tune_subtractor(kind: str, sequence_dirs, space=None, max_depth_m: float = 8.0) -> TuningResult:
    """Grid search of ``space`` (default :data:`SEARCH_SPACE`\\ ``[kind]``) for the best F1, the
    pixel counts summed over ``sequence_dirs``. The opening is applied to the masks of one run,
    so each (history, threshold, learning rate) runs once."""
    if kind not in SEARCH_SPACE:
        raise ValueError(f"Expected kind among {sorted(SEARCH_SPACE)}, got {kind!r}")
    space = SEARCH_SPACE[kind] if space is None else space
    keys = ("history", "threshold", "learning_rate", "opening_px")
    if set(space) != set(keys):
        raise ValueError(f"Expected a search space with keys {keys}, got {sorted(space)}")
    sequences = [_encoded_frames(Path(folder), max_depth_m) for folder in sequence_dirs]
    if not sequences:
        raise ValueError("Expected at least one tuning sequence folder, got none")
    trials = []
    for history, threshold, rate in itertools.product(space["history"], space["threshold"], space["learning_rate"]):
        base = SubtractorParams(kind, history, threshold, rate, 0, max_depth_m)
        totals = {k: np.zeros(3, dtype=np.int64) for k in space["opening_px"]}
        for frames in sequences:
            models = {name: base.create() for name in frames[0][0]} if frames else {}
            for images, truths in frames:
                for name, model in models.items():
                    raw = model.apply(images[name], learningRate=rate) > 0
                    for k in totals:
                        totals[k] += _counts(_open(raw, k), truths[name], images[name] > 0)
        trials += [(replace(base, opening_px=k), mask_scores(*(int(v) for v in counts))[2]) for k, counts in totals.items()]
    default = SubtractorParams(kind, threshold=_OPENCV_DEFAULT_THRESHOLD[kind], max_depth_m=max_depth_m)
    as_default = lambda p: sum(getattr(p, k) == getattr(default, k) for k in keys)  # ties go to OpenCV's defaults
    best, best_f1 = max(trials, key=lambda t: (-1.0 if math.isnan(t[1]) else t[1], as_default(t[0])))
    return TuningResult(best, best_f1, tuple(trials))


# ----------------------------------------------------------------------------------- tables
def _bold_best(values, best, digits: int = 3):
    """Which values are the best as printed (rounded to ``digits``)."""
    values = [v if math.isnan(v) or math.isinf(v) else round(v, digits) for v in values]
    finite = [v for v in values if not math.isnan(v)]
    target = best(finite) if finite else None
    return [v == target for v in values]


def _fmt(value: float, digits: int, bold: bool) -> str:
    text = "-" if math.isnan(value) else f"{value:.{digits}f}"
    return f"**{text}**" if bold and not math.isnan(value) else text


def _table_rows(label: str, group: list) -> list[str]:
    columns = [("precision", max, 3), ("recall", max, 3), ("f1", max, 3), ("ms_per_frame", min, 1)]
    marks = {key: _bold_best([getattr(r, key) for r in group], best, digits) for key, best, digits in columns}
    lines = []
    for i, row in enumerate(group):
        cells = [_fmt(getattr(row, key), digits, marks[key][i]) for key, _, digits in columns]
        lines.append(f"| {label if i == 0 else ''} | {row.method} | " + " | ".join(cells) + " |")
    return lines


def background_table_markdown(rows) -> str:
    """Rows of :func:`compare_background` as a Markdown table laid out like Table I (best in bold
    per sequence), then the mean of the per-sequence scores per method over every sequence and
    over the sequences held out of the tuning."""
    rows = list(rows)
    if not rows:
        raise ValueError("Expected at least one BackgroundRow, got none")
    lines = ["| sequence | method | precision | recall | F1 | ms/frame |", "|---|---|---|---|---|---|"]
    sequences = list(dict.fromkeys(r.sequence for r in rows))
    for name in sequences:
        group = [r for r in rows if r.sequence == name]
        lines += _table_rows(name + (" (tuning)" if group[0].tuning else ""), group)
    methods = list(dict.fromkeys(r.method for r in rows))
    for title, keep in (("mean, all", lambda r: True), ("mean, held out", lambda r: not r.tuning)):
        chosen = [r for r in rows if keep(r)]
        count = len({r.sequence for r in chosen})
        if not chosen or (title == "mean, held out" and count == len(sequences)):
            continue
        means = []
        for method in methods:
            mine = [r for r in chosen if r.method == method]
            mean = {k: float(np.nanmean([getattr(r, k) for r in mine])) for k in ("precision", "recall", "f1", "ms_per_frame")}
            means.append(replace(mine[0], sequence=title, **mean))
        lines += _table_rows(f"{title} ({count})", means)
    return "\n".join(lines) + "\n"
