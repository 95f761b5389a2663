"""The uvt target's flow-head options: u standardisation (statistics carried by the checkpoint) and the
flow times the decode term sees."""

from __future__ import annotations

import lightning as L
import numpy as np
import pytest
import torch

from tests.policy.test_policy import build, make_batch, obs_of
from uvt.policy import load_policy
from uvt.policy.targets.base import masked_mean
from uvt.policy.targets.uvt import u_statistics

RNG = np.random.default_rng(0)
# Unequal per-dimension scales and offsets, as the MVAE's u has.
U_TRAIN = (RNG.normal(size=(500, 32)) * np.linspace(0.3, 1.5, 32) + np.linspace(-0.4, 0.3, 32)).astype(np.float32)


def flow_uvt(**target_over):
    return build(head="flow_matching", target="uvt", target_over=target_over, u_train=U_TRAIN)


def test_u_statistics_per_dim_and_global():
    shift, scale = u_statistics(U_TRAIN, "per_dim")
    np.testing.assert_allclose(shift, U_TRAIN.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(scale, U_TRAIN.std(0), rtol=1e-5)
    shift, scale = u_statistics(U_TRAIN, "global")
    assert shift == [0.0] * 32
    np.testing.assert_allclose(scale, [U_TRAIN.std()] * 32, rtol=1e-5)
    with pytest.raises(ValueError, match="valid"):
        u_statistics(U_TRAIN, "none")


def test_standardised_head_sees_unit_scale_u_and_decodes_raw_u():
    m = flow_uvt(standardize="per_dim")
    u = torch.as_tensor(U_TRAIN[:64])
    x = m.target.head_units(u)
    assert x.shape == (64, 1, 32)
    np.testing.assert_allclose(x.flatten(1).numpy().std(0), U_TRAIN[:64].std(0) / U_TRAIN.std(0), rtol=1e-4)
    # decode undoes the standardisation before g_a, which still takes raw u.
    with torch.no_grad():
        torch.testing.assert_close(m.target.decode(x), m.target.decoder(u).view(64, 8, 7))
    # Without standardisation the head's units are u itself.
    plain = flow_uvt()
    torch.testing.assert_close(plain.target.head_units(u).flatten(1), u)


def test_standardisation_statistics_travel_in_the_checkpoint(tmp_path):
    m = flow_uvt(standardize="global")
    trainer = L.Trainer(max_steps=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, accelerator="cpu")
    batch = make_batch()
    trainer.fit(m, torch.utils.data.DataLoader([batch], batch_size=None))
    ckpt = tmp_path / "policy.ckpt"
    trainer.save_checkpoint(ckpt)
    loaded = load_policy(ckpt)
    torch.testing.assert_close(loaded.target.u_scale, m.target.u_scale)
    assert float(loaded.target.u_scale[0]) == pytest.approx(float(U_TRAIN.std()), rel=1e-5)
    obs = obs_of(make_batch(seed=5))
    m.reset()
    loaded.reset()
    np.testing.assert_array_equal(m.predict_action(obs), loaded.predict_action(obs))


def test_standardise_without_training_u_fails_naming_the_fix():
    with pytest.raises(ValueError, match="u_train"):
        build(head="flow_matching", target="uvt", target_over={"standardize": "per_dim"})
    with pytest.raises(ValueError, match="standardize"):
        flow_uvt(standardize="zscore")
    with pytest.raises(ValueError, match="decode_time"):
        flow_uvt(decode_time="late")


@pytest.mark.parametrize("mode,expect", [("all", [1, 1, 1, 1]), ("one_minus_t", [0.9, 0.6, 0.3, 0.05]),
                                         ("below", [1, 0, 0, 0])])
def test_decode_time_weights(mode, expect):
    m = flow_uvt(decode_time=mode, decode_t_max=0.3)
    t = torch.tensor([0.1, 0.4, 0.7, 0.95])
    torch.testing.assert_close(m.target.decode_weights(t).flatten(), torch.tensor(expect, dtype=torch.float32))


def test_decode_term_only_sees_the_flow_times_it_is_given():
    batch = make_batch()
    m = flow_uvt(decode_time="below", decode_t_max=0.5)
    m.eval()
    a = m.action_norm.normalize(batch["actions"])
    with torch.no_grad():
        feats = m.encode(batch["images"], batch["proprio"], batch["instruction"])
        m.head.sample_time = lambda n, device: torch.full((n,), 0.8)      # every sample noisier than t_max
        assert m.target.loss(m.head, feats, batch, a)["decode_loss"].item() == 0.0
        m.head.sample_time = lambda n, device: torch.full((n,), 0.2)
        low = m.target.loss(m.head, feats, batch, a)["decode_loss"].item()
    assert low > 0.0
    # The default (all): the plain masked mean of the decode error of the one-step estimate, at every t.
    base = flow_uvt()
    base.eval()
    with torch.no_grad(), torch.random.fork_rng(devices=[]):
        torch.manual_seed(3)
        got = base.target.loss(base.head, feats, batch, a)["decode_loss"]
        torch.manual_seed(3)
        ft = base.head.flow_terms(feats, base.target.head_units(batch["uvt"]))
        want = masked_mean((base.target.decode(ft.x_hat) - a).abs(), batch["action_mask"].unsqueeze(-1))
    torch.testing.assert_close(got, want)
