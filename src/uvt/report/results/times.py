"""What the page's jobs cost: wall time and machine from their status.json, and which ran side by side."""

from __future__ import annotations

import datetime as _dt
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

from uvt.core.machine import describe
from uvt.report.render import ENV


def job_statuses(dirs: Sequence[Path]) -> list[tuple[Path, dict]]:
    """(run dir, status.json) of every job below ``dirs`` (unreadable ones skipped)."""
    out = []
    for f in (f for d in map(Path, dirs) if d.is_dir() for f in sorted(d.rglob("status.json"))):
        try:
            out.append((f.parent, json.loads(f.read_text())))
        except (OSError, ValueError):
            continue
    return out


def _timed(st: Mapping) -> bool:
    """A job whose start and finish are its own (not a record restored from a report)."""
    return bool(st.get("started") and st.get("finished") and not st.get("restored_from"))


def job_intervals(statuses: Sequence[tuple[Path, dict]]) -> list[tuple[str, str, str, str]]:
    """(run dir, host, started, finished) of the timed jobs."""
    return [(str(d.resolve()), str(st.get("host", "?")), st["started"], st["finished"])
            for d, st in statuses if _timed(st)]


def untimed_done(statuses: Sequence[tuple[Path, dict]]) -> int:
    return sum(st.get("state") == "done" and not _timed(st) for _d, st in statuses)


def machine_time(intervals: Sequence[tuple[str, str, str, str]]) -> dict:
    """The summed start-to-finish spans, and the machine time: the union of the spans per host (jobs side
    by side on one machine count once), summed over hosts; a job listed twice counts once."""
    spans: dict[str, list] = {}
    for _d, host, a, b in dict.fromkeys(intervals):
        spans.setdefault(host, []).append((_dt.datetime.fromisoformat(a), _dt.datetime.fromisoformat(b)))
    summed = union = 0.0
    for host_spans in spans.values():
        end = None
        for a, b in sorted(host_spans):
            summed += (b - a).total_seconds()
            if end is None or a > end:
                union, end = union + (b - a).total_seconds(), b
            elif b > end:
                union, end = union + (b - end).total_seconds(), b
    return {"jobs": sum(map(len, spans.values())), "summed": summed, "machine": union, "hosts": len(spans)}


def job_times(runs, others: Sequence[tuple[str, str, str, str]] = ()) -> dict:
    """Wall time of the runs' finished jobs (``total_seconds``: every attempt; older jobs: the last attempt's
    ``seconds``), first start, last finish, machines, restored records, and how many ran while another
    job of ``others`` ran on the same host."""
    t = {"seconds": 0.0, "jobs": 0, "failed": 0, "started": [], "finished": [], "machines": {}, "partly_timed": 0,
         "restored": 0, "side_by_side": 0, "resumed": []}
    for r in runs:
        st, secs = r.status or {}, (r.status or {}).get("total_seconds", (r.status or {}).get("seconds"))
        if st.get("resumes"):      # [{"stage": ..., "from_step": ...}]: the job continued from a checkpoint
            t["resumed"].append((Path(r.path).name, [(str(x.get("stage", "?")), x.get("from_step"))
                                                     for x in st["resumes"]]))
        if r.restored:
            t["restored"] += 1
            continue
        if not st and r.metrics is not None:    # a plain run (no sweep): the stages it computed
            st, secs = {"state": "done"}, sum(float(x.get("seconds") or 0.0) for x in r.metrics.get("stages", {})
                                              .values() if not x.get("hit"))
            key = "machine not recorded (not a sweep job; seconds from metrics.json)"
            t["machines"][key] = t["machines"].get(key, 0) + 1
        if st.get("state") in ("done", "failed") and secs is not None:
            t["seconds"] += float(secs)
            t["jobs"] += 1
            t["failed"] += st["state"] == "failed"
            t["partly_timed"] += int(st.get("attempt", 1)) > 1 and "total_seconds" not in st
        for k in ("started", "finished"):
            if st.get(k):
                t[k].append(st[k])
        if st.get("started") and st.get("finished"):
            me, host = str(Path(r.path).resolve()), str(st.get("host", "?"))
            t["side_by_side"] += any(d != me and h == host and a < st["finished"] and st["started"] < b
                                     for d, h, a, b in others)
        if r.status:
            key = describe(st["machine"]) if st.get("machine") else f"host {st.get('host', '?')} (machine not recorded)"
            t["machines"][key] = t["machines"].get(key, 0) + 1
    return t


def times_line(t: dict) -> str:
    return ENV.get_template("times.md.j2").module.times_line(t).strip()


def machine_time_line(t: dict, restored: int) -> str:
    return ENV.get_template("times.md.j2").module.machine_time_line(t, restored).strip()
