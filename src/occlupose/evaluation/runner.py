"""The jobs of ``occlupose evaluate``: each (sequence, method, run) tracked once, its per-joint errors
against the ground truth stored in its own file.

A job is a pure function of its parameters (:meth:`EvalJob.params`: the sequence's fingerprint,
the method, the seed, the whole tracker configuration): run ``r`` uses seed ``seed_base + r``, and
tracking is deterministic per seed (numba runs one thread per job, so the result does not depend
on where the job ran). Results go to ``REPORT_DIR/runs/<sequence>__<method>__run<r>.npz`` through a
temporary file and :func:`os.replace`, so a killed evaluation leaves only complete results; the
next one skips the jobs whose result exists with the same parameters and recomputes the others.

Jobs run in a process pool (``n_jobs``), in this process (``n_jobs=1``) or on a Dask distributed
cluster (``scheduler``, the ``occlupose[cluster]`` extra); the workers must see the sequence
folders at the same paths. Only this process writes result files.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import multiprocessing
import os
import tempfile
import time
import warnings
from collections.abc import Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import OcclusionPoseError
from ..joints import JOINT_INDEX, N_JOINTS
from ..tracker import TrackerConfig

__all__ = ["EvaluationError", "EvalJob", "RunResult", "find_sequences", "build_jobs", "track_job", "run_jobs", "in_view",
           "result_path", "read_result", "write_result", "RESULT_FORMAT", "METHODS", "match_people", "MATCH_GATE_M"]

log = logging.getLogger(__name__)
RESULT_FORMAT = 3  # 3: people matched one to one within MATCH_GATE_M
METHODS = ("ours", "apf", "ps")
_TORSO = JOINT_INDEX["torso"]
_HASHED_LIMIT = 64 * 2**20  # files larger than this are fingerprinted by size only


class EvaluationError(OcclusionPoseError, ValueError):
    """Bad input to ``occlupose evaluate``, or a missing optional dependency."""


@dataclass(frozen=True)
class EvalJob:
    """One (sequence, method, run); ``config`` is the full tracker configuration (method included)."""

    sequence_dir: str
    run: int
    seed: int
    config: TrackerConfig

    @property
    def sequence(self) -> str:
        return Path(self.sequence_dir).name

    @property
    def method(self) -> str:
        return self.config.method

    @property
    def key(self) -> str:
        return f"{self.sequence}__{self.method}__run{self.run}"

    def params(self) -> dict:
        """What the result depends on, as JSON-compatible values (compared on resume): the configuration
        as given, and ``resolved``, what its unset keys stood for when the job ran (the filter's
        settings), so a changed preset is a changed parameter."""
        config = json.loads(json.dumps(dataclasses.asdict(self.config), default=str))
        return {"format": RESULT_FORMAT, "sequence": self.sequence, "fingerprint": sequence_fingerprint(self.sequence_dir),
                "method": self.method, "run": self.run, "seed": self.seed, "config": config,
                "resolved": _resolved(self.config.filter_settings())}


@dataclass(frozen=True, eq=False)
class RunResult:
    """A job's stored result (P true people, F frames).

    errors_m : (F, P, 15) metres, NaN where untracked or the true joint is unknown
    estimated_m : (F, P, 15, 3) float32 world metres, the estimate matched to each true person (NaN: none)
    truth_m : (F, P, 15, 3) world metres, NaN where absent; visible : (F, P, 15) bool (seen by some camera)
    in_view : (F, P) bool, the true torso inside some camera's image (occlusions aside)
    step_s : (F,) seconds per tracker step, NaN for skipped frames
    """

    params: dict
    errors_m: np.ndarray
    estimated_m: np.ndarray
    truth_m: np.ndarray
    visible: np.ndarray
    in_view: np.ndarray
    step_s: np.ndarray
    fps: float
    person_ids: tuple[int, ...]
    skipped_frames: int

    @property
    def known(self) -> np.ndarray:
        """(F, P, 15) bool: true joint known."""
        return np.isfinite(self.truth_m).all(axis=-1)

    @property
    def present(self) -> np.ndarray:
        """(F, P) bool: the frames scored, where some true joint is known and the person is in view
        (a person outside every camera's field of view cannot be tracked; one hidden behind
        furniture inside it is scored)."""
        return self.known.any(axis=-1) & self.in_view


# ----------------------------------------------------------------------------------- jobs
def _is_sequence(folder: Path) -> bool:
    return (folder / "sequence.toml").is_file() or (folder / "rgb_depth_pos.txt").is_file()


def find_sequences(paths: Iterable) -> list[Path]:
    """Each path is a sequence folder or a folder of them (a suite); returns the sequence folders."""
    found = []
    for path in map(Path, paths):
        if not path.is_dir():
            raise EvaluationError(f"{path}: expected a sequence folder or a folder of them, it does not exist or is not a folder")
        inner = [path] if _is_sequence(path) else sorted(p for p in path.iterdir() if p.is_dir() and _is_sequence(p))
        if not inner:
            raise EvaluationError(f"{path}: expected a sequence folder (with sequence.toml) or a folder of them, found neither")
        found += inner
    names = [p.name for p in found]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise EvaluationError(f"Expected sequences with distinct folder names (results are stored by name), got {twice} more than once")
    return found


def build_jobs(sequences, methods, runs: int, config: TrackerConfig = TrackerConfig(), seed_base: int = 0) -> list[EvalJob]:
    """Every (sequence, method, run); run ``r`` uses seed ``seed_base + r``. ``config``'s method is
    replaced by each of ``methods``; its particles and layers are kept (None: the method's paper
    setting), but PS has no layers."""
    methods = list(methods)
    unknown = [m for m in methods if m not in METHODS]
    if not methods or unknown:
        raise EvaluationError(f"Expected methods among {', '.join(METHODS)}, got {methods}")
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise EvaluationError(f"Expected runs an integer >= 1, got {runs!r}")
    configs = [_method_config(config, m) for m in dict.fromkeys(methods)]
    return [EvalJob(str(Path(s)), r, seed_base + r, c) for s in sequences for c in configs for r in range(runs)]


def _method_config(config: TrackerConfig, method: str) -> TrackerConfig:
    """``config`` for ``method``; PS has no annealing, so ``n_layers`` and ``survival`` are dropped for it."""
    ps = method == "ps"
    config = dataclasses.replace(config, method=method, n_layers=None if ps else config.n_layers,
                                 survival=None if ps else config.survival)
    try:
        config.filter_settings()
    except ValueError as exc:
        raise EvaluationError(f"{method}: {exc}") from None
    return config


@lru_cache(maxsize=256)
def _fingerprint(folder: str, stamp: tuple) -> str:
    digest = hashlib.sha256()
    for path, size, _ in stamp:
        digest.update(f"{Path(path).relative_to(folder)}:{size}\n".encode())
        if size <= _HASHED_LIMIT:
            digest.update(Path(path).read_bytes())
    return digest.hexdigest()[:16]


def sequence_fingerprint(folder) -> str:
    """A hash of the sequence's description and ground truth (the top-level files and ``groundtruth/``;
    depth images are not read)."""
    folder = Path(folder)
    files = sorted(p for d in (folder, folder / "groundtruth") if d.is_dir() for p in d.iterdir() if p.is_file())
    return _fingerprint(str(folder), tuple((str(p), p.stat().st_size, p.stat().st_mtime_ns) for p in files))


# ----------------------------------------------------------------------------------- tracking
#: A true person is matched to no estimate whose torso is farther than this (m): that frame is untracked.
MATCH_GATE_M = 1.0


def _centre(joints_m: np.ndarray) -> np.ndarray:
    """The torso joint of ``(..., 15, 3)``, or the mean of the known joints where the torso is unknown."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # nobody there: all NaN
        return np.where(np.isfinite(joints_m[..., _TORSO, :]), joints_m[..., _TORSO, :], np.nanmean(joints_m, axis=-2))


def match_people(live: np.ndarray, truth_m: np.ndarray, gate_m: float = MATCH_GATE_M) -> dict[int, int]:
    """One-to-one matching of true people to estimates by torso distance (the assignment of least
    total distance, :func:`scipy.optimize.linear_sum_assignment`), pairs farther than ``gate_m``
    dropped. live : (K, 15, 3) estimates; truth_m : (P, 15, 3) true joints of the people present.
    Returns {true person index: estimate index}."""
    from scipy.optimize import linear_sum_assignment

    if len(live) == 0 or len(truth_m) == 0:
        return {}
    distance = np.linalg.norm(_centre(truth_m)[:, None] - _centre(live)[None], axis=-1)
    rows, cols = linear_sum_assignment(np.where(np.isfinite(distance), distance, 1e9))
    return {int(p): int(k) for p, k in zip(rows, cols) if distance[p, k] <= gate_m}


def in_view(cameras, truth_m) -> np.ndarray:
    """(F, P) bool: the true torso (the mean of the known joints where the torso is unknown) projects
    inside the image of some camera, in front of it. truth_m : (F, P, 15, 3) world metres."""
    truth_m = np.asarray(truth_m, dtype=float)
    centre = _centre(truth_m)
    seen = np.zeros(truth_m.shape[:2], bool)
    for camera in cameras:
        uv, z = camera.project(centre)
        height, width = camera.shape
        with np.errstate(invalid="ignore"):
            seen |= (z > 0) & (uv[..., 0] >= -0.5) & (uv[..., 0] < width - 0.5) & (uv[..., 1] >= -0.5) & (uv[..., 1] < height - 0.5)
    return seen


def _track(job: EvalJob) -> dict:
    from ..io import open_recording
    from ..pipeline import grid_box_from_depth
    from ..tracker import Tracker

    reader = open_recording(job.sequence_dir)
    truth = reader.groundtruth()
    if truth is None:
        raise EvaluationError(f"{job.sequence_dir}: expected ground truth (groundtruth/joints.csv) to score against, found none")
    frames, people = truth.positions_m.shape[:2]
    estimated = np.full((frames, people, N_JOINTS, 3), np.nan, np.float32)
    errors = np.full((frames, people, N_JOINTS), np.nan)
    step_s = np.full(frames, np.nan)
    present = np.isfinite(truth.positions_m).all(axis=-1).any(axis=-1)
    box = reader.info.grid or grid_box_from_depth(reader.cameras, reader.frame(0).depth_m)
    tracker = Tracker(reader.cameras, box, job.config, seed=job.seed, fps=reader.info.fps)
    for frame in reader:
        t0 = time.perf_counter()
        estimate = tracker.step(frame.depth_m, frame.index, frame.timestamp_s)
        step_s[frame.index] = time.perf_counter() - t0
        live = np.array([p.joints_m for p in estimate.people if not p.paused]).reshape(-1, N_JOINTS, 3)
        here = np.flatnonzero(present[frame.index])
        for p, k in match_people(live, truth.positions_m[frame.index, here]).items():  # unmatched: untracked, NaN
            estimated[frame.index, here[p]] = live[k]
            errors[frame.index, here[p]] = np.linalg.norm(live[k] - truth.positions_m[frame.index, here[p]], axis=1)
    return {"errors_m": errors, "estimated_m": estimated, "truth_m": truth.positions_m, "visible": truth.visible,
            "in_view": in_view(reader.cameras, truth.positions_m),
            "step_s": step_s, "fps": np.float64(reader.info.fps), "person_ids": np.array(truth.person_ids, np.int64),
            "skipped_frames": np.int64(len(reader.skipped))}


def track_job(job: EvalJob) -> dict:
    """Track one job with one numba thread; returns the arrays of its :class:`RunResult`."""
    import numba

    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return _track(job)
    finally:
        numba.set_num_threads(previous)


# ----------------------------------------------------------------------------------- storage
def result_path(runs_dir, job: EvalJob) -> Path:
    return Path(runs_dir) / f"{job.key}.npz"


def write_result(path, params: dict, arrays: dict) -> Path:
    """Write a result atomically: a temporary file in the same folder, then :func:`os.replace`."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".part")
    try:
        with os.fdopen(fd, "wb") as handle:
            np.savez(handle, params=np.array(json.dumps(params, sort_keys=True)), **arrays)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o644)  # mkstemp's 0o600 would hide results from the rest of a lab
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_result(path) -> RunResult:
    """Read a stored result; raises :class:`EvaluationError` naming the file when it is unreadable."""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        params = json.loads(str(arrays.pop("params")))
        return RunResult(params=params, errors_m=arrays["errors_m"], estimated_m=arrays["estimated_m"],
                         truth_m=arrays["truth_m"], visible=arrays["visible"].astype(bool),
                         in_view=arrays["in_view"].astype(bool), step_s=arrays["step_s"],
                         fps=float(arrays["fps"]), person_ids=tuple(int(i) for i in arrays["person_ids"]),
                         skipped_frames=int(arrays["skipped_frames"]))
    except (OSError, ValueError, KeyError) as exc:
        raise EvaluationError(f"{path}: not a readable evaluation result ({exc})") from None


def _resolved(settings) -> dict:
    """What a job's unset keys stood for: its filter's settings (the method's preset)."""
    return {"filter": {"kind": type(settings).__name__, **dataclasses.asdict(settings)}}


def _comparable(params: dict) -> dict:
    """``params`` as compared on resume: the configuration's unset (None) keys dropped (what they
    stood for is compared in ``resolved``). A result stored by a version of occlupose whose
    parameters differ from this one's (a key added or gone, no ``resolved``) is recomputed."""
    config = {k: v for k, v in params.get("config", {}).items() if v is not None}
    return {**params, "config": config, "resolved": params.get("resolved")}


def _up_to_date(path: Path, params: dict) -> bool:
    if not path.exists():
        return False
    try:
        stored = read_result(path).params
    except EvaluationError as exc:
        log.warning("recomputing %s: %s", path.name, exc)
        return False
    if _comparable(stored) != _comparable(json.loads(json.dumps(params, sort_keys=True))):
        log.info("recomputing %s: its parameters differ from this evaluation's", path.name)
        return False
    return True


# ----------------------------------------------------------------------------------- execution
def _dask_client(address: str):
    """A client of the scheduler at ``address`` and Dask's ``as_completed``."""
    try:
        from distributed import Client, as_completed as dask_completed
    except ImportError:
        raise EvaluationError("--scheduler needs Dask distributed: pip install 'occlupose[cluster]'") from None
    try:
        return Client(address, timeout=30), dask_completed
    except (OSError, TimeoutError) as exc:
        raise EvaluationError(f"Expected a Dask scheduler at {address!r}, could not connect ({exc})") from None


def _outcome(job: EvalJob, result) -> tuple[EvalJob, dict]:
    """``(job, result())``; a failed job raises :class:`EvaluationError` naming it."""
    try:
        return job, result()
    except EvaluationError:
        raise
    except Exception as exc:
        raise EvaluationError(f"job {job.key} failed: {type(exc).__name__}: {exc} "
                              f"(the finished results are kept: run again to resume)") from exc


def _execute(pending: list[EvalJob], n_jobs: int, scheduler: str | None) -> Iterator[tuple[EvalJob, dict]]:
    if not pending:
        return
    if scheduler is not None:
        client, dask_completed = _dask_client(scheduler)
        try:
            futures = client.map(track_job, pending, pure=False)
            job_of = {f.key: job for f, job in zip(futures, pending)}
            for future in dask_completed(futures):
                yield _outcome(job_of[future.key], future.result)
        finally:
            client.close()
    elif n_jobs == 1:
        for job in pending:
            yield _outcome(job, lambda: track_job(job))
    else:
        pool = ProcessPoolExecutor(min(n_jobs, len(pending)), mp_context=multiprocessing.get_context("spawn"))
        try:
            futures = {pool.submit(track_job, job): job for job in pending}
            for future in as_completed(futures):
                yield _outcome(futures[future], future.result)
        finally:
            pool.shutdown(wait=False, cancel_futures=True)


def run_jobs(jobs: list[EvalJob], runs_dir, n_jobs: int | None = None, scheduler: str | None = None,
             progress: bool = True) -> tuple[int, int]:
    """Compute the jobs whose result is missing or stale; returns (computed, reused)."""
    from ..progress import progress as progress_bar

    if n_jobs is None:
        n_jobs = os.cpu_count() or 1
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs < 1:
        raise EvaluationError(f"Expected jobs an integer >= 1, got {n_jobs!r}")
    runs_dir = Path(runs_dir)
    runs_dir.mkdir(parents=True, exist_ok=True)
    for stale in runs_dir.glob(".tmp-*.part"):  # left by a killed evaluation
        stale.unlink(missing_ok=True)
    params = {job.key: job.params() for job in jobs}
    pending = [job for job in jobs if not _up_to_date(result_path(runs_dir, job), params[job.key])]
    with progress_bar(total=len(jobs), initial=len(jobs) - len(pending), desc="evaluate", unit="job", enabled=progress) as bar:
        for job, arrays in _execute(pending, n_jobs, scheduler):
            write_result(result_path(runs_dir, job), params[job.key], arrays)
            bar.set_postfix_str(job.key, refresh=False)
            bar.update()
    return len(pending), len(jobs) - len(pending)
