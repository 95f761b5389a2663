"""How each method's episodes end (success, timeout, dropped_object, a crashed worker, ...), pooled over its
seeds: the suite rows' ``reasons`` of ``eval/results_<step>.csv``, unperturbed. Where success is low this
says what fails instead: a policy that never gets going (timeouts) or one that grasps and drops."""

from __future__ import annotations

from collections import Counter

import pandas as pd

from uvt.eval.metrics import NO_PERTURBATION, REASONS, SUITE_ROW

COLUMNS = ["method", "suite", "step", "seeds", "episodes", "reason", "count", "share"]


def outcomes(rows: pd.DataFrame, methods: list[str]) -> pd.DataFrame:
    """One row per method x suite x step x reason seen, from the report's tidy rows (``run_rows``: duplicates
    already dropped); tables written before reasons were kept add none."""
    suite_rows = rows[(rows["task"] == SUITE_ROW) & (rows["perturbation"] == NO_PERTURBATION)
                      & rows["reasons"].map(bool)]
    order = {m: i for i, m in enumerate(methods)}
    out = []
    for (m, suite, step), g in sorted(suite_rows.groupby(["method", "suite", "step"]),
                                      key=lambda kv: (kv[0][1], order.get(kv[0][0], len(order)), kv[0][2])):
        counts = sum((Counter(r) for r in g["reasons"]), Counter())
        n = sum(counts.values())
        out += [{"method": m, "suite": suite, "step": step, "seeds": g["seed"].nunique(), "episodes": n,
                 "reason": k, "count": c, "share": c / n} for k, c in counts.items()]
    return pd.DataFrame(out, columns=COLUMNS)


def outcome_table(df: pd.DataFrame, suite: str) -> tuple[list[str], list[list[str]], list[bool]]:
    """Wide: a row per method and step, a column per reason (% of the episodes), REASONS order."""
    d = df[df["suite"] == suite]
    seen = set(d["reason"])
    reasons = [r for r in REASONS if r in seen] + sorted(seen - set(REASONS))
    wide = d.pivot_table(index=["method", "step", "seeds", "episodes"], columns="reason", values="share",
                         aggfunc="first", fill_value=0.0, sort=False)[reasons]
    body = [[*map(str, key), *(f"{100 * v:.1f}" for v in row)] for key, row in zip(wide.index, wide.to_numpy())]
    return (["method", "step", "seeds", "episodes", *(f"{r} %" for r in reasons)], body,
            [False, True, True, True, *([True] * len(reasons))])
