"""uvt.analysis.flow: the flow-head measurements on a micro policy."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.policy.test_policy import build, make_batch
from uvt.analysis.flow import euler_sample, flow_diagnostics, u_spread
from uvt.policy.targets.base import masked_mean


def test_euler_sample_is_the_heads_own_sampler_at_unit_noise():
    m = build(head="flow_matching", target="uvt").eval()
    b = make_batch()
    with torch.no_grad():
        feats = m.encode(b["images"], b["proprio"], b["instruction"])
        want = m.head.sample(feats, torch.Generator().manual_seed(4))
        got = euler_sample(m.head, feats, tuple(want.shape), steps=m.head.num_steps, noise_scale=1.0,
                           generator=torch.Generator().manual_seed(4))
        zero = euler_sample(m.head, feats, tuple(want.shape), steps=m.head.num_steps, noise_scale=0.0,
                            generator=torch.Generator().manual_seed(4))
    torch.testing.assert_close(got, want)
    assert not torch.allclose(zero, want)


@pytest.mark.parametrize("target", ["uvt", "action"])
def test_flow_diagnostics_measures_samples_and_time_bins(target):
    m = build(head="flow_matching", target=target).eval()
    batches = [make_batch(seed=s) for s in (0, 1)]
    out = flow_diagnostics(m, batches, steps=(2, 4), noise_scales=(1.0, 0.0), t_edges=(0.0, 0.5, 1.0),
                           mvae_decoder=m.target.decoder if target == "uvt" else None)
    for k in ("sample_l1/steps=2/noise=1", "sample_l1/steps=4/noise=0", "flow_loss/t=0.0-0.5",
              "one_step_l1/t=0.5-1.0"):
        assert np.isfinite(out[k]) and out[k] > 0
    # The decoded error per action dimension averages back to the sample's L1 (every dimension counts
    # the same entries here), and the per-sample quantiles are ordered.
    per_dim = out["sample_abs_err_per_action_dim"]
    assert len(per_dim) == m.target.action_dim
    assert np.mean(per_dim) == pytest.approx(out["sample_l1/steps=2/noise=1"], rel=1e-5)
    assert 0 < out["sample_l1_p50"] <= out["sample_l1_p95"]
    if target == "uvt":
        # At initialisation g_a is the MVAE's decoder: both decode the true u identically.
        assert out["true_target_decoded_l1"] == pytest.approx(out["true_target_mvae_decoder_l1"], rel=1e-6)
        with torch.no_grad():
            a = [m.action_norm.normalize(b["actions"]) for b in batches]
            want = [masked_mean((m.target.decode(m.target.head_units(b["uvt"])) - x).abs(),
                                b["action_mask"].unsqueeze(-1)) for b, x in zip(batches, a)]
        assert out["true_target_decoded_l1"] == pytest.approx(float(sum(want) / 2), rel=1e-5)
        assert len(out["sample_abs_err_per_dim"]) == 32
    else:
        assert "true_target_decoded_l1" not in out


def test_flow_diagnostics_refuses_a_regression_head():
    with pytest.raises(ValueError, match="flow-matching head"):
        flow_diagnostics(build(head="regression", target="uvt"), [make_batch()])


def test_u_spread():
    u = np.stack([np.full(10, 2.0), np.arange(10.0)], 1)
    s = u_spread(u)
    assert s["rows"] == 10 and s["dim_std_min"] == 0.0 and s["dim_mean_max"] == 4.5
