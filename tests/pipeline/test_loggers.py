"""uvt.pipeline.loggers: the logger config group, the resumable CSV log, wandb (offline, one run per job,
continued on resume, with config, git state and stage keys), and the progress display. In-process,
on Lightning's BoringModel; tests/test_resume.py runs the same through train.py with a real kill."""

import csv
import json
import logging
import re
import struct
import time
from pathlib import Path

import lightning as L
import pytest
import yaml
from lightning.pytorch.callbacks import TQDMProgressBar
from lightning.pytorch.demos.boring_classes import BoringModel
from omegaconf import OmegaConf

from uvt.core import progress as PG
from uvt.core.config import to_plain
from uvt.pipeline import loggers as LG

pytestmark = pytest.mark.filterwarnings(r"ignore:.*isinstance\(treespec, LeafSpec\)")  # Lightning 2.6 on torch 2.13
ROOT = Path(__file__).resolve().parents[2]
META = {"git_sha": "0123abcd", "git_dirty": False, "policy_key": "pk",
        "stage_keys": {"demos": "kd", "lam": "kl", "codes": "kc", "mvae": "km", "targets": "kt"}}


@pytest.fixture
def wandb_env(tmp_path, monkeypatch):
    """wandb offline with every one of its directories in tmp, and no console capture."""
    monkeypatch.setenv("WANDB_MODE", "offline")
    for var, sub in (("WANDB_DIR", "dir"), ("WANDB_CONFIG_DIR", "config"), ("WANDB_CACHE_DIR", "cache"),
                     ("WANDB_DATA_DIR", "data")):
        monkeypatch.setenv(var, str(tmp_path / "wandb_home" / sub))
    monkeypatch.setenv("WANDB_CONSOLE", "off")
    monkeypatch.setenv("WANDB_SILENT", "true")
    # wandb.init puts its service's address into os.environ (WANDB_SERVICE); undo that afterwards so
    # later subprocesses (tests/test_resume.py) start their own service
    monkeypatch.setenv("WANDB_SERVICE", "")
    monkeypatch.delenv("WANDB_SERVICE")


def wandb_records(path: Path) -> list:
    """The records of an offline run's ``run-<id>.wandb`` (W&B's LevelDB-style log of protobufs)."""
    from wandb.proto import wandb_internal_pb2 as pb

    data = path.read_bytes()
    assert data[:4] == b":W&B", data[:7]
    pos, block, payloads, buf = 7, 32768, [], b""
    while pos + 7 <= len(data):
        if block - pos % block < 7:          # a block's tail too short for a header is padding
            pos += block - pos % block
            continue
        _crc, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
        if pos + 7 + length > len(data):     # still being written
            break
        chunk, pos = data[pos + 7:pos + 7 + length], pos + 7 + length
        if kind == 1:
            payloads.append(chunk)
        elif kind == 2:
            buf = chunk
        elif kind == 3:
            buf += chunk
        elif kind == 4:
            payloads.append(buf + chunk)
    out = []
    for p in payloads:
        r = pb.Record()
        r.ParseFromString(p)
        out.append(r)
    return out


def finished_records(path: Path, timeout: float = 60) -> list:
    """The records of a finished offline run. wandb's service may still be writing the file when
    ``run.finish()`` returns, so wait for its exit record."""
    deadline = time.time() + timeout
    while True:
        records = wandb_records(path) if path.is_file() else []
        kinds = [r.WhichOneof("record_type") for r in records]
        if "exit" in kinds and "run" in kinds:
            return records
        if time.time() > deadline:
            raise AssertionError(f"{path}: no exit record after {timeout}s; records: {kinds}")
        time.sleep(0.2)


class Model(BoringModel):
    def training_step(self, batch, batch_idx):
        out = super().training_step(batch, batch_idx)
        self.log("train/loss", out["loss"], prog_bar=True)
        return out


def _cfg(run_name="job", **logger):
    return OmegaConf.create({"run_name": run_name, "seed": 0, "data": {"chunk": 8},
                             "logger": {**LG.DEFAULTS, **logger}})


def _fit(run_dir: Path, cfg, *, resuming: bool, max_steps=20, meta=META, callbacks=(), every=5):
    lcfg = LG.logger_config(cfg)
    setup = LG.policy_loggers(cfg, run_dir, lcfg, resuming=resuming, meta=meta)
    trainer = L.Trainer(max_steps=max_steps, logger=setup.loggers, callbacks=[*setup.callbacks, *callbacks,
                        PG.LogLineProgress(every)], log_every_n_steps=every, limit_val_batches=0,
                        enable_model_summary=False, enable_checkpointing=False, accelerator="cpu",
                        default_root_dir=str(run_dir))
    ok = False
    try:
        trainer.fit(Model())
        ok = True
    finally:
        setup.finish({"steps": trainer.global_step}, ok=ok)
    return setup


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# --- config --------------------------------------------------------------------------------------

def test_logger_group_composes_csv_by_default_and_wandb_on_top():
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        csv_cfg = compose("train")
        wandb_cfg = compose("train", overrides=["logger=wandb"])
    assert LG.logger_config(csv_cfg) == LG.DEFAULTS         # conf/logger/csv.yaml == the code defaults
    node = to_plain(wandb_cfg.logger, resolve=False)         # unresolved: sweep_dir needs a Hydra run
    assert node["name"] == "wandb" and node["log_every_n_steps"] == LG.DEFAULTS["log_every_n_steps"]
    assert node["wandb"]["mode"] is None and node["wandb"]["project"] == "uvt"
    assert node["wandb"]["sweep_dir"] == "${hydra:sweep.dir}"


def test_logger_config_rejects_bad_values_by_name():
    assert LG.logger_config(OmegaConf.create({}))["name"] == "csv"     # a config without the group
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['nope'\]"):
        LG.logger_config(_cfg(nope=1))
    with pytest.raises(ValueError, match="logger.progress='fancy'; valid: auto | rich | tqdm | log"):
        LG.logger_config(_cfg(progress="fancy"))
    with pytest.raises(ValueError, match="logger.log_every_n_steps must be >= 1"):
        LG.logger_config(_cfg(log_every_n_steps=0))
    with pytest.raises(ValueError, match="logger=wandb needs a logger.wandb block"):
        LG.logger_config(_cfg(name="wandb"))
    with pytest.raises(ValueError, match="logger='tensorboard'; valid: csv | wandb"):
        LG.logger_config(_cfg(name="tensorboard"))


def test_wandb_mode_is_offline_unless_the_user_says_otherwise(monkeypatch):
    monkeypatch.delenv("WANDB_MODE", raising=False)
    assert LG.wandb_mode(None) == "offline"
    monkeypatch.setenv("WANDB_MODE", "online")
    assert LG.wandb_mode(None) == "online"
    assert LG.wandb_mode("disabled") == "disabled"          # logger.wandb.mode wins over the environment


def test_run_identity_names_sweep_points_after_their_override_dir(tmp_path):
    sweep = tmp_path / "outputs" / "sweeps" / "abl"
    assert LG.run_identity("abl", tmp_path / "outputs" / "abl", sweep) == ("abl", None)
    assert LG.run_identity("abl", sweep / "seed=1,target=action", sweep) == ("seed=1,target=action", "abl")
    assert LG.run_identity("abl", sweep, sweep) == ("abl", "abl")
    assert LG.run_identity("abl", tmp_path, None) == ("abl", None)


def test_git_info_of_the_checkout_and_of_a_plain_directory(tmp_path):
    g = LG.git_info()
    if (ROOT / ".git").exists():
        assert re.fullmatch(r"[0-9a-f]{40}", g["sha"]) and isinstance(g["dirty"], bool)
    assert LG.git_info(tmp_path) == {"sha": None, "dirty": None}


# --- CSV -----------------------------------------------------------------------------------------

def test_csv_log_is_replaced_on_a_fresh_start_and_continued_on_resume(tmp_path):
    run_dir = tmp_path / "run"
    _fit(run_dir, _cfg(), resuming=False, max_steps=20)
    f = run_dir / "logs" / "metrics.csv"
    first = _rows(f)
    assert [int(r["step"]) for r in first if r["train/loss"]] == [4, 9, 14, 19]
    assert "lr-SGD" in first[0]                                          # the LR monitor's column
    hparams = yaml.safe_load((run_dir / "logs" / "hparams.yaml").read_text())
    assert hparams["uvt"] == META                                        # git + stage keys next to the CSV

    _fit(run_dir, _cfg(), resuming=True, max_steps=10)                  # "resumed": the file is kept
    assert _rows(f)[:len(first)] == first and len(_rows(f)) > len(first)
    _fit(run_dir, _cfg(), resuming=False, max_steps=10)                 # starts over: replaced
    assert [int(r["step"]) for r in _rows(f) if r["train/loss"]] == [4, 9]


def test_csv_truncate_keeps_what_the_checkpoint_saw_and_its_own_step(tmp_path):
    lg = LG.ResumableCSVLogger(tmp_path, fresh=True)
    for s in range(10):
        lg.log_metrics({"a": float(s)}, step=s)
    lg.log_metrics({"eval": 1.0}, step=10)          # an evaluation at global step 10, before the checkpoint
    lg.save()
    rows_at_checkpoint = lg.experiment.rows_on_disk
    assert rows_at_checkpoint == 11
    for s, k in ((9, "b"), (9, "val"), (10, "a"), (11, "a"), (12, "c")):   # after the checkpoint at step 10
        lg.log_metrics({k: 1.0}, step=s)
    lg.save()
    with open(lg.metrics_file, "a") as f:
        f.write("1.0,")                             # the kill cut the last row short

    resumed = LG.ResumableCSVLogger(tmp_path, fresh=False)
    resumed.truncate(rows_at_checkpoint, before_step=10)
    rows = _rows(resumed.metrics_file)
    # the checkpoint's rows, plus the rows of step 9 logged after it (not redone); steps >= 10 dropped
    assert [(int(r["step"]), next(k for k in ("a", "eval", "b", "val", "c") if r.get(k))) for r in rows] == \
        [*((s, "a") for s in range(10)), (10, "eval"), (9, "b"), (9, "val")]
    resumed.log_metrics({"a": 10.0, "d": 2.0}, step=10)   # a new column after resume: header rewritten
    resumed.save()
    rows = _rows(resumed.metrics_file)
    assert len(rows) == 14 and rows[-1]["d"] == "2.0" and rows[0]["a"] == "0.0"

    old = LG.ResumableCSVLogger(tmp_path, fresh=False)      # a checkpoint without a row count: by step
    old.truncate(None, before_step=5)
    assert sorted({int(r["step"]) for r in _rows(old.metrics_file)}) == [0, 1, 2, 3, 4]


def test_checkpoint_carries_the_csv_row_count(tmp_path):
    run_dir = tmp_path / "run"
    lcfg = LG.logger_config(_cfg())
    setup = LG.policy_loggers(_cfg(), run_dir, lcfg, resuming=False, meta=META)
    trainer = L.Trainer(max_steps=10, logger=setup.loggers, callbacks=setup.callbacks, log_every_n_steps=5,
                        limit_val_batches=0, enable_model_summary=False, enable_progress_bar=False,
                        enable_checkpointing=False, accelerator="cpu")
    trainer.fit(Model())
    trainer.save_checkpoint(tmp_path / "c.ckpt")
    import torch

    ckpt = torch.load(tmp_path / "c.ckpt", weights_only=False)
    assert ckpt[LG.CSV_ROWS_KEY] == len(_rows(run_dir / "logs" / "metrics.csv")) > 0


# --- wandb ---------------------------------------------------------------------------------------

def _offline_runs(run_dir: Path) -> list[Path]:
    return sorted((run_dir / "wandb").glob("offline-run-*"))


def _of_run(name: str, run_id: str) -> bool:
    """wandb names an offline run's dir offline-run-<second>-<id>, and appends -1, -2... when a second
    attempt of the same run starts within the same second (a fast machine)."""
    return re.fullmatch(rf"offline-run-\d{{8}}_\d{{6}}-{run_id}(-\d+)?", name) is not None


def test_wandb_offline_run_records_config_keys_and_git_and_resumes_the_same_run(tmp_path, wandb_env):
    run_dir = tmp_path / "outputs" / "job"
    cfg = _cfg(name="wandb", wandb={"project": "uvt", "entity": None, "mode": None, "name": None, "group": None,
                                    "tags": ["t"], "sweep_dir": str(tmp_path / "outputs" / "sweeps" / "job")})
    _fit(run_dir, cfg, resuming=False)
    run_id = (run_dir / LG.WANDB_ID_FILE).read_text().strip()
    assert re.fullmatch(r"[a-z0-9]{8}", run_id)
    (first,) = _offline_runs(run_dir)
    assert first.name.endswith(f"-{run_id}")
    records = finished_records(first / f"run-{run_id}.wandb")
    run = next(r.run for r in records if r.WhichOneof("record_type") == "run")
    assert (run.run_id, run.display_name, run.project, run.run_group) == (run_id, "job", "uvt", "")
    config = {u.key: json.loads(u.value_json) for u in run.config.update}
    assert config["uvt"] == META and config["run_name"] == "job" and config["logger"]["name"] == "wandb"
    summary = {u.key: json.loads(u.value_json) for r in records if r.WhichOneof("record_type") == "summary"
               for u in r.summary.update if u.key}
    assert summary["git_sha"] == "0123abcd" and summary["final/steps"] == 20
    exit_ = next(r.exit for r in records if r.WhichOneof("record_type") == "exit")
    assert exit_.exit_code == 0

    _fit(run_dir, cfg, resuming=True, max_steps=30)            # a resumed job continues the run
    assert (run_dir / LG.WANDB_ID_FILE).read_text().strip() == run_id
    runs = [d.name for d in _offline_runs(run_dir)]
    assert [_of_run(n, run_id) for n in runs] == [True, True], runs

    _fit(run_dir, cfg, resuming=False, max_steps=5)            # a policy started over is a new run
    new_id = (run_dir / LG.WANDB_ID_FILE).read_text().strip()
    assert new_id != run_id and [_of_run(d.name, new_id) for d in _offline_runs(run_dir)].count(True) == 1


def test_wandb_sweep_point_is_named_and_grouped(tmp_path, wandb_env):
    sweep = tmp_path / "outputs" / "sweeps" / "abl"
    run_dir = sweep / "target=action"
    cfg = _cfg(run_name="abl", name="wandb", wandb={"project": "uvt", "mode": "offline", "sweep_dir": str(sweep)})
    _fit(run_dir, cfg, resuming=False, max_steps=2)
    (d,) = _offline_runs(run_dir)
    run = next(r.run for r in finished_records(next(d.glob("run-*.wandb"))) if r.WhichOneof("record_type") == "run")
    assert (run.display_name, run.run_group) == ("target=action", "abl")


# --- progress ------------------------------------------------------------------------------------

def test_progress_display_choice():
    lcfg = LG.logger_config(_cfg())
    assert type(PG.progress_bar(lcfg, 100, terminal=True)) is PG.StepRichProgressBar
    bar = PG.progress_bar(lcfg, 100, terminal=False)
    assert isinstance(bar, PG.LogLineProgress) and bar.every_n_steps == 5
    assert PG.progress_bar({**lcfg, "progress_every_n_steps": 7}, 100, terminal=False).every_n_steps == 7
    assert isinstance(PG.progress_bar({**lcfg, "progress": "tqdm"}, 100), TQDMProgressBar)
    assert type(PG.progress_bar({**lcfg, "progress": "rich"}, 100, terminal=False)) is PG.StepRichProgressBar
    assert not PG.stdout_is_terminal()            # pytest captures stdout: auto gives log lines here
    with pytest.raises(ValueError, match="logger.progress='x'"):
        PG.progress_bar({**lcfg, "progress": "x"}, 100)


def test_log_line_progress_reports_steps_validation_and_the_end(tmp_path, caplog):
    with caplog.at_level(logging.INFO, logger="uvt.core.progress"):
        _fit(tmp_path / "run", _cfg(), resuming=False, max_steps=10, every=5)
    lines = [r.getMessage() for r in caplog.records if r.name == "uvt.core.progress"]
    assert lines[0] == "training: step 0 of 10"
    steps = [ln for ln in lines if ln.startswith("train step")]
    assert [ln.split(" | ")[0] for ln in steps] == ["train step 5/10", "train step 10/10"]
    assert "it/s" in steps[0] and "eta " in steps[0] and "train/loss=" in steps[0]
    assert lines[-1].startswith("done: step 10/10")


def test_rich_bar_shows_steps_not_negative_epochs():
    bar = PG.StepRichProgressBar()
    trainer = L.Trainer(max_steps=50, logger=False, callbacks=[bar], enable_checkpointing=False,
                        enable_model_summary=False, accelerator="cpu")
    bar._trainer = trainer                                        # what Callback.setup does
    assert bar._get_train_description(0).strip() == "Epoch 0"    # max_epochs is -1 for a step budget
    items = bar.get_metrics(trainer, None)
    assert items["step"] == "0/50" and "v_num" not in items
