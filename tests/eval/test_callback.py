"""The rollout-eval callback, with a tiny LightningModule and a fake ``run`` (no simulator): it fires
once per configured step (also with gradient accumulation and across a resume), at the end, once in
fast_dev_run, evaluates in eval + inference mode and restores every submodule's mode, logs at the
global step, uploads videos to a wandb-like logger and writes the results files."""

import lightning as L
import numpy as np
import pytest
import torch
from lightning.pytorch.loggers import Logger
from torch import nn
from torch.utils.data import DataLoader, TensorDataset

from uvt.eval.callback import RolloutEvalCallback
from uvt.eval.metrics import EpisodeRecord, EvalResults
from uvt.eval.video import write_video

CFG = {"suite": "single_arm", "tasks": ["Lift", "Stack"], "trials_per_task": 4, "every_steps": [2, 4],
       "at_end": True, "video": True}


class Tiny(L.LightningModule):
    def __init__(self):
        super().__init__()
        self.lin = nn.Linear(2, 1)
        self.frozen = nn.Linear(2, 1)

    def training_step(self, batch, batch_idx):
        return self.lin(batch[0]).pow(2).mean()

    def validation_step(self, batch, batch_idx):
        pass

    def configure_optimizers(self):
        return torch.optim.SGD(self.lin.parameters(), lr=0.01)

    def reset(self):
        pass

    def predict_action(self, obs):
        return np.zeros((len(obs["instruction"]), 4, 7), np.float32)


class FakeRun:
    """Stands in for uvt.eval.runner.run_config; Lift's success grows with the step, Stack always 0."""

    def __init__(self, video=None):
        self.calls, self.video = [], video

    def __call__(self, policy, cfg, video_dir=None, **overrides):
        step = policy.trainer.global_step
        self.calls.append({"step": step, "training": policy.training, "inference": torch.is_inference_mode_enabled(),
                           "video_dir": video_dir, "overrides": overrides})
        n = int(cfg["trials_per_task"])
        eps = [EpisodeRecord("Lift", "single_arm", i, i, success=i < min(step, n), half_success=False, steps=5,
                             reason="success" if i < min(step, n) else "timeout") for i in range(n)]
        eps += [EpisodeRecord("Stack", "single_arm", i, i, False, False, 5, "timeout") for i in range(n)]
        return EvalResults(eps, videos={"none/Lift": str(self.video)} if self.video else {})


class Experiment:
    def __init__(self):
        self.logged = []

    def log(self, payload):
        self.logged.append(payload)


class MemLogger(Logger):
    """Keeps what is logged; its ``experiment`` has ``log`` like a wandb run."""

    def __init__(self):
        super().__init__()
        self.rows, self._exp = [], Experiment()

    @property
    def name(self):
        return "mem"

    @property
    def version(self):
        return "0"

    @property
    def experiment(self):
        return self._exp

    def log_hyperparams(self, params, *args, **kwargs):
        pass

    def log_metrics(self, metrics, step=None):
        self.rows.append((step, dict(metrics)))


def loader(n=40):
    g = torch.Generator().manual_seed(0)
    return DataLoader(TensorDataset(torch.randn(n, 2, generator=g)), batch_size=2)


def trainer(tmp_path, cb, logger=None, **kw):
    kw = {"max_steps": 5, "accumulate_grad_batches": 2, "logger": logger or False, "enable_checkpointing": False,
          "enable_progress_bar": False, "enable_model_summary": False, "num_sanity_val_steps": 1,
          "limit_val_batches": 1, "val_check_interval": 4, "default_root_dir": str(tmp_path), **kw}
    return L.Trainer(accelerator="cpu", devices=1, callbacks=[cb], **kw)


def test_fires_once_per_step_with_accumulation_and_at_the_end(tmp_path):
    video = write_video(np.zeros((3, 8, 8, 3), np.uint8), tmp_path / "v.mp4")
    fake, logger = FakeRun(video), MemLogger()
    cb = RolloutEvalCallback(CFG, output_dir=tmp_path / "eval", run_fn=fake)
    model = Tiny()
    trainer(tmp_path, cb, logger).fit(model, loader(), loader(4))
    assert [c["step"] for c in fake.calls] == [2, 4, 5]       # 2 batches per step: each step seen twice
    assert all(not c["training"] and c["inference"] for c in fake.calls)
    assert fake.calls[0]["video_dir"] == tmp_path / "eval" / "videos" / "step_2"
    assert model.training                                      # restored after every evaluation
    evals = [(s, m) for s, m in logger.rows if "eval/single_arm/success" in m]
    assert [s for s, _ in evals] == [2, 4, 5]
    assert evals[0][1]["eval/single_arm/Lift/success"] == pytest.approx(0.5)
    assert evals[0][1]["eval/single_arm/success"] == pytest.approx(0.25)
    assert evals[0][1]["eval/single_arm/success_ci_low"] < 0.25 < evals[0][1]["eval/single_arm/success_ci_high"]
    assert evals[-1][1]["eval/best_success"] == pytest.approx(0.5)
    assert cb.best_success == pytest.approx(0.5) and cb.last_eval_step == 5
    assert sorted(cb.done_steps) == [2, 4, 5]
    for s in (2, 4, 5):
        assert (tmp_path / "eval" / f"results_{s}.md").is_file() and (tmp_path / "eval" / f"results_{s}.csv").is_file()
    vids = [p for p in logger.experiment.logged if "eval/video/none/Lift" in p]
    assert len(vids) == 3 and vids[0]["trainer/global_step"] == 2
    assert type(vids[0]["eval/video/none/Lift"]).__name__ == "Video"


def test_state_survives_resume_mid_accumulation(tmp_path):
    """Resumed at step 2 with gradient accumulation, the first batch ends at step 2 again: the restored
    done set keeps it from firing twice."""
    fake = FakeRun()
    first = trainer(tmp_path, RolloutEvalCallback(CFG, output_dir=tmp_path / "eval", run_fn=fake), max_steps=2)
    first.fit(Tiny(), loader())
    ckpt = tmp_path / "step2.ckpt"
    first.save_checkpoint(ckpt)
    assert [c["step"] for c in fake.calls] == [2]              # at_end: step 2 was already evaluated

    cb = RolloutEvalCallback(CFG, output_dir=tmp_path / "eval", run_fn=fake)
    trainer(tmp_path, cb, max_steps=4).fit(Tiny(), loader(), ckpt_path=ckpt)
    assert [c["step"] for c in fake.calls] == [2, 4]
    assert cb.history == {2: pytest.approx(0.25), 4: pytest.approx(0.5)}


def test_final_evaluation_is_in_the_last_checkpoint(tmp_path):
    """The at-end evaluation runs before the last step's checkpoint is written, so a run killed after
    that checkpoint (e.g. during a long final evaluation) cannot resume past it: resuming from a
    checkpoint at max_steps skips fit and every hook, and must find the evaluation done."""
    fake = FakeRun()
    cb = RolloutEvalCallback(CFG, output_dir=tmp_path / "eval", run_fn=fake)
    ckpt_cb = L.pytorch.callbacks.ModelCheckpoint(dirpath=tmp_path / "ckpt", save_last=True, save_top_k=0,
                                                  every_n_train_steps=5)
    L.Trainer(accelerator="cpu", devices=1, callbacks=[cb, ckpt_cb], max_steps=5, logger=False,
              enable_progress_bar=False, enable_model_summary=False, default_root_dir=str(tmp_path),
              limit_val_batches=0).fit(Tiny(), loader())
    assert [c["step"] for c in fake.calls] == [2, 4, 5]
    state = torch.load(tmp_path / "ckpt" / "last.ckpt", map_location="cpu", weights_only=False)
    assert state["global_step"] == 5
    saved = next(v for k, v in state["callbacks"].items() if k.startswith("RolloutEvalCallback"))
    assert saved["done_steps"] == [2, 4, 5] and sorted(saved["history"]) == [2, 4, 5]

    again = RolloutEvalCallback(CFG, output_dir=tmp_path / "eval", run_fn=fake)
    L.Trainer(accelerator="cpu", devices=1, callbacks=[again], max_steps=5, logger=False, enable_progress_bar=False,
              enable_model_summary=False, default_root_dir=str(tmp_path),
              limit_val_batches=0).fit(Tiny(), loader(), ckpt_path=tmp_path / "ckpt" / "last.ckpt")
    assert len(fake.calls) == 3 and sorted(again.history) == [2, 4, 5] and again.last_eval_step == 5


def test_state_dict_round_trip():
    cb = RolloutEvalCallback(CFG, run_fn=FakeRun())
    cb.done_steps, cb.last_eval_step, cb.best_success, cb.history = {2, 10}, 10, 0.75, {2: 0.5, 10: 0.75}
    other = RolloutEvalCallback(CFG, run_fn=FakeRun())
    other.load_state_dict(torch.load(_save(cb.state_dict()), weights_only=True))
    assert (other.done_steps, other.last_eval_step, other.best_success, other.history) == \
        ({2, 10}, 10, 0.75, {2: 0.5, 10: 0.75})


def _save(obj):
    import io

    buf = io.BytesIO()
    torch.save(obj, buf)
    buf.seek(0)
    return buf


def test_fast_dev_run_runs_one_short_episode_at_the_end(tmp_path):
    fake = FakeRun()
    cb = RolloutEvalCallback({**CFG, "every_steps": [1]}, output_dir=tmp_path / "eval", run_fn=fake)
    trainer(tmp_path, cb, fast_dev_run=True, max_steps=-1, accumulate_grad_batches=1).fit(Tiny(), loader(), loader(4))
    assert len(fake.calls) == 1
    ov = fake.calls[0]["overrides"]
    assert ov["trials_per_task"] == 1 and ov["max_steps"] == 5 and ov["workers"] == 1
    assert [t.name for t in ov["tasks"]] == ["Lift"]


def test_every_submodule_mode_is_restored(tmp_path):
    model = Tiny()
    model.train()
    model.frozen.eval()
    seen = {}

    def run_fn(policy, cfg, video_dir=None, **kw):
        seen["modes"] = [m.training for m in policy.modules()]
        return EvalResults([EpisodeRecord("Lift", "single_arm", 0, 0, False, False, 1, "timeout")])

    cb = RolloutEvalCallback(CFG, output_dir=tmp_path, run_fn=run_fn)
    cb._rollouts(model, 0, smoke=False)
    assert seen["modes"] == [False, False, False]
    assert (model.training, model.lin.training, model.frozen.training) == (True, True, False)


def test_disabled_config_builds_no_callback():
    assert RolloutEvalCallback.from_config({"enabled": False}, output_dir="x") is None
    assert RolloutEvalCallback.from_config(None, output_dir="x") is None
    cb = RolloutEvalCallback.from_config(CFG, output_dir="x", run_fn=FakeRun())
    assert cb.every_steps == [2, 4] and cb.at_end


@pytest.mark.slow
def test_fast_dev_run_with_the_real_runner(tmp_path):
    """The whole path inside a Trainer: spawned sim worker, the module as the policy, files written."""
    cfg = {**CFG, "tasks": ["Lift"], "image_size": 32, "progress": False}
    cb = RolloutEvalCallback(cfg, output_dir=tmp_path / "eval")
    trainer(tmp_path, cb, fast_dev_run=True, max_steps=-1, accumulate_grad_batches=1).fit(Tiny(), loader())
    md = (tmp_path / "eval" / "results_1.md").read_text()
    assert "| none | single_arm | Lift | 1 | 0 | 0 | 0.0 % |" in md
    assert (tmp_path / "eval" / "videos" / "step_1" / "Lift.mp4").is_file()
