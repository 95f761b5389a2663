"""Kill and resume through ``train.py``, as a user does it: a policy run SIGKILLed after a checkpoint
continues to the same final step with its optimiser, schedule, callback, CSV log and wandb run; a
stage killed in the middle of its build is rebuilt complete on the next run. See docs/logging.md."""

import csv
import json
import os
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


def test_stage_killed_mid_build_is_rebuilt_complete(tmp_path):
    """A pipeline-level kill during the mvae stage (tests/test_cache.py covers the cache alone)."""
    cache = tmp_path / "cache"
    env = _env(tmp_path, cache)
    cmd = _cmd(tmp_path / "out", "+experiment=mvae_synthetic", "num_threads=1", "mvae.max_steps=100",
               "mvae.val_every=10", "mvae.synthetic.num_demos=12", "mvae.synthetic.steps=20",
               "trainer.enable_progress_bar=false")
    log1 = tmp_path / "first.log"
    with open(log1, "w") as f:
        proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=f, stderr=subprocess.STDOUT,
                                start_new_session=True)
        # mid-way: the first best-so-far checkpoint exists inside the build's temporary directory
        _kill_when(proc, lambda: bool(list(cache.glob("mvae/.tmp-*/checkpoints/*.ckpt"))), log1)
    assert list(cache.glob("mvae/.tmp-*")), "the killed build should have left its temporary directory"
    assert not [p for p in (cache / "mvae").iterdir() if not p.name.startswith(".")], "no artifact may be published"

    second = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    text = second.stdout + second.stderr
    assert second.returncode == 0, text[-4000:]
    assert "removed 1 partial artifact" in text
    metrics = json.loads((tmp_path / "out" / "mvae_synthetic" / "metrics.json").read_text())
    assert not metrics["stages"]["mvae"]["hit"] and metrics["metrics"]["mvae/steps"] == 100
    assert not list(cache.glob("mvae/.tmp-*"))
    art = Path(metrics["stages"]["mvae"]["path"])
    from uvt.mvae.artifact import load_artifact

    load_artifact(art)
    assert (art / "meta.json").is_file() and (art / "stage_metrics.json").is_file()
