"""What the results page says about the policy a job just trained: printed after the main job's own
numbers, so a single 4000-step run is read beside the seeded comparisons. Read from the page's
comparison tables (docs/results/<section>/comparisons.csv, written by ``python -m uvt.report.results``);
nothing is printed where the checkout has no such table."""

from __future__ import annotations

import csv
from pathlib import Path

# (head, target) -> the results sections that compare that pair with its action baseline, and what each holds
SECTIONS = {("flow_matching", "uvt"): (("flow_screen", "the main job's tasks"), ("libero_heads", "LIBERO-Spatial"))}
RESULTS = Path(__file__).resolve().parents[3] / "docs" / "results"


def evidence_lines(head: str, target: str, results_dir: Path = RESULTS) -> list[str]:
    """One line per suite-level comparison of ``target`` vs action for this head, from the page's tables."""
    lines = []
    for section, what in SECTIONS.get((head, target), ()):
        f = results_dir / section / "comparisons.csv"
        if not f.is_file():
            continue
        with f.open(newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if r["task"] == "(suite)" and r["baseline"].startswith("action")
                    and r["method"].split(" / ")[0].split("+")[0] == target and r.get("perturbation", "none") == "none"
                    and _default_variant(r["method"], target)]
        for r in rows:
            d = 100 * float(r["delta"])
            interval = (f" [{100 * float(r['low']):+.1f}, {100 * float(r['high']):+.1f}]"
                        if r.get("low") and r.get("high") else "")     # too few seeds for an interval: none
            lines.append(f"{target} vs action, {head} head, {what} ({r['suite']} @ {r['step']}, {r['seeds']} vs "
                         f"{r['base_seeds']} seeds): {d:+.1f} points{interval}, {r['verdict']} "
                         f"(docs/results.md, section {section})")
    return lines


def _default_variant(method: str, target: str) -> bool:
    """A screen's changed variants (``.../ variant=uvt_flow_std``) are not what the main job runs."""
    variants = [p.split("=", 1)[1] for p in method.split(" / ") if p.startswith("variant=")]
    return not variants or variants == [target]
