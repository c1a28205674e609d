"""Issue 18 point 2: the share of joints within 10 cm (by hand, through score_sequence and
score_rows), the summary by situation (tags; medians and percentiles by hand), the worst
sequences (a never-tracked one included), reading the tags and the report's files. Everything on
hand-built errors: nothing is tracked here."""

from __future__ import annotations

import csv
import dataclasses
import json
import math

import numpy as np
import pytest

from occlupose.evaluation.metrics import (MetricParams, RunsSummary, frame_error, joints_within_pct, score_sequence,
                                          summarise_runs)
from occlupose.evaluation.report import Row, score_rows, summary_text, table_markdown, write_report
from occlupose.evaluation.runner import EvaluationError, RunResult
from occlupose.evaluation.situations import (ALL, sequence_figures, sequence_tags, tag_summary, tag_summary_text,
                                             tag_table_markdown, worst_markdown, worst_sequences)

FPS = 10.0


def _result(errors_m, known=None, in_view=None, run=0) -> RunResult:
    """A stored result of one person: errors_m (F, 15) metres (NaN: untracked); known (F, 15): the
    true joint known (default all); in_view (F,) (default all)."""
    errors = np.asarray(errors_m, dtype=float)[:, None]
    F = errors.shape[0]
    known = np.ones((F, 15), bool) if known is None else np.asarray(known, bool)
    truth = np.where(known[:, None, :, None], 0.0, np.nan) * np.ones((F, 1, 15, 3))
    errors = np.where(known[:, None], errors, np.nan)  # the runner's errors are NaN where the truth is unknown
    view = np.ones((F, 1), bool) if in_view is None else np.asarray(in_view, bool)[:, None]
    return RunResult({"run": run, "seed": run}, errors, np.zeros((F, 1, 15, 3), np.float32), truth,
                     np.ones((F, 1, 15), bool), view, np.full(F, 0.01), FPS, (1,), 0)


def _hand_case():
    """Four frames: 10 of 15 joints within 10 cm; untracked (15 misses); not present (left out);
    joint 0 at exactly 10 cm (a hit), joints 1-2 of unknown truth (left out), the rest at 20 cm."""
    errors = np.full((4, 15), 0.05)
    errors[0, :5] = 0.15
    errors[1] = np.nan
    errors[2] = 0.0
    errors[3] = 0.20
    errors[3, 0] = 0.10
    known = np.ones((4, 15), bool)
    known[3, 1:3] = False
    in_view = np.array([True, True, False, True])
    return errors, known, in_view


# ----------------------------------------------------------------------------------- joints within 10 cm
def test_the_share_of_joints_within_10cm_by_hand():
    errors, known, in_view = _hand_case()
    before = errors.copy()
    expected = 100.0 * (10 + 0 + 1) / (15 + 15 + 13)
    assert joints_within_pct(errors, in_view, 0.10, known) == pytest.approx(expected)
    np.testing.assert_array_equal(errors, before)  # input not mutated
    assert joints_within_pct(errors, in_view, 0.10) == pytest.approx(100.0 * 11 / 45)  # no mask: every joint scored
    assert joints_within_pct(errors, in_view, 0.20, known) == pytest.approx(100.0 * 28 / 43)  # 20 cm: frame 3 all hits
    assert math.isnan(joints_within_pct(errors, np.zeros(4, bool)))  # nobody present: nothing scored
    masked = np.where(known, errors, np.nan)
    s = score_sequence(frame_error(masked, known), in_view, FPS, MetricParams(), masked, known)
    assert s.joints10_pct == pytest.approx(expected) and s.untracked == 1
    assert math.isnan(score_sequence(frame_error(masked, known), in_view, FPS).joints10_pct)  # no per-joint errors given


def test_the_share_of_joints_within_10cm_through_table_one():
    errors, known, in_view = _hand_case()
    every, visible = score_rows({("s", "ours"): [_result(errors, known, in_view)]})
    assert every.summary.mean["joints10_pct"] == pytest.approx(100.0 * 11 / 43)
    assert visible.summary.mean["joints10_pct"] == pytest.approx(100.0 * 11 / 43)  # every joint visible here
    assert "joints<10cm [%]" in table_markdown([every]) and "25.58" in table_markdown([every])
    assert "j<10%" in summary_text([every]) and "25.6" in summary_text([every])
    runs = summarise_runs([score_sequence([0.05, 0.05], [True, True], FPS, errors_m=np.full((2, 15), e)) for e in (0.05, 0.15)])
    assert (runs.mean["joints10_pct"], runs.min["joints10_pct"], runs.max["joints10_pct"]) == (50.0, 0.0, 100.0)


def test_bad_inputs_to_the_joint_share_name_the_shapes():
    with pytest.raises(ValueError, match=r"Expected present with shape \(4, 1\).*got \(3, 1\)"):
        joints_within_pct(np.zeros((4, 15)), np.ones(3, bool))
    with pytest.raises(ValueError, match=r"Expected joints_mask with the shape of errors_m \(4, 15\), got \(4, 14\)"):
        joints_within_pct(np.zeros((4, 15)), np.ones(4, bool), 0.1, np.ones((4, 14), bool))
    with pytest.raises(ValueError, match=r"Expected errors_m with shape \(F, 15\)"):
        joints_within_pct(np.zeros((4, 14)), np.ones(4, bool))
    with pytest.raises(ValueError, match="Expected joint_within_m a finite number > 0, got 0"):
        MetricParams(joint_within_m=0)


# ----------------------------------------------------------------------------------- by tag
def _row(sequence, under20, mean_cm, joints10, method="ours", untracked=0.0) -> Row:
    scores = {"under10_pct": math.nan, "under15_pct": math.nan, "under20_pct": under20, "over20_pct": 100 - under20,
              "untracked_pct": untracked, "mean_cm": mean_cm, "std_cm": math.nan, "longest_bad_s": 0.0, "joints10_pct": joints10}
    return Row(sequence, method, "all", RunsSummary(1, 0, 10, scores, scores, scores))


#: a: 80 %, 8 cm; b: 60 %, 12 cm; c: never tracked; d: 90 %, 6 cm (and PS on d only)
ROWS = [_row("a", 80, 8, 70), _row("b", 60, 12, 50), _row("c", 0, math.nan, 0, untracked=100.0), _row("d", 90, 6, 85),
        _row("d", 90, 6, 85, "ps"), dataclasses.replace(_row("a", 0, 99, 0), subset="visible")]  # a visible row: not used
TAGS = {"a": ("legs_hidden", "two_people"), "b": ("legs_hidden",), "c": ("legs_hidden", "two_people"), "d": ()}


def test_the_summary_by_tag_by_hand():
    rows = {(r.method, r.tag): r for r in tag_summary(ROWS, TAGS)}
    assert list(rows) == [("ours", ALL), ("ours", "legs_hidden"), ("ours", "two_people"), ("ps", ALL)]
    every = rows["ours", ALL]  # under 20: 0, 60, 80, 90; errors 6, 8, 12 (c has none); joints 0, 50, 70, 85
    assert (every.sequences, every.never_tracked) == (4, 1)
    assert (every.under20_median, every.under20_p10, every.under20_worst) == pytest.approx((70.0, 18.0, 0.0))
    assert (every.mean_cm_median, every.mean_cm_p90, every.mean_cm_worst) == pytest.approx((8.0, 11.2, 12.0))
    assert every.joints10_median == pytest.approx(60.0)
    legs = rows["ours", "legs_hidden"]  # a, b, c
    assert (legs.sequences, legs.under20_median, legs.under20_p10, legs.under20_worst) == pytest.approx((3, 60.0, 12.0, 0.0))
    assert (legs.mean_cm_median, legs.mean_cm_p90, legs.mean_cm_worst, legs.joints10_median) == pytest.approx((10.0, 11.6, 12.0, 50.0))
    two = rows["ours", "two_people"]  # a, c
    assert (two.sequences, two.under20_median, two.under20_p10, two.never_tracked) == pytest.approx((2, 40.0, 8.0, 1))
    assert (two.mean_cm_median, two.mean_cm_p90, two.mean_cm_worst, two.joints10_median) == pytest.approx((8.0, 8.0, 8.0, 35.0))
    one = rows["ps", ALL]  # one sequence: median = p10 = worst
    assert (one.sequences, one.under20_median, one.under20_p10, one.under20_worst) == (1, 90.0, 90.0, 90.0)
    assert (one.mean_cm_median, one.mean_cm_p90, one.mean_cm_worst) == (6.0, 6.0, 6.0)
    assert [(r.method, r.tag) for r in tag_summary(ROWS)] == [("ours", ALL), ("ps", ALL)]  # no tags: overall only
    assert tag_summary(ROWS, {"x": ("legs_hidden",)}) == tag_summary(ROWS)  # tags of a sequence not in the rows
    text = tag_table_markdown(tag_summary(ROWS, TAGS))
    assert "| OURS | two_people | 2 | 40.0 | 8.0 | 0.0 | 8.0 | 8.0 | 8.0 | 1 | 35.0 |" in text
    assert tag_summary_text(tag_summary(ROWS, TAGS)).count("\n") == 2  # header and the two ALL rows
    with pytest.raises(EvaluationError, match=r"Expected tags other than 'all'.*got it on \['b'\]"):
        tag_summary(ROWS, {"b": ("all",)})


def test_the_worst_five_rank_a_never_tracked_sequence_first_and_break_ties_by_error():
    rows = ROWS[:4] + [_row("e", 0, 40, 0), _row("f", 50, 15, 30), _row("g", 50, 25, 20)]
    worst = worst_sequences(rows, TAGS)
    assert [f.sequence for f in worst] == ["c", "e", "g", "f", "b"]
    assert (worst[0].under20_pct, worst[0].tags) == (0, ("legs_hidden", "two_people"))
    assert math.isnan(worst[0].mean_cm)
    assert [f.sequence for f in worst_sequences(ROWS, TAGS, count=2)] == ["c", "b", "d"]  # two of OURS, PS' only one
    text = worst_markdown(worst)
    assert "| OURS | 1 | c | 0.0 | — | 0.0 | 100.0 | OK | legs_hidden, two_people |" in text
    assert "| OURS | 2 | e | 0.0 | 40.0 | 0.0 | 0.0 | OK | — |" in text
    with pytest.raises(ValueError, match="Expected count an integer >= 1, got 0"):
        worst_sequences(rows, TAGS, count=0)
    assert [f.sequence for f in sequence_figures(ROWS)] == ["a", "b", "c", "d", "d"]  # all-joints rows only


# ----------------------------------------------------------------------------------- tags and files
def test_sequence_tags_are_read_from_scenario_json(tmp_path):
    from occlupose.evaluation.behaviours import chair_scenario

    assert sequence_tags(tmp_path) == ()  # no scenario.json
    scenario = dataclasses.asdict(chair_scenario())
    scenario.pop("tags", None)
    (tmp_path / "scenario.json").write_text(json.dumps(scenario, default=str))
    assert sequence_tags(tmp_path) == ()  # no key
    scenario["tags"] = ["legs_hidden", "sensor:kinect_v2", "legs_hidden"]
    (tmp_path / "scenario.json").write_text(json.dumps(scenario, default=str))
    assert sequence_tags(tmp_path) == ("legs_hidden", "sensor:kinect_v2")
    (tmp_path / "scenario.json").write_text(json.dumps({"tags": "legs_hidden"}))
    with pytest.raises(EvaluationError, match=r"scenario.json: expected field 'tags' a list of non-empty strings, got 'legs_hidden'"):
        sequence_tags(tmp_path)
    (tmp_path / "scenario.json").write_text("{not json")
    with pytest.raises(EvaluationError, match="scenario.json: expected JSON"):
        sequence_tags(tmp_path)


def test_write_report_writes_the_summary_by_tag_and_the_worst_list(tmp_path):
    good = np.full((20, 15), 0.05)
    half = good.copy()
    half[10:] = 0.35  # run 1: 50 % under 20 cm, mean 20 cm
    results = {("walk", "ours"): [_result(good, run=0), _result(half, run=1)],
               ("lost", "ours"): [_result(np.full((20, 15), np.nan))]}
    (tmp_path / "seqs" / "walk").mkdir(parents=True)
    (tmp_path / "seqs" / "walk" / "scenario.json").write_text(json.dumps({"tags": ["legs_hidden"]}))
    tags = {"walk": sequence_tags(tmp_path / "seqs" / "walk"), "lost": ("legs_hidden", "two_people")}
    write_report(tmp_path / "r", results, tags=tags)
    by_tag = (tmp_path / "r" / "by_tag.md").read_text()
    assert "| OURS | all | 2 | 37.5 | 7.5 | 0.0 | 12.5 | 12.5 | 12.5 | 1 | 37.5 |" in by_tag  # walk: 75 % and 12.5 cm over runs
    assert "| OURS | two_people | 1 | 0.0 | 0.0 | 0.0 | — | — | — | 1 | 0.0 |" in by_tag
    worst = (tmp_path / "r" / "worst.md").read_text()
    assert worst.index("| OURS | 1 | lost | 0.0 | — |") < worst.index("| OURS | 2 | walk | 75.0 | 12.5 |")
    with open(tmp_path / "r" / "by_tag.csv") as fh:
        lines = list(csv.DictReader(fh))
    assert [(r["approach"], r["tag"], r["sequences"]) for r in lines] == [("OURS", "all", "2"), ("OURS", "legs_hidden", "2"),
                                                                         ("OURS", "two_people", "1")]
    page = (tmp_path / "r" / "report.html").read_text()
    assert "By situation" in page and "<td>legs_hidden, two_people</td>" in page
    write_report(tmp_path / "r", {("walk", "ours"): results["walk", "ours"]}, tags={})  # one untagged sequence: none
    assert not any((tmp_path / "r" / name).exists() for name in ("by_tag.md", "by_tag.csv", "worst.md"))
    assert "By situation" not in (tmp_path / "r" / "report.html").read_text()
