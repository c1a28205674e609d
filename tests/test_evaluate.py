"""occlupose evaluate (issue 5): the paper's scores (IV) on hand-built errors, the FAIL criterion's
edges, and end to end on two tiny rendered sequences: the report, the reuse of finished results, a
run killed with SIGKILL and restarted, the process pool and the Dask paths."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from occlupose.cli import main
from occlupose.evaluation import EvaluationError, config_with, evaluate
from occlupose.evaluation.metrics import (MetricParams, frame_error, joint_error, longest_bad_run_s,
                                          occlusion_intervals, score_sequence, summarise_runs)
from occlupose.evaluation.report import markdown_to_html, paper_table
from occlupose.evaluation.runner import _up_to_date, build_jobs, find_sequences, read_result, write_result
from occlupose.tracker import TrackerConfig

FPS = 10.0  # hand-built sequences: 2 s = 20 frames
SEQUENCES = ("seq02_walk_behind_couch", "seq11_walk_past_low_box")  # procedural motion only: nothing read from ../shared
SMALL = ["--methods", "ours,apf", "--runs", "2", "--particles", "30", "--layers", "2", "--quiet"]
TABLES = ("table1.md", "table1.csv", "per_joint.csv")


def _scores(D, present=None, **params):
    D = np.asarray(D, dtype=float)
    present = np.ones(D.shape, bool) if present is None else np.asarray(present)
    return score_sequence(D, present, FPS, MetricParams(**params))


# ----------------------------------------------------------------------------------- metrics
def test_frame_error_is_the_mean_over_the_selected_joints():
    errors = np.tile(np.arange(15, dtype=float), (3, 1)) / 100  # 0 .. 14 cm
    errors[2] = np.nan  # untracked
    mask = np.zeros((3, 15), bool)
    mask[:, [0, 4]] = True
    before = errors.copy()
    assert np.allclose(frame_error(errors)[:2], 0.07) and np.isnan(frame_error(errors)[2])
    assert np.allclose(frame_error(errors, mask)[:2], 0.02)
    mask[1] = False
    assert np.isnan(frame_error(errors, mask)[1])  # no joint selected
    np.testing.assert_array_equal(errors, before)  # input not mutated
    with pytest.raises(ValueError, match=r"Expected errors_m with shape \(F, 15\).*got \(3, 14\)"):
        frame_error(np.zeros((3, 14)))
    with pytest.raises(ValueError, match="Expected joints_mask with the shape of errors_m"):
        frame_error(errors, mask[:2])


def test_the_papers_scores_by_hand():
    D = [0.05, 0.12, 0.18, 0.25, np.nan, np.nan]
    present = [True, True, True, True, True, False]  # the last frame: nobody to track
    s = _scores(D, present)
    assert (s.frames, s.untracked) == (5, 1)
    assert (s.under10_pct, s.under15_pct, s.under20_pct) == (20.0, 40.0, 60.0)
    assert s.over20_pct == 40.0 and s.untracked_pct == 20.0  # untracked counts as over 20 cm
    tracked = np.array([5.0, 12.0, 18.0, 25.0])
    assert math.isclose(s.mean_cm, tracked.mean()) and math.isclose(s.std_cm, np.sqrt(((tracked - 15.0) ** 2).mean()))
    assert s.status == "OK" and s.longest_bad_s == 0.1  # the untracked frame


def test_bin_edges_are_strict_below_and_over20_takes_exactly_20cm():
    s = _scores([0.10, 0.15, 0.20])
    assert (s.under10_pct, s.under15_pct, s.under20_pct, s.over20_pct) == (0.0, 100 / 3, 200 / 3, 100 / 3)
    assert s.under20_pct + s.over20_pct == 100.0


def test_nothing_tracked_gives_nan_errors_and_100_percent_over():
    s = _scores([np.nan] * 5)
    assert math.isnan(s.mean_cm) and s.over20_pct == 100.0 and s.untracked == 5
    empty = _scores([np.nan] * 3, [False] * 3)
    assert empty.frames == 0 and math.isnan(empty.under10_pct) and empty.status == "OK"


@pytest.mark.parametrize("D, present, failed", [
    ([0.31] * 20, None, False),  # exactly 2 s over: not more than 2 s
    ([0.31] * 21, None, True),
    ([0.30] * 30, None, False),  # exactly 30 cm is not over
    ([0.31] * 10 + [np.nan] * 11, None, True),  # untracked frames count as over
    ([0.31] * 10 + [np.nan] + [0.31] * 11, [True] * 10 + [False] + [True] * 11, False),  # absent: the run ends
    ([0.31] * 10 + [0.10] + [0.31] * 11, None, True),  # one good frame is no recovery: 2.2 s
    ([0.31] * 10 + [0.10] * 5 + [0.31] * 11, None, False),  # recovered for 0.5 s: two runs of 1.0 and 1.1 s
    ([0.31] * 10 + [0.10] * 4 + [0.31] * 7, None, True),  # 0.4 s: one run of 2.1 s
    (([np.nan] * 9 + [0.05]) * 5, None, True),  # restarted every tenth frame and lost again: 4.9 s
    ([0.10] * 5 + [0.5] * 25 + [0.10] * 5, None, True),
])
def test_the_fail_criterion_edges(D, present, failed):
    s = _scores(D, present)
    assert s.failed is failed and s.status == ("FAIL" if failed else "OK")


def test_the_fail_thresholds_are_parameters():
    assert _scores([0.25] * 21).status == "OK"
    assert _scores([0.25] * 21, fail_error_m=0.2).status == "FAIL"
    assert _scores([0.31] * 11).status == "OK"
    assert _scores([0.31] * 11, fail_duration_s=1.0).status == "FAIL"
    assert _scores([0.31] * 10 + [0.10] + [0.31] * 11, recovery_s=0).status == "OK"  # any good frame ends a run
    assert _scores([0.31] * 10 + [0.10] * 5 + [0.31] * 11, recovery_s=0.6).status == "FAIL"
    with pytest.raises(ValueError, match="Expected fail_error_m a finite number > 0, got 0"):
        MetricParams(fail_error_m=0)
    with pytest.raises(ValueError, match=r"Expected recovery_s a finite number >= 0 \(seconds\), got -1"):
        MetricParams(recovery_s=-1)
    with pytest.raises(ValueError, match="Expected fail_duration_s a finite number > 0, got nan"):
        MetricParams(fail_duration_s=math.nan)
    with pytest.raises(ValueError, match=r"Expected bins_m three increasing distances > 0 \(metres\), got \(0.2, 0.1, 0.3\)"):
        MetricParams(bins_m=(0.2, 0.1, 0.3))


def test_runs_of_two_people_are_counted_apart():
    D = np.full((30, 2), 0.05)
    D[:21, 1] = 0.5
    assert _scores(D).failed and math.isclose(longest_bad_run_s(D, np.ones_like(D, bool), FPS, 0.3), 2.1)
    D = np.full((30, 2), 0.05)
    D[:11, 0], D[11:22, 1] = 0.5, 0.5  # 22 bad frames in a row, but not by the same person
    assert not _scores(D).failed
    with pytest.raises(ValueError, match=r"Expected present with the shape of D_m \(30, 2\), got \(30, 1\)"):
        score_sequence(D, np.ones((30, 1), bool), FPS)
    with pytest.raises(ValueError, match="Expected fps > 0, got 0"):
        longest_bad_run_s(D, np.ones_like(D, bool), 0, 0.3)


def test_runs_are_averaged_with_their_spread():
    runs = [_scores([0.05, 0.25]), _scores([0.05, 0.05]), _scores([0.05] + [np.nan])]
    summary = summarise_runs(runs)
    assert summary.runs == 3 and summary.frames == 2 and summary.failed_runs == 0 and summary.status == "OK"
    assert summary.mean["under10_pct"] == pytest.approx(200 / 3) and summary.min["under10_pct"] == 50.0
    assert summary.max["under10_pct"] == 100.0 and summary.mean["untracked_pct"] == pytest.approx(50 / 3)
    assert summary.mean["mean_cm"] == pytest.approx((15 + 5 + 5) / 3)
    failing = summarise_runs([_scores([0.5] * 21), _scores([0.1] * 21)])
    assert failing.failed_runs == 1 and failing.status == "FAIL"
    nothing = summarise_runs([_scores([np.nan] * 2), _scores([0.1, 0.1])])
    assert nothing.mean["mean_cm"] == pytest.approx(10.0)  # a run that tracked nothing has no mean error
    with pytest.raises(ValueError, match=r"Expected the runs to score the same frames, got frame counts \[1, 2\]"):
        summarise_runs([_scores([0.1]), _scores([0.1, 0.1])])
    with pytest.raises(ValueError, match="Expected one or more SequenceScores"):
        summarise_runs([])


def test_joint_error_and_occlusion_intervals():
    errors = np.full((4, 15), 0.1)
    errors[1, 3] = 0.5
    errors[2] = np.nan
    mask = np.ones((4, 15), bool)
    mask[0, 3] = False
    per_joint = joint_error(errors, mask)
    assert per_joint[3] == pytest.approx((0.5 + 0.1) / 2) and per_joint[0] == pytest.approx(0.1)
    assert np.isnan(joint_error(errors, np.zeros((4, 15), bool))).all()
    visible = np.ones((8, 15), bool)
    visible[1:3, :8] = False  # 8 hidden
    visible[3, :7] = False  # 7 hidden: not enough
    visible[5:8, :9] = False
    present = np.array([True] * 6 + [False, True])
    assert occlusion_intervals(visible, present) == [(1, 3), (5, 6), (7, 8)]
    assert occlusion_intervals(visible, present, min_hidden=7) == [(1, 4), (5, 6), (7, 8)]
    with pytest.raises(ValueError, match=r"Expected min_hidden an integer in 1..15, got 0"):
        occlusion_intervals(visible, present, 0)


def test_the_papers_table_is_transcribed_whole():
    rows = paper_table()
    assert len(rows) == 36 and [r["approach"] for r in rows[:3]] == ["APF", "PS", "OURS"]
    for row in rows:
        assert float(row["under20_pct"]) + float(row["over20_pct"]) == pytest.approx(100.0, abs=0.011)
        assert float(row["under10_pct"]) <= float(row["under15_pct"]) <= float(row["under20_pct"])
    seq1_ours = next(r for r in rows if (r["sequence"], r["approach"]) == ("Seq1", "OURS"))
    assert (seq1_ours["mean_cm"], seq1_ours["std_cm"], seq1_ours["status"]) == ("17.25", "10.86", "")
    assert sum(r["status"] == "FAIL" for r in rows) == 13


def test_markdown_to_html_tables_bold_and_raw_html():
    text = "# Title\n\nsome **bold**\n\n| a | b |\n|---|---|\n| **1** | <2> |\n"
    out = markdown_to_html(text)
    assert "<h2>Title</h2>" in out and "<b>bold</b>" in out and "<td><b>1</b></td><td>&lt;2&gt;</td>" in out
    assert markdown_to_html("<p>raw</p>") == "<p>raw</p>"


# ----------------------------------------------------------------------------------- jobs
def test_sequences_and_suites_are_found_and_named_once(tmp_path):
    for name in ("b", "a"):
        (tmp_path / "suite" / name).mkdir(parents=True)
        (tmp_path / "suite" / name / "sequence.toml").touch()
    (tmp_path / "suite" / "notes").mkdir()
    assert [p.name for p in find_sequences([tmp_path / "suite"])] == ["a", "b"]
    assert find_sequences([tmp_path / "suite" / "a"]) == [tmp_path / "suite" / "a"]
    with pytest.raises(EvaluationError, match="found neither"):
        find_sequences([tmp_path / "suite" / "notes"])
    with pytest.raises(EvaluationError, match="does not exist"):
        find_sequences([tmp_path / "missing"])
    with pytest.raises(EvaluationError, match=r"distinct folder names .* got \['a'\] more than once"):
        find_sequences([tmp_path / "suite", tmp_path / "suite" / "a"])


def test_jobs_use_seed_base_plus_run():
    jobs = build_jobs(["/x/s1"], ["ours", "ps"], 3, TrackerConfig(n_particles=30), seed_base=10)
    assert [(j.key, j.seed) for j in jobs[:3]] == [("s1__ours__run0", 10), ("s1__ours__run1", 11), ("s1__ours__run2", 12)]
    assert [j.method for j in jobs] == ["ours"] * 3 + ["ps"] * 3 and all(j.config.n_particles == 30 for j in jobs)
    with pytest.raises(EvaluationError, match=r"Expected methods among ours, apf, ps, got \['ours', 'pso'\]"):
        build_jobs(["/x/s1"], ["ours", "pso"], 1)
    with pytest.raises(EvaluationError, match="Expected runs an integer >= 1, got 0"):
        build_jobs(["/x/s1"], ["ours"], 0)
    layered = build_jobs(["/x/s1"], ["apf", "ps"], 1, TrackerConfig(n_particles=30, n_layers=2))
    assert [(j.method, j.config.n_layers) for j in layered] == [("apf", 2), ("ps", None)]  # PS has no layers
    with pytest.raises(EvaluationError, match="ours: Expected"):
        build_jobs(["/x/s1"], ["ours"], 1, TrackerConfig(n_particles=-3))


def test_a_person_is_in_view_when_the_torso_projects_inside_some_image():
    from occlupose.camera import Camera, Intrinsics
    from occlupose.evaluation.runner import in_view

    camera = Camera.look_at("c", Intrinsics(100.0, 100.0, 49.5, 39.5, 100, 80), (0, 0, 1), (0, 5, 1))
    truth = np.full((5, 1, 15, 3), np.nan)
    truth[0, 0] = (0.0, 3.0, 1.0)  # straight ahead
    truth[1, 0] = (0.0, -3.0, 1.0)  # behind the camera
    truth[2, 0] = (2.0, 3.0, 1.0)  # beyond the left/right edge (u = 49.5 + 100 * 2 / 3)
    truth[3, 0] = (0.0, 3.0, 1.0)
    truth[3, 0, 2] = np.nan  # torso unknown: the known joints' mean
    assert in_view([camera], truth)[:, 0].tolist() == [True, False, False, True, False]
    side = Camera.look_at("side", camera.intrinsics, (4, 3, 1), (0, 3, 1))
    assert in_view([camera, side], truth)[:, 0].tolist() == [True, False, True, True, False]


def test_frames_out_of_view_are_not_scored():
    from occlupose.evaluation.report import score_rows
    from occlupose.evaluation.runner import RunResult

    errors = np.full((4, 1, 15), np.nan)
    errors[2:] = 0.12  # tracked once in view
    visible = np.ones((4, 1, 15), bool)
    visible[3, 0, :5] = False
    result = RunResult({"run": 0, "seed": 0}, errors, np.zeros((4, 1, 15, 3), np.float32), np.zeros((4, 1, 15, 3)),
                       visible, np.array([[False], [False], [True], [True]]), np.full(4, 0.01), FPS, (1,), 0)
    every, seen = score_rows({("s", "ours"): [result]})
    assert (every.subset, every.summary.frames, every.summary.mean["untracked_pct"], every.summary.mean["under15_pct"]) == \
        ("all", 2, 0.0, 100.0)
    assert seen.subset == "visible" and seen.summary.frames == 2 and seen.summary.mean["mean_cm"] == pytest.approx(12.0)


# ----------------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    """Two 1 s sequences (30 frames) of the quick paper suite, rendered without motion files."""
    from occlupose.sim.simulate import simulate
    from occlupose.sim.suite import suite_scenarios

    root = tmp_path_factory.mktemp("evaluate")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the other sequences' clips fall back to procedural motion
        scenarios = {s.name: s for s in suite_scenarios("paper", quick=True, motion_dir=root / "no-motion-files")}
    for name in SEQUENCES:
        simulate(dataclasses.replace(scenarios[name], duration_s=1.0), root / "suite" / name, progress=False)
    return root / "suite"


@pytest.fixture(scope="module")
def reference(suite, tmp_path_factory):
    """The uninterrupted evaluation, in this process (--jobs 1)."""
    out = tmp_path_factory.mktemp("reference") / "report"
    assert main(["evaluate", str(suite), "--out", str(out), "--jobs", "1", *SMALL]) == 0
    return out


def _naive_mean_cm(result):
    """Mean over tracked frames of the mean over the 15 joints of |estimate - truth|, by loops."""
    frames = []
    for f in range(result.errors_m.shape[0]):
        estimate, truth = result.estimated_m[f, 0].astype(float), result.truth_m[f, 0]
        if np.isfinite(estimate).all():
            frames.append(np.mean([np.linalg.norm(estimate[j] - truth[j]) for j in range(15)]))
    return 100 * np.mean(frames)


def _naive_joints10_pct(result):
    """Of every joint with a known truth in a frame where the person is in view, the percentage whose
    estimate is within 10 cm of it (an untracked person's joints: misses), by loops (issue 18)."""
    hits = scored = 0
    for f in range(result.errors_m.shape[0]):
        if not result.in_view[f, 0]:
            continue
        estimate, truth = result.estimated_m[f, 0].astype(float), result.truth_m[f, 0]
        for j in range(15):
            if np.isfinite(truth[j]).all():
                scored += 1
                hits += bool(np.isfinite(estimate[j]).all() and np.linalg.norm(estimate[j] - truth[j]) <= 0.10)
    return 100 * hits / scored


def test_the_report_is_laid_out_like_table_one(reference, capsys):
    md = (reference / "table1.md").read_text()
    assert ("| sequence | approach | <10cm [%] | <15cm [%] | <20cm [%] | >20cm [%] | Avg Err [cm] | Std Dev [cm] "
            "| joints<10cm [%] | status |") in md
    paper = md.split("The paper's figures on its own data")[1]  # the paper has no joints<10cm column
    assert "| Std Dev [cm] | status |" in paper and "joints<10cm" not in paper
    assert (reference / "by_tag.md").is_file() and (reference / "worst.md").is_file()  # two sequences: an overall summary
    assert "## Visible joints only" in md and "The paper's figures on its own data" in md and "**" in md
    rows = (reference / "table1.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2 * 2  # sequences x approaches x (all, visible)
    assert len((reference / "per_joint.csv").read_text().splitlines()) == 1 + 2 * 2 * 2 * 15
    assert len((reference / "timing.csv").read_text().splitlines()) == 1 + 8
    page = (reference / "report.html").read_text()
    assert page.count("src='data:image/png;base64,") == 1 + 2 * 2  # per joint; per sequence: over time, skeletons
    assert "http" not in page and "The paper's figures on its own data" in page
    header = rows[0].split(",")
    for line in rows[1:]:
        cells = dict(zip(header, line.split(",")))
        if cells["joints"] != "all":
            continue
        results = [read_result(reference / "runs" / f"{cells['sequence']}__{cells['approach'].lower()}__run{r}.npz") for r in (0, 1)]
        assert float(cells["mean_cm"]) == pytest.approx(np.mean([_naive_mean_cm(r) for r in results]), abs=1e-4)
        assert float(cells["joints10_pct"]) == pytest.approx(np.mean([_naive_joints10_pct(r) for r in results]), abs=1e-4)
        assert results[0].params["seed"] == 0 and results[1].params["seed"] == 1
        assert 0 < float(cells["mean_cm"]) < 60 and cells["status"] == "OK"  # 1 s: too short to fail


def test_a_second_invocation_reuses_every_result(reference, suite):
    before = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in (reference / "runs").iterdir()}
    tables = {name: (reference / name).read_bytes() for name in TABLES}
    done = evaluate([suite], reference, ("ours", "apf"), 2, config_with(TrackerConfig(), 30, 2), progress=False)
    assert (done.computed, done.reused) == (0, 8)
    assert {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in (reference / "runs").iterdir()} == before
    assert {name: (reference / name).read_bytes() for name in TABLES} == tables


def test_corrupt_or_stale_results_are_recomputed(reference, suite, tmp_path):
    out = tmp_path / "report"
    shutil.copytree(reference / "runs", out / "runs")
    (out / "runs" / "seq11_walk_past_low_box__apf__run1.npz").write_bytes(b"half a file")
    done = evaluate([suite], out, ("ours", "apf"), 2, config_with(TrackerConfig(), 30, 2), progress=False)
    assert (done.computed, done.reused) == (1, 7)
    assert all((out / name).read_bytes() == (reference / name).read_bytes() for name in TABLES)
    changed = evaluate([suite / SEQUENCES[0]], out, ("ours", "ps"), 1, config_with(TrackerConfig(), 31, 2), progress=False)
    assert (changed.computed, changed.reused) == (2, 0)  # other particles: other parameters; PS runs without layers
    assert read_result(out / "runs" / f"{SEQUENCES[0]}__ours__run0.npz").params["config"]["n_particles"] == 31


def test_a_result_of_an_earlier_version_is_recomputed_and_an_unset_key_still_matches(reference, tmp_path):
    """No compatibility shims (issue 22): a result stored without ``resolved`` or without a key the
    configuration now has is stale; an unset (None) key matches a result stored with it unset."""
    path = reference / "runs" / f"{SEQUENCES[0]}__apf__run0.npz"
    result = read_result(path)
    stored = result.params
    assert stored["resolved"]["filter"] == {"kind": "APF", "n_particles": 30, "n_layers": 2, "survival": 0.5}
    assert _up_to_date(path, stored) and not _up_to_date(path, {**stored, "seed": stored["seed"] + 1})
    arrays = {name: getattr(result, name) for name in ("errors_m", "estimated_m", "truth_m", "visible", "in_view", "step_s")}
    arrays = {**arrays, "fps": result.fps, "person_ids": np.array(result.person_ids), "skipped_frames": result.skipped_frames}
    no_resolved = {k: v for k, v in stored.items() if k != "resolved"}
    assert not _up_to_date(write_result(tmp_path / "old.npz", no_resolved, arrays), stored)
    older = json.loads(json.dumps(stored))
    del older["config"]["occlusion"]["widen"]  # a key this version has and that one had not
    assert not _up_to_date(write_result(tmp_path / "older.npz", older, arrays), stored)
    unset = json.loads(json.dumps(stored))
    unset["config"]["n_layers"] = None
    assert _up_to_date(write_result(tmp_path / "unset.npz", unset, arrays), {**unset, "config": {
        k: v for k, v in unset["config"].items() if k != "n_layers"}})


def test_sigkill_and_restart_lose_nothing_and_give_the_same_report(reference, suite, tmp_path):
    out = tmp_path / "report"
    command = [sys.executable, "-m", "occlupose.cli", "evaluate", str(suite), "--out", str(out), *SMALL]
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    process = subprocess.Popen(command + ["--jobs", "1"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 300
    while not list((out / "runs").glob("*.npz")) and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)
    process.wait()
    finished = sorted(p.name for p in (out / "runs").glob("*.npz"))
    assert process.returncode == -signal.SIGKILL, process.stderr.read().decode()
    assert 1 <= len(finished) < 8
    kept = {name: (out / "runs" / name).read_bytes() for name in finished}
    for name in finished:
        assert read_result(out / "runs" / name).params["method"] in ("ours", "apf")  # complete files only
    restarted = subprocess.run(command + ["--jobs", "2"], env=env, capture_output=True, text=True, timeout=300)
    assert restarted.returncode == 0, restarted.stderr
    assert f"{8 - len(finished)} jobs run, {len(finished)} reused" in restarted.stdout, (finished, restarted.stdout[-200:])
    assert all((out / "runs" / name).read_bytes() == data for name, data in kept.items())  # nothing redone
    assert sorted(p.name for p in (out / "runs").iterdir()) == sorted(p.name for p in (reference / "runs").iterdir())
    for name in TABLES:  # same seeds, same poses: in this process, in a killed one and in a process pool
        ours, theirs = (out / name).read_text().splitlines(), (reference / name).read_text().splitlines()
        assert ours == theirs, (name, finished, [(a, b) for a, b in zip(ours, theirs) if a != b][:3])


def test_the_dask_path_gives_the_same_results(reference, suite, tmp_path):
    distributed = pytest.importorskip("distributed", reason="the Dask path needs occlupose[cluster]")
    name = SEQUENCES[0]
    with distributed.LocalCluster(n_workers=1, processes=False, threads_per_worker=1, dashboard_address=None) as cluster:
        done = evaluate([suite / name], tmp_path, ("ours",), 1, config_with(TrackerConfig(), 30, 2),
                        scheduler=cluster.scheduler_address, progress=False)
    assert (done.computed, done.reused) == (1, 0)
    ours, theirs = (read_result(folder / "runs" / f"{name}__ours__run0.npz") for folder in (tmp_path, reference))
    np.testing.assert_array_equal(ours.errors_m, theirs.errors_m)
    assert ours.params == theirs.params


def test_a_missing_dask_gives_a_one_line_hint(suite, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails as if not installed
    code = main(["evaluate", str(suite), "--out", str(tmp_path / "r"), "--scheduler", "tcp://127.0.0.1:1", *SMALL])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "pip install 'occlupose[cluster]'" in err


def test_bad_arguments_are_one_line_errors(suite, tmp_path, capsys):
    assert main(["evaluate", str(suite), "--out", str(tmp_path), "--methods", "ours,pso", "--quiet"]) == 2
    assert "Expected methods among ours, apf, ps, got ['ours', 'pso']" in capsys.readouterr().err
    assert main(["evaluate", str(suite), "--out", str(tmp_path), "--fail-cm", "-1", "--quiet"]) == 2
    assert "Expected fail_error_m a finite number > 0" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path / "none"), "--out", str(tmp_path), "--quiet"]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_a_failing_job_is_named_and_the_finished_ones_are_kept(suite, tmp_path, monkeypatch):
    from occlupose.evaluation import runner

    real, calls = runner.track_job, []

    def fails_second(job):
        if calls:
            raise RuntimeError("boom")
        calls.append(job.key)
        return real(job)

    monkeypatch.setattr(runner, "track_job", fails_second)
    name = SEQUENCES[0]
    with pytest.raises(EvaluationError, match=rf"job {name}__ours__run1 failed: RuntimeError: boom \(the finished results are kept"):
        evaluate([suite / name], tmp_path, ("ours",), 2, config_with(TrackerConfig(), 30, 2), n_jobs=1, progress=False)
    assert [p.name for p in (tmp_path / "runs").iterdir()] == [f"{name}__ours__run0.npz"]


def test_background_sections_score_the_masked_sequences_and_the_chair(suite, tmp_path):
    from occlupose.evaluation import background_sections
    from occlupose.evaluation.behaviours import chair_scenario

    sections = background_sections([suite], tmp_path / "report", progress=False, chair=chair_scenario(duration_s=3.0, move_at_s=1.2))
    [(title, text)] = sections
    assert "MOG2" in title and "mog2_tuned" in text and "chair" in text
    assert (tmp_path / "report" / "background.md").read_text().strip() == text.strip()
    with open(tmp_path / "report" / "background.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["sequence"] for r in rows} == set(SEQUENCES) and {r["method"] for r in rows} >= {"hmm", "mog2", "knn"}
    assert all(0.0 <= float(r["f1"]) <= 1.0 for r in rows)


def test_people_are_matched_one_to_one_within_the_gate():
    from occlupose.evaluation.runner import match_people

    def person(x):
        joints = np.zeros((15, 3))
        joints[:, 0] = x
        return joints

    truth = np.stack([person(0.0), person(2.0)])
    assert match_people(np.stack([person(0.1)]), truth) == {0: 0}  # the second true person is not matched to the first's estimate
    assert match_people(np.stack([person(2.2), person(-0.1)]), truth) == {0: 1, 1: 0}
    assert match_people(np.stack([person(1.0), person(1.1)]), truth) == {0: 0, 1: 1}  # 1.0 and 0.9 m: both within the gate
    assert match_people(np.stack([person(1.05)]), truth) == {1: 0}  # the nearer true person takes it
    assert match_people(np.stack([person(0.5), person(0.3)]), truth) == {0: 1}  # 1.5 m from the second: left out
    assert match_people(np.stack([person(5.0)]), truth) == {}  # too far from everyone: untracked
    assert match_people(np.empty((0, 15, 3)), truth) == {}
    hidden_torso = person(2.0)
    hidden_torso[2] = np.nan  # the torso unknown: the mean of the known joints places the person
    assert match_people(np.stack([person(2.1)]), np.stack([person(0.0), hidden_torso])) == {1: 0}
