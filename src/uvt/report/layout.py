"""The paper's table layouts (Table III: suite success per budget; Table I: per task and suite; success by
perturbation) from the summary over seeds: the cells of their Markdown tables and their wide CSV."""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from uvt.eval.metrics import SUITE_ROW
from uvt.report.methods import CORE, seed_key
from uvt.report.runs import NO_LAM
from uvt.report.table import CI_WILSON

HEADERS = {"target": "target", "lam": "LAM", "head": "head"}
WILSON_MARK = "†"


def pct(x: float) -> str:
    return f"{100 * x:.1f}"


def cell_text(c, n_row: int) -> str:
    """``mean [low, high]`` in %, ``†``: one seed (Wilson), ``(n=k)``: k of the row's seeds, ``—``: none."""
    if c is None:
        return "—"
    return (f"{pct(c.mean)} [{pct(c.ci_low)}, {pct(c.ci_high)}]" + (WILSON_MARK if c.ci == CI_WILSON else "")
            + (f" (n={c.n_seeds})" if c.n_seeds < n_row else ""))


def wide(summary: pd.DataFrame, perturbation: str, suite: str, columns: Sequence[tuple]) -> list[tuple]:
    """(method, seeds, {column: summary row}) for every method with a value in the table. A column is
    (perturbation, task, step); ``perturbation`` None: the table's own."""
    cells: dict[str, dict] = {}
    want = {(p or perturbation, t, s): (p, t, s) for p, t, s in columns}
    for r in summary[summary["suite"] == suite].itertuples():
        col = want.get((r.perturbation, r.task, r.step))
        if col is not None:
            cells.setdefault(r.method, {})[col] = r
    return [(m, sorted({sd for c in cs.values() for sd in c.seeds}, key=seed_key), cs) for m, cs in cells.items()]


def short_names(tasks: Sequence[str]) -> dict[str, str]:
    """Task names without the words they all share at the start and at the end, when what is left
    still tells them apart (LIBERO's ``pick_up_the_black_bowl_<where>_and_place_it_on_the_plate`` ->
    ``…<where>…``); names with nothing in common are kept as they are."""
    words = {t: t.split("_") for t in dict.fromkeys(tasks)}
    if len(words) < 2:
        return {t: t for t in words}
    ws = list(words.values())
    pre = 0
    while all(len(w) > pre + 1 for w in ws) and len({w[pre] for w in ws}) == 1:
        pre += 1
    suf = 0
    while all(len(w) > pre + suf + 1 for w in ws) and len({w[-1 - suf] for w in ws}) == 1:
        suf += 1
    if pre == suf == 0:
        return {t: t for t in words}
    short = {t: ("…" if pre else "") + " ".join(w[pre:len(w) - suf]) + ("…" if suf else "") for t, w in words.items()}
    return short if len(set(short.values())) == len(short) else {t: t for t in words}


def column_name(p, t, s, n_tasks: int, names: dict[str, str] | None = None) -> str:
    if p is not None:
        return f"{p} @ {s}"
    t = "suite" if t == SUITE_ROW else (names or {}).get(t, t)
    return f"{t} @ {s}" if n_tasks > 1 else f"@ {s} steps"


def table_markdown(rows: list[tuple], labels: dict, extras: list[str], columns: Sequence[tuple],
                   label_cols: Sequence[str] = CORE) -> tuple[list[str], list[list[str]], list[bool]]:
    """(header, body, right-aligned) of a paper-layout table, for :func:`uvt.report.render.table`."""
    n_tasks = len({t for _p, t, _s in columns})
    names = short_names([t for _p, t, _s in columns if t != SUITE_ROW])   # the CSV keeps the full names
    header = [HEADERS.get(k, k) for k in label_cols] + list(extras) + ["seeds"] + \
        [column_name(p, t, s, n_tasks, names) for p, t, s in columns]
    body = [[labels[m][k] for k in label_cols] + [labels[m].get(e, NO_LAM) for e in extras]
            + [" ".join(map(str, seeds))] + [cell_text(cs.get(c), len(seeds)) for c in columns]
            for m, seeds, cs in rows]
    return header, body, [False] * (len(label_cols) + len(extras) + 1) + [True] * len(columns)


def table_csv(rows: list[tuple], labels: dict, extras: list[str], columns: Sequence[tuple], table: str,
              suite: str, perturbation: str) -> list[dict]:
    """The wide CSV layout: per cell ``<task>@<step> mean / ci_low / ci_high / n_seeds / ci``."""
    out = []
    for m, seeds, cs in rows:
        d = {"table": table, "suite": suite, "perturbation": perturbation, "method": m,
             **{k: labels[m].get(k, NO_LAM) for k in (*CORE, *extras)}, "seeds": " ".join(map(str, seeds))}
        for (_p, t, s), c in ((col, cs[col]) for col in columns if col in cs):
            d.update({f"{t}@{s} {k}": getattr(c, k) for k in ("mean", "ci_low", "ci_high", "n_seeds", "ci")})
        out.append(d)
    return out
