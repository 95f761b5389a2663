"""Kept records of runs: the small files a report reads (``KEPT``), copied from ``outputs/`` to the same path
below the records dir with paths made relative to the repository, so the page survives a new machine
(docs/report.md, "Records"): ``python -m uvt.report.records keep|restore [DIRS...]``. Records of runs whose
directories are gone: scripts/records_from_report.py."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from omegaconf import OmegaConf

from uvt.core.fileio import swap_dir, temp_dir_for
from uvt.core.runfiles import STATUS_FILE, read_json
from uvt.report.build import relpath
from uvt.report.discover import discover, sweep_grid
from uvt.report.runs import ReportError, is_run_dir, load_run

RECORDS_DIR, OUTPUTS_DIR = Path("docs/results/runs"), Path("outputs")
KEPT = (".hydra/config.yaml", ".hydra/overrides.yaml", "metrics.json", "status.json")
# logs/metrics.csv: the run's validation curve (a few kB), so whether a baseline still improves can be read back
KEPT_GLOBS = ("eval/results_*.csv", "eval/results_*.md", "analysis/*.json", "logs/metrics.csv")


@dataclass
class Kept:
    src: Path
    dst: Path
    action: str      # kept | unchanged | left | not kept | restored | not restored | exists
    why: str = ""


def kept_files(run_dir: Path) -> list[Path]:
    """The files of ``run_dir`` a record keeps, relative to it."""
    files = [Path(f) for f in KEPT if (run_dir / f).is_file()]
    return files + [p.relative_to(run_dir) for g in KEPT_GLOBS for p in sorted(run_dir.glob(g)) if p.is_file()]


# -- paths relative to the repository ------------------------------------------------------------------
def origins(run: Path, root: Path) -> list[str]:
    """The repositories a run's files may name, longest first: this one (``root``), the one its
    status.json's run_dir was in (that path less the run's path below ``root``), its sweep's Hydra cwd."""
    out = {str(root.resolve())}
    here = relpath(run, root)
    rd = (read_json(run / STATUS_FILE) or {}).get("run_dir")
    if isinstance(rd, str) and os.path.isabs(rd) and not os.path.isabs(here) and rd.endswith("/" + here):
        out.add(rd[: -len(here) - 1])
    for d in (run, *run.parents):
        if (d / "multirun.yaml").is_file():
            cwd = OmegaConf.select(OmegaConf.load(d / "multirun.yaml"), "hydra.runtime.cwd", default=None)
            out |= {str(cwd)} if cwd and os.path.isabs(str(cwd)) else set()
            break
    return sorted(out, key=len, reverse=True)


def relative(node, bases: list[str]):
    """``node`` with every absolute path below one of ``bases`` made relative to it (``.`` for the base)."""
    if isinstance(node, dict):
        return {k: relative(v, bases) for k, v in node.items()}
    if isinstance(node, list):
        return [relative(v, bases) for v in node]
    if isinstance(node, str) and node.startswith("/"):
        for b in bases:
            if node == b or node.startswith(b + "/"):
                return node[len(b) + 1:] or "."
    return node


def record_bytes(path: Path, bases: list[str]) -> bytes:
    """A file as a record keeps it: JSON and multirun.yaml with relative paths, anything else as it is."""
    data = path.read_bytes()
    if path.suffix == ".json":
        obj = json.loads(data)
        new = relative(obj, bases)
        return data if new == obj else json.dumps(new, indent=2).encode()
    if path.name == "multirun.yaml":
        obj = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
        new = relative(obj, bases)
        return data if new == obj else OmegaConf.to_yaml(OmegaConf.create(new)).encode()
    return data


def _write(src: Path, dst: Path, files: list[Path], bases: list[str] | None) -> None:
    for f in files:
        (dst / f).parent.mkdir(parents=True, exist_ok=True)
        if bases is None:
            shutil.copy2(src / f, dst / f)
        else:
            (dst / f).write_bytes(record_bytes(src / f, bases))


def _same(src: Path, dst: Path, files: list[Path], bases: list[str]) -> bool:
    return sorted(kept_files(dst)) == sorted(files) and \
        all(record_bytes(src / f, bases) == (dst / f).read_bytes() for f in files)


def _sweep_roots(src: Path) -> list[Path]:
    return sorted({p.parent for p in src.rglob("multirun.yaml")})


def _grid_size(root: Path) -> int:
    """Grid points of ``root/multirun.yaml`` (0: none). A one-point launch must not replace the whole grid's."""
    return len(sweep_grid(root)[0]) if (root / "multirun.yaml").is_file() else 0


def keep(src: Path, dst: Path, root: Path | None = None) -> list[Kept]:
    """Copy the records of every run in and below ``src`` to the same place below ``dst``, paths relative
    to the repository (``root``, default the working directory)."""
    src, dst, root = Path(src), Path(dst), Path(root) if root is not None else Path.cwd()
    out = []
    for r in discover([src])[0]:
        target, mine = dst / r.relative_to(src), load_run(r).state
        if mine == "not started":      # only a config (a point a dry run composed): nothing to report yet
            out.append(Kept(r, target, "not kept", "never started (only its .hydra config)"))
            continue
        files, bases = kept_files(r), origins(r, root)
        if target.is_dir() and _same(r, target, files, bases):
            out.append(Kept(r, target, "unchanged"))
            continue
        theirs = load_run(target).state if is_run_dir(target) else None
        if theirs == "done" and mine != "done":
            out.append(Kept(r, target, "left", f"the record is done, the run is {mine}"))
            continue
        tmp = temp_dir_for(target)     # built beside it, swapped in: a kill leaves the old or the new record
        _write(r, tmp, files, bases)
        swap_dir(tmp, target)
        out.append(Kept(r, target, "kept", mine))
    for g in _sweep_roots(src):
        t = dst / g.relative_to(src) / "multirun.yaml"
        if _grid_size(g) >= _grid_size(t.parent):
            t.parent.mkdir(parents=True, exist_ok=True)
            t.write_bytes(record_bytes(g / "multirun.yaml", origins(g, root)))
    return out


def restore(src: Path, dst: Path) -> list[Kept]:
    """Copy the finished records from ``src`` back to ``dst`` (an ``outputs/`` tree) into job dirs without a
    status.json. An unfinished record is not restored: it holds no checkpoint, so its job runs again."""
    src, dst = Path(src), Path(dst)
    out = []
    for r in discover([src])[0]:
        target = dst / r.relative_to(src)
        if (target / "status.json").is_file() or (target / "metrics.json").is_file():
            out.append(Kept(r, target, "exists", f"{target} has its own status.json / metrics.json"))
        elif (state := load_run(r).state) != "done":
            out.append(Kept(r, target, "not restored", f"state {state}: no checkpoint kept, the job runs again"))
        else:
            _write(r, target, kept_files(r), None)
            out.append(Kept(r, target, "restored", state))
    for g in _sweep_roots(src):
        t = dst / g.relative_to(src) / "multirun.yaml"
        if not t.exists():
            t.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(g / "multirun.yaml", t)
    return out


# -- CLI -------------------------------------------------------------------------------------------
def print_kept(results: list[Kept]) -> None:
    for k in results:
        if k.action != "unchanged":
            print(f"{k.action:<9} {k.dst}" + (f"  ({k.why})" if k.why else ""))
    print(", ".join(f"{n} {a}" for a, n in Counter(k.action for k in results).items()) or "nothing to do")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m uvt.report.records",
                                description="Keep the report's files of runs (configs, status, metrics, evaluation "
                                            "tables, analysis JSON) under docs/results/runs, and restore them.")
    p.add_argument("--records", default=str(RECORDS_DIR), help=f"the records' root (default {RECORDS_DIR})")
    p.add_argument("--outputs", default=str(OUTPUTS_DIR), help=f"the runs' root (default {OUTPUTS_DIR})")
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("keep", help="copy runs below --outputs into --records").add_argument(
        "dirs", nargs="*", help="run or sweep dirs below --outputs (default: every outputs/sweeps/*)")
    sub.add_parser("restore", help="copy records back below --outputs (job dirs without status.json only)") \
        .add_argument("dirs", nargs="*", help="record dirs below --records (default: every sweep kept)")
    a = p.parse_args(sys.argv[1:] if argv is None else argv)
    records, outputs = Path(a.records), Path(a.outputs)
    try:
        base, other = (outputs, records) if a.cmd == "keep" else (records, outputs)
        sweeps = base / "sweeps"
        dirs = [Path(d) for d in a.dirs] or sorted(p for p in (sweeps.iterdir() if sweeps.is_dir() else [])
                                                   if p.is_dir())
        if not dirs:
            raise ReportError(f"{sweeps}: no sweep dirs (name the dirs to {a.cmd})")
        results = []
        for d in dirs:
            try:
                rel = d.resolve().relative_to(base.resolve())
            except ValueError:
                raise ReportError(f"{d}: not below {base} (--{'outputs' if a.cmd == 'keep' else 'records'})") from None
            results += keep(d, other / rel) if a.cmd == "keep" else restore(d, other / rel)
        print_kept(results)
    except ReportError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
