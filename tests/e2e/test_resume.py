"""Kill and resume through ``train.py``, as a user does it: a policy run SIGKILLed after a checkpoint
continues to the same final step with its optimiser, schedule, callback, CSV log and wandb run; a
run SIGKILLed at an arbitrary step, of the policy (both heads), the LAM or the MVAE, and resumed (twice)
ends bit for bit where the uninterrupted run ends, and its record says from which steps it resumed.
See docs/logging.md#resume."""

import csv
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[2]
EVERY = (10,)                 # rollout evaluation during the 40-step run: callback state that must survive
POLICY = ("+experiment=smoke", "num_threads=1", "run_name=r", "policy.max_steps=40", "policy.ckpt_every=10",
          "policy.val_every=20", "eval=smoke", f"eval.every_steps=[{','.join(map(str, EVERY))}]",
          "eval.trials_per_task=1", "eval.max_steps=10", "logger=wandb", "logger.progress=log")


def _env(tmp: Path, cache: Path) -> dict:
    w = tmp / "wandb_home"
    # WANDB_SERVICE: a wandb service this pytest process started (tests/test_logging.py) must not be
    # shared with the runs: the killed run's stream would stay open in it ("run ID ... is in use")
    env = {k: v for k, v in os.environ.items() if k != "WANDB_SERVICE"}
    return {**env, "UVT_CACHE": str(cache), "PYTHONUNBUFFERED": "1", "WANDB_MODE": "offline",
            "WANDB_DIR": str(w), "WANDB_CONFIG_DIR": str(w / "config"), "WANDB_CACHE_DIR": str(w / "cache"),
            "WANDB_DATA_DIR": str(w / "data"), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def _cmd(out: Path, *overrides) -> list[str]:
    return [sys.executable, str(ROOT / "train.py"), f"paths.output_dir={out}", *overrides]


@pytest.fixture(scope="module")
def smoke_cache(tmp_path_factory):
    """The smoke chain's upstream artifacts (demos .. targets), built once for this module."""
    tmp = tmp_path_factory.mktemp("smoke_upstream")
    cache = tmp / "cache"
    res = subprocess.run(_cmd(tmp / "out", "+experiment=smoke", "num_threads=1", "run_until=targets"),
                         cwd=tmp, env=_env(tmp, cache), capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    return cache


def _kill_when(proc: subprocess.Popen, ready, log: Path, timeout: float = 240) -> None:
    """SIGKILL ``proc``'s whole process group (env workers, wandb) as soon as ``ready()`` holds.
    ``ready()`` is checked with the group stopped (SIGSTOP), so what it sees is what the kill leaves:
    on a busy machine a running process would write another checkpoint between the check and the kill."""
    deadline = time.time() + timeout
    try:
        while True:
            if proc.poll() is not None:
                pytest.fail(f"the run ended (rc {proc.returncode}) before it could be killed:\n"
                            + log.read_text()[-3000:])
            if time.time() > deadline:
                pytest.fail("timed out waiting for the kill point:\n" + log.read_text()[-3000:])
            os.killpg(proc.pid, signal.SIGSTOP)
            if ready():
                break
            os.killpg(proc.pid, signal.SIGCONT)
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)


def _ckpt_step(path: Path) -> int | None:
    """global_step of a checkpoint, None while it does not exist (Lightning writes it atomically)."""
    try:
        return int(torch.load(path, map_location="cpu", weights_only=False)["global_step"])
    except (FileNotFoundError, EOFError, RuntimeError):
        return None


def _csv_steps(path: Path, column: str) -> list[int]:
    with open(path, newline="") as f:
        return [int(r["step"]) for r in csv.DictReader(f) if r.get(column)]


def test_killed_policy_run_resumes_where_it_stopped(smoke_cache, tmp_path):
    out = tmp_path / "out"
    run_dir = out / "r"
    last = run_dir / "checkpoints" / "last.ckpt"
    env, cmd = _env(tmp_path, smoke_cache), _cmd(out, *POLICY)

    log1 = tmp_path / "first.log"
    with open(log1, "w") as f:
        proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=f, stderr=subprocess.STDOUT,
                                start_new_session=True)
        killed_at: list[int] = []

        def checkpoint_written():
            # a checkpoint at step >= 10, and its step's training row (logged at step - 1) flushed, which
            # happens at the start of the next batch: a kill in between loses that one row
            s = _ckpt_step(last)
            metrics_csv = run_dir / "logs" / "metrics.csv"
            if s is None or s < 10 or not metrics_csv.is_file():
                return False
            try:
                flushed = s - 1 in _csv_steps(metrics_csv, "train/loss")
            except (ValueError, TypeError):     # stopped in the middle of writing a row
                return False
            if flushed:
                killed_at.append(s)
            return flushed

        _kill_when(proc, checkpoint_written, log1)
    resumed_from = killed_at[0]
    assert 10 <= resumed_from < 40, resumed_from
    assert not (run_dir / "policy.ckpt").exists(), "the killed run must not have finished"
    assert not (run_dir / "metrics.json").exists(), "the killed run must not have written its report"
    run_id = (run_dir / "wandb_run_id").read_text().strip()
    assert [p.name.endswith(f"-{run_id}") for p in (run_dir / "wandb").glob("offline-run-*")] == [True]

    second = subprocess.run(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, timeout=600)
    text = second.stdout
    (tmp_path / "second.log").write_text(text)
    assert second.returncode == 0, text[-4000:]
    assert f"resuming the policy from {last}" in text
    # evaluations done before the checkpoint are not run again
    for s in EVERY:
        assert (f"rollout eval at step {s}:" in text) == (s > resumed_from), s

    final = torch.load(run_dir / "policy.ckpt", map_location="cpu", weights_only=False)
    assert final["global_step"] == 40
    assert torch.load(last, map_location="cpu", weights_only=False)["global_step"] == 40
    opt_steps = {float(s["step"]) for s in final["optimizer_states"][0]["state"].values()}
    assert opt_steps == {40.0}, opt_steps                      # AdamW's per-parameter step counts
    assert final["lr_schedulers"][0]["last_epoch"] == 40        # the warm-up + cosine schedule
    cb = next(v for k, v in final["callbacks"].items() if k.startswith("RolloutEvalCallback"))
    assert cb["done_steps"] == [*EVERY, 40] and sorted(cb["history"]) == [*EVERY, 40]

    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["metrics"]["policy/steps"] == 40
    assert list(metrics["metrics"]["policy/eval_history"]) == [str(s) for s in (*EVERY, 40)]

    # the CSV log continues: each metric once per step, the killed run's rows kept, none repeated
    metrics_csv = run_dir / "logs" / "metrics.csv"
    assert _csv_steps(metrics_csv, "train/loss") == [9, 19, 29, 39]
    assert _csv_steps(metrics_csv, "val/loss") == [19, 39]
    assert _csv_steps(metrics_csv, "lr-AdamW/pg1") == [9, 19, 29, 39]
    assert _csv_steps(metrics_csv, "eval/single_arm/success") == [*EVERY, 40]

    # the same wandb run, continued in a second offline directory
    assert (run_dir / "wandb_run_id").read_text().strip() == run_id
    dirs = sorted((run_dir / "wandb").glob("offline-run-*"))
    assert len(dirs) == 2 and all(d.name.endswith(f"-{run_id}") for d in dirs)
    assert f"wandb run {run_id}" in text and "continuing it" in text


# --- exact resume: SIGKILL at an arbitrary step, resume, compare with the uninterrupted run -----------

def _progress_steps(log: Path) -> list[int]:
    """The steps of the log-line progress display (``train step N/M``) printed so far."""
    return [int(m) for m in re.findall(r"train step (\d+)/", log.read_text(errors="replace"))]


def _run_killed_at(cmd: list[str], env: dict, cwd: Path, log: Path, step: int) -> int:
    """Start ``cmd`` and SIGKILL it once its progress display has passed ``step``; the last step shown."""
    with open(log, "w") as f:
        proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=f, stderr=subprocess.STDOUT, start_new_session=True)
        _kill_when(proc, lambda: bool(_progress_steps(log)) and _progress_steps(log)[-1] >= step, log)
    return _progress_steps(log)[-1]


def _run(cmd: list[str], env: dict, cwd: Path, log: Path) -> str:
    res = subprocess.run(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         timeout=600)
    log.write_text(res.stdout)
    assert res.returncode == 0, res.stdout[-4000:]
    return res.stdout


class _Background:
    """The uninterrupted reference run, started first and waited for last: it runs beside the killed ones."""

    def __init__(self, cmd: list[str], env: dict, cwd: Path, log: Path):
        self.log = log
        self._f = open(log, "w")
        self.proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=self._f, stderr=subprocess.STDOUT)

    def wait(self) -> str:
        rc = self.proc.wait(timeout=600)
        self._f.close()
        assert rc == 0, self.log.read_text()[-4000:]
        return self.log.read_text()


def _kill_twice_then_finish(cmd, env, cwd: Path, kills: tuple[int, int]) -> list[str]:
    """Run ``cmd`` killed past ``kills[0]``, again (it resumes) killed past ``kills[1]``, then to the end."""
    logs = []
    for i, step in enumerate(kills):
        shown = _run_killed_at(cmd, env, cwd, cwd / f"killed{i}.log", step)
        assert shown >= step
        logs.append((cwd / f"killed{i}.log").read_text())
    logs.append(_run(cmd, env, cwd, cwd / "finished.log"))
    return logs


def _same_state_dicts(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def _killed_twice_then_finished(cmd, env, tmp: Path, cache: Path, stage: str, kill_at: tuple[int, int],
                                resume_ckpt: str, resumed_text: str) -> int:
    """Kill a cached stage's build at ``kill_at[0]``, check it kept its checkpoint in the cache's work dir and
    published nothing, kill it again at ``kill_at[1]``, then let it finish; the first kill's last shown step."""
    shown = _run_killed_at(cmd, env, tmp, tmp / "killed0.log", kill_at[0])
    assert len(list(cache.glob(f"{stage}/.work-*/{resume_ckpt}"))) == 1
    assert not [p for p in (cache / stage).iterdir() if not p.name.startswith(".")], "no artifact may be published"
    _run_killed_at(cmd, env, tmp, tmp / "killed1.log", kill_at[1])
    text = _run(cmd, env, tmp, tmp / "finished.log")
    assert resumed_text in text and not list(cache.glob(f"{stage}/.work-*"))
    return shown


def _recorded_resumes(run_dir: Path, stage: str) -> list[int]:
    """The resume steps of ``stage`` in the run's status.json and metrics.json (they must agree)."""
    status = json.loads((run_dir / "status.json").read_text())
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert status["resumes"] == metrics["resumes"] and metrics["resumed"] is bool(metrics["resumes"])
    assert {r["stage"] for r in status["resumes"]} <= {stage}
    return [r["from_step"] for r in status["resumes"]]


EXACT = ("+experiment=smoke", "num_threads=1", "policy.max_steps=30", "policy.ckpt_every=10", "policy.val_every=10",
         "eval=none", "logger.progress=log", "logger.progress_every_n_steps=1")


@pytest.mark.slow
@pytest.mark.parametrize("head,extra", [("flow_matching", ()), ("regression", ()),
                                        ("regression", ("policy.augment={shift: 2}",))],
                         ids=["flow_matching", "regression", "regression-augment"])
def test_policy_killed_at_any_step_ends_where_the_uninterrupted_run_ends(smoke_cache, tmp_path, head, extra):
    """Killed at step >= 13 (checkpoint 10, whose validation the resume does not redo), resumed, killed
    again at step >= 24, resumed: the same weights, validation metrics and CSV log as one straight run
    (with image augmentation too: its draws come from the RNG streams the checkpoint restores)."""
    env = _env(tmp_path, smoke_cache)
    out = tmp_path / "out"
    ref = _Background(_cmd(out, *EXACT, f"head={head}", *extra, "run_name=ref"), env, tmp_path, tmp_path / "ref.log")
    cmd = _cmd(out, *EXACT, f"head={head}", *extra, "run_name=killed")
    logs = _kill_twice_then_finish(cmd, env, tmp_path, (13, 24))
    ref.wait()
    assert "resuming the policy from" in logs[1] and "resuming the policy from" in logs[2]
    assert "not resumable" not in logs[1] + logs[2]       # Lightning's warning for a loader without state

    a, b = out / "ref", out / "killed"
    assert _recorded_resumes(b, "policy") == [10, 20]
    assert _recorded_resumes(a, "policy") == []
    ma = json.loads((a / "metrics.json").read_text())["metrics"]
    mb = json.loads((b / "metrics.json").read_text())["metrics"]
    val = {k: v for k, v in ma.items() if k.startswith("policy/val/")}
    assert val and val == {k: v for k, v in mb.items() if k.startswith("policy/val/")}
    assert mb["policy/resumed_from_step"] == 20 and "policy/resumed_from_step" not in ma
    fa = torch.load(a / "policy.ckpt", map_location="cpu", weights_only=False)
    fb = torch.load(b / "policy.ckpt", map_location="cpu", weights_only=False)
    _same_state_dicts(fa["state_dict"], fb["state_dict"])
    # every logged value too: the CSV log of the killed run is the uninterrupted run's, row for row
    assert (a / "logs" / "metrics.csv").read_text() == (b / "logs" / "metrics.csv").read_text()


def _upstream_cache(smoke_cache: Path, tmp: Path, name: str) -> Path:
    """A cache holding the smoke demos only (each run below builds its own LAM from them)."""
    cache = tmp / name
    shutil.copytree(smoke_cache / "demos", cache / "demos")
    return cache


LAM = ("+experiment=smoke", "num_threads=1", "run_until=lam", "lam.max_steps=40")


@pytest.mark.slow
def test_lam_killed_at_any_step_resumes_in_its_work_dir_and_ends_the_same(smoke_cache, tmp_path):
    """The LAM stage keeps its checkpoints (every 2 of 40 steps) in the cache's work directory: killed
    twice at arbitrary steps, it continues there, publishes nothing until done, and ends as the
    uninterrupted build does (weights, metrics, CSV log)."""
    ref_cache, cache = _upstream_cache(smoke_cache, tmp_path, "ref_cache"), _upstream_cache(smoke_cache, tmp_path, "c")
    ref = _Background(_cmd(tmp_path / "ref_out", *LAM, "run_name=ref"), _env(tmp_path, ref_cache), tmp_path,
                      tmp_path / "ref.log")
    env, cmd = _env(tmp_path, cache), _cmd(tmp_path / "out", *LAM, "run_name=killed")
    shown = _killed_twice_then_finished(cmd, env, tmp_path, cache, "lam", (13, 27), "checkpoints/last.ckpt",
                                        "resuming the LAM from")
    assert shown < 40
    ref.wait()

    steps = _recorded_resumes(tmp_path / "out" / "killed", "lam")
    assert len(steps) == 2 and 0 < steps[0] < steps[1] < 40 and all(s % 2 == 0 for s in steps), steps
    (ra,), (rb,) = list(ref_cache.glob("lam/[!.]*")), list(cache.glob("lam/[!.]*"))
    assert not (rb / "checkpoints").exists()
    _same_state_dicts(torch.load(ra / "lam.pt", weights_only=True)["state_dict"],
                      torch.load(rb / "lam.pt", weights_only=True)["state_dict"])
    drop = ("train_seconds", "train_steps_per_s", "resumed_from_step")
    qa, qb = (json.loads((r / "lam_metrics.json").read_text()) for r in (ra, rb))
    assert qb["resumed_from_step"] == steps[-1]
    assert {k: v for k, v in qa.items() if k not in drop} == {k: v for k, v in qb.items() if k not in drop}

    def rows(r: Path) -> list[dict]:
        with open(r / "logs" / "version_0" / "metrics.csv", newline="") as f:
            return [{k: v for k, v in row.items() if not k.startswith(tuple(f"lam_final/{d}" for d in drop))}
                    for row in csv.DictReader(f)]

    assert rows(ra) == rows(rb)


MVAE = ("+experiment=mvae_synthetic", "num_threads=1", "mvae.max_steps=300", "mvae.val_every=50", "mvae.batch_size=64",
        "mvae.synthetic.num_demos=40", "mvae.synthetic.steps=20")


@pytest.mark.slow
def test_mvae_killed_at_any_step_resumes_in_its_work_dir_and_ends_the_same(tmp_path):
    """The MVAE stage (checkpoints every 15 of 300 steps, in the cache's work dir): killed twice at
    arbitrary steps, it publishes nothing until done and ends with the uninterrupted build's weights,
    best checkpoint and metrics."""
    ref = _Background(_cmd(tmp_path / "ref_out", *MVAE, "run_name=ref"), _env(tmp_path, tmp_path / "ref_cache"),
                      tmp_path, tmp_path / "ref.log")
    cache = tmp_path / "cache"
    env, cmd = _env(tmp_path, cache), _cmd(tmp_path / "out", *MVAE, "run_name=killed")
    _killed_twice_then_finished(cmd, env, tmp_path, cache, "mvae", (100, 200), "resume/last.ckpt",
                                "resuming the MVAE from")
    ref.wait()

    steps = _recorded_resumes(tmp_path / "out" / "killed", "mvae")
    assert len(steps) == 2 and 0 < steps[0] < steps[1] < 300 and all(s % 15 == 0 for s in steps), steps
    (ra,), (rb,) = list((tmp_path / "ref_cache").glob("mvae/[!.]*")), list(cache.glob("mvae/[!.]*"))
    assert not (rb / "checkpoints").exists() and not (rb / "resume").exists()
    _same_state_dicts(torch.load(ra / "mvae.pt", weights_only=True)["state_dict"],
                      torch.load(rb / "mvae.pt", weights_only=True)["state_dict"])
    drop = ("train_seconds", "resumed_from_step")
    qa, qb = (json.loads((r / "stage_metrics.json").read_text()) for r in (ra, rb))
    assert qb["resumed_from_step"] == steps[-1] and qa["steps"] == 300
    assert {k: v for k, v in qa.items() if k not in drop} == {k: v for k, v in qb.items() if k not in drop}
    from uvt.mvae.artifact import load_artifact

    load_artifact(rb)
    assert (rb / "meta.json").is_file()


PRETRAIN = ("+experiment=smoke", "+pretrain=smoke", "target=action", "num_threads=1", "run_until=pretrain",
            "pretrain.val_every=20", "logger.progress=log")


@pytest.mark.slow
def test_pretrain_killed_at_any_step_resumes_in_its_work_dir_and_ends_the_same(tmp_path):
    """The pretrain stage (checkpoints every 2 of 40 steps, in the cache's work dir): killed twice at
    arbitrary steps, it publishes nothing until done and ends with the uninterrupted build's weights
    and metrics. Its demos (and the run's own) are collected once, beforehand."""
    demos = tmp_path / "demos_cache"
    _run(_cmd(tmp_path / "demos_out", *PRETRAIN, "pretrain.max_steps=1", "run_name=demos"), _env(tmp_path, demos),
         tmp_path, tmp_path / "demos.log")
    ref_cache, cache = tmp_path / "ref_cache", tmp_path / "cache"
    for c in (ref_cache, cache):
        shutil.copytree(demos / "demos", c / "demos")
    run = (*PRETRAIN, "pretrain.max_steps=40")
    ref = _Background(_cmd(tmp_path / "ref_out", *run, "run_name=ref"), _env(tmp_path, ref_cache), tmp_path,
                      tmp_path / "ref.log")
    env, cmd = _env(tmp_path, cache), _cmd(tmp_path / "out", *run, "run_name=killed")
    shown = _killed_twice_then_finished(cmd, env, tmp_path, cache, "pretrain", (13, 27), "checkpoints/last.ckpt",
                                        "resuming the pretraining from")
    assert shown < 40
    ref.wait()

    steps = _recorded_resumes(tmp_path / "out" / "killed", "pretrain")
    assert len(steps) == 2 and 0 < steps[0] < steps[1] < 40 and all(s % 2 == 0 for s in steps), steps
    (ra,), (rb,) = list(ref_cache.glob("pretrain/[!.]*")), list(cache.glob("pretrain/[!.]*"))
    assert ra.name == rb.name and not (rb / "checkpoints").exists()
    _same_state_dicts(torch.load(ra / "pretrain.ckpt", weights_only=True)["state_dict"],
                      torch.load(rb / "pretrain.ckpt", weights_only=True)["state_dict"])
    qa, qb = (json.loads((r / "stage_metrics.json").read_text()) for r in (ra, rb))
    assert qb.pop("resumed_from_step") == steps[-1] and qa["steps"] == 40 and "val/loss" in qa
    assert qa == qb
