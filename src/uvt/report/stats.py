"""Methods, per-run success rows and their aggregation over seeds.

* A run's **method** is its target, its LAM (for targets that use one), its head, plus the config keys
  that tell the given runs apart (a swept ``target.decode_weight``, ``mvae.model.latent_dim``, a
  ``backbone`` choice, a ``variant``; see ``varying_keys``). Seeds, paths, threads, sweep bookkeeping
  and the evaluation settings never split methods (``DEFAULT_IGNORE``; ``--ignore`` adds keys). A key
  only splits runs that have it and whose target uses it, so an action baseline next to a gamma
  sweep is not labelled with a gamma, and a key that adds nothing to the ones already chosen (the
  ``variant`` of a Table III sweep, which is target + LAM) is not shown.
* **Per run**, at each evaluated step: success = (#full + 0.5 #half) / #trials per task and for the
  pooled suite row, with the run's 95 % Wilson interval (``uvt.eval.metrics.wilson_interval``).
  With perturbations, ``(all perturbed)`` pools every perturbed episode (all perturbations but
  ``none``) of a task.
* **Over seeds**: the mean of the runs' success rates and a Student-t 95 % interval,
  mean ± t_{0.975, n-1} · s / sqrt(n) (s: sample standard deviation), clipped to [0, 1]. With a
  single seed there is no spread to estimate: the run's Wilson interval over its trials is used and
  the cell is marked.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from typing import Any

from uvt.eval.metrics import NO_PERTURBATION, SUITE_ROW, wilson_interval
from uvt.report.runs import DEFAULT_IGNORE, NO_LAM, TARGET_ORDER, Issue, Run

PERTURBED_ALL = "(all perturbed)"
CI_T = "student_t"
CI_WILSON = "wilson_1_seed"
CORE = ("target", "lam", "head")


def flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict) or not d:
        return {prefix.rstrip("."): d} if prefix else {}
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _is_interp(v: Any) -> bool:
    return isinstance(v, str) and v.startswith("${") and v.endswith("}")


def _show(v: Any) -> str:
    """A config value as a label: ``1`` and ``1.0`` are the same number (a sweep's ``gamma=1`` vs a
    config's ``1.0``)."""
    if isinstance(v, str):
        return v
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return json.dumps(v, default=str)


def _ignored(key: str, ignore: tuple[str, ...]) -> bool:
    return any(key == p or key.startswith(p + ".") for p in ignore)


def _relevant(run: Run, key: str) -> bool:
    top = key.split(".", 1)[0]
    if top == "lam" and not run.uses_lam:
        return False
    if top == "mvae" and run.target != "uvt":
        return False
    return True


def varying_keys(runs: list[Run], ignore: tuple[str, ...] = DEFAULT_IGNORE) -> list[str]:
    """Config keys (dotted), beyond target/LAM/head, that tell the runs apart, in label order.

    Starting from the runs grouped by (target, LAM, head), each candidate key in turn is kept when it
    splits one of the current groups, comparing only the runs that have the key (a key a run does not
    have, e.g. the gamma of a non-UVT target or a key added to the config tree later, splits
    nothing); the groups are then refined by it. Candidates: ``variant.name`` first (a named bundle of
    choices says it in one word), then the other group choices (``backbone.name``), then plain keys;
    ignored keys, keys a run's target does not use (``lam.*`` for the action target, ``mvae.*`` for
    all but UVT) and interpolations (``policy.max_steps: ${benchmark.late_steps}``) are never
    candidates."""
    flat = [flatten(r.config) for r in runs]
    raw = [flatten(r.raw) for r in runs]
    named = {k for r in runs for k, v in (r.config or {}).items() if isinstance(v, dict) and "name" in v}

    def value(i: int, key: str) -> str | None:
        if key not in flat[i] or not _relevant(runs[i], key):
            return None
        return _show(flat[i][key])

    candidates = []
    for key in {k for f in flat for k in f}:
        if _ignored(key, ignore) or key in ("target.name", "head.name", "lam.name"):
            continue
        present = [i for i in range(len(runs)) if value(i, key) is not None]
        if not present or all(_is_interp(raw[i].get(key)) for i in present):
            continue   # unused, or derived from another key (which shows the variation itself)
        candidates.append(key)

    def priority(k: str) -> tuple:
        group_choice = k.count(".") == 1 and k.endswith(".name") and k.split(".", 1)[0] in named
        return (k != "variant.name", not group_choice, k)

    candidates.sort(key=priority)
    groups: list[list[int]] = list(_partition(range(len(runs)), lambda i: (runs[i].target, runs[i].lam,
                                                                           runs[i].head)))
    kept = []
    for key in candidates:
        if not any(len({value(i, key) for i in g} - {None}) > 1 for g in groups):
            continue
        kept.append(key)
        groups = [sub for g in groups for sub in _partition(g, lambda i: value(i, key))]
    return kept


def _partition(items, key) -> list[list[int]]:
    parts: dict = {}
    for i in items:
        parts.setdefault(key(i), []).append(i)
    return list(parts.values())


def extra_name(key: str) -> str:
    """The column name of a varying key: a group's option by the group's name (``backbone``)."""
    return key[: -len(".name")] if key.endswith(".name") and key.count(".") == 1 else key


def assign_methods(runs: list[Run], ignore: tuple[str, ...] = DEFAULT_IGNORE) -> list[str]:
    """Set ``run.label`` (target, lam, head and the extra varying keys) and ``run.method`` on the runs
    with a config; return the extra column names."""
    with_cfg = [r for r in runs if r.config is not None and r.not_policy_reason() is None]
    keys = varying_keys(with_cfg, ignore)
    names = [extra_name(k) for k in keys]
    for r in with_cfg:
        flat = flatten(r.config)
        label = {"target": r.target, "lam": r.lam, "head": r.head}
        for k, n in zip(keys, names):
            label[n] = _show(flat[k]) if k in flat and _relevant(r, k) else NO_LAM   # "-": not set / not used
        r.label = label
        r.method = method_name(label, names)
    return names


def method_name(label: dict[str, str], extras: list[str]) -> str:
    first = label["target"] + (f"+{label['lam']}" if label.get("lam", NO_LAM) != NO_LAM else "")
    parts = [first, label["head"]] + [f"{n}={label[n]}" for n in extras if label.get(n, NO_LAM) != NO_LAM]
    return " / ".join(parts)


def _num_or_str(v: str):
    try:
        return (0, float(v), "")
    except ValueError:
        return (1, 0.0, v)


def method_sort_key(label: dict[str, str], extras: list[str]):
    t = label["target"]
    order = TARGET_ORDER.index(t) if t in TARGET_ORDER else len(TARGET_ORDER)
    return (order, t, label["lam"] != NO_LAM, label["lam"], label["head"], *(_num_or_str(label[n]) for n in extras))


# -- per-run rows -----------------------------------------------------------------------------------
def _row(run: Run, step: int, pert: str, suite: str, task: str, trials: int, full: int, half: int) -> dict:
    x = full + 0.5 * half
    lo, hi = wilson_interval(x, trials)
    return {"method": run.method, **run.label, "seed": run.seed, "step": step, "perturbation": pert,
            "suite": suite, "task": task, "n_trials": trials, "full": full, "half": half,
            "success": x / trials, "ci_low": lo, "ci_high": hi, "run_dir": str(run.path)}


def run_rows(runs: list[Run]) -> tuple[list[dict], list[Issue]]:
    """Tidy rows (one per run, step, perturbation, suite, task; the suite's pooled row has task
    ``(suite)``), plus an issue for every (method, seed, step) reported by two runs (the first one by
    path is kept)."""
    rows: list[dict] = []
    issues: list[Issue] = []
    seen: dict[tuple, str] = {}
    for run in sorted(runs, key=lambda r: str(r.path)):
        if not run.method:
            continue
        for step, table in sorted(run.evals.items()):
            key = (run.method, run.seed, step)
            if key in seen:
                issues.append(Issue(str(run.path), f"duplicate: seed {run.seed} of {run.method} at step {step} is also "
                                                   f"reported by {seen[key]}; this run's results are not used",
                                    "duplicate"))
                continue
            seen[key] = str(run.path)
            pooled: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0, 0])
            for r in table:
                rows.append(_row(run, step, r["perturbation"], r["suite"], r["task"], r["trials"], r["full"],
                                 r["half"]))
                if r["perturbation"] != NO_PERTURBATION:
                    acc = pooled[(r["suite"], r["task"])]
                    acc[0] += r["trials"]
                    acc[1] += r["full"]
                    acc[2] += r["half"]
            for (suite, task), (n, full, half) in pooled.items():
                rows.append(_row(run, step, PERTURBED_ALL, suite, task, n, full, half))
    return rows, issues


# -- over seeds -------------------------------------------------------------------------------------
def student_t_interval(values: list[float], level: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high) of the two-sided Student-t interval for the mean of ``values`` (n >= 2)."""
    from scipy.stats import t

    n = len(values)
    if n < 2:
        raise ValueError(f"a Student-t interval needs at least 2 values, got {n}")
    mean = sum(values) / n
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = float(t.ppf(0.5 + level / 2, n - 1)) * sd / math.sqrt(n)
    return mean, mean - half, mean + half


def summarize(rows: list[dict], extras: list[str]) -> list[dict]:
    """One row per (method, perturbation, suite, task, step): the mean over seeds and its 95 % CI."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        groups[(r["method"], r["perturbation"], r["suite"], r["task"], r["step"])].append(r)
    out = []
    for (method, pert, suite, task, step), rs in groups.items():
        rs = sorted(rs, key=lambda r: (r["seed"] is None, r["seed"] if r["seed"] is not None else 0))
        vals = [r["success"] for r in rs]
        n = len(vals)
        if n >= 2:
            mean, lo, hi = student_t_interval(vals)
            sd = math.sqrt(sum((v - mean) ** 2 for v in vals) / (n - 1))
            ci = CI_T
        else:
            mean, lo, hi, sd, ci = vals[0], rs[0]["ci_low"], rs[0]["ci_high"], float("nan"), CI_WILSON
        first = rs[0]
        out.append({"method": method, **{k: first[k] for k in (*CORE, *extras)}, "perturbation": pert,
                    "suite": suite, "task": task, "step": step, "n_seeds": n,
                    "seeds": " ".join(str(r["seed"]) for r in rs), "mean": mean, "std": sd,
                    "ci_low": max(0.0, lo), "ci_high": min(1.0, hi), "ci": ci,
                    "n_trials": sum(r["n_trials"] for r in rs),
                    "per_seed": " ".join(f"{v:.6g}" for v in vals)})
    return out


def order_summary(summary: list[dict], labels: dict[str, dict], extras: list[str]) -> list[dict]:
    def key(r):
        return (method_sort_key(labels[r["method"]], extras), r["suite"], r["perturbation"] != NO_PERTURBATION,
                r["perturbation"], r["task"] == SUITE_ROW, r["task"], r["step"])

    return sorted(summary, key=key)
