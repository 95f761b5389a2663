"""Evaluation metrics: the paper's success formula (half successes count 0.5, only when not full),
Wilson intervals on known values, and the results outputs (table, summary keys, Markdown, CSV)."""

import csv

import pytest

from uvt.eval.metrics import SUITE_ROW, EpisodeRecord, EvalResults, episode_score, group_stats, wilson_interval


def rec(task="Lift", suite="single_arm", i=0, success=False, half=False, reason=None, pert="none", steps=10):
    reason = reason or ("success" if success else "timeout")
    return EpisodeRecord(task=task, suite=suite, index=i, seed=100 + i, success=success, half_success=half,
                         steps=steps, reason=reason, perturbation=pert)


@pytest.mark.parametrize("x,n,lo,hi", [
    (0, 10, 0.0, 0.2775),        # textbook values of the 95 % Wilson score interval
    (5, 10, 0.2366, 0.7634),
    (10, 10, 0.7225, 1.0),
    (1, 20, 0.0089, 0.2361),
])
def test_wilson_interval_known_values(x, n, lo, hi):
    got = wilson_interval(x, n)
    assert got == pytest.approx((lo, hi), abs=1e-4)


def test_wilson_interval_edge_cases():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(0, 100)[0] == 0.0 and wilson_interval(100, 100)[1] == 1.0   # exactly, not 3e-18 off
    lo, hi = wilson_interval(2.5, 10)      # fractional: the score with half successes
    assert lo < 0.25 < hi
    with pytest.raises(ValueError, match="successes <= n"):
        wilson_interval(11, 10)


def test_half_success_counts_half_only_when_not_full():
    assert episode_score(True, True) == 1.0
    assert episode_score(False, True) == 0.5
    assert episode_score(False, False) == 0.0
    # 2 full (one of them also half), 3 half only, 5 failures -> (2 + 0.5 * 3) / 10
    eps = ([rec(i=0, success=True, half=True), rec(i=1, success=True)]
           + [rec(i=2 + j, half=True) for j in range(3)] + [rec(i=5 + j) for j in range(5)])
    st = group_stats(eps)
    assert (st.trials, st.full, st.half) == (10, 2, 3)
    assert st.success == pytest.approx(0.35)
    assert (st.ci_low, st.ci_high) == pytest.approx(wilson_interval(3.5, 10))
    assert st.reasons == {"success": 2, "timeout": 8}


def test_failed_workers_count_as_failed_trials():
    eps = [rec(i=0, success=True), rec(i=1, reason="worker_crash"), rec(i=2, reason="worker_timeout"),
           rec(i=3, reason="dropped_object")]
    assert group_stats(eps).success == pytest.approx(0.25)


def test_unknown_reason_is_rejected():
    with pytest.raises(ValueError, match="not one of"):
        rec(reason="exploded")


def results() -> EvalResults:
    eps = [rec("Lift", i=0, success=True), rec("Lift", i=1, half=True),
           rec("Stack", i=0), rec("Stack", i=1, success=True),
           rec("Lift", i=0, pert="camera"), rec("Lift", i=1, pert="camera"),
           rec("Stack", i=0, pert="camera", success=True), rec("Stack", i=1, pert="camera")]
    return EvalResults(eps)


def test_table_rows_per_task_and_suite():
    rows = results().table()
    plain = [r for r in rows if r["perturbation"] == "none"]
    assert [r["task"] for r in plain] == ["Lift", "Stack", SUITE_ROW]
    assert [r["success"] for r in plain] == pytest.approx([0.75, 0.5, 0.625])
    assert plain[-1]["trials"] == 4 and plain[-1]["half"] == 1


def test_summary_keys():
    s = results().summary()
    assert s["eval/single_arm/Lift/success"] == pytest.approx(0.75)
    assert s["eval/single_arm/success"] == pytest.approx(0.625)
    assert s["eval/single_arm/success_ci_low"] < 0.625 < s["eval/single_arm/success_ci_high"]
    assert s["eval/camera/single_arm/Stack/success"] == pytest.approx(0.5)
    assert s["eval/camera/single_arm/success"] == pytest.approx(0.25)
    assert results().mean_success() == pytest.approx(0.625)
    assert results().mean_success("camera") == pytest.approx(0.25)


def test_perturbation_table_has_one_column_per_kind():
    pt = {(r["suite"], r["task"]): r for r in results().perturbation_table()}
    assert pt[("single_arm", "Lift")]["none"] == pytest.approx(0.75)
    assert pt[("single_arm", "Lift")]["camera"] == pytest.approx(0.0)
    assert pt[("single_arm", SUITE_ROW)]["camera"] == pytest.approx(0.25)
    md = results().to_markdown()
    assert "| suite | task | none | camera |" in md
    assert "| none | single_arm | Lift | 2 | 1 | 1 | 75.0 % |" in md


def test_csv_round_trip(tmp_path):
    res = results()
    paths = res.write(tmp_path, "results_7")
    assert paths["markdown"].read_text() == res.to_markdown()
    with open(paths["csv"]) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(res.table())
    assert float(rows[0]["success"]) == pytest.approx(res.table()[0]["success"])
    with open(paths["episodes"]) as f:
        eps = list(csv.DictReader(f))
    assert [e["reason"] for e in eps] == [e.reason for e in res.episodes]


@pytest.mark.parametrize("x,n", [(3, 7), (12, 20), (49, 50)])
def test_wilson_matches_scipy_for_binary_outcomes(x, n):
    from scipy.stats import binomtest

    ci = binomtest(x, n).proportion_ci(method="wilson")
    assert wilson_interval(x, n) == pytest.approx((ci.low, ci.high), abs=1e-12)
