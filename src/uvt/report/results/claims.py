"""The claims table that opens the page: per claim of the paper (``claims:`` in the spec, ``spec.Claim``) the
paper's number, ours with its interval, the verdict, seeds x episodes and the section (docs/report.md)."""

from __future__ import annotations

import re

import numpy as np

from uvt.eval.metrics import NO_PERTURBATION, SUITE_ROW
from uvt.report.compare import cell_difference, match_methods
from uvt.report.render import render
from uvt.report.results.analysis import MEASURES, AnalysisSection, smooth_verdict
from uvt.report.results.sections import Page, ReportSection, cell_name, interval, points
from uvt.report.runs import ReportError
from uvt.report.stats import HIGHER, LOWER, UNRESOLVED, ruled_out, run_test

HEADER = ["claim", "paper", "ours: Δ [whole-seed CI]", "Welch t-CI", "verdict", "baseline: regime", "cell",
          "seeds × episodes", "§"]
FLOOR, CEILING = 0.10, 0.90          # the baseline's success below / above which a difference means less
FLOOR_SHORT = "off floor sooner?"        # what a floor row answers, in its cell


def regime(rate: float) -> str:
    return "floor" if rate < FLOOR else "ceiling" if rate > CEILING else "band"


def trained_of_evaluated(rep) -> tuple[list[str], list[str]] | None:
    """(evaluated tasks, trained tasks) where a section's runs evaluate fewer tasks than they train on."""
    for run in rep.used:
        ev, trained = run.eval_tasks(), run.get("data.tasks")
        if ev and not trained:
            from uvt.sim.tasks import get_suite

            try:
                trained = [t.name for t in get_suite(str(run.get("data.suite")))]
            except (KeyError, ImportError):
                return None
        if ev and trained and set(ev) < set(trained):
            return list(ev), list(trained)
    return None


def paper_delta(paper: str) -> float | None:
    """The paper's difference where its quote gives one in brackets, e.g. "95.0 vs 78.8 (+16.2), ..."."""
    m = re.search(r"\(([+-]\d+(?:\.\d+)?)\)", paper)
    return float(m.group(1)) if m else None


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


def _report_claim(c: dict, s: ReportSection, where: str, margin: float | None = None,
                  exploratory: bool = False) -> dict:
    """The row's cells of a report claim (``ours``, ``welch``, ``verdict``, ``regime``, ``cell``, ``n``),
    from the design's runs, or every run when ``exploratory``."""
    rep = s.report
    if rep is None or rep.summary.empty:
        return {"ours": "not run yet"}
    m, b = _one(rep.labels, c["method"], "method", where), _one(rep.labels, c["baseline"], "baseline", where)
    if m is None or b is None:
        side, want = ("method", c["method"]) if m is None else ("baseline", c["baseline"])
        return {"ours": f"not run yet (no run of the section is the {side} {show_filter(want)})"}
    suites = list(rep.layout)
    suite = c["suite"] or (suites[0] if len(suites) == 1 else None)
    if suite not in rep.layout:
        raise ReportError(f"{where}: name the suite ('suite': one of {suites})")
    rows, summary = s.cells(exploratory)
    steps, budget = sorted(set(rows["step"])), c["budget"]
    step = steps[0] if budget == "early" else steps[-1] if budget == "late" else int(budget)
    cell = (c["perturbation"], suite, c["task"], step)
    summ = summary.set_index(["method", "perturbation", "suite", "task", "step"])["mean"]
    if (m, *cell) not in summ.index or (b, *cell) not in summ.index:
        return {"ours": f"not evaluated yet ({cell_name(cell[0], cell[2], step)})"}
    d, (ea, eb) = cell_difference(rows, m, b, *cell)
    base = summ[(b, *cell)]
    earlier = [summ[(b, *cell[:3], st)] for st in steps if st < step and (b, *cell[:3], st) in summ.index]
    late = bool(earlier) and regime(base) != "floor" and base <= earlier[-1]    # the baseline stopped rising
    sub = trained_of_evaluated(rep)
    where_ = ("suite" if cell[2] == SUITE_ROW else cell[2]) + (f" of {len(sub[0])} / {len(sub[1])} tasks" if sub
                                                               else "")
    verdict = ruled_out(d.verdict, d.low, d.high, margin)
    iv = interval(d.low, d.high)
    ours = f"{points(d.delta)}{'' if iv == '—' else ' ' + iv} ({100 * summ[(m, *cell)]:.1f} vs {100 * base:.1f})"
    return {"ours": ours,
            "welch": interval(d.t_low, d.t_high), "verdict": verdict,
            "regime": f"{100 * base:.1f} % {regime(base)}",
            "cell": f"{where_}{'' if cell[0] == NO_PERTURBATION else ', ' + cell[0]} @ {step}"
                    + (" (late)" if late else ""),
            "n": f"{d.seeds[0]} × {ea} vs {d.seeds[1]} × {eb}", "floor": regime(base) == "floor", "tasks": sub,
            "diff": d, "regime_name": regime(base)}


def _clustering_claim(c: dict, s: AnalysisSection) -> dict:
    rows = [(mu, ma) for _n, lab, mu, ma in s.clustering() if lab == c["label"]]
    if not rows:
        return {"ours": "not run yet"}
    diffs = {k: [mu[k] - ma[k] for mu, ma in rows] for k in MEASURES}
    ours = "; ".join(f"{k.replace('knn_accuracy', 'k-NN acc.')} {np.mean(diffs[k]):+.3f}" for k in MEASURES)
    if len(rows) < 2:     # u_t is one MVAE's: its seed-to-seed spread is unknown
        verdict = f"{UNRESOLVED} (1 MVAE)"
    else:
        v = {run_test([mu[k] for mu, _a in rows], [ma[k] for _u, ma in rows]).verdict for k in MEASURES}
        verdict = v.pop() if len(v) == 1 else UNRESOLVED
    return {"ours": ours, "verdict": verdict, "n": f"{len(rows)} MVAE × {rows[0][0].get('n', '?')} points"}


def _smoothness_claim(c: dict, s: AnalysisSection) -> dict:
    spec = s.spec.get("smoothness_compare") or {}
    g, b = c.get("method") or (spec.get("against") or [None])[0], c.get("baseline") or spec.get("baseline")
    if g not in s.jerk or b not in s.jerk:
        return {"ours": "not run yet"}
    d = run_test(s.jerk[g], s.jerk[b])
    mg, mb = np.mean(s.jerk[g]), np.mean(s.jerk[b])
    return {"ours": f"jerk {d.delta:+.3f} (× {mg / mb:.2f})",
            "verdict": smooth_verdict(d).strip("*"), "n": f"{len(s.jerk[g])} vs {len(s.jerk[b])} runs"}


def _row(c: dict, ours: dict, page: Page, titles: dict, paper: bool = True) -> list[str]:
    v = ours.get("verdict", "—")
    return [c["claim"], *([c["paper"]] if paper else []), ours["ours"], ours.get("welch", "—"),
            f"**{v}**" if v in (HIGHER, LOWER, "smoother", "rougher") else v,
            ours.get("regime", "—") + (f": {FLOOR_SHORT}" if ours.get("floor") else ""),
            ours.get("cell", "—"), ours.get("n", "—"), page.ref(c["section"], titles[c["section"]])]


def claims_table(claims: list[dict], sections: dict, titles: dict, page: Page, spec_path) -> list[str]:
    """The claims table (the design's runs), the notes its rows need, and the exploratory table (every run,
    where a section has runs beyond its declared design)."""
    body, explore, subsets, beyond, page.forest = [], [], {}, {}, []
    for i, c in enumerate(claims):
        where, s = f"{spec_path}: claims[{i}]", sections[c["section"]]
        if isinstance(s, ReportSection):
            ours = _report_claim(c, s, where, page.margin)
            if ours.get("tasks"):
                subsets.setdefault(tuple(map(tuple, ours["tasks"])), []).append(c["section"])
            if s.beyond:
                beyond[c["section"]] = s.beyond
                explore.append(_row(c, _report_claim(c, s, where, page.margin, exploratory=True), page, titles,
                                    paper=False))
        else:
            ours = (_clustering_claim if c["measure"] == "clustering" else _smoothness_claim)(c, s)
        body.append(_row(c, ours, page, titles))
        if ours.get("diff") is not None:
            page.forest.append((f"{c['claim']} [{c['section']}]", ours["diff"], ours["regime_name"],
                                paper_delta(c["paper"])))
    return render("claims.md.j2", header=HEADER, body=body, explore=explore, subsets=subsets, beyond=beyond,
                  page=page, floor=FLOOR, ceiling=CEILING, ref=lambda x: page.ref(x, titles[x])).split("\n")
