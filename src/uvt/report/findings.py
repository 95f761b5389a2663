"""Plain statements from a report's summary: is a method above, below or level with its baseline?

A comparison pairs each method that matches ``against`` with the baseline method that matches
``baseline`` and agrees with it on the ``within`` label keys (by default the head: UVT on a flow
head is compared with the action baseline on a flow head). The verdict: **higher** / **lower** when
the two sides' 95 % intervals do not overlap, **overlap** otherwise. Each side's interval is the wider
hull of its Student-t CI over seeds and the Wilson interval of all its episodes pooled: with 2-3 seeds
the t-interval alone collapses to a point whenever the seeds happen to agree (three seeds at 0 %), and
would then "separate" from anything. A Welch t-test over the seeds' success rates is given next to it
when both sides have two seeds or more. Non-overlap of two 95 % intervals is the stricter criterion
(roughly p < 0.01 for equal widths), so "overlap" does not mean "same": it means these runs cannot tell.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from uvt.eval.metrics import wilson_interval
from uvt.report.runs import ReportError
from uvt.report.stats import CI_WILSON

HIGHER, LOWER, OVERLAP = "higher", "lower", "overlap"


@dataclass
class Comparison:
    method: str
    baseline: str
    suite: str
    task: str
    perturbation: str
    step: int
    a: dict          # the method's summary row (mean, ci_low, ci_high, n_seeds, per_seed, ...)
    b: dict          # the baseline's

    @property
    def diff(self) -> float:
        """Difference of the means, in success-rate units (0.1 = 10 points)."""
        return self.a["mean"] - self.b["mean"]

    @property
    def verdict(self) -> str:
        (alo, ahi), (blo, bhi) = verdict_interval(self.a), verdict_interval(self.b)
        if alo > bhi:
            return HIGHER
        if ahi < blo:
            return LOWER
        return OVERLAP

    @property
    def welch_p(self) -> float | None:
        """Two-sided Welch t-test p over the per-seed success rates (None below 2 seeds a side,
        NaN when both sides have zero variance and equal means)."""
        xa, xb = _per_seed(self.a), _per_seed(self.b)
        if len(xa) < 2 or len(xb) < 2:
            return None
        from scipy import stats

        if _var(xa) < 1e-12 and _var(xb) < 1e-12:      # seeds that agree up to float rounding
            return 1.0 if math.isclose(sum(xa) / len(xa), sum(xb) / len(xb)) else 0.0
        with warnings.catch_warnings():     # one side's seeds agree: scipy warns, the Welch p is still right
            warnings.filterwarnings("ignore", "Precision loss occurred", RuntimeWarning)
            return float(stats.ttest_ind(xa, xb, equal_var=False).pvalue)


def verdict_interval(row: Mapping) -> tuple[float, float]:
    """The hull of the cell's CI over seeds and the Wilson interval of its pooled episodes."""
    n = int(row.get("n_trials") or 0)
    wlo, whi = wilson_interval(min(float(n), max(0.0, row["mean"] * n)), n)
    return min(row["ci_low"], wlo), max(row["ci_high"], whi)


def _per_seed(row: Mapping) -> list[float]:
    return [float(v) for v in str(row.get("per_seed", "")).split()]


def _var(x: list[float]) -> float:
    m = sum(x) / len(x)
    return sum((v - m) ** 2 for v in x)


def match_methods(labels: Mapping[str, Mapping], want: Mapping[str, str]) -> list[str]:
    """The methods whose label has every ``key: value`` of ``want`` (values compared as strings)."""
    return [m for m, lab in labels.items() if all(str(lab.get(k)) == str(v) for k, v in want.items())]


def compare(summary: Sequence[dict], labels: Mapping[str, Mapping], baseline: Mapping[str, str],
            against: Sequence[Mapping[str, str]], within: Sequence[str] = ("head",),
            tasks: Sequence[str] | None = None, perturbations: Sequence[str] | None = None) -> list[Comparison]:
    """Every (method, baseline) pair, at every (perturbation, suite, task, step) cell both have.

    ``tasks``: the task column names to compare (None: all, the suite row included); same for
    ``perturbations``. A method that matches ``against`` but no baseline is skipped; two baselines
    for one method is an error (the spec must name the baseline more precisely)."""
    index = {(r["method"], r["perturbation"], r["suite"], r["task"], r["step"]): r for r in summary}
    bases = match_methods(labels, baseline)
    out: list[Comparison] = []
    for want in against:
        for m in match_methods(labels, want):
            if m in bases:
                continue
            pair = [b for b in bases if all(labels[b].get(k) == labels[m].get(k) for k in within)]
            if len(pair) > 1:
                raise ReportError(f"compare: method {m!r} has {len(pair)} baselines matching {dict(baseline)} "
                                  f"with the same {list(within)}: {pair}; name the baseline more precisely")
            if not pair:
                continue
            b = pair[0]
            for (mm, pert, suite, task, step), row in index.items():
                if mm != m or (tasks is not None and task not in tasks):
                    continue
                if perturbations is not None and pert not in perturbations:
                    continue
                other = index.get((b, pert, suite, task, step))
                if other is not None:
                    out.append(Comparison(m, b, suite, task, pert, step, row, other))
    out.sort(key=lambda c: (c.method, c.perturbation, c.suite, c.task, c.step))
    return out


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def _cell(row: Mapping) -> str:
    seeds = f"{row['n_seeds']} seed{'s' if row['n_seeds'] != 1 else ''}"
    kind = ", Wilson CI of one seed's trials" if row.get("ci") == CI_WILSON else ""
    lo, hi = verdict_interval(row)
    # the verdict reads the hull: say so where it is wider than the interval shown, or a reader sees
    # two separate t-intervals next to "intervals overlap"
    n = int(row.get("n_trials") or 0)
    judged = "" if (lo, hi) == (row["ci_low"], row["ci_high"]) else \
        f"; judged on [{_pct(lo)}, {_pct(hi)}], widened by the Wilson interval of its {n} pooled trials"
    return f"{_pct(row['mean'])} [{_pct(row['ci_low'])}, {_pct(row['ci_high'])}] ({seeds}{kind}{judged})"


def sentence(c: Comparison, names: Mapping[str, str] | None = None) -> str:
    """One Markdown bullet: ``**uvt higher** than action at 4000 steps (suite): ...``."""
    names = names or {}
    m, b = names.get(c.method, c.method), names.get(c.baseline, c.baseline)
    where = "the suite" if c.task == "(suite)" else c.task
    pert = "" if c.perturbation == "none" else f", {c.perturbation}"
    points = f"{round(100 * c.diff, 1) + 0.0:+.1f} points"      # + 0.0: no "-0.0"
    if c.verdict == OVERLAP:
        head = f"{m} vs {b}: **intervals overlap**"
    else:
        head = f"**{m} {c.verdict}** than {b}"
    p = c.welch_p
    ptxt = "" if p is None else f"; Welch t-test over seeds p = {p:.2g}"
    return (f"{head} ({where}{pert}, @ {c.step} steps): {_cell(c.a)} vs {_cell(c.b)}, {points}{ptxt}.")


def tally(comps: Sequence[Comparison]) -> dict[str, int]:
    out = {HIGHER: 0, LOWER: 0, OVERLAP: 0}
    for c in comps:
        out[c.verdict] += 1
    return out
