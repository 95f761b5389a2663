"""Method against baseline, cell by cell: the difference with its whole-seed and Welch intervals, the
paired difference by (task, init state) where both sides ran the same init states, and the verdict
(``uvt.report.stats``; docs/report.md, "Comparisons")."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from uvt.report.runs import ReportError
from uvt.report.stats import Paired, difference, paired_difference
from uvt.report.table import CELL, counts, strata

COLUMNS = ["method", "baseline", *CELL, "mean", "base_mean", "seeds", "base_seeds", "episodes", "base_episodes",
           "delta", "low", "high", "t_low", "t_high", "paired", "p_improve", "verdict"]
INIT_STATE = ["perturbation", "task", "index", "seed"]    # an episode's init state in results_<step>_episodes.csv


def match_methods(labels: Mapping[str, Mapping], want: Mapping[str, str]) -> list[str]:
    """The methods whose label has every ``key: value`` of ``want`` (compared as strings)."""
    return [m for m, lab in labels.items() if all(str(lab.get(k)) == str(v) for k, v in want.items())]


def pairs(labels: Mapping[str, Mapping], baseline: Mapping, against: Sequence[Mapping],
          within: Sequence[str] = ("head",)) -> list[tuple[str, str]]:
    """(method, baseline) pairs; two baselines for one method is an error (name the baseline better)."""
    bases, out = match_methods(labels, baseline), []
    for want in against:
        for m in match_methods(labels, want):
            pair = [b for b in bases if m not in bases and all(labels[b].get(k) == labels[m].get(k) for k in within)]
            if len(pair) > 1:
                raise ReportError(f"compare: method {m!r} has {len(pair)} baselines matching {dict(baseline)} "
                                  f"with the same {list(within)}: {pair}; name the baseline more precisely")
            out += [(m, pair[0])] if pair and (m, pair[0]) not in out else []
    return out


def cell_difference(rows: pd.DataFrame, method: str, base: str, perturbation: str, suite: str, task: str,
                    step: int):
    """(Difference, episodes per seed of each side) of ``method - base`` in one cell."""
    a, b = (strata(rows[(rows["method"] == m) & (rows["step"] == step)], perturbation, suite, task)
            for m in (method, base))
    keys = sorted(set(zip(a["perturbation"], a["task"])) | set(zip(b["perturbation"], b["task"])))
    ca, cb = counts(a, keys), counts(b, keys)
    d = difference(ca, cb, key="|".join(map(str, (method, base, perturbation, suite, task, step))))
    d = dataclasses.replace(d, paired=paired(a, b, step, set(keys)))
    return d, tuple(round(c[..., 0].sum() / len(c)) for c in (ca, cb))


def _init_state_scores(cell_rows: pd.DataFrame, step: int, strata_keys: set) -> pd.Series | None:
    """Mean score over the side's seeds per init state, or None when a run has no episode table or the
    runs did not all run the same init states."""
    per_run = []
    for run in {r.path: r for r in cell_rows["run"]}.values():
        ep = run.episodes(step)
        if ep is None:
            return None
        ep = ep[[k in strata_keys for k in zip(ep["perturbation"], ep["task"])]]
        per_run.append(ep.set_index(INIT_STATE)["score"].sort_index())
    if not per_run or any(not r.index.equals(per_run[0].index) for r in per_run):
        return None
    return pd.concat(per_run, axis=1).mean(axis=1)


def paired(a: pd.DataFrame, b: pd.DataFrame, step: int, strata_keys: set) -> Paired | None:
    """The paired difference by (task, init state) when every run of both sides ran the same init states."""
    sa, sb = (_init_state_scores(r, step, strata_keys) for r in (a, b))
    if sa is None or sb is None or not sa.index.equals(sb.index) or sa.empty:
        return None
    return paired_difference(np.asarray(sa), np.asarray(sb))


def compare(summary: pd.DataFrame, rows: pd.DataFrame, labels: Mapping[str, Mapping], baseline: Mapping,
            against: Sequence[Mapping], within: Sequence[str] = ("head",), tasks: Sequence[str] | None = None,
            perturbations: Sequence[str] | None = None) -> pd.DataFrame:
    """One row per (method, baseline, cell); ``tasks`` / ``perturbations`` restrict the cells (None: all)."""
    cells = {(r.method, r.perturbation, r.suite, r.task, r.step): r for r in summary.itertuples()}
    out = []
    for m, b in pairs(labels, baseline, against, within):
        for (mm, *cell), row in cells.items():
            pert, _suite, task, _step = cell
            other = cells.get((b, *cell))
            if mm != m or other is None or (tasks is not None and task not in tasks) or \
                    (perturbations is not None and pert not in perturbations):
                continue
            d, (ea, eb) = cell_difference(rows, m, b, *cell)
            out.append([m, b, *cell, row.mean, other.mean, *d.seeds, ea, eb, d.delta, d.low, d.high, d.t_low,
                        d.t_high, d.paired, d.p_improve, d.verdict])
    return pd.DataFrame(out, columns=COLUMNS).sort_values(["method", "perturbation", "suite", "task", "step"],
                                                          kind="stable").reset_index(drop=True)
