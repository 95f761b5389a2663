"""The page's ``analysis`` section: t-SNE cluster metrics (``uvt.analysis.tsne``) and smoothness
(``uvt.analysis.smoothness``) of named runs. Their JSON and PNG are copied to ``docs/results/<id>/<name>/``
so the page keeps them when outputs/ is gone, and read from there."""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass, field

import pandas as pd

from uvt.report.results.sections import Page, lines
from uvt.report.stats import HIGHER, LOWER, RunTest, run_test, student_t_interval

SPACES = {"u": "u_t", "a": "a_t"}
MEASURES = ("silhouette", "knn_accuracy")


@dataclass
class AnalysisSection:
    spec: dict
    tsne: list[tuple[str, dict]] = field(default_factory=list)          # (run name, tsne.json)
    smoothness: list[tuple[str, dict]] = field(default_factory=list)
    lam: list[tuple[str, dict]] = field(default_factory=list)           # (run name, its lam/* metrics)
    jerk: dict[str, list[float]] = field(default_factory=dict)          # group -> the policy's jerk per run
    figures: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)

    def groups(self) -> list[tuple[str, str, RunTest | None]]:
        """(group, baseline group, the jerk of group vs baseline over runs; None when a side has no run)."""
        spec = self.spec.get("smoothness_compare") or {}
        base = spec.get("baseline")
        return [(g, base, run_test(self.jerk[g], self.jerk[base])
                 if g in self.jerk and base in self.jerk else None) for g in spec.get("against", [])]

    def clustering(self) -> list[tuple[str, str, dict, dict]]:
        """(run, label, u_t metrics, a_t metrics) for each label with at least two classes."""
        out = []
        for name, data in self.tsne:
            sp = data.get("spaces", {})
            u, a = sp.get("u", {}).get("original", {}), sp.get("a", {}).get("original", {})
            out += [(name, lab, u[lab], a[lab]) for lab in sorted(set(u) & set(a)) if u[lab].get("classes", 2) >= 2]
        return out


def analysis_section(sec: dict, page: Page) -> AnalysisSection:
    s = AnalysisSection(sec)
    for entry in sec["runs"]:
        name, src = entry["name"], page.root / entry["dir"]
        dst, canon = page.files / sec["id"] / name, page.kept / sec["id"] / name
        if canon != dst and canon.is_dir():     # --out elsewhere: start from the files kept beside the page
            shutil.copytree(canon, dst, dirs_exist_ok=True)
        for what in entry.get("do", ["tsne", "smoothness"]):
            if what == "lam":
                _lam_metrics(s, name, src, dst, entry["dir"])
                continue
            if (src / "analysis" / f"{what}.json").is_file():      # fresh output next to the run: keep it
                dst.mkdir(parents=True, exist_ok=True)
                for f in (src / "analysis" / f"{what}.{ext}" for ext in ("json", "png")):
                    if f.is_file():
                        shutil.copyfile(f, dst / f.name)
            kept = dst / f"{what}.json"
            if not kept.is_file():
                s.missing.append(f"`{what}` of {name} (`python -m uvt.analysis.{what} run_dir={entry['dir']}`)")
                continue
            data = json.loads(kept.read_text())
            (s.tsne if what == "tsne" else s.smoothness).append((name, data))
            policy = [m for k, m in data.get("table", {}).items() if not k.startswith("demo")]
            if what == "smoothness" and entry.get("group") and policy:
                s.jerk.setdefault(str(entry["group"]), []).append(float(policy[0]["msj"]))
            if entry.get("figure", True) and (dst / f"{what}.png").is_file():
                s.figures.append(f"![{what} — {name}]({page.rel(dst / f'{what}.png')})")
    return s


def _lam_metrics(s: AnalysisSection, name: str, src, dst, where: str) -> None:
    """The run's ``lam/*`` scalars (uvt.lam.metrics, in its metrics.json), kept as ``lam.json``."""
    run_metrics = src / "metrics.json"
    if run_metrics.is_file():
        m = json.loads(run_metrics.read_text()).get("metrics", {})
        lam = {k[len("lam/"):]: v for k, v in m.items() if k.startswith("lam/") and isinstance(v, (int, float))}
        if lam:
            dst.mkdir(parents=True, exist_ok=True)
            (dst / "lam.json").write_text(json.dumps(lam, indent=1, sort_keys=True) + "\n")
    kept = dst / "lam.json"
    if kept.is_file():
        s.lam.append((name, json.loads(kept.read_text())))
    else:
        s.missing.append(f"the LAM metrics of {name} (a run of the lam stage: `{where}/metrics.json`)")


SMOOTH_COLUMNS = ["run", "series", "trajectories", "steps", "jerk", "high-band", "jerk ÷ demos",
                  "high-band ÷ demos"]
LAM_COLUMNS = [("usage", "codebook_usage"), ("perplexity", "perplexity"), ("probe R²", "probe_r2"),
               ("R², shuffled", "probe_r2_shuffled"), ("NMI", "nmi"), ("NMI, shuffled", "nmi_shuffled"),
               ("recon gap", "recon_gap")]


def fmt(x) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


def _gt(x, y) -> bool:
    return all(isinstance(v, (int, float)) and not math.isnan(v) for v in (x, y)) and x > y


def grouping_verdict(mu: dict, ma: dict) -> str:
    wins = [k for k in MEASURES if _gt(mu.get(k), ma.get(k))]
    losses = [k for k in MEASURES if _gt(ma.get(k), mu.get(k))]
    return ("u_t groups it more than a_t on both measures" if len(wins) == 2 else
            "a_t groups it more than u_t on both measures" if len(losses) == 2 else
            "the two measures disagree" if wins and losses else "no difference")


def jerk_cell(vals: list[float]) -> str:
    if len(vals) < 2:
        return f"{vals[0]:.3f} (1 run)"
    m, lo, hi = student_t_interval(vals)
    return f"{m:.3f} [{lo:.3f}, {hi:.3f}] ({len(vals)} runs)"


def smooth_verdict(d: RunTest) -> str:
    return {LOWER: "**smoother**", HIGHER: "**rougher**"}.get(d.verdict, d.verdict)


def render_analysis(s: AnalysisSection, page: Page) -> list[str]:
    sec = {"id": "analysis", "text": "", "commands": [], **s.spec}     # a section made in code may leave them out
    tsne_rows = [[name, lab, SPACES[k], str(dict(s.tsne)[name]["spaces"][k].get("dim", "?")), fmt(m.get("silhouette")),
                  fmt(m.get("knn_accuracy")), fmt(m.get("knn_chance")), str(m.get("n", "?"))]
                 for name, lab, mu, ma in s.clustering() for k, m in (("u", mu), ("a", ma))]
    csv = None
    if s.smoothness:
        rows, demos = [], {}
        for name, data in s.smoothness:
            table = data.get("table", {})
            demo = next((m for k, m in table.items() if k.startswith("demo")), None)
            for series, m in table.items():
                row = [series, str(m.get("trajectories", "?")), str(m.get("steps", "?")), fmt(m.get("msj")),
                       fmt(m.get("hf_fraction"))]
                if m is demo:          # the same held-out demos for every run: one row, not one per run
                    demos.setdefault(tuple(row), []).append(name)
                    continue
                ratio = demo and demo.get("msj") and demo.get("hf_fraction")
                rows.append([name, *row, f"{m['msj'] / demo['msj']:.2f}×" if ratio else "—",
                             f"{m['hf_fraction'] / demo['hf_fraction']:.2f}×" if ratio else "—"])
        rows += [[", ".join(names) if len(names) < len(s.smoothness) else f"all {len(names)} runs", *row,
                  "1.00×", "1.00×"]
                 for row, names in demos.items()]
        f = page.files / sec["id"] / "smoothness.csv"   # per run; the page compares groups
        f.parent.mkdir(parents=True, exist_ok=True)
        pd.DataFrame(rows, columns=SMOOTH_COLUMNS).to_csv(f, index=False, lineterminator="\r\n")
        csv = page.rel(f)
    mean = lambda xs: sum(xs) / len(xs)  # noqa: E731
    groups = [[g, b, jerk_cell(s.jerk[g]) if g in s.jerk else "no run yet",
               jerk_cell(s.jerk[b]) if b in s.jerk else "no run yet",
               *([f"{mean(s.jerk[g]) / mean(s.jerk[b]):.2f}", f"{d.delta:+.3f}", f"{d.p:.2f}", smooth_verdict(d)]
                 if d else ["—"] * 4)] for g, b, d in (s.groups() if s.jerk else [])]
    return lines("analysis_section.md.j2", sec=sec, s=s, page=page, tsne_rows=tsne_rows, smoothness_csv=csv,
                 lam_columns=LAM_COLUMNS,
                 lam_rows=[[name, *(fmt(m.get(k)) for _c, k in LAM_COLUMNS)] for name, m in s.lam],
                 groups=groups, grouping_verdict=grouping_verdict, fmt=fmt)
