"""The results page: ``python -m uvt.report.results [--spec docs/results.yaml] [--out docs/results.md]``.

``docs/results.yaml`` lists the page's sections in order; each names the run or sweep directories it
reads and the prose that frames it (prose only: every number on the page is read from run files).
Section kinds:

* ``report``: ``uvt.report.build_report`` over ``dirs`` into ``docs/results/<id>/`` (report.md, CSVs,
  PNGs), then the chosen tables (``tables: [III]``, ``[I]``, ``[perturbation]``), the plot, the
  comparisons (``compare:``, see ``uvt.report.findings``), the jobs' wall time and machine, and how
  much is missing. No run yet: the section says so and gives its commands.
* ``run``: one pipeline run's files kept under docs (``dir``: ``metrics.json`` and the
  evaluation table ``results_<step>.md``): the stage table (cache hit / computed, seconds) and the
  evaluation table.
* ``analysis``: t-SNE / cluster metrics (``uvt.analysis.tsne``) and smoothness
  (``uvt.analysis.smoothness``) of named runs; their JSON and PNG are copied under
  ``docs/results/<id>/<name>/`` so the page keeps them when ``outputs/`` is gone.

See docs/report.md ("The results page").
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import shutil
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from omegaconf import OmegaConf

from uvt.core.machine import describe, machine_info
from uvt.report import findings as F
from uvt.report.build import Report, build_report
from uvt.report.records import keep
from uvt.report.render import markdown_table
from uvt.report.runs import ReportError, discover

KINDS = ("report", "run", "analysis")
SUITE_TASK = "(suite)"


# -- the spec ------------------------------------------------------------------------------------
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
    seen = set()
    for i, sec in enumerate(spec["sections"]):
        where = f"{path}: sections[{i}]"
        if not isinstance(sec, dict):
            raise ReportError(f"{where}: expected a mapping, got {type(sec).__name__}")
        for key in ("id", "kind", "title"):
            if not sec.get(key):
                raise ReportError(f"{where}: missing key '{key}'")
        if sec["kind"] not in KINDS:
            raise ReportError(f"{where} ({sec['id']}): kind {sec['kind']!r}; valid kinds: {', '.join(KINDS)}")
        if sec["id"] in seen:
            raise ReportError(f"{where}: duplicate id {sec['id']!r}")
        seen.add(sec["id"])
        need = {"report": "dirs", "run": "dir", "analysis": "runs"}[sec["kind"]]
        if not sec.get(need):
            raise ReportError(f"{where} ({sec['id']}): a {sec['kind']} section needs '{need}'")
        bad = [t for t in sec.get("tables", []) if t not in ("I", "III", "perturbation")]
        if bad:
            raise ReportError(f"{where} ({sec['id']}): tables {bad}; valid: I, III, perturbation")
    return spec


# -- helpers -------------------------------------------------------------------------------------
def _rel(path: Path, page: Path) -> str:
    return os.path.relpath(Path(path).resolve(), page.parent.resolve()).replace(os.sep, "/")


def _commands(cmds: Sequence[str] | None) -> list[str]:
    return ["```bash", *cmds, "```", ""] if cmds else []


def _text(sec: Mapping) -> list[str]:
    t = str(sec.get("text") or "").strip()
    return [t, ""] if t else []


def _hms(seconds: float) -> str:
    s = int(round(seconds))
    h, m = divmod(s, 3600)
    m, s = divmod(m, 60)
    return f"{h} h {m:02d} min" if h else f"{m} min {s:02d} s"


def _git_commit(root: Path) -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def job_statuses(dirs: list[Path]) -> list[tuple[Path, dict]]:
    """(run dir, status.json) of every job below ``dirs``, read once for the page (unreadable ones skipped)."""
    out = []
    for d in dirs:
        for f in sorted(Path(d).rglob("status.json")) if Path(d).is_dir() else []:
            try:
                out.append((f.parent, json.loads(f.read_text())))
            except (OSError, ValueError):
                continue
    return out


def _timed(st: Mapping) -> bool:
    """A job whose start and finish are its own (not a record restored from a report)."""
    return bool(st.get("started") and st.get("finished") and not st.get("restored_from"))


def job_intervals(statuses: list[tuple[Path, dict]]) -> list[tuple[str, str, str, str]]:
    """(run dir, host, started, finished) of every timed job of ``statuses`` (:func:`job_statuses`): what
    :func:`job_times` checks a section's jobs against to tell which ran side by side."""
    return [(str(d.resolve()), str(st.get("host", "?")), st["started"], st["finished"])
            for d, st in statuses if _timed(st)]


def machine_time(intervals: Sequence[tuple[str, str, str, str]]) -> dict:
    """The compute a set of jobs (:func:`job_intervals`) took: their summed start-to-finish spans, and
    the machine time, the union of the spans per host summed over hosts (jobs side by side on one
    machine count once), which is what a time budget on one machine is about."""
    spans: dict[str, list[tuple[_dt.datetime, _dt.datetime]]] = {}
    for _d, host, a, b in dict.fromkeys(intervals):
        spans.setdefault(host, []).append((_dt.datetime.fromisoformat(a), _dt.datetime.fromisoformat(b)))
    summed = union = 0.0
    for host_spans in spans.values():
        end = None
        for a, b in sorted(host_spans):
            summed += (b - a).total_seconds()
            if end is None or a > end:
                union += (b - a).total_seconds()
                end = b
            elif b > end:
                union += (b - end).total_seconds()
                end = b
    return {"jobs": sum(map(len, spans.values())), "summed": summed, "machine": union, "hosts": len(spans)}


def _machine_time_line(t: dict, restored: int) -> str:
    if not t["jobs"]:
        return "No timed job yet."
    line = (f"Compute: the {t['jobs']} timed jobs on this page ran **{_hms(t['machine'])}** of machine time "
            f"(the union of their start-to-finish spans per host, over {t['hosts']} host name(s); jobs run side by "
            f"side count once), {_hms(t['summed'])} summed over the jobs.")
    if restored:
        line += f" {restored} finished job(s) are restored records without times: not counted."
    return line


def _untimed_done(statuses: list[tuple[Path, dict]]) -> int:
    """Finished jobs that carry no times of their own (records restored from a report)."""
    return sum(st.get("state") == "done" and not _timed(st) for _d, st in statuses)


def job_times(rep: Report, others: list[tuple[str, str, str, str]] = ()) -> dict:
    """Wall time of the jobs from their status.json: the sum over finished jobs of the seconds of all
    their attempts (``total_seconds``; older jobs: the last attempt's ``seconds``), the first start and
    last finish, the machines they ran on, and how many ran while another job of ``others``
    (:func:`job_intervals`) ran on the same host: their seconds overlap, so the sum is more than the
    time the sweep took."""
    total, n, failed, started, finished, machines, untimed, restored = 0.0, 0, 0, [], [], {}, 0, 0
    side_by_side = 0
    for r in rep.runs:
        st = r.status or {}
        if r.restored:
            restored += 1
            continue
        secs = st.get("total_seconds", st.get("seconds"))
        if not st and r.metrics is not None:    # a plain run (no sweep): the stages it computed
            st = {"state": "done"}
            secs = sum(float(x.get("seconds") or 0.0) for x in r.metrics.get("stages", {}).values()
                       if not x.get("hit"))
            machines["machine not recorded (not a sweep job; seconds from metrics.json)"] = \
                machines.get("machine not recorded (not a sweep job; seconds from metrics.json)", 0) + 1
        if st.get("state") in ("done", "failed") and secs is not None:
            total += float(secs)
            n += 1
            failed += st["state"] == "failed"
            if int(st.get("attempt", 1)) > 1 and "total_seconds" not in st:
                untimed += 1
        if st.get("started"):
            started.append(st["started"])
        if st.get("finished"):
            finished.append(st["finished"])
        if st.get("started") and st.get("finished"):
            me, host = str(Path(r.path).resolve()), str(st.get("host", "?"))
            side_by_side += any(d != me and h == host and a < st["finished"] and st["started"] < b
                                for d, h, a, b in others)
        if r.status:
            m = st.get("machine")
            key = describe(m) if m else f"host {st.get('host', '?')} (machine not recorded)"
            machines[key] = machines.get(key, 0) + 1
    return {"seconds": total, "jobs": n, "failed": failed, "first_start": min(started) if started else None,
            "last_finish": max(finished) if finished else None, "machines": machines, "partly_timed": untimed,
            "restored": restored, "side_by_side": side_by_side}


def _times_line(t: dict) -> str:
    restored = ""
    if t.get("restored"):
        restored = (f" {t['restored']} job(s) are records restored from an earlier generated report (their "
                    "run dirs were lost; their wall time and machine were not in it): not counted.")
    if not t["jobs"]:
        return ("No job has finished yet." if not t.get("restored") else "No timed job.") + restored
    ended = f"{t['jobs'] - t['failed']} done" + (f", {t['failed']} failed or stopped" if t["failed"] else "")
    line = f"Wall time: **{_hms(t['seconds'])}** summed over the jobs that ended ({ended})"
    if t["first_start"] and t["last_finish"]:
        line += f" (first start {t['first_start']}, last finish {t['last_finish']})"
    if t["partly_timed"]:
        line += (f"; {t['partly_timed']} of them resumed a killed attempt whose time was not recorded "
                 "(counted: the last attempt)")
    if t.get("side_by_side"):
        line += (f"; {t['side_by_side']} job(s) ran while another job ran on the same machine, so this sum "
                 "is more than the elapsed time and their seconds are not those of a job run alone")
    line += "."
    if t["machines"]:
        line += " Ran on: " + "; ".join(f"{k} — {v} job(s)" for k, v in t["machines"].items()) + "."
    return line + restored


# -- sections ------------------------------------------------------------------------------------
def _kept(live: Path, root: Path, records: Mapping) -> Path:
    """Keep the runs of ``live`` (a dir below the spec's ``records.outputs``) in their record dir and
    return the record dir: the section reads the records, so the page survives the loss of outputs/."""
    outputs, rec_root = root / records.get("outputs", "outputs"), root / records["dir"]
    try:
        rel = live.relative_to(outputs)
    except ValueError:
        raise ReportError(f"{live}: a section dir must be below {outputs} (records.outputs in the spec) "
                          "to be kept under records.dir") from None
    rec = rec_root / rel
    if _has_runs(live):
        for k in keep(live, rec):
            if k.action == "left":
                print(f"note: kept the finished record {k.dst}, not {k.src} ({k.why})", file=sys.stderr)
    return rec


def _section_dirs(sec: dict, root: Path, records: Mapping | None) -> list[Path]:
    """The dirs a report section reads: its runs' records (kept first) or, without records, the dirs."""
    return [_kept(root / d, root, records) for d in sec["dirs"]] if records else [root / d for d in sec["dirs"]]


def _report_section(sec: dict, dirs: list[Path], root: Path, page: Path, docs_out: Path, progress: bool,
                    tally: dict, others: list) -> list[str]:
    L = [f"## {sec['title']}", "", *_text(sec)]
    present = [d for d in dirs if _has_runs(d)]
    cmds = sec.get("commands") or []
    if not present:
        return L + ["**Not run yet.** " + ("It is made by:" if cmds else ""), "", *_commands(cmds)]
    out = docs_out / sec["id"]
    command = "python -m uvt.report " + " ".join(os.path.relpath(d, root) for d in present) + \
        f" --out {os.path.relpath(out, root)}"
    rep = build_report(present, out, ignore=tuple(sec.get("ignore", [])), command=command, progress=progress)
    L += _commands(cmds)
    done = sum(r.state == "done" for r in rep.runs)
    if not rep.summary:
        return L + [f"**Not run yet:** {len(rep.runs)} job director{'y' if len(rep.runs) == 1 else 'ies'}, "
                    "none has evaluated a policy so far.", ""]
    L.append(f"Read {len(rep.runs)} run(s), {done} finished; full report: [{_rel(out / 'report.md', page)}]"
             f"({_rel(out / 'report.md', page)}) (tables as CSV next to it). " + _times_line(job_times(rep, others)))
    L.append("")
    tables = sec.get("tables") or ["III"]
    for kind in tables:
        for entry in rep.tables.get(kind, []):
            if kind == "III":
                L += [f"Suite success (`{entry[0]}`), mean [95 % CI] over seeds:", "", entry[1]]
            elif kind == "I":
                suite, pert, md = entry
                what = "unperturbed" if pert == "none" else "all perturbations pooled"
                L += [f"Per task and suite average (`{suite}`, {what}), mean [95 % CI] over seeds:", "", md]
            else:
                L += [f"Suite success by perturbation (`{entry[0]}`):", "", entry[1]]
    for key, caption in (("plot", "success vs training step"), ("plot_perturbed", "perturbed, pooled")):
        if key in rep.files:
            L += [f"![{caption}]({_rel(rep.files[key], page)})", ""]
    L += _findings(sec, rep, tally)
    n_missing = len(rep.issues)
    L.append(f"Missing or unfinished: {n_missing} entr{'y' if n_missing == 1 else 'ies'}"
             + (" (listed in the report's last section)." if n_missing else "."))
    L.append("")
    return L


def _has_runs(d: Path) -> bool:
    """A directory that exists and holds at least one run directory (a sweep not launched yet: no)."""
    if not d.is_dir():
        return False
    try:
        return bool(discover([d])[0])
    except ReportError:
        return False


def _findings(sec: dict, rep: Report, tally: dict) -> list[str]:
    """The comparison bullets; ``tally[section title]`` gets the verdict counts for the page summary."""
    spec = sec.get("compare")
    if not spec:
        return []
    against = spec.get("against") or []
    comps = F.compare(rep.summary, rep.labels, spec.get("baseline") or {}, against,
                      within=tuple(spec.get("within", ["head"])), tasks=spec.get("tasks"),
                      perturbations=spec.get("perturbations"))
    if not comps:
        return ["**Comparisons:** none yet (a method and its baseline must both have evaluated a cell).", ""]
    t = F.tally(comps)
    tally[sec["title"]] = (t, sec["id"])
    L = [f"**Comparisons** (each method against its baseline, per cell; "
         f"{t[F.HIGHER]} higher, {t[F.LOWER]} lower, {t[F.OVERLAP]} with overlapping 95 % intervals):", ""]
    L += ["* " + F.sentence(c) for c in comps]
    return L + [""]


def _run_section(sec: dict, root: Path, page: Path) -> list[str]:
    L = [f"## {sec['title']}", "", *_text(sec), *_commands(sec.get("commands"))]
    d = root / sec["dir"]
    mpath = d / "metrics.json"
    if not mpath.is_file():
        return L + [f"**Not run yet** (no `{_rel(mpath, page)}`).", ""]
    try:
        metrics = json.loads(mpath.read_text())
        stages = metrics["stages"]
    except (json.JSONDecodeError, KeyError) as e:
        raise ReportError(f"{mpath}: not a pipeline metrics.json ({e})") from None
    body, total = [], 0.0
    for name, st in stages.items():
        secs = float(st.get("seconds") or 0.0)
        total += secs
        body.append([name, "cache hit" if st.get("hit") else "computed", f"{secs:.0f}"])
    body.append(["**sum**", "", f"**{total:.0f}**"])
    L += [f"Stages, from [{mpath.name}]({_rel(mpath, page)}):", "",
          markdown_table(["stage", "status", "seconds"], body, ["---", "---", "---:"])]
    tables = sorted(d.glob("results_*.md"), key=lambda p: int(p.stem.split("_")[1]) if p.stem.split("_")[1].isdigit() else -1)
    if tables:
        last = tables[-1]
        L += [f"Evaluation at {last.stem.split('_')[1]} steps, from [{last.name}]({_rel(last, page)}):", "",
              last.read_text().strip(), ""]
    return L


def _analysis_section(sec: dict, root: Path, page: Path, docs_out: Path) -> list[str]:
    L = [f"## {sec['title']}", "", *_text(sec), *_commands(sec.get("commands"))]
    keep = docs_out / sec["id"]
    tsne_rows, smooth_rows, figures, missing, tsne_notes, smooth_notes = [], [], [], [], [], []
    groups: dict[str, list[float]] = {}     # group -> the policy's normalised jerk of each run
    for entry in sec["runs"]:
        name, src = entry["name"], root / entry["dir"]
        dst = keep / name
        for what in entry.get("do", ["tsne", "smoothness"]):
            fresh = src / "analysis" / f"{what}.json"
            if fresh.is_file():       # copy what the analysis wrote in the run dir next to the page
                dst.mkdir(parents=True, exist_ok=True)
                for ext in ("json", "png"):
                    f = src / "analysis" / f"{what}.{ext}"
                    if f.is_file():
                        shutil.copyfile(f, dst / f.name)
            kept = dst / f"{what}.json"
            if not kept.is_file():
                missing.append(f"`{what}` of {name} (`python -m uvt.analysis.{what} run_dir={entry['dir']}`)")
                continue
            data = json.loads(kept.read_text())
            if what == "tsne":
                tsne_rows += _tsne_rows(name, data)
                tsne_notes += _tsne_notes(name, data)
            else:
                smooth_rows += _smooth_rows(name, data)
                smooth_notes += _smooth_notes(name, data)
                policy = [m for k, m in data.get("table", {}).items() if not k.startswith("demo")]
                if entry.get("group") and policy:
                    groups.setdefault(str(entry["group"]), []).append(float(policy[0]["msj"]))
            if entry.get("figure", True) and (dst / f"{what}.png").is_file():
                figures.append(f"![{what} — {name}]({_rel(dst / f'{what}.png', page)})")
    if tsne_rows:
        L += ["Cluster metrics in the original spaces (z-scored per feature; k-NN folds hold out whole demos):", "",
              markdown_table(["run", "label", "space", "dim", "silhouette", "k-NN accuracy", "chance", "points"],
                             tsne_rows, ["---"] * 4 + ["---:"] * 4)]
        L += [*tsne_notes, ""]
    if smooth_rows:
        L += ["Smoothness of the actions the policy executes open-loop on held-out demos, and of the demos "
              "themselves (lower = smoother):", "",
              markdown_table(["run", "series", "trajectories", "steps", "norm. mean sq. jerk", "high-band energy"],
                             smooth_rows, ["---", "---", "---:", "---:", "---:", "---:"]), *smooth_notes, ""]
        L += _group_notes(sec.get("smoothness_compare"), groups)
    L += [*figures, ""] if figures else []
    if missing:
        L += ["Not run yet: " + "; ".join(missing) + ".", ""]
    return L


def _group_notes(spec: Mapping | None, groups: Mapping[str, list[float]]) -> list[str]:
    """Policy jerk per group of runs (mean [95 % t-CI] over its seeds), each group against the baseline
    group: lower / higher when the intervals do not overlap."""
    if not spec or not groups:
        return []
    from uvt.report.stats import student_t_interval

    def cell(vals):
        if len(vals) < 2:
            return vals[0], vals[0], vals[0], f"{vals[0]:.3f} (1 run)"
        m, lo, hi = student_t_interval(vals)
        return m, lo, hi, f"{m:.3f} [{lo:.3f}, {hi:.3f}] ({len(vals)} runs)"

    base = spec.get("baseline")
    if base not in groups:
        return [f"Smoothness by group: no run of the baseline group {base!r} yet.", ""]
    bm, blo, bhi, btxt = cell(groups[base])
    out = ["Policy's normalised jerk by group, mean [95 % CI] over seeds:", ""]
    for g in spec.get("against", []):
        if g not in groups:
            out.append(f"* {g}: no run yet.")
            continue
        m, lo, hi, txt = cell(groups[g])
        verdict = ("**smoother**" if hi < blo else "**rougher**" if lo > bhi else "intervals overlap")
        if len(groups[g]) < 2 or len(groups[base]) < 2:
            verdict = "one run on a side, no interval yet"
        out.append(f"* {g} vs {base}: {verdict}: {txt} vs {btxt}, ratio {m / bm:.2f}.")
    return out + [""]


def _fmt(x) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


def _tsne_rows(name: str, data: dict) -> list[list[str]]:
    rows = []
    spaces = data.get("spaces", {})
    labels = sorted({lab for s in spaces.values() for lab in s.get("original", {})})
    for lab in labels:
        for space in ("u", "a"):
            m = spaces.get(space, {}).get("original", {}).get(lab)
            if not m or m.get("classes", 2) < 2:
                continue
            rows.append([name, lab, {"u": "u_t", "a": "a_t"}[space], str(spaces[space].get("dim", "?")),
                         _fmt(m.get("silhouette")), _fmt(m.get("knn_accuracy")), _fmt(m.get("knn_chance")),
                         str(m.get("n", data.get("n_points", "?")))])
    return rows


def _tsne_notes(name: str, data: dict) -> list[str]:
    """Per label: does u_t group it better than a_t, on both measures, on one, or on neither?"""
    spaces = data.get("spaces", {})
    u, a = spaces.get("u", {}).get("original", {}), spaces.get("a", {}).get("original", {})
    out = []
    for lab in sorted(set(u) & set(a)):
        mu, ma = u[lab], a[lab]
        if mu.get("classes", 2) < 2:
            continue
        wins = [k for k in ("silhouette", "knn_accuracy") if _gt(mu.get(k), ma.get(k))]
        losses = [k for k in ("silhouette", "knn_accuracy") if _gt(ma.get(k), mu.get(k))]
        verdict = ("u_t groups it more than a_t on both measures" if len(wins) == 2 else
                   "a_t groups it more than u_t on both measures" if len(losses) == 2 else
                   "the two measures disagree" if wins and losses else "no difference")
        out.append(f"* {name}, by {lab}: {verdict} (silhouette {_fmt(mu.get('silhouette'))} vs "
                   f"{_fmt(ma.get('silhouette'))}, k-NN accuracy {_fmt(mu.get('knn_accuracy'))} vs "
                   f"{_fmt(ma.get('knn_accuracy'))}, chance {_fmt(mu.get('knn_chance'))}).")
    return out


def _gt(x, y) -> bool:
    ok = all(isinstance(v, (int, float)) and not math.isnan(v) for v in (x, y))
    return ok and x > y


def _smooth_notes(name: str, data: dict) -> list[str]:
    """The policy's jerk relative to the demonstrations' (a ratio below 1: smoother than the demos)."""
    table = data.get("table", {})
    demo = next((m for k, m in table.items() if k.startswith("demo")), None)
    out = []
    for series, m in table.items():
        if m is demo or demo is None or not demo.get("msj"):
            continue
        out.append(f"* {name}: {series} has {m['msj'] / demo['msj']:.2f}× the demonstrations' normalised jerk and "
                   f"{m['hf_fraction'] / demo['hf_fraction']:.2f}× their high-band energy.")
    return out


def _smooth_rows(name: str, data: dict) -> list[list[str]]:
    rows = []
    for series, m in data.get("table", {}).items():
        rows.append([name, series, str(m.get("trajectories", "?")), str(m.get("steps", "?")), _fmt(m.get("msj")),
                     _fmt(m.get("hf_fraction"))])
    return rows


def _anchor(title: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, spaces to dashes."""
    keep = "".join(ch for ch in title.lower() if ch.isalnum() or ch in " -_")
    return keep.replace(" ", "-")


# -- the page ------------------------------------------------------------------------------------
def build_results(spec_path: str | os.PathLike = "docs/results.yaml", out: str | os.PathLike | None = None,
                  root: str | os.PathLike | None = None, progress: bool = False) -> Path:
    """Write the results page (default ``docs/results.md``, its files under ``docs/results/``)."""
    root = Path(root) if root is not None else Path.cwd()
    spec_path = Path(spec_path) if Path(spec_path).is_absolute() else root / spec_path
    spec = load_spec(spec_path)
    page = Path(out) if out is not None else root / spec.get("out", "docs/results.md")
    page = page if page.is_absolute() else root / page
    docs_out = page.parent / spec.get("files_dir", "results")
    now = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    commit = _git_commit(root)
    L = [f"# {spec.get('title', 'Results')}", "",
         f"Generated by `python -m uvt.report.results` from [{spec_path.name}]({_rel(spec_path, page)}) on {now}"
         + (f" (code at commit `{commit}`)" if commit else "") + "; do not edit by hand: every number below is "
         "read from the runs' files. Page made on: " + describe(machine_info()) + ".", "",
         *_text(spec)]
    body, tally = [], {}
    # every section's runs first (kept as records), so each section can tell which of its jobs ran
    # side by side with any job on the page
    reports = [sec for sec in spec["sections"] if sec["kind"] == "report"]
    dirs = {id(sec): _section_dirs(sec, root, spec.get("records")) for sec in reports}
    statuses = job_statuses(list(dict.fromkeys(d for ds in dirs.values() for d in ds)))
    others = job_intervals(statuses)
    for sec in spec["sections"]:
        if sec["kind"] == "report":
            body += _report_section(sec, dirs[id(sec)], root, page, docs_out, progress, tally, others)
        elif sec["kind"] == "run":
            body += _run_section(sec, root, page)
        else:
            body += _analysis_section(sec, root, page, docs_out)
    L += ["## At a glance", "", "Each comparison is one method against its baseline in one table cell (task or "
          "suite, budget, perturbation); the verdict rule is in uvt/report/findings.py: higher or lower only when "
          "the two 95 % intervals over seeds do not overlap.", ""]
    if tally:
        L.append(markdown_table(["section", "higher", "lower", "intervals overlap"],
                                [[f"[{title}](#{_anchor(title)})", str(t[F.HIGHER]), str(t[F.LOWER]),
                                  str(t[F.OVERLAP])] for title, (t, _id) in tally.items()],
                                ["---", "---:", "---:", "---:"]))
    else:
        L += ["No comparison has both sides evaluated yet.", ""]
    L += [_machine_time_line(machine_time(others), _untimed_done(statuses)), ""]
    L += body
    page.parent.mkdir(parents=True, exist_ok=True)
    from uvt.core.fileio import write_text_atomic

    write_text_atomic(page, "\n".join(L).rstrip() + "\n")
    return page


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m uvt.report.results",
                                description="Write the results page (docs/results.md) from the sections of its "
                                            "spec (docs/results.yaml): reports of the sweeps, the default run and "
                                            "the analyses, every number read from the run files.")
    p.add_argument("--spec", default="docs/results.yaml", help="the page's sections (default: docs/results.yaml)")
    p.add_argument("--out", default=None, help="the page (default: the spec's 'out', else docs/results.md)")
    p.add_argument("--root", default=None, help="the directory the spec's paths are relative to (default: cwd)")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        page = build_results(args.spec, args.out, args.root, progress=sys.stderr.isatty())
    except ReportError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
