"""The page's spec (docs/results.yaml) as structured configs: types, choices, missing and unknown keys are
checked by OmegaConf against these dataclasses, the rules across keys below them, before any work starts,
so that a mistake is named with where it is. ``load_spec`` returns plain dicts with every key present."""

from __future__ import annotations

import dataclasses
import os
import re
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

from omegaconf import MISSING, OmegaConf
from omegaconf.errors import ConfigKeyError, MissingMandatoryValue, OmegaConfBaseException

from uvt.eval.metrics import NO_PERTURBATION, SUITE_ROW
from uvt.report.runs import ReportError

KINDS = {"report": "dirs", "run": "dir", "analysis": "runs"}     # kind -> the key it needs
Table = Enum("Table", {k: k for k in ("I", "III", "perturbation")})
Measure = Enum("Measure", {k: k for k in ("clustering", "smoothness")})


@dataclass
class Design:           # a comparison's design, declared before its runs
    seeds: list[int] = MISSING
    episodes_per_task: int | None = None
    budgets: list[int] | None = None
    note: str | None = None


@dataclass
class Compare:
    baseline: dict[str, Any] = field(default_factory=dict)
    against: list[dict[str, Any]] = field(default_factory=list)
    within: list[str] = field(default_factory=lambda: ["head"])
    tasks: list[str] | None = None
    perturbations: list[str] | None = None


@dataclass
class AnalysisRun:
    name: str = MISSING
    dir: str = MISSING
    do: list[str] = field(default_factory=lambda: ["tsne", "smoothness"])
    group: str | None = None
    figure: bool = True


@dataclass
class SmoothnessCompare:
    baseline: str | None = None
    against: list[str] = field(default_factory=list)


@dataclass
class Section:
    id: str = MISSING
    kind: str = MISSING             # KINDS; checked by hand, it decides which key the section needs
    title: str = MISSING
    text: str = ""
    commands: list[str] = field(default_factory=list)
    dirs: list[str] = field(default_factory=list)            # report
    dir: str | None = None                                    # run
    runs: list[AnalysisRun] = field(default_factory=list)     # analysis
    tables: list[Table] = field(default_factory=list)
    ignore: list[str] = field(default_factory=list)
    design: Design | None = None
    compare: Compare | None = None
    invalid_perturbed: str | None = None
    outcomes: Any = None            # true: the tables on the page; "csv": a link
    smoothness_compare: SmoothnessCompare | None = None


@dataclass
class Claim:
    claim: str = MISSING
    paper: str = MISSING
    section: str = MISSING
    method: Any = None              # report: a label filter; analysis smoothness: a group
    baseline: Any = None
    budget: Any = "early"           # early | late | a training step
    task: str = SUITE_ROW
    perturbation: str = NO_PERTURBATION
    suite: str | None = None
    measure: Measure | None = None  # analysis claims
    label: str = "task"


@dataclass
class Power:
    section: str = MISSING
    difference: float | None = None     # default: the spec's margin
    budget: Any = "early"
    suite: str | None = None
    task: str = SUITE_ROW
    perturbation: str = NO_PERTURBATION
    power: float = 0.8
    seeds: list[int] | None = None      # None: uvt.report.power's
    trials_per_task: list[int] | None = None
    baseline: list[float] | None = None
    differences: list[float] | None = None
    seed_sd: float | None = None


@dataclass
class Records:
    dir: str = MISSING
    outputs: str = "outputs"


@dataclass
class Spec:
    sections: list[Any] = MISSING       # each checked as a Section (errors name its index)
    title: str = "Results"
    out: str = "docs/results.md"
    files_dir: str = "results"
    records: Records | None = None
    margin: float | None = None
    eval_tasks_note: str = ""
    text: str = ""
    claims: list[Any] = field(default_factory=list)
    power: Any = None                   # one mapping or a list of them


# what a key's value must be, where OmegaConf's own message would not say it
HINTS = {"design": "'design' must be a mapping with 'seeds': a list of integers (and optionally episodes_per_task, "
                   "budgets, note)"}


def typed(schema: type, node: Any, where: str) -> dict:
    """``node`` as ``schema`` says (defaults filled in), or a ReportError naming the key and the valid choices."""
    if not isinstance(node, dict):
        raise ReportError(f"{where}: expected a mapping, got {node!r}")
    try:
        cfg = OmegaConf.merge(OmegaConf.structured(schema), node)
        return OmegaConf.to_container(cfg, enum_to_str=True, throw_on_missing=True)
    except OmegaConfBaseException as e:
        key, msg = e.full_key, str(e).splitlines()[0]     # the lines after the first: OmegaConf's internals
        msg = re.sub(r"expected one of \[(.*)\]", r"valid: \1", msg)
        if isinstance(e, MissingMandatoryValue):
            msg = f"missing key '{key}'"
        elif isinstance(e, ConfigKeyError):
            msg = f"{msg}; valid keys: " + ", ".join(f.name for f in dataclasses.fields(schema))
        else:
            msg = f"{key}: {msg}"
        top = re.split(r"[.\[]", key)[0]
        if top in HINTS:
            msg = f"{HINTS[top]}, got {node.get(top)!r} ({msg})"
        raise ReportError(f"{where}: {msg}") from None


def _need(where: str, d: dict, *keys: str) -> None:
    for k in keys:
        if not d.get(k):
            raise ReportError(f"{where}: missing key '{k}'")


def _budget(where: str, b) -> None:
    if b not in ("early", "late") and not (isinstance(b, int) and b > 0):
        raise ReportError(f"{where}: budget {b!r}; valid: early, late or a training step")


def _fractions(where: str, xs) -> None:
    if not all(isinstance(x, (int, float)) and 0 < x < 1 for x in xs):
        raise ReportError(f"{where}: difference, power, baseline, differences and seed_sd are fractions in (0, 1) "
                          f"(0.15 = 15 points), got {xs}")


def load_spec(path: str | os.PathLike) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ReportError(f"{path}: no such results spec (the page's sections: docs/results.yaml)")
    raw = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    if not isinstance(raw, dict) or not isinstance(raw.get("sections"), list) or not raw["sections"]:
        raise ReportError(f"{path}: expected a mapping with a non-empty list 'sections'")
    spec = typed(Spec, raw, str(path))
    margin = spec["margin"]
    if margin is not None and not 0 < margin < 1:
        raise ReportError(f"{path}: 'margin' must be a success-rate difference in (0, 1) (e.g. 0.15 for 15 points), "
                          f"got {margin!r}")
    kinds: dict[str, str] = {}
    for i, sec in enumerate(spec["sections"]):
        where = f"{path}: sections[{i}]" + (f" ({sec['id']})" if isinstance(sec, dict) and "id" in sec else "")
        sec = spec["sections"][i] = typed(Section, sec, where)
        if sec["kind"] not in KINDS:
            raise ReportError(f"{where}: kind {sec['kind']!r}; valid kinds: {', '.join(KINDS)}")
        if sec["id"] in kinds:
            raise ReportError(f"{where}: duplicate id {sec['id']!r}")
        kinds[sec["id"]] = sec["kind"]
        if not sec[KINDS[sec["kind"]]]:
            raise ReportError(f"{where}: a {sec['kind']} section needs '{KINDS[sec['kind']]}'")
        d = sec["design"]
        if d and (not d["seeds"] or (d["episodes_per_task"] or 1) <= 0 or not all(b > 0 for b in d["budgets"] or [])):
            raise ReportError(f"{where}: 'design' needs 'seeds' (a non-empty list), a positive episodes_per_task "
                              f"and budgets that are training steps, got {d}")
    for i, c in enumerate(spec["claims"]):
        where = f"{path}: claims[{i}]"
        c = spec["claims"][i] = typed(Claim, c, where)
        kind = kinds.get(c["section"])
        if kind not in ("report", "analysis"):
            raise ReportError(f"{where}: section {c['section']!r} is not a report or analysis section of the spec "
                              f"({', '.join(k for k, v in kinds.items() if v in ('report', 'analysis'))})")
        if kind == "report":
            _need(where, c, "method", "baseline")
            _budget(where, c["budget"])
        elif c["measure"] is None:
            raise ReportError(f"{where}: an analysis claim needs 'measure': {' or '.join(m.name for m in Measure)}")
    pw = spec["power"]
    spec["power"] = [] if pw is None else list(pw) if isinstance(pw, list) else [pw]
    for i, pw in enumerate(spec["power"]):
        where = f"{path}: power[{i}]"
        pw = spec["power"][i] = typed(Power, pw, where)
        if pw["difference"] is None:
            pw["difference"] = margin       # the difference the page calls "the one that matters"
        _need(where, pw, "difference")
        if kinds.get(pw["section"]) != "report":
            raise ReportError(f"{where}: section {pw['section']!r} is not a report section of the spec")
        _budget(where, pw["budget"])
        _fractions(where, [pw["difference"], pw["power"], *(pw["baseline"] or []), *(pw["differences"] or []),
                           *([pw["seed_sd"]] if pw["seed_sd"] is not None else [])])
        if any(k < 2 for k in pw["seeds"] or [2]):
            raise ReportError(f"{where}: seeds of a design are at least 2 a side, got {pw['seeds']}")
    return spec
