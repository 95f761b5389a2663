"""The main job's printout quotes the page's comparisons of its head and target with the action baseline."""

import csv

from uvt.pipeline.evidence import RESULTS, evidence_lines

FIELDS = ["method", "baseline", "perturbation", "suite", "task", "step", "seeds", "base_seeds", "delta", "low", "high",
          "verdict"]


def _write(path, rows):
    path.parent.mkdir(parents=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, FIELDS)
        w.writeheader()
        w.writerows(rows)


def test_suite_rows_of_the_target_against_action_are_quoted(tmp_path):
    base = {"baseline": "action / flow_matching", "perturbation": "none", "suite": "single_arm", "step": "2000",
            "seeds": "2", "base_seeds": "2", "delta": "0.05", "low": "-0.1", "high": "0.2", "verdict": "not resolved"}
    _write(tmp_path / "flow_screen" / "comparisons.csv", [
        {**base, "method": "uvt+univla_like / flow_matching", "task": "(suite)"},
        {**base, "method": "uvt+univla_like / flow_matching", "task": "Lift"},             # a task row: not quoted
        {**base, "method": "two_head+univla_like / flow_matching", "task": "(suite)"},     # another method
        {**base, "method": "uvt+univla_like / flow_matching", "task": "(suite)", "perturbation": "camera"},
        # a screen's changed variant is not the main job; its default variant is, even without an interval
        {**base, "method": "uvt+univla_like / flow_matching / variant=uvt_flow_std", "task": "(suite)"},
        {**base, "method": "uvt+univla_like / flow_matching / variant=uvt", "task": "(suite)", "step": "4000",
         "low": "", "high": "", "verdict": "not resolved (2 vs 2 seeds)"}])
    lines = evidence_lines("flow_matching", "uvt", tmp_path)
    assert lines == ["uvt vs action, flow_matching head, the main job's tasks (single_arm @ 2000, 2 vs 2 seeds): "
                     "+5.0 points [-10.0, +20.0], not resolved (docs/results.md, section flow_screen)",
                     "uvt vs action, flow_matching head, the main job's tasks (single_arm @ 4000, 2 vs 2 seeds): "
                     "+5.0 points, not resolved (2 vs 2 seeds) (docs/results.md, section flow_screen)"]
    assert evidence_lines("regression", "uvt", tmp_path) == []
    assert evidence_lines("flow_matching", "uvt", tmp_path / "none") == []


def test_the_committed_page_has_the_flow_head_comparison():
    lines = evidence_lines("flow_matching", "uvt", RESULTS)
    assert any("LIBERO-Spatial" in line and "libero_heads" in line for line in lines)
