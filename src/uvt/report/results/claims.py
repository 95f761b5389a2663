"""The claims table that opens the page: per claim of the paper (``claims:`` in the spec), the paper's number
(quoted in the spec, with its source), ours with its interval, the verdict, seeds x episodes and the section.

A ``report`` claim names its section, ``method`` and ``baseline`` (label filters, each matching one method
there), and its cell: ``budget`` (early = the first evaluated step, late = the last, or a step), ``task``
(default the suite), ``perturbation`` (default none), ``suite`` (where the section has several). An
``analysis`` claim names ``measure: clustering`` (u_t vs a_t, ``label`` default task) or ``smoothness``
(the jerk of ``method`` vs ``baseline`` groups, default the section's smoothness_compare).
"""

from __future__ import annotations

import numpy as np

from uvt.eval.metrics import NO_PERTURBATION, SUITE_ROW
from uvt.report.compare import cell_difference, match_methods
from uvt.report.layout import markdown
from uvt.report.results.analysis import MEASURES, AnalysisSection, fmt, smooth_verdict
from uvt.report.results.sections import Page, ReportSection, cell_name, interval, points
from uvt.report.runs import ReportError
from uvt.report.stats import HIGHER, LOWER, UNRESOLVED, ruled_out, seed_difference

HEADER = ["claim", "paper", "ours: Δ [95 % CI]", "verdict", "seeds × episodes", "section"]


def show_filter(want: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in want.items())


def _one(labels: dict, want: dict, what: str, where: str) -> str | None:
    """The one method of the section that ``want`` names; None when none has run yet (the row says so)."""
    found = match_methods(labels, want)
    if not found:
        return None
    if len(found) != 1:
        raise ReportError(f"{where}: {what} {want} matches {len(found)} methods of the section ({', '.join(labels)}); "
                          "name it more precisely")
    return found[0]


def _report_claim(c: dict, s: ReportSection, where: str, margin: float | None = None) -> list[str]:
    rep = s.report
    if rep is None or rep.summary.empty:
        return ["not run yet", "—", "—"]
    m, b = _one(rep.labels, c["method"], "method", where), _one(rep.labels, c["baseline"], "baseline", where)
    if m is None or b is None:
        side, want = ("method", c["method"]) if m is None else ("baseline", c["baseline"])
        return [f"not run yet (no run of the section is the {side} {show_filter(want)})", "—", "—"]
    suites = list(rep.layout)
    suite = c.get("suite") or (suites[0] if len(suites) == 1 else None)
    if suite not in rep.layout:
        raise ReportError(f"{where}: name the suite ('suite': one of {suites})")
    steps, budget = rep.layout[suite][1], c.get("budget", "early")
    step = steps[0] if budget == "early" else steps[-1] if budget == "late" else int(budget)
    cell = (c.get("perturbation", NO_PERTURBATION), suite, c.get("task", SUITE_ROW), step)
    summ = rep.summary.set_index(["method", "perturbation", "suite", "task", "step"])["mean"]
    if (m, *cell) not in summ.index or (b, *cell) not in summ.index:
        return [f"not evaluated yet ({cell_name(cell[0], cell[2], step)})", "—", "—"]
    d, (ea, eb) = cell_difference(rep.rows, m, b, *cell)
    return [f"{points(d.delta)} {interval(d.low, d.high)} points ({100 * summ[(m, *cell)]:.1f} vs "
            f"{100 * summ[(b, *cell)]:.1f}, {cell_name(cell[0], cell[2], step)})",
            ruled_out(d.verdict, d.low, d.high, margin),
            f"{d.seeds[0]} × {ea} vs {d.seeds[1]} × {eb}"]


def _clustering_claim(c: dict, s: AnalysisSection) -> list[str]:
    rows = [(mu, ma) for _n, lab, mu, ma in s.clustering() if lab == c.get("label", "task")]
    if not rows:
        return ["not run yet", "—", "—"]
    diffs = {k: [mu[k] - ma[k] for mu, ma in rows] for k in MEASURES}
    ours = "; ".join(f"{k.replace('knn_accuracy', 'k-NN accuracy')} {np.mean(diffs[k]):+.3f} "
                     f"({fmt(np.mean([u[k] for u, _a in rows]))} vs {fmt(np.mean([a[k] for _u, a in rows]))})"
                     for k in MEASURES)
    if len(rows) < 2:     # u_t is one MVAE's: its seed-to-seed spread is unknown
        verdict = f"{UNRESOLVED} (1 MVAE)"
    else:
        v = {seed_difference(diffs[k], [0.0] * len(rows), f"cluster|{k}").verdict for k in MEASURES}
        verdict = v.pop() if len(v) == 1 else UNRESOLVED
    return [f"{ours}; chance {fmt(rows[0][0].get('knn_chance'))}", verdict,
            f"{len(rows)} MVAE × {rows[0][0].get('n', '?')} points"]


def _smoothness_claim(c: dict, s: AnalysisSection) -> list[str]:
    spec = s.spec.get("smoothness_compare") or {}
    g, b = c.get("method") or (spec.get("against") or [None])[0], c.get("baseline") or spec.get("baseline")
    if g not in s.jerk or b not in s.jerk:
        return ["not run yet", "—", "—"]
    d = seed_difference(s.jerk[g], s.jerk[b], f"jerk|{g}|{b}")      # the key of AnalysisSection.groups
    traj = next((m.get("trajectories", "?") for _n, data in s.smoothness for k, m in data.get("table", {}).items()
                 if not k.startswith("demo")), "?")
    mg, mb = np.mean(s.jerk[g]), np.mean(s.jerk[b])
    return [f"{d.delta:+.3f} [{d.low:+.3f}, {d.high:+.3f}] normalised jerk ({mg:.3f} vs {mb:.3f}, ratio {mg / mb:.2f})",
            smooth_verdict(d).strip("*"), f"{len(s.jerk[g])} × {traj} vs {len(s.jerk[b])} × {traj} trajectories"]


def claims_table(claims: list[dict], sections: dict, titles: dict, page: Page, spec_path) -> str:
    body = []
    for i, c in enumerate(claims):
        where, s = f"{spec_path}: claims[{i}]", sections[c["section"]]
        if isinstance(s, ReportSection):
            ours = _report_claim(c, s, where, page.margin)
        else:
            ours = (_clustering_claim if c["measure"] == "clustering" else _smoothness_claim)(c, s)
        if ours[1] in (HIGHER, LOWER, "smoother", "rougher"):
            ours[1] = f"**{ours[1]}**"
        body.append([c["claim"], c["paper"], *ours, page.link(titles[c["section"]])])
    return markdown(HEADER, body)
