"""Hydra multirun sweeps (docs/sweeps.md): every sweep composes and expands to its jobs, the launchers
compose, a real multirun with a failing job reports it, finishes the others and exits non-zero, and a
relaunch skips finished jobs and resumes a killed one."""

import json
import math
import os
import re
import signal
import subprocess
import sys
import time

import pytest
from omegaconf import OmegaConf

from helpers import ROOT, compose, train
from uvt.core import config as CC
from uvt.core import runfiles as RF
from uvt.sweep import checks as CK
from uvt.sweep import groups as GR
from uvt.sweep import job as JB
from uvt.sweep import status as ST
from uvt.sweep import summary as SM

SWEEPS = ROOT / "sweeps"
GR.register_sweeps(SWEEPS)

# sweep -> number of jobs (the counts; docs/sweeps.md lists the same)
GRID_SWEEPS = {"target_ablation": 12, "step_budget": 6, "gamma": 5, "latent_dim": 4, "uvt_loss": 2, "heads": 4,
               "bimanual": 2, "libero_table3": 24, "libero_heads": 6, "libero_loss": 3}
HAS_OPTUNA = __import__("importlib.util").util.find_spec("hydra_plugins.hydra_optuna_sweeper") is not None


def _compose(overrides, hydra_cfg=False):
    return compose(overrides, hydra=hydra_cfg)


def _points(sweep, *extra):
    """The jobs of a sweep as Hydra's basic sweeper makes them: its params (then the command line)
    expanded into the cartesian product, one override list per job."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    cfg = _compose([f"+sweep={sweep}", *extra], hydra_cfg=True)
    params = [f"{k}={v}" for k, v in cfg.hydra.sweeper.params.items()]
    parsed = OverridesParser.create().parse_overrides([*params, *extra])
    batches = BasicSweeper.split_arguments(parsed, None)
    return [list(job) for batch in batches for job in batch]


def _train(tmp, *args, cache=None, timeout=600, check=None):
    return train(tmp, *args, cache=cache, timeout=timeout, check=check)


def _dry_lines(out):
    return re.findall(r"^\[dry-run\] #(\d+)\s+(\w+)\s+(\S+)", out, re.M)


# --- composition -----------------------------------------------------------------------------

@pytest.mark.parametrize("sweep,jobs", sorted(GRID_SWEEPS.items()))
def test_dry_run_lists_every_job_of_each_sweep(tmp_path, sweep, jobs):
    # latent_dim through the joblib launcher, uvt_loss through submitit (its local executor: the SLURM
    # launcher's code path without sbatch): the jobs run in other processes and are collected all the same
    launcher = {"latent_dim": ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"],
                # a folder without %j: submitit's local executor fills %j in only after starting the job,
                # which then races its parent to create that folder (seen as FileNotFoundError under load)
                "uvt_loss": ["hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10",
                             "hydra.launcher.submitit_folder=${hydra.sweep.dir}/.submitit"]}.get(sweep, [])
    res = _train(tmp_path, "-m", f"+sweep={sweep}", "dry_run=true", *launcher, check=0)
    assert f"dry run: {jobs} jobs: {jobs} todo" in res.stdout, res.stdout[-3000:] + res.stderr[-3000:]
    if sweep != "uvt_loss":   # submitit jobs print into <sweep dir>/.submitit/, the parent prints the table
        lines = _dry_lines(res.stdout)
        assert len(lines) == jobs, res.stdout[-3000:]
        assert {state for _, state, _ in lines} == {"todo"}
        assert len({name for _, _, name in lines}) == jobs            # one directory per point
    assert (tmp_path / "out" / "sweeps" / sweep).is_dir()          # run_name = the sweep's name
    assert not list((tmp_path / "out").rglob(RF.STATUS_FILE))        # a dry run writes no status


def test_sweep_points_compose_to_what_the_paper_tables_compare():
    points = {sweep: _points(sweep) for sweep in GRID_SWEEPS}
    assert {s: len(p) for s, p in points.items()} == GRID_SWEEPS
    # ~0.4 s a composition: every point of the variant sweeps (seed 0), the first point of the others
    # (the dry runs compose them all)
    chosen = {s: [p for p in ps if not any(o in ("seed=1", "seed=2") for o in p)]
              if s in ("target_ablation", "uvt_loss") else ps[:1] for s, ps in points.items()}
    jobs = {s: [_compose([f"+sweep={s}", *p]) for p in ps] for s, ps in chosen.items()}
    for s, ps in chosen.items():
        for c, p in zip(jobs[s], ps):
            CK.check_choices(c, p)
            CK.check_benchmark(c)
    assert sorted(p for p in points["target_ablation"] if "variant=uvt" in p) == [
        ["variant=uvt", f"seed={i}"] for i in range(3)]

    abl = jobs["target_ablation"]
    assert {(c.variant.name, c.target.name, c.lam.name) for c in abl} == {
        ("action", "action", "univla_like"), ("two_head_univla", "two_head", "univla_like"),
        ("two_head_villax", "two_head", "villax_like"), ("uvt", "uvt", "univla_like")}
    assert all(c.head.name == "regression" and c.backbone.name == "tiny_qwen" for c in abl)

    scales = {"default": _compose(["benchmark=default"]),
              "libero": _compose(["benchmark=libero", "data=libero_spatial"])}
    bench = scales["default"]
    for c in (c for js in jobs.values() for c in js):   # every sweep runs at its benchmark's one scale
        bench = scales["libero" if c.run_name.startswith("libero_") else "default"]
        assert c.benchmark == bench.benchmark
        assert c.policy.max_steps == c.benchmark.late_steps
        assert list(c.eval.every_steps) == [c.benchmark.early_steps]
        assert 0 < c.benchmark.early_steps < c.benchmark.late_steps
        for key in ("data.demos_per_task", "data.tasks", "eval.tasks", "eval.trials_per_task", "upstream_seed"):
            if key == "eval.trials_per_task" and c.run_name == "step_budget":
                continue   # its perturbed evaluation (7 conditions) runs fewer trials, checked below
            if key == "eval.tasks" and c.run_name == "bimanual":
                continue   # another suite: every one of its tasks, checked below
            assert OmegaConf.select(c, key) == OmegaConf.select(bench, key), key

    bench = scales["default"]
    assert {(c.target.align_loss, c.target.decode_weight) for c in jobs["uvt_loss"]} == {("l2", 0.5), ("l1", 1.0)}
    lib = jobs["libero_table3"][0]
    assert (lib.data.suite, lib.eval.suite, lib.data.render_mode, lib.eval.render_mode) == (
        "libero_spatial", "libero_spatial", "lite", "lite")
    assert sorted(map(sorted, points["libero_table3"])) == sorted(
        sorted([f"variant={v}", f"seed={i}"]) for v in ("action", "two_head_univla", "two_head_villax", "uvt")
        for i in range(6))
    assert {(c.head.name, c.target.name) for c in jobs["libero_heads"]} == {("flow_matching", "action")}
    assert {(c.target.align_loss, c.target.decode_weight) for c in jobs["libero_loss"]} == {("l1", 1.0)}
    assert jobs["step_budget"][0].eval.name == "perturbed"
    assert 0 < jobs["step_budget"][0].eval.trials_per_task < bench.eval.trials_per_task
    assert all(c.target.name == "uvt" and c.head.name == "regression" for s in ("gamma", "latent_dim")
               for c in jobs[s])
    assert sorted(map(sorted, points["step_budget"])) == sorted(
        sorted([f"target={t}", f"seed={i}"]) for t in ("action", "uvt") for i in range(3))
    assert [p for p, in points["gamma"]] == [f"target.decode_weight={g}" for g in ("0", "0.25", "0.5", "1", "2")]
    assert [p for p, in points["latent_dim"]] == [f"mvae.model.latent_dim={d}" for d in (8, 16, 32, 64)]
    bi = jobs["bimanual"][0]
    assert (bi.data.suite, bi.eval.suite, bi.eval.tasks, bi.target.name) == ("bimanual", "bimanual", None, "action")
    assert "frontview" in bi.data.cameras and list(bi.eval.cameras) == list(bi.data.cameras)
    assert sorted(points["bimanual"]) == [["target=action"], ["target=uvt"]]
    assert sorted(map(sorted, points["heads"])) == sorted(
        sorted([f"head={h}", f"target={t}"]) for h in ("regression", "flow_matching") for t in ("action", "uvt"))


def test_experiment_before_the_sweep_keeps_its_scale_after_it_is_refused():
    # +experiment=smoke first: the sweep's variant and family win, the experiment's scale beats the benchmark
    args = ["+experiment=smoke", "+sweep=target_ablation", "variant=two_head_villax"]
    ok = _compose(args)
    assert (ok.target.name, ok.lam.name, ok.head.name) == ("two_head", "villax_like", "regression")
    assert (ok.data.demos_per_task, ok.policy.max_steps, ok.run_name) == (4, 8, "target_ablation")
    CK.check_choices(ok, args)
    # written after the sweep, the experiment replaces the sweep's family and the variant's target
    args = ["+sweep=target_ablation", "+experiment=smoke", "variant=two_head_villax"]
    with pytest.raises(ValueError, match=r"sweep 'target_ablation' stands for backbone=tiny_qwen.*\+experiment"):
        CK.check_choices(_compose(args), args)
    args = [*args, "backbone=tiny_qwen", "head=regression"]
    with pytest.raises(ValueError, match=r"variant 'two_head_villax' stands for target=two_head.*\+experiment"):
        CK.check_choices(_compose(args), args)
    # a choice made on the command line is deliberate
    args = ["+sweep=gamma", "head=flow_matching"]
    CK.check_choices(_compose(args), args)


def test_benchmark_budgets_are_checked():
    cfg = _compose(["benchmark=default", "benchmark.early_steps=4000", "benchmark.late_steps=4000"])
    with pytest.raises(ValueError, match=r"benchmark.early_steps=4000 must be in \(0, benchmark.late_steps=4000\)"):
        CK.check_benchmark(cfg)


def test_unknown_sweep_lists_the_valid_ones(tmp_path):
    res = _train(tmp_path, "-m", "+sweep=nope", "dry_run=true")
    assert res.returncode != 0
    assert "Could not find 'sweep/nope'" in res.stderr and "target_ablation" in res.stderr


def test_launchers_compose_without_slurm():
    joblib = _compose(["+sweep=gamma", "hydra/launcher=joblib"], hydra_cfg=True).hydra.launcher
    assert joblib._target_.endswith("JoblibLauncher")
    plain = _compose(["+sweep=gamma", "hydra/launcher=submitit_slurm"], hydra_cfg=True).hydra.launcher
    assert plain._target_.endswith("SlurmLauncher")
    slurm = _compose(["+sweep=gamma", "hydra/launcher=slurm"], hydra_cfg=True)
    ln = slurm.hydra.launcher
    assert ln._target_.endswith("SlurmLauncher")
    assert (ln.gpus_per_node, ln.tasks_per_node, ln.nodes) == (1, 1, 1)          # one single-GPU job per point
    assert ln.timeout_min > 60 and ln.array_parallelism >= 1 and ln.max_num_timeout >= 1
    assert CC.to_plain(ln, resolve=False)["submitit_folder"] == "${hydra.sweep.dir}/.submitit/%j"   # inside the sweep
    assert slurm.hydra.callbacks.uvt_sweep._target_ == "uvt.sweep.summary.SweepCallback"


@pytest.mark.skipif(not HAS_OPTUNA, reason="hydra_plugins.hydra_optuna_sweeper is not installed "
                    "(optional extra: pip install -e '.[optuna]')")
def test_optuna_sweep_composes():
    cfg = _compose(["+sweep=optuna_gamma"], hydra_cfg=True)
    assert cfg.hydra.sweeper._target_.endswith("OptunaSweeper")
    assert cfg.hydra.sweeper.params["target.decode_weight"].startswith("interval(")
    assert cfg.objective == "policy/eval/single_arm/success"


def test_optuna_sweep_without_the_plugin_names_the_extra(tmp_path):
    if HAS_OPTUNA:
        pytest.skip("the optuna sweeper is installed")
    res = _train(tmp_path, "-m", "+sweep=optuna_gamma", "dry_run=true")
    assert res.returncode != 0 and '.[optuna]' in res.stderr


# --- skip / resume decisions -----------------------------------------------------------------

def test_skip_logic(tmp_path):
    cfg = {"a": 1, "policy": {"max_steps": 8}, "num_threads": 1, "paths": {"run_dir": "/x"}}
    h = CC.config_hash(cfg)
    assert CC.config_hash({**cfg, "num_threads": 4, "rerun": True, "paths": {"run_dir": "/y"}}) == h
    assert CC.config_hash({**cfg, "policy": {"max_steps": 9}}) != h

    run = tmp_path / "run"
    assert ST.job_state(run, h).state == ST.TODO
    assert ST.decide(ST.job_state(run, h)) == ST.Decision(True, False, "never started")

    ST.write_status(run, {"state": "running", "config_hash": h, "started": "t0"})
    st = ST.job_state(run, h)
    assert st.state == ST.PARTIAL and ST.decide(st).run and not ST.decide(st).fresh        # killed: resume

    ST.write_status(run, {"state": "failed", "config_hash": h, "error": "ValueError: x"})
    st = ST.job_state(run, h)
    assert st.state == ST.FAILED and "ValueError: x" in st.reason and not ST.decide(st).fresh

    ST.write_status(run, {"state": "done", "config_hash": h, "config": CC.job_config(cfg)})
    st = ST.job_state(run, h)
    assert st.state == ST.DONE and not ST.decide(st).run                                    # skipped
    assert ST.decide(st, rerun=True) == ST.Decision(True, True, ST.decide(st, rerun=True).reason)  # from scratch

    other = {**cfg, "policy": {"max_steps": 9}}
    st = ST.job_state(run, CC.config_hash(other), CC.job_config(other))
    assert st.state == ST.CHANGED and "policy.max_steps: 8 -> 9" in st.reason
    assert not ST.decide(st).run and "rerun=true" in ST.decide(st).reason   # finished results are kept ...
    assert ST.decide(st, rerun=True).run and ST.decide(st, rerun=True).fresh  # ... unless asked
    ST.write_status(run, {"state": "failed", "config_hash": h})
    st = ST.job_state(run, CC.config_hash(other), CC.job_config(other))
    assert st.state == ST.TODO and st.changed and ST.decide(st).run           # an unfinished one just runs

    (run / "checkpoints").mkdir()
    (run / "checkpoints" / "last.ckpt").write_bytes(b"")
    (run / RF.STATUS_FILE).unlink()
    assert ST.job_state(run, h).state == ST.PARTIAL


def test_each_launch_keeps_its_own_job_records(tmp_path):
    """A second launch into a sweep dir (a dry run, other seeds from another shell) must not wipe the
    job table of one still running; the records of an ended launch (dead pid) and old flat records go."""
    import socket

    cfg = OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}, "dry_run": False})
    jobs = tmp_path / JB.JOBS_DIR
    host = socket.gethostname()
    live = jobs / f"{host}-{os.getppid()}"                  # another launch, still running
    live.mkdir(parents=True)
    (live / "0.json").write_text(json.dumps({"num": 0, "outcome": "done"}))
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    ended = jobs / f"{host}-{dead.pid}"
    ended.mkdir()
    (ended / "0.json").write_text("{}")
    (jobs / "3.json").write_text("{}")                      # an older version's flat record
    cb = SM.SweepCallback(exit_on_failure=False)
    try:
        cb.on_multirun_start(cfg)
        assert cb.records_dir == jobs / f"{host}-{os.getpid()}" and cb.records_dir.is_dir()
        assert os.environ[JB.RECORDS_ENV] == str(cb.records_dir)
    finally:
        os.environ.pop(JB.RECORDS_ENV, None)
    assert (live / "0.json").is_file() and not ended.exists() and not (jobs / "3.json").exists()
    assert SM.read_records(cb.records_dir) == []


# --- real multiruns ----------------------------------------------------------------------------

SMOKE = ["+experiment=smoke", "data.demos_per_task=2", "eval=none", "num_threads=1",
         "trainer.enable_progress_bar=false"]
# two UVT points sharing one LAM and one MVAE, and two points failing at once (an invalid run_until)
POINTS = ["target.decode_weight=0.5,1", "run_until=policy,bogus"]


@pytest.fixture(scope="module")
def multirun(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    t0 = time.time()
    res = _train(tmp, "-m", *SMOKE, *POINTS, "run_name=fail", cache=tmp / "cache", check=1)
    return tmp, res, time.time() - t0


def _job_dirs(tmp):
    base = tmp / "out" / "sweeps" / "fail"
    return {(w, u): base / f"data.demos_per_task=2,eval=none,run_until={u},target.decode_weight={w}"
            for w in ("0.5", "1") for u in ("policy", "bogus")}


def test_failed_job_is_reported_the_others_finish_exit_is_nonzero(multirun):
    tmp, res, _ = multirun
    dirs = _job_dirs(tmp)
    for (_w, until), d in dirs.items():
        st = json.loads((d / RF.STATUS_FILE).read_text())
        assert st["started"] and st["finished"] and st["config_hash"]
        if until == "policy":
            assert st["state"] == "done" and st["metrics"]["steps"] == 8 and st["error"] is None
        else:
            assert st["state"] == "failed"
            assert st["error"].startswith("ValueError: run_until='bogus'; valid stages")
            assert "Traceback" in st["traceback"] and "plan" in st["traceback"]
    assert "4 jobs: 2 done, 2 failed" in res.stdout
    assert re.search(r"│ 1 │ failed .*run_until=bogus", res.stdout), res.stdout[-3000:]
    summary = json.loads((tmp / "out" / "sweeps" / "fail" / SM.SUMMARY_FILE).read_text())
    assert summary["counts"] == {"done": 2, "failed": 2}
    assert [j["outcome"] for j in summary["jobs"]] == ["done", "failed", "done", "failed"]
    assert "2 of 4 jobs failed" in res.stderr + res.stdout


def test_jobs_share_one_mvae(multirun):
    tmp, _, _ = multirun
    dirs = _job_dirs(tmp)
    first = json.loads((dirs["0.5", "policy"] / "metrics.json").read_text())["stages"]
    second = json.loads((dirs["1", "policy"] / "metrics.json").read_text())["stages"]
    assert not first["mvae"]["hit"] and second["mvae"]["hit"] and second["lam"]["hit"]
    assert first["mvae"]["key"] == second["mvae"]["key"]
    assert len([p for p in (tmp / "cache" / "mvae").iterdir() if not p.name.startswith(".")]) == 1


def test_relaunch_skips_finished_jobs_and_resumes_a_killed_one(multirun):
    tmp, _, _ = multirun
    dirs = _job_dirs(tmp)
    done, killed = dirs["0.5", "policy"], dirs["1", "policy"]
    before = json.loads((done / RF.STATUS_FILE).read_text())
    # make job #2 look killed after its last checkpoint: status still "running", no final weights
    st = json.loads((killed / RF.STATUS_FILE).read_text())
    ST.write_status(killed, {**st, "state": "running", "finished": None})
    (killed / "policy.ckpt").unlink()
    assert (killed / "checkpoints" / "last.ckpt").is_file()

    saved = {d: (d / ".hydra" / "config.yaml").read_text() for d in dirs.values()}
    grid = (tmp / "out" / "sweeps" / "fail" / "multirun.yaml").read_text()
    dry = _train(tmp, "-m", *SMOKE, *POINTS, "run_name=fail", "dry_run=true", cache=tmp / "cache", check=0)
    assert [s for _, s, _ in _dry_lines(dry.stdout)] == ["done", "failed", "partial", "failed"]
    # a dry run only reads started jobs: their saved configs and the launch's grid stay as they were
    assert {d: (d / ".hydra" / "config.yaml").read_text() for d in dirs.values()} == saved
    assert (tmp / "out" / "sweeps" / "fail" / "multirun.yaml").read_text() == grid

    # the same command (threads and progress bar are not part of a job's identity)
    res = _train(tmp, "-m", *[a for a in SMOKE if not a.startswith(("num_threads", "trainer."))], *POINTS,
                 "run_name=fail", cache=tmp / "cache", check=1)
    out = res.stdout + res.stderr
    assert "4 jobs: 1 done, 1 skipped, 2 failed" in res.stdout, out[-3000:]
    assert f"resuming the policy from {killed / 'checkpoints' / 'last.ckpt'}" in out
    after = json.loads((done / RF.STATUS_FILE).read_text())
    assert after["finished"] == before["finished"] and after["attempt"] == 1     # untouched
    resumed = json.loads((killed / RF.STATUS_FILE).read_text())
    assert resumed["state"] == "done" and resumed["attempt"] == 2 and (killed / "policy.ckpt").is_file()
    # the resumed job's time adds to the attempt it continued; what ran it is recorded
    assert resumed["total_seconds"] == pytest.approx(st["total_seconds"] + resumed["seconds"], abs=0.11)
    assert resumed["machine"]["cores"] >= 1 and resumed["machine"]["gpu"] == "none"
    assert after["total_seconds"] == before["total_seconds"] == before["seconds"]
    assert json.loads((dirs["0.5", "bogus"] / RF.STATUS_FILE).read_text())["attempt"] == 2


@pytest.mark.slow
def test_a_really_killed_job_resumes_from_its_last_checkpoint(tmp_path):
    """SIGKILL a one-job multirun after its first checkpoint; the relaunch continues it to the end."""
    args = ["-m", "+experiment=smoke", "target=action", "eval=none", "policy.max_steps=120", "policy.ckpt_every=5",
            "policy.val_every=60", "num_threads=1", "trainer.enable_progress_bar=false", "run_name=kill"]
    env = {**os.environ, "UVT_CACHE": str(tmp_path / "cache"), "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, str(ROOT / "train.py"), *args, f"paths.output_dir={tmp_path / 'out'}"]
    job = (tmp_path / "out" / "sweeps" / "kill" /
           "eval=none,policy.ckpt_every=5,policy.max_steps=120,policy.val_every=60,target=action")
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.time() + 600
        while not (job / "checkpoints" / "last.ckpt").is_file():
            assert proc.poll() is None and time.time() < deadline, "the job ended before its first checkpoint"
            time.sleep(0.2)
        time.sleep(1.0)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
    assert json.loads((job / RF.STATUS_FILE).read_text())["state"] == "running"
    res = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "resuming the policy from" in res.stdout + res.stderr
    st = json.loads((job / RF.STATUS_FILE).read_text())
    assert st["state"] == "done" and st["attempt"] == 2 and st["metrics"]["steps"] == 120
    assert not math.isnan(st["seconds"])


def test_other_ranks_resume_as_rank_zero_decided(tmp_path, monkeypatch):
    cfg = OmegaConf.create({"resume": "auto", "seed": 0})
    h = CC.config_hash(cfg)
    monkeypatch.setenv(JB.LAUNCH_ENV, "launch-1")
    # rank 0 turned the finished job into a fresh run (rerun=true): resume=false for every rank
    ST.write_status(tmp_path, {"state": "running", "config_hash": h, "launch": "launch-1", "resume": False})
    assert JB._follow_rank_zero(cfg, tmp_path, h).resume is False


def test_a_running_jobs_status_names_its_machine(tmp_path):
    """The results page says where each job ran, the running ones included."""
    seen = {}

    def runner(cfg):
        seen.update(RF.read_status(tmp_path / "run"))
        return {"metrics": {}}

    JB.run_job(OmegaConf.create({"paths": {"run_dir": str(tmp_path / "run")}, "seed": 0, "num_threads": 1}),
               runner=runner)
    assert seen["state"] == ST.RUNNING and seen["machine"]["cores"] >= 1
    assert seen["machine"]["torch_threads"] == 1      # the threads the job asked for, set after this status
    assert RF.read_status(tmp_path / "run")["state"] == ST.DONE
