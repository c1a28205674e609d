"""``occlupose evaluate``: paper section IV on any sequences with ground truth (issue 5).

Every (sequence, method, run) is tracked (:mod:`.runner`: resumable, in a process pool or on a Dask
cluster), scored (:mod:`.metrics`: the paper's D, mu, sigma and percentages, and an automatic
STATUS) and reported (:mod:`.report`: Table I as Markdown and CSV, per-joint errors, an HTML page
with plots and the paper's own Table I).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from ..tracker import TrackerConfig
from .metrics import MetricParams
from .runner import EvaluationError, build_jobs, find_sequences, read_result, result_path, run_jobs

__all__ = ["evaluate", "Evaluation", "MetricParams", "EvaluationError", "background_sections"]


@dataclass(frozen=True, eq=False)
class Evaluation:
    """What :func:`evaluate` did: the Table I rows, the jobs computed and reused, the report folder."""

    rows: list
    computed: int
    reused: int
    out_dir: Path


def evaluate(paths, out_dir, methods=("ours", "apf", "ps"), runs: int = 3, config: TrackerConfig = TrackerConfig(),
             seed_base: int = 0, n_jobs: int | None = None, scheduler: str | None = None, progress: bool = True,
             params: MetricParams = MetricParams(), extra_sections=(), command: str | None = None,
             background: bool = False) -> Evaluation:
    """Track every sequence of ``paths`` (sequence folders or folders of them) with every method
    ``runs`` times (seeds ``seed_base + r``), store the results in ``out_dir/runs`` and write the report.

    ``config`` is the tracker configuration (its method is replaced by each of ``methods``);
    ``extra_sections`` are (title, Markdown or HTML) pairs appended to ``report.html``;
    ``background``: after the tracking (whose results are kept if this is interrupted), add
    :func:`background_sections` to them.
    """
    from .report import write_report

    sequences = find_sequences(paths)
    jobs = build_jobs(sequences, methods, runs, config, seed_base)
    out = Path(out_dir)
    computed, reused = run_jobs(jobs, out / "runs", n_jobs, scheduler, progress)
    if background:
        extra_sections = [*extra_sections, *background_sections(paths, out, progress)]
    results = {}
    for job in jobs:
        results.setdefault((job.sequence, job.method), []).append(read_result(result_path(out / "runs", job)))
    rows = write_report(out, results, params, extra_sections, {s.name: s for s in sequences}, command)
    return Evaluation(rows, computed, reused, out)


def config_with(config: TrackerConfig, particles: int | None, layers: int | None) -> TrackerConfig:
    """``config`` with the particle and layer counts replaced where given."""
    overrides = {k: v for k, v in (("n_particles", particles), ("n_layers", layers)) if v is not None}
    return dataclasses.replace(config, **overrides)


def background_sections(paths, out_dir, progress: bool = True, chair=None) -> list[tuple[str, str]]:
    """Stage 1 against OpenCV's MOG2 and KNN (:mod:`.background`) on the sequences of ``paths`` that
    have the simulator's person masks, plus the two behaviours on :func:`.behaviours.chair_scenario`
    (rendered once into ``out_dir/background/``; ``chair``: another such scenario). Writes ``background.md`` and ``background.csv`` in
    ``out_dir``; returns the report section ``[(title, markdown)]``."""
    import csv

    from ..sim.simulate import simulate
    from .background import background_table_markdown, compare_background
    from .behaviours import background_behaviours, behaviour_table_markdown, chair_scenario, moved_region

    out = Path(out_dir)
    with_masks = [s for s in find_sequences(paths) if (s / "masks").is_dir()]
    if not with_masks:
        raise EvaluationError(f"Expected sequences with person masks (masks/<camera>/, as the simulator writes) for --background, "
                              f"got none among {[str(p) for p in paths]}")
    rows = compare_background(with_masks)
    scenario = chair_scenario() if chair is None else chair
    room = out / "background" / scenario.name
    if not (room / "sequence.toml").exists():
        simulate(scenario, room, progress=progress)
    behaviours = background_behaviours(room, scenario)
    move_s = moved_region(scenario, "chair")[1] / scenario.fps
    text = (background_table_markdown(rows) + f"\n\nThe moved chair and the empty room ({scenario.name}: nobody in the room, "
            f"its chair moved at {move_s:g} s of {scenario.duration_s:g} s):\n\n" + behaviour_table_markdown(behaviours, scenario.fps))
    out.mkdir(parents=True, exist_ok=True)
    (out / "background.md").write_text(text + "\n", encoding="utf-8")
    with open(out / "background.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(dataclasses.asdict(rows[0])))
        writer.writeheader()
        writer.writerows(dataclasses.asdict(r) for r in rows)
    return [("Stage 1 against MOG2 and KNN (person masks against the simulator's)", text)]
