"""The page's spec (docs/results.yaml): its sections, the claims table and the power calculation, checked
before any work starts so that a mistake is named with where it is."""

from __future__ import annotations

import os
from pathlib import Path

from omegaconf import OmegaConf

from uvt.report.runs import ReportError

KINDS = {"report": "dirs", "run": "dir", "analysis": "runs"}     # kind -> the key it needs
TABLES = ("I", "III", "perturbation")
MEASURES = ("clustering", "smoothness")


def _need(where: str, d: dict, *keys: str) -> None:
    for k in keys:
        if not d.get(k):
            raise ReportError(f"{where}: missing key '{k}'")


def _budget(where: str, b) -> None:
    if b not in ("early", "late") and not (isinstance(b, int) and b > 0):
        raise ReportError(f"{where}: budget {b!r}; valid: early, late or a training step")


def _ints(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, int) and not isinstance(x, bool) for x in v)


def _design(where: str, d) -> None:
    """A comparison's design, declared before its runs: the seeds (required), episodes per task, budgets."""
    if d is None:
        return
    if not isinstance(d, dict) or not _ints(d.get("seeds")):
        raise ReportError(f"{where}: 'design' must be a mapping with 'seeds': a list of integers "
                          f"(and optionally episodes_per_task, budgets, note), got {d!r}")
    ept, budgets = d.get("episodes_per_task"), d.get("budgets")
    if ept is not None and not (isinstance(ept, int) and ept > 0):
        raise ReportError(f"{where}: design.episodes_per_task must be a positive integer, got {ept!r}")
    if budgets is not None and not _ints(budgets):
        raise ReportError(f"{where}: design.budgets must be a list of training steps, got {budgets!r}")


def load_spec(path: str | os.PathLike) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ReportError(f"{path}: no such results spec (the page's sections: docs/results.yaml)")
    spec = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    if not isinstance(spec, dict) or not isinstance(spec.get("sections"), list) or not spec["sections"]:
        raise ReportError(f"{path}: expected a mapping with a non-empty list 'sections'")
    rec = spec.get("records")
    if rec is not None and (not isinstance(rec, dict) or not rec.get("dir")):
        raise ReportError(f"{path}: 'records' must be a mapping with 'dir' (and optionally 'outputs'), got {rec!r}")
    margin = spec.get("margin")
    if margin is not None and not (isinstance(margin, (int, float)) and 0 < margin < 1):
        raise ReportError(f"{path}: 'margin' must be a success-rate difference in (0, 1) (e.g. 0.15 for 15 points), "
                          f"got {margin!r}")
    kinds: dict[str, str] = {}
    for i, sec in enumerate(spec["sections"]):
        where = f"{path}: sections[{i}]"
        if not isinstance(sec, dict):
            raise ReportError(f"{where}: expected a mapping, got {type(sec).__name__}")
        _need(where, sec, "id", "kind", "title")
        where += f" ({sec['id']})"
        if sec["kind"] not in KINDS:
            raise ReportError(f"{where}: kind {sec['kind']!r}; valid kinds: {', '.join(KINDS)}")
        if sec["id"] in kinds:
            raise ReportError(f"{where}: duplicate id {sec['id']!r}")
        kinds[sec["id"]] = sec["kind"]
        if not sec.get(KINDS[sec["kind"]]):
            raise ReportError(f"{where}: a {sec['kind']} section needs '{KINDS[sec['kind']]}'")
        _design(where, sec.get("design"))
        bad = [t for t in sec.get("tables", []) if t not in TABLES]
        if bad:
            raise ReportError(f"{where}: tables {bad}; valid: {', '.join(TABLES)}")
    for i, c in enumerate(spec.get("claims") or []):
        where = f"{path}: claims[{i}]"
        _need(where, c, "claim", "paper", "section")
        kind = kinds.get(c["section"])
        if kind not in ("report", "analysis"):
            raise ReportError(f"{where}: section {c['section']!r} is not a report or analysis section of the spec "
                              f"({', '.join(k for k, v in kinds.items() if v in ('report', 'analysis'))})")
        if kind == "report":
            _need(where, c, "method", "baseline")
            _budget(where, c.get("budget", "early"))
        elif c.get("measure") not in MEASURES:
            raise ReportError(f"{where}: an analysis claim needs 'measure': {' or '.join(MEASURES)}")
    for i, pw in enumerate(power_entries(spec)):
        where = f"{path}: power[{i}]"
        if not isinstance(pw, dict):
            raise ReportError(f"{where}: expected a mapping (section, difference, ...), got {pw!r}")
        if margin is not None:
            pw.setdefault("difference", margin)     # the difference the page calls "the one that matters"
        _need(where, pw, "section", "difference")
        if kinds.get(pw["section"]) != "report":
            raise ReportError(f"{where}: section {pw['section']!r} is not a report section of the spec")
        _budget(where, pw.get("budget", "early"))
        if not 0 < float(pw["difference"]) < 1 or not 0 < float(pw.get("power", 0.8)) < 1:
            raise ReportError(f"{where}: difference and power are fractions in (0, 1) (0.15 = 15 points)")
        fractions = [*pw.get("baseline", []), *pw.get("differences", []),
                     *([pw["seed_sd"]] if pw.get("seed_sd") is not None else [])]
        if not all(isinstance(x, (int, float)) and 0 < x < 1 for x in fractions):
            raise ReportError(f"{where}: baseline, differences and seed_sd are fractions in (0, 1), got "
                              f"{fractions}")
        if any(k < 2 for k in pw.get("seeds", [2])):
            raise ReportError(f"{where}: seeds of a design are at least 2 a side, got {pw['seeds']}")
    return spec


def power_entries(spec: dict) -> list[dict]:
    """The spec's power calculations: ``power:`` is one mapping or a list of them (one per section)."""
    pw = spec.get("power")
    return [] if pw is None else list(pw) if isinstance(pw, list) else [pw]
