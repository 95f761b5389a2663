"""A run's method: target, LAM (for targets that use one), head, plus the config keys that tell the given
runs apart (a swept ``target.decode_weight``, a ``backbone`` choice, a ``variant``); docs/report.md, "Methods".
"""

from __future__ import annotations

import json
from typing import Any

from uvt.report.runs import DEFAULT_IGNORE, NO_LAM, TARGET_ORDER, Run

CORE = ("target", "lam", "head")


def flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict) or not d:
        return {prefix.rstrip("."): d} if prefix else {}
    out: dict[str, Any] = {}
    for k, v in d.items():
        out.update(flatten(v, f"{prefix}{k}.") if isinstance(v, dict) and v else {f"{prefix}{k}": v})
    return out


def show(v: Any) -> str:
    """A config value as a label: ``1`` and ``1.0`` are the same number."""
    if isinstance(v, str):
        return v
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return json.dumps(v, default=str)


def _interpolated(v: Any) -> bool:
    return isinstance(v, str) and v.startswith("${") and v.endswith("}")


def _relevant(run: Run, key: str) -> bool:
    top = key.split(".", 1)[0]
    return not (top == "lam" and not run.uses_lam) and not (top == "mvae" and run.target != "uvt")


def _partition(items, key) -> list[list[int]]:
    parts: dict = {}
    for i in items:
        parts.setdefault(key(i), []).append(i)
    return list(parts.values())


def varying_keys(runs: list[Run], ignore: tuple[str, ...] = DEFAULT_IGNORE) -> list[str]:
    """Dotted config keys beyond target/LAM/head that tell the runs apart, in label order.

    From the runs grouped by (target, LAM, head), each candidate is kept when it splits a current group
    (comparing only the runs that have it); the groups are then refined by it. Candidates: ``variant.name``
    first, then the other group choices (``backbone.name``), then plain keys; never ignored keys, keys a
    run's target does not use, or interpolations (``policy.max_steps: ${benchmark.late_steps}``)."""
    flat, raw = [flatten(r.config) for r in runs], [flatten(r.raw) for r in runs]
    named = {k for r in runs for k, v in (r.config or {}).items() if isinstance(v, dict) and "name" in v}

    def value(i: int, key: str) -> str | None:
        return show(flat[i][key]) if key in flat[i] and _relevant(runs[i], key) else None

    candidates = []
    for key in {k for f in flat for k in f}:
        if any(key == p or key.startswith(p + ".") for p in ignore) or key in ("target.name", "head.name",
                                                                               "lam.name"):
            continue
        present = [i for i in range(len(runs)) if value(i, key) is not None]
        if present and not all(_interpolated(raw[i].get(key)) for i in present):   # derived: its source shows it
            candidates.append(key)

    def priority(k: str) -> tuple:
        group_choice = k.count(".") == 1 and k.endswith(".name") and k.split(".", 1)[0] in named
        return (k != "variant.name", not group_choice, k)

    groups = _partition(range(len(runs)), lambda i: (runs[i].target, runs[i].lam, runs[i].head))
    kept = []
    for key in sorted(candidates, key=priority):
        if any(len({value(i, key) for i in g} - {None}) > 1 for g in groups):
            kept.append(key)
            groups = [sub for g in groups for sub in _partition(g, lambda i, k=key: value(i, k))]
    return kept


def extra_name(key: str) -> str:
    """The column of a varying key: a group's option by the group's name (``backbone``)."""
    return key[: -len(".name")] if key.endswith(".name") and key.count(".") == 1 else key


def assign_methods(runs: list[Run], ignore: tuple[str, ...] = DEFAULT_IGNORE) -> list[str]:
    """Set ``run.label`` and ``run.method`` on the runs with a policy config; return the extra columns."""
    with_cfg = [r for r in runs if r.config is not None and r.not_policy_reason() is None]
    keys = varying_keys(with_cfg, ignore)
    names = [extra_name(k) for k in keys]
    for r in with_cfg:
        flat = flatten(r.config)
        r.label = {"target": r.target, "lam": r.lam, "head": r.head,
                   **{n: show(flat[k]) if k in flat and _relevant(r, k) else NO_LAM for k, n in zip(keys, names)}}
        r.method = method_name(r.label, names)
    return names


def method_name(label: dict[str, str], extras: list[str]) -> str:
    first = label["target"] + (f"+{label['lam']}" if label.get("lam", NO_LAM) != NO_LAM else "")
    return " / ".join([first, label["head"], *(f"{n}={label[n]}" for n in extras if label.get(n, NO_LAM) != NO_LAM)])


def _num_or_str(v: str):
    try:
        return (0, float(v), "")
    except ValueError:
        return (1, 0.0, v)


def method_sort_key(label: dict[str, str], extras: list[str]):
    """Action, two-head, UVT (Table III's order), then LAM, head and the varying keys (numbers as numbers)."""
    t = label["target"]
    order = TARGET_ORDER.index(t) if t in TARGET_ORDER else len(TARGET_ORDER)
    return (order, t, label["lam"] != NO_LAM, label["lam"], label["head"], *(_num_or_str(label[n]) for n in extras))


def seed_key(s) -> tuple:
    try:
        return (0, int(s), "")
    except (TypeError, ValueError):
        return (1, 0, str(s))
