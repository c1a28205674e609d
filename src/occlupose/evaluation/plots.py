"""The report's figures as PNG bytes (matplotlib's Agg canvas, no pyplot: nothing global is touched).

* error over time per method, the occlusion intervals shaded (the paper's Fig. 1 in numbers);
* the per-joint error bars;
* one frame per sequence with each method's skeleton over the depth image (Fig. 1 and Fig. 8).
"""

from __future__ import annotations

import base64
import io
import warnings

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..joints import JOINT_INDEX, JOINT_NAMES
from .metrics import MetricParams, frame_error, joint_error, occlusion_intervals

__all__ = ["img_tag", "error_over_time_png", "per_joint_png", "skeleton_frame_png", "pick_frame"]

COLOURS = {"ours": "#d62728", "apf": "#1f77b4", "ps": "#2ca02c"}
DPI = 80


def _png(figure: Figure) -> bytes:
    FigureCanvasAgg(figure)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI, bbox_inches="tight")
    return buffer.getvalue()


def img_tag(png: bytes) -> str:
    """An ``<img>`` with the PNG embedded (base64): the page needs no other file."""
    return f"<img src='data:image/png;base64,{base64.b64encode(png).decode('ascii')}'>"


def _nanmean(stack: np.ndarray) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: untracked in every run
        return np.nanmean(stack, axis=0)


def error_over_time_png(sequence: str, by_method: dict, params: MetricParams = MetricParams(), min_hidden: int = 8) -> bytes:
    """D over time (cm), one panel per true person: each run thin, the mean over runs thick;
    grey where at least ``min_hidden`` true joints are hidden; ticks at the bottom where untracked."""
    first = next(iter(by_method.values()))[0]
    people = first.errors_m.shape[1]
    figure = Figure(figsize=(11, 2.6 * people))
    times = np.arange(first.errors_m.shape[0]) / first.fps
    for p in range(people):
        ax = figure.add_subplot(people, 1, p + 1)
        for a, b in occlusion_intervals(first.visible[:, p], first.present[:, p], min_hidden):
            ax.axvspan(times[a], times[b - 1] + 1 / first.fps, color="0.85", lw=0)
        for k, (method, runs) in enumerate(by_method.items()):
            colour = COLOURS.get(method, f"C{k}")
            D = np.array([100 * frame_error(r.errors_m[:, p], r.known[:, p]) for r in runs])
            for row in D:
                ax.plot(times, row, color=colour, lw=0.6, alpha=0.35)
            ax.plot(times, _nanmean(D), color=colour, lw=1.6, label=method.upper())
            untracked = first.present[:, p] & np.isnan(D).any(axis=0)
            ax.plot(times[untracked], np.full(untracked.sum(), -1.5 - 1.5 * k), "|", color=colour, ms=5)
        ax.axhline(100 * params.bins_m[2], color="0.4", ls=":", lw=0.8)
        ax.axhline(100 * params.fail_error_m, color="0.2", ls="--", lw=0.8)
        ax.set_ylim(bottom=-2 - 1.5 * len(by_method))
        ax.set_ylabel(f"D [cm], person {first.person_ids[p]}" if people > 1 else "D [cm]")
        ax.legend(loc="upper left", fontsize=8, ncol=len(by_method))
    ax.set_xlabel(f"time [s]  (grey: >= {min_hidden} of 15 true joints hidden; dotted {100 * params.bins_m[2]:g} cm, "
                  f"dashed {100 * params.fail_error_m:g} cm; ticks below 0: untracked in some run)")
    figure.suptitle(f"{sequence}: error over time")
    return _png(figure)


def per_joint_png(results: dict, masks) -> bytes:
    """Mean error per joint over all sequences: bar = mean over runs of the runs' mean over sequences,
    whisker = min-max over runs; left all frames, right visible joints only."""
    methods = list(dict.fromkeys(m for _, m in results))
    figure = Figure(figsize=(12, 3.4))
    x = np.arange(len(JOINT_NAMES))
    width = 0.8 / len(methods)
    for panel, subset in enumerate(("all", "visible")):
        ax = figure.add_subplot(1, 2, panel + 1)
        for k, method in enumerate(methods):
            runs = [r for (_, m), rs in results.items() if m == method for r in rs]
            n_runs = max(r.params["run"] for r in runs) + 1
            per_run = np.array([_nanmean(np.array([100 * joint_error(r.errors_m, masks(r, subset)[0])
                                                   for r in runs if r.params["run"] == i])) for i in range(n_runs)])
            mean = _nanmean(per_run)
            spread = None
            if n_runs > 1:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # a joint never scored
                    spread = np.array([mean - np.nanmin(per_run, axis=0), np.nanmax(per_run, axis=0) - mean])
            ax.bar(x + (k - (len(methods) - 1) / 2) * width, mean, width, yerr=spread, capsize=2,
                   color=COLOURS.get(method, f"C{k}"), label=method.upper())
        ax.set_xticks(x, [n.replace("_", " ") for n in JOINT_NAMES], rotation=60, ha="right", fontsize=8)
        ax.set_ylabel("mean error [cm]")
        ax.set_title("all joints" if subset == "all" else "visible joints only", fontsize=10)
        ax.legend(fontsize=8)
    return _png(figure)


def pick_frame(by_method: dict) -> int | None:
    """The frame to picture: among frames where the first person is present, the most methods
    tracked it (first run), then the most true joints hidden; the earliest of ties. None when the
    person is never present."""
    first = next(iter(by_method.values()))[0]
    present = first.present[:, 0]
    if not present.any():
        return None
    tracked = sum(np.isfinite(runs[0].errors_m[:, 0]).any(axis=1).astype(int) for runs in by_method.values())
    hidden = (~first.visible[:, 0]).sum(axis=1)
    score = np.where(present, tracked * 100 + hidden, -1)
    return int(np.argmax(score))


def _skeleton(ax, uv: np.ndarray, colour, style: str = "-", hollow=None) -> None:
    from ..sim.preview import BONES

    for a, b in BONES:
        i, j = JOINT_INDEX[a], JOINT_INDEX[b]
        ax.plot(uv[[i, j], 0], uv[[i, j], 1], style, color=colour, lw=1.6)
    filled = np.ones(len(uv), bool) if hollow is None else ~hollow
    ax.plot(uv[filled, 0], uv[filled, 1], "o", color=colour, ms=3)
    if hollow is not None:
        ax.plot(uv[hollow, 0], uv[hollow, 1], "o", mfc="none", mec=colour, ms=5)


def skeleton_frame_png(folder, sequence: str, by_method: dict) -> bytes | None:
    """The picked frame's depth image (first camera) with the true skeleton (white, hidden joints
    hollow) and each method's estimate of its first run, one panel per method."""
    from ..io import open_recording

    index = pick_frame(by_method)
    if index is None:
        return None
    reader = open_recording(folder)
    camera = reader.cameras[0]
    depth = reader.frame(index).depth_m[camera.name]
    first = next(iter(by_method.values()))[0]
    seen = depth[depth > 0]
    low, high = np.percentile(seen, [1, 99]) if seen.size else (0.0, 1.0)
    figure = Figure(figsize=(4.2 * len(by_method), 3.6))
    for k, (method, runs) in enumerate(by_method.items()):
        ax = figure.add_subplot(1, len(by_method), k + 1)
        ax.imshow(np.where(depth > 0, depth, np.nan), cmap="gray", vmin=low, vmax=high)
        ax.set_xlim(0, camera.shape[1])
        ax.set_ylim(camera.shape[0], 0)
        for p in np.flatnonzero(first.present[index]):
            _skeleton(ax, camera.project(first.truth_m[index, p])[0], "white", "--", ~first.visible[index, p])
            estimate = runs[0].estimated_m[index, p].astype(float)
            if np.isfinite(estimate).all():
                _skeleton(ax, camera.project(estimate)[0], COLOURS.get(method, f"C{k}"))
        D = 100 * frame_error(runs[0].errors_m[index, :1], runs[0].known[index, :1])[0]
        ax.set_title(f"{method.upper()}: D = {D:.1f} cm" if np.isfinite(D) else f"{method.upper()}: untracked", fontsize=10)
        ax.axis("off")
    hidden = int((~first.visible[index, 0]).sum())
    figure.suptitle(f"{sequence}, frame {index} ({index / first.fps:.2f} s), camera {camera.name}: truth dashed white "
                    f"({hidden} of 15 joints hidden, hollow), run 1 of each method", fontsize=10)
    return _png(figure)
