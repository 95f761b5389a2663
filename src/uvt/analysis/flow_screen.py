"""The flow-head screen's table (docs/policy.md, "UVT on the flow-matching head"): per variant, the
offline measurements of ``uvt.analysis.flow`` beside each seed's closed-loop success.

    python -m uvt.analysis.flow_screen dirs=outputs/sweeps/flow_screen [measure=true] [batches=10]

``dirs`` (comma-separated) are sweep dirs, or their records (docs/results/runs/sweeps/flow_screen): every
job dir below them with a metrics.json counts. ``measure=true`` first runs ``uvt.analysis.flow`` on a
finished job that has no analysis/flow_diagnostics.json yet (it needs the job's policy.ckpt and the cache).
The intervals are the results page's (its flow_screen section): this table is the per-seed view.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd
from omegaconf import OmegaConf

from uvt.analysis.io import ANALYSIS_DIR, FLOW_DIAGNOSTICS, RunDirError, parse_overrides, read_metrics, resolve_run_dir

# column -> key of analysis/flow_diagnostics.json (normalised action units, as val/action_l1)
OFFLINE = {
    "sampled L1": "sample_l1/steps=10/noise=1",
    "sampled L1, p95": "sample_l1_p95",
    "sampled L1, noise mean": "sample_l1/steps=10/noise=0",
    "true target L1": "true_target_decoded_l1",
    "one-step L1, t<0.2": "one_step_l1/t=0.0-0.2",
    "one-step L1, t>0.8": "one_step_l1/t=0.8-1.0",
}
FIRST = ("action", "uvt")   # the baseline and UVT's default open the table; the changes follow


def job_dirs(dirs: Sequence[str]) -> list[Path]:
    """The finished job dirs (with metrics.json) at or below ``dirs``."""
    out = []
    for d in dirs:
        root = resolve_run_dir(d)
        if not root.is_dir():
            raise RunDirError(f"{root}: no such directory (a sweep dir, or its records)")
        out += sorted(p.parent for p in root.rglob("metrics.json"))
    if not out:
        raise RunDirError(f"no finished job (a dir with metrics.json) below {list(dirs)}")
    return out


def job_row(job: Path) -> dict:
    """One job: variant, seed, validation L1, success per evaluated step and the offline measurements."""
    cfg = OmegaConf.load(job / ".hydra" / "config.yaml")
    metrics = read_metrics(job).get("metrics", {})
    row = {"variant": OmegaConf.select(cfg, "variant.name", default=None) or str(cfg.target.name),
           "seed": int(cfg.seed), "val L1": metrics.get("policy/val/action_l1")}
    for step, success in (metrics.get("policy/eval_history") or {}).items():
        row[f"success @ {int(step)}"] = float(success)
    diag = job / ANALYSIS_DIR / FLOW_DIAGNOSTICS
    if diag.is_file():
        d = json.loads(diag.read_text())
        row.update({col: d.get(key) for col, key in OFFLINE.items()})
    return row


def screen_table(rows: list[dict]) -> pd.DataFrame:
    """Per variant: seeds, the mean of each offline column over seeds, and each seed's success (%)."""
    df = pd.DataFrame(rows)
    success = sorted((c for c in df if c.startswith("success @ ")), key=lambda c: int(c.split("@ ")[1]))
    offline = [c for c in ("val L1", *OFFLINE) if c in df]
    out = []
    for variant, g in df.sort_values("seed").groupby("variant", sort=False):
        rec = {"variant": variant, "seeds": ", ".join(str(s) for s in g["seed"])}
        rec.update({c: g[c].mean() for c in offline})     # NaN where no seed has it (action: no true-u)
        rec.update({c: " / ".join(f"{100 * v:.1f}" for v in g[c] if pd.notna(v)) for c in success})
        out.append(rec)
    table = pd.DataFrame(out)
    order = {v: i for i, v in enumerate(FIRST)}
    return table.sort_values("variant", key=lambda s: s.map(lambda v: (order.get(v, len(order)), v)))


def markdown(table: pd.DataFrame) -> str:
    """The table as markdown: numbers to 3 places, a measurement no seed has as a dash."""
    def cell(v):
        if isinstance(v, float):
            return "—" if pd.isna(v) else f"{v:.3f}"
        return v

    return table.map(cell).to_markdown(index=False, disable_numparse=True)


def main(argv: Sequence[str]) -> pd.DataFrame:
    kw = parse_overrides(argv, {"dirs": str, "measure": str, "batches": int})
    jobs = job_dirs((kw.get("dirs") or "outputs/sweeps/flow_screen").split(","))
    if str(kw.get("measure", "false")).lower() in ("true", "1", "yes"):
        from uvt.analysis import flow

        for job in jobs:
            if not (job / ANALYSIS_DIR / FLOW_DIAGNOSTICS).is_file():
                flow.main([f"run_dir={job}", f"batches={kw.get('batches', 10)}"])
    table = screen_table([job_row(j) for j in jobs])
    print(markdown(table))
    return table


if __name__ == "__main__":
    main(sys.argv[1:])
