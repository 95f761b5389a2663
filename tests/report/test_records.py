"""uvt.report.records: runs kept under docs/results/runs, restored into outputs/, and made from a report.

The sweep is test_report.py's fake one (Hydra-composed configs, evaluation tables written by
EvalResults.write); a record must give the report the same numbers as the run it was kept from."""

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from omegaconf import OmegaConf
from report.fake_runs import BASE, COUNTS, _compose, _job

from uvt.core import config as CC
from uvt.report import build_report
from uvt.report.records import keep, kept_files, restore
from uvt.report.results import build_results
from uvt.sweep import status as ST

PREFIX = "data.tasks=[Lift,Stack],eval.every_steps=[4]"


def _sweep(root):
    for target in ("action", "uvt"):
        for seed in (0, 1):
            d = _job(root, f"{PREFIX},seed={seed},target={target}", [f"seed={seed}", f"target={target}"],
                     {s: COUNTS[(target, seed, s)] for s in (4, 8)})
            (d / "checkpoints").mkdir()
            (d / "checkpoints" / "last.ckpt").write_bytes(b"\0" * 4096)   # not kept
            (d / "analysis").mkdir()
            (d / "analysis" / "smoothness.json").write_text('{"jerk": 1.0}')
            (d / "logs").mkdir()             # the validation curve, as the CSV logger writes it
            (d / "logs" / "metrics.csv").write_text("step,policy/val/loss\n4,0.9\n8,0.7\n")
            (d / "logs" / "hparams.yaml").write_text("{}\n")                # not kept
    mr = _compose(BASE, hydra=True)
    mr.hydra.sweeper.params = {"target": "action,uvt"}
    mr.hydra.overrides.task = [*BASE, "seed=0,1"]
    OmegaConf.save(mr, root / "multirun.yaml")
    return root


def _summary(rep):
    return sorted((r.method, r.task, r.step, round(r.mean, 9), r.n_seeds) for r in rep.summary.itertuples())


def test_a_record_gives_the_report_the_same_numbers_and_keeps_no_checkpoint(tmp_path):
    live = _sweep(tmp_path / "outputs" / "sweeps" / "abl")
    rec = tmp_path / "records" / "sweeps" / "abl"
    got = keep(live, rec)
    assert [k.action for k in got] == ["kept"] * 4
    job = rec / f"{PREFIX},seed=0,target=uvt"
    assert sorted(map(str, kept_files(job))) == sorted([".hydra/config.yaml", ".hydra/overrides.yaml",
                                                        "analysis/smoothness.json", "eval/results_4.csv",
                                                        "logs/metrics.csv",
                                                        "eval/results_4.md", "eval/results_4_episodes.csv",
                                                        "eval/results_8.csv", "eval/results_8.md",
                                                        "eval/results_8_episodes.csv", "metrics.json",
                                                        "status.json"])
    assert not (job / "checkpoints").exists() and (rec / "multirun.yaml").is_file()
    assert (job / "logs" / "metrics.csv").read_text().splitlines()[-1] == "8,0.7"     # the curve can be read back
    a = build_report([live], tmp_path / "ra")
    shutil.rmtree(tmp_path / "outputs")                     # the machine is gone: the records remain
    b = build_report([rec], tmp_path / "rb")
    assert _summary(a) == _summary(b) and len(b.runs) == 4
    assert [i.why for i in b.issues] == [i.why for i in a.issues]     # same grid, nothing missing in either
    # a record is itself a run dir: it can be kept elsewhere as it is
    assert {k.action for k in keep(rec, tmp_path / "records2")} == {"kept"}


def test_a_finished_record_is_not_replaced_by_an_unfinished_run(tmp_path):
    live = _sweep(tmp_path / "outputs" / "sweeps" / "abl")
    rec = tmp_path / "records"
    keep(live, rec)
    job = f"{PREFIX},seed=1,target=action"
    assert {k.action for k in keep(live, rec)} == {"unchanged"}
    # a relaunch on a new machine: the job dir starts again (running, one evaluation so far)
    shutil.rmtree(live / job)
    _job(live, job, ["seed=1", "target=action"], {4: COUNTS[("action", 1, 4)]}, state="running")
    got = {k.dst.name: k for k in keep(live, rec)}
    assert got[job].action == "left" and "running" in got[job].why
    assert json.loads((rec / job / "status.json").read_text())["state"] == "done"
    assert (rec / job / "eval" / "results_8.csv").is_file()
    # it finishes (with other counts): now the record follows it
    shutil.rmtree(live / job)
    _job(live, job, ["seed=1", "target=action"], {4: COUNTS[("uvt", 1, 4)], 8: COUNTS[("uvt", 1, 8)]})
    assert {k.dst.name: k.action for k in keep(live, rec)}[job] == "kept"
    assert (rec / job / "eval" / "results_4.csv").read_bytes() == (live / job / "eval" / "results_4.csv").read_bytes()
    assert not [p for p in rec.iterdir() if p.name.startswith(".")]      # no temp folder left behind


def test_a_point_that_never_started_is_not_kept(tmp_path):
    live = _sweep(tmp_path / "outputs" / "sweeps" / "abl")
    composed = live / f"{PREFIX},seed=2,target=uvt"            # a dry run's config, nothing ran
    (composed / ".hydra").mkdir(parents=True)
    shutil.copy2(live / f"{PREFIX},seed=0,target=uvt" / ".hydra" / "config.yaml", composed / ".hydra")
    got = {k.dst.name: k for k in keep(live, tmp_path / "records")}
    assert got[composed.name].action == "not kept" and "never started" in got[composed.name].why
    assert not (tmp_path / "records" / composed.name).exists()
    assert [k.action for n, k in sorted(got.items()) if n != composed.name] == ["kept"] * 4


def test_restore_lets_a_relaunched_sweep_skip_the_finished_jobs(tmp_path):
    live = _sweep(tmp_path / "outputs" / "sweeps" / "abl")
    job = live / f"{PREFIX},seed=0,target=uvt"
    cfg = {"seed": 0, "target": {"name": "uvt"}}
    h = CC.config_hash(cfg)
    st = json.loads((job / "status.json").read_text())
    (job / "status.json").write_text(json.dumps({**st, "config_hash": h}))
    rec = tmp_path / "records"
    keep(live, rec)
    killed = rec / f"{PREFIX},seed=1,target=action"          # a job that was running when its machine went
    ST.write_status(killed, {**json.loads((killed / "status.json").read_text()), "state": "running"})
    fresh = tmp_path / "new_machine" / "outputs"
    (fresh / f"{PREFIX},seed=1,target=uvt").mkdir(parents=True)
    (fresh / f"{PREFIX},seed=1,target=uvt" / "status.json").write_text('{"state": "running"}')
    got = {k.dst.name: k.action for k in restore(rec, fresh)}
    assert got[job.name] == "restored" and got[f"{PREFIX},seed=1,target=uvt"] == "exists"
    assert got[killed.name] == "not restored" and not (fresh / killed.name).exists()   # it runs again
    assert json.loads((fresh / f"{PREFIX},seed=1,target=uvt" / "status.json").read_text()) == {"state": "running"}
    state = ST.job_state(fresh / job.name, h, cfg)
    assert state.state == ST.DONE and ST.decide(state).run is False


def _from_report_script():
    """scripts/records_from_report.py (a one-off recovery, outside the package), loaded as a module."""
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "scripts" / "records_from_report.py"
    spec = importlib.util.spec_from_file_location("records_from_report", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_from_report_makes_records_with_the_reports_numbers(tmp_path):
    from_report = _from_report_script().from_report
    live = _sweep(tmp_path / "outputs" / "sweeps" / "abl")
    _job(live, f"{PREFIX},seed=0,target=two_head", ["seed=0", "target=two_head"], {4: COUNTS[("two_head", 0, 4)]},
         state="running")
    a = build_report([live], tmp_path / "report")
    configs = tmp_path / "composed"            # what a dry run leaves: Hydra's files only
    for d in live.iterdir():
        if d.is_dir():
            shutil.copytree(d / ".hydra", configs / d.name / ".hydra")
    shutil.copy2(live / "multirun.yaml", configs / "multirun.yaml")
    shutil.rmtree(tmp_path / "outputs")
    got = from_report(tmp_path / "report", configs, tmp_path / "rec", note="lost")
    assert sorted(k.action for k in got) == ["left"] + ["restored"] * 4     # the running job is not made done
    b = build_report([tmp_path / "rec"], tmp_path / "rb")
    want = [r for r in _summary(a) if not r[0].startswith("two_head")]
    assert _summary(b) == want
    st = json.loads((tmp_path / "rec" / f"{PREFIX},seed=0,target=uvt" / "status.json").read_text())
    assert st["state"] == "done" and st["restored_from"].endswith("success_by_run.csv") and st["note"] == "lost"
    # the hash a relaunched sweep compares: the job is skipped once restored into outputs/
    cfg = OmegaConf.load(configs / f"{PREFIX},seed=0,target=uvt" / ".hydra" / "config.yaml")
    for k in ("paths", "hydra"):      # Hydra-only interpolations, left out of the hash
        cfg.pop(k, None)
    assert st["config_hash"] == CC.config_hash(cfg)
    # a restored record is done without metrics.json: not listed as broken (and the grid is complete)
    assert b.issues == []


def test_results_page_keeps_its_runs_and_is_made_again_without_outputs(tmp_path):
    root = tmp_path / "repo"
    _sweep(root / "outputs" / "sweeps" / "abl")
    spec = {"title": "R", "out": "docs/results.md", "records": {"dir": "docs/results/runs", "outputs": "outputs"},
            "sections": [{"id": "abl", "kind": "report", "title": "Abl", "dirs": ["outputs/sweeps/abl"],
                          "tables": ["III"], "compare": {"baseline": {"target": "action"},
                                                         "against": [{"target": "uvt"}], "tasks": ["(suite)"]}}]}
    (root / "docs").mkdir(parents=True)
    (root / "docs" / "results.yaml").write_text(json.dumps(spec))
    page = build_results("docs/results.yaml", root=root)
    first = page.read_text()
    assert (root / "docs" / "results" / "runs" / "sweeps" / "abl" / "multirun.yaml").is_file()
    shutil.rmtree(root / "outputs")
    second = build_results("docs/results.yaml", root=root).read_text()
    strip = [ln for ln in first.splitlines() if not ln.startswith("Generated by")]
    assert strip == [ln for ln in second.splitlines() if not ln.startswith("Generated by")]
    assert "Suite success" in second
    assert "docs/results/runs/sweeps/abl" in (root / "docs" / "results" / "abl" / "report.md").read_text()


def test_cli_keep_needs_dirs_below_outputs(tmp_path):
    (tmp_path / "elsewhere").mkdir()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    r = subprocess.run([sys.executable, "-m", "uvt.report.records", "--outputs", str(tmp_path / "outputs"), "keep",
                        str(tmp_path / "elsewhere")], capture_output=True, text=True, env=env)
    assert r.returncode == 2 and "not below" in r.stderr
    r = subprocess.run([sys.executable, "-m", "uvt.report.records", "--outputs", str(tmp_path / "outputs"), "keep"],
                       capture_output=True, text=True, env=env)
    assert r.returncode == 2 and "no sweep dirs" in r.stderr


def test_a_one_point_launch_does_not_replace_the_kept_grid(tmp_path):
    live = _sweep(tmp_path / "outputs" / "sweeps" / "abl")
    rec = tmp_path / "records"
    keep(live, rec)
    whole = (rec / "multirun.yaml").read_text()
    one = OmegaConf.load(live / "multirun.yaml")        # `train.py -m +sweep=abl target=uvt seed=0`
    one.hydra.sweeper.params = {}
    one.hydra.overrides.task = [*BASE, "target=uvt", "seed=0"]
    OmegaConf.save(one, live / "multirun.yaml")
    keep(live, rec)
    assert (rec / "multirun.yaml").read_text() == whole
    assert build_report([rec], tmp_path / "r").issues == []       # the 4-point grid, all 4 kept


def test_kept_records_store_paths_relative_to_the_repository(tmp_path):
    """A run made in another checkout (its status.json and metrics.json name that machine's absolute paths)
    is kept with those paths relative to the repository, and the report reads old and new records alike."""
    root = tmp_path / "repo"
    live = _sweep(root / "outputs" / "sweeps" / "abl")
    job = live / f"{PREFIX},seed=0,target=uvt"
    elsewhere = "/home/someone/uvt"                          # the checkout the job ran in
    st = json.loads((job / "status.json").read_text())
    (job / "status.json").write_text(json.dumps({**st, "run_dir": f"{elsewhere}/outputs/sweeps/abl/{job.name}"}))
    m = json.loads((job / "metrics.json").read_text())
    m["stages"] = {"demos": {"path": f"{elsewhere}/.cache/uvt/demos/abc", "hit": True},
                   "policy": {"path": f"{elsewhere}/outputs/sweeps/abl/{job.name}/policy.ckpt"},
                   "other": {"path": "/opt/elsewhere/file"}}      # outside any repository: left as it is
    (job / "metrics.json").write_text(json.dumps(m))
    mr = OmegaConf.load(live / "multirun.yaml")
    mr.hydra.runtime.cwd = str(root)
    OmegaConf.save(mr, live / "multirun.yaml")
    old = build_report([live], tmp_path / "old")
    rec = root / "docs" / "results" / "runs" / "sweeps" / "abl"
    keep(live, rec, root=root)
    kept = json.loads((rec / job.name / "status.json").read_text())
    assert kept["run_dir"] == f"outputs/sweeps/abl/{job.name}"
    stages = json.loads((rec / job.name / "metrics.json").read_text())["stages"]
    assert [stages[k]["path"] for k in ("demos", "policy", "other")] == [
        ".cache/uvt/demos/abc", f"outputs/sweeps/abl/{job.name}/policy.ckpt", "/opt/elsewhere/file"]
    assert OmegaConf.load(rec / "multirun.yaml").hydra.runtime.cwd == "."
    assert str(root) not in "".join(p.read_text() for p in rec.rglob("*") if p.is_file())
    assert {k.action for k in keep(live, rec, root=root)} == {"unchanged"}     # kept as it would be again
    new = build_report([rec], tmp_path / "new", root=root)
    assert _summary(new) == _summary(old) and [i.why for i in new.issues] == [i.why for i in old.issues]
    with (new.files["success_by_run"]).open() as f:          # the report's CSVs are relative to the root too
        assert {r["run_dir"] for r in csv.DictReader(f)} == {f"docs/results/runs/sweeps/abl/{d.name}"
                                                            for d in rec.iterdir() if d.is_dir()}
