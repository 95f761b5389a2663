"""The policy on the real batch contract: DemoDataModule batches (demo files written here) -> fit -> act."""

from __future__ import annotations

import lightning as L
import numpy as np
import torch

from helpers import tiny_policy, write_task_file
from uvt.data.datamodule import DemoDataModule
from uvt.policy import load_policy


def test_policy_fits_datamodule_batches_and_acts(tmp_path):
    d = tmp_path / "demos"
    d.mkdir()
    write_task_file(d, "Lift", [6, 9, 7, 8], seed=0)
    write_task_file(d, "Stack", [5, 8, 6], seed=1)
    dm = DemoDataModule(d, chunk=4, frame_gap=2, batch_size=4, seed=0)
    dm.setup("fit")
    image = dm.train_dataset[0]["images"].shape[-1]

    policy = tiny_policy("action", head="flow_matching", image_size=image, action_stats=dm.norm_stats["action"],
                         proprio_stats=dm.norm_stats["proprio"], chunk=4, action_dim=dm.action_dim,
                         proprio_dim=dm.proprio_dim, num_views=2, instructions=dm.instructions,
                         optim_cfg={"warmup_steps": 1}, seed=0)
    L.seed_everything(0, verbose=False)
    trainer = L.Trainer(max_steps=3, limit_val_batches=2, val_check_interval=3, logger=False,
                        enable_progress_bar=False, enable_model_summary=False, accelerator="cpu",
                        gradient_clip_val=1.0, default_root_dir=tmp_path)
    trainer.fit(policy, datamodule=dm)
    assert torch.isfinite(trainer.callback_metrics["val/action_l1"])

    b = next(iter(dm.val_dataloader()))
    obs = {"images": b["images"].numpy(), "proprio": b["proprio"].numpy(), "instruction": b["instruction"]}
    policy.reset()
    a = policy.predict_action(obs)
    assert a.shape == (len(b["instruction"]), 4, dm.action_dim)
    lo, hi = np.array(dm.norm_stats["action"]["q01"]), np.array(dm.norm_stats["action"]["q99"])
    assert np.all(a >= lo - 1e-5) and np.all(a <= hi + 1e-5)
    ckpt = tmp_path / "last.ckpt"
    trainer.save_checkpoint(ckpt)
    reloaded = load_policy(ckpt)
    reloaded.reset()
    np.testing.assert_array_equal(reloaded.predict_action(obs), a)
