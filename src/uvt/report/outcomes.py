"""How each method's episodes end (success, timeout, dropped_object, a crashed worker, ...), pooled over its
seeds: the suite rows' ``reasons`` of ``eval/results_<step>.csv``, unperturbed. Where success is low this
says what fails instead: a policy that never gets going (timeouts) or one that grasps and drops."""

from __future__ import annotations

import pandas as pd

from uvt.eval.metrics import NO_PERTURBATION, REASONS, SUITE_ROW
from uvt.report.runs import Run

COLUMNS = ["method", "suite", "step", "seeds", "episodes", "reason", "count", "share"]


def outcomes(used: list[Run], methods: list[str]) -> pd.DataFrame:
    """One row per method x suite x step x reason seen (tables written before reasons were kept add none)."""
    acc: dict[tuple, dict] = {}
    seen: set[tuple] = set()
    for run in sorted(used, key=lambda r: str(r.path)):     # a duplicate seed: the first by path, as run_rows
        for step, table in run.evals.items():
            if (run.method, run.seed, step) in seen:
                continue
            seen.add((run.method, run.seed, step))
            for r in table:
                if r["task"] != SUITE_ROW or r["perturbation"] != NO_PERTURBATION or not r.get("reasons"):
                    continue
                a = acc.setdefault((run.method, r["suite"], step), {"seeds": set(), "reasons": {}})
                a["seeds"].add(run.seed)
                for k, v in r["reasons"].items():
                    a["reasons"][k] = a["reasons"].get(k, 0) + v
    order = {m: i for i, m in enumerate(methods)}
    rows = []
    for (m, suite, step), a in sorted(acc.items(), key=lambda kv: (kv[0][1], order.get(kv[0][0], len(order)),
                                                                     kv[0][2])):
        n = sum(a["reasons"].values())
        rows += [{"method": m, "suite": suite, "step": step, "seeds": len(a["seeds"]), "episodes": n,
                  "reason": k, "count": c, "share": c / n} for k, c in a["reasons"].items()]
    return pd.DataFrame(rows, columns=COLUMNS)


def outcome_table(df: pd.DataFrame, suite: str) -> tuple[list[str], list[list[str]], list[bool]]:
    """Wide: a row per method and step, a column per reason (% of the episodes), REASONS order."""
    d = df[df["suite"] == suite]
    seen = set(d["reason"])
    reasons = [r for r in REASONS if r in seen] + sorted(seen - set(REASONS))
    body = []
    for (m, step), g in d.groupby(["method", "step"], sort=False):
        share = dict(zip(g["reason"], g["share"]))
        body.append([m, str(step), str(g["seeds"].iloc[0]), str(g["episodes"].iloc[0]),
                     *(f"{100 * share[r]:.1f}" if r in share else "0.0" for r in reasons)])
    return (["method", "step", "seeds", "episodes", *(f"{r} %" for r in reasons)], body,
            [False, True, True, True, *([True] * len(reasons))])
