"""uvt.core.resume + uvt.data.resumable on a toy fit: a fit resumed from the checkpoint of ANY step
(mid-epoch, the last batch of an epoch, a validation step) sees the same batches and the same random
draws, and ends with the same weights, as the uninterrupted fit."""

import random

import lightning as L
import numpy as np
import pytest
import torch
from torch.utils.data import Dataset

from uvt.core.resume import AtomicCheckpointIO, TrainingStreams, rng_state, set_rng_state
from uvt.core.runfiles import forget_resumes, read_resumes, record_resume
from uvt.data.resumable import ResumableLoader, SeededSampler, ShuffledBatches

N, BATCH, STEPS = 10, 3, 11          # 4 batches per epoch (the last one partial): epochs end at 4, 8


class Items(Dataset):
    def __len__(self):
        return N

    def __getitem__(self, idx):
        if isinstance(idx, list):        # ShuffledBatches hands over a whole batch of indices
            return torch.stack([self[i] for i in idx])
        i, epoch = idx if isinstance(idx, tuple) else (idx, 0)
        return torch.tensor([float(i), float(epoch)])


class Toy(L.LightningModule):
    """Every training step draws from torch, NumPy and python; validation draws from torch too."""

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(2))
        self.seen: list[tuple] = []

    def training_step(self, batch, batch_idx):
        noise = torch.randn(2)
        extra = float(np.random.rand()) + random.random()
        self.seen.append((self.global_step, tuple(batch[:, 0].int().tolist()), float(noise[0]), extra))
        return ((self.w - noise) ** 2).sum() * (1 + extra) + (batch.sum() * 0 * self.w).sum()

    def validation_step(self, batch, batch_idx):
        torch.randn(5)                   # validation must not move the training stream
        return None

    def configure_optimizers(self):
        return torch.optim.Adam(self.parameters(), lr=0.1)


def _fit(tmp, sampler_kind: str, ckpt: str | None = None, every: int = 1):
    L.seed_everything(0, verbose=False)
    if sampler_kind == "seeded":
        loader = ResumableLoader(Items(), batch_size=BATCH, seed=0, sampler=SeededSampler(N, 0, shuffle=True))
    else:
        loader = ResumableLoader(Items(), batch_size=None, seed=0, sampler=ShuffledBatches(N, BATCH, False, seed=0))
    val = torch.utils.data.DataLoader(Items(), batch_size=4)
    model = Toy()
    ckpt_cb = L.pytorch.callbacks.ModelCheckpoint(dirpath=tmp, filename="s{step}", every_n_train_steps=every,
                                                  save_top_k=-1)
    streams = TrainingStreams()
    trainer = L.Trainer(max_steps=STEPS, val_check_interval=3, check_val_every_n_epoch=None, logger=False,
                        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0,
                        callbacks=[streams, ckpt_cb], plugins=[AtomicCheckpointIO()], deterministic=True,
                        accelerator="cpu", devices=1)
    trainer.fit(model, train_dataloaders=loader, val_dataloaders=val, ckpt_path=ckpt)
    return model, streams


@pytest.mark.parametrize("sampler_kind", ["seeded", "shuffled_batches"])
def test_resume_from_every_step_matches_the_uninterrupted_fit(tmp_path, sampler_kind):
    ref, _ = _fit(tmp_path / "ref", sampler_kind)
    assert len(ref.seen) == STEPS
    for step in range(1, STEPS):
        (ckpt,) = (tmp_path / "ref").glob(f"s*step={step}.ckpt")
        got, streams = _fit(tmp_path / f"from{step}", sampler_kind, ckpt=str(ckpt))
        assert streams.resumed_from == step
        assert got.seen == ref.seen[step:], f"resumed from step {step}"
        assert torch.equal(got.w, ref.w), f"resumed from step {step}"


def test_resume_twice_in_a_row(tmp_path):
    ref, _ = _fit(tmp_path / "ref", "seeded", every=1)
    first, _ = _fit(tmp_path / "a", "seeded", ckpt=str(next((tmp_path / "ref").glob("s*step=2.ckpt"))))
    second, _ = _fit(tmp_path / "b", "seeded", ckpt=str(next((tmp_path / "a").glob("s*step=7.ckpt"))))
    assert first.seen == ref.seen[2:] and second.seen == ref.seen[7:]
    assert torch.equal(second.w, ref.w)


def test_without_the_streams_a_resume_differs(tmp_path):
    """The test above can fail: a resumed fit without TrainingStreams' RNG restore draws other noise."""
    ref, _ = _fit(tmp_path / "ref", "seeded")
    ckpt = next((tmp_path / "ref").glob("s*step=5.ckpt"))
    state = torch.load(ckpt, weights_only=False)
    state["callbacks"].pop("TrainingStreams")
    torch.save(state, ckpt)
    got, _ = _fit(tmp_path / "x", "seeded", ckpt=str(ckpt))
    assert [s[1] for s in got.seen] == [s[1] for s in ref.seen[5:]]     # the loader position alone still holds
    assert [s[2] for s in got.seen] != [s[2] for s in ref.seen[5:]]


def test_rng_state_round_trip():
    s = rng_state()
    a = (random.random(), float(np.random.rand()), float(torch.rand(1)))
    set_rng_state(s)
    assert (random.random(), float(np.random.rand()), float(torch.rand(1))) == a


def test_resume_ledger(tmp_path):
    assert read_resumes(tmp_path) == []
    record_resume(tmp_path, "lam", 10)
    record_resume(tmp_path, "policy", 20)
    record_resume(tmp_path, "policy", 30)
    assert read_resumes(tmp_path) == [{"stage": "lam", "from_step": 10}, {"stage": "policy", "from_step": 20},
                                      {"stage": "policy", "from_step": 30}]
    forget_resumes(tmp_path, "policy")
    assert read_resumes(tmp_path) == [{"stage": "lam", "from_step": 10}]
    forget_resumes(tmp_path)
    assert read_resumes(tmp_path) == [] and not (tmp_path / "resumes.json").exists()
