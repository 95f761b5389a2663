import numpy as np
import pytest
import torch

from uvt.mvae import MVAE, kl_standard_normal, poe_fuse
from uvt.mvae.artifact import evaluate_mvae, load_artifact, precompute_targets, save_artifact, train_mvae
from uvt.mvae.data import PairedChunks, PairedDataError, join_codes, synthetic_pairs
from uvt.mvae.module import MVAEModule


def _rand(shape, seed):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(*shape, generator=g)


def test_poe_fuse_matches_closed_form():
    mu_a, mu_z = _rand((5, 8), 0), _rand((5, 8), 1)
    var_a, var_z = _rand((5, 8), 2).exp(), _rand((5, 8), 3).exp()
    aa, az = 0.7, 1.9
    mu, var = poe_fuse(mu_a, var_a, mu_z, var_z, aa, az)
    tau = aa / var_a + az / var_z
    expected_mu = (aa / var_a * mu_a + az / var_z * mu_z) / tau
    torch.testing.assert_close(var, 1 / tau)
    torch.testing.assert_close(mu, expected_mu)
    # 0-d tensor alphas give the same result as floats
    mu2, var2 = poe_fuse(mu_a, var_a, mu_z, var_z, torch.tensor(aa), torch.tensor(az))
    torch.testing.assert_close(mu2, mu)
    torch.testing.assert_close(var2, var)


def test_poe_equal_precision_and_alpha_is_plain_average():
    mu_a, mu_z = _rand((4, 6), 4), _rand((4, 6), 5)
    var = _rand((4, 6), 6).exp()
    mu, fused_var = poe_fuse(mu_a, var, mu_z, var, 1.3, 1.3)
    torch.testing.assert_close(mu, (mu_a + mu_z) / 2)
    torch.testing.assert_close(fused_var, var / 2.6)


def test_alpha_receives_gradients():
    model = MVAE(chunk=4, action_dim=3, num_tokens=2, codebook_size=5, latent_dim=8, hidden=16)
    out = model(torch.randn(6, 4, 3), torch.randint(0, 5, (6, 2)), sample=False)
    out["u"].pow(2).sum().backward()
    assert model.log_alpha_a.grad is not None and model.log_alpha_a.grad.abs() > 0
    assert model.log_alpha_z.grad is not None and model.log_alpha_z.grad.abs() > 0
    assert model.alpha_a > 0 and model.alpha_z > 0


def test_kl_matches_closed_form_and_is_zero_at_prior():
    mu, var = _rand((3, 5), 7), _rand((3, 5), 8).exp()
    p = torch.distributions.Normal(mu, var.sqrt())
    q = torch.distributions.Normal(torch.zeros_like(mu), torch.ones_like(var))
    torch.testing.assert_close(kl_standard_normal(mu, var), torch.distributions.kl_divergence(p, q))
    assert kl_standard_normal(mu, var).shape == (3, 5)
    assert torch.all(kl_standard_normal(torch.zeros(2, 4), torch.ones(2, 4)) == 0)


def test_missing_code_uses_action_expert_only():
    model = MVAE(chunk=2, action_dim=2, num_tokens=1, codebook_size=3, latent_dim=4, hidden=8)
    a, c = torch.randn(2, 2, 2), torch.randint(0, 3, (2, 1))
    post = model.encode(a, c, code_valid=torch.tensor([True, False]))
    torch.testing.assert_close(post["mu"][1], post["mu_a"][1])
    assert not torch.allclose(post["mu"][0], post["mu_a"][0])


def test_initial_logvar_biases_follow_release():
    model = MVAE(chunk=8, action_dim=7, num_tokens=4, codebook_size=16)
    assert torch.all(model.action_encoder.net[-1].bias[32:] == -2.0)
    assert torch.all(model.code_encoder.net[-1].bias[32:] == 1.0)


def test_synthetic_convergence_small_scale(tmp_path):
    # A scaled-down version of `+experiment=mvae_synthetic` (which reaches L1 < 0.05, acc > 99 %).
    pairs = synthetic_pairs(num_demos=128, steps=30, seed=1)
    train, val = pairs.split_by_demo(0.15, seed=1)
    assert not set(train.demo) & set(val.demo)
    module, metrics = train_mvae(train, val, {"latent_dim": 32, "hidden": 256, "depth": 2},
                                 {"kl_ramp_steps": 300}, {"lr": 2e-3, "min_lr": 1e-5}, batch_size=128,
                                 max_steps=1200, out_dir=tmp_path, seed=1,
                                 trainer_kwargs={"enable_progress_bar": False}, val_every=300)
    assert metrics["val_action_l1"] < 0.1
    assert metrics["val_code_acc"] > 0.95
    assert metrics["active_dims"] > 0


def test_training_is_seeded(tmp_path):
    pairs = synthetic_pairs(num_demos=12, steps=20, seed=2)
    train, val = pairs.split_by_demo(0.2, seed=0)
    runs = [train_mvae(train, val, {"latent_dim": 8, "hidden": 32}, {}, {}, batch_size=64, max_steps=30,
                       out_dir=tmp_path / str(i), seed=3, trainer_kwargs={"enable_progress_bar": False},
                       val_every=30)[1] for i in range(2)]
    assert runs[0]["val_action_l1"] == runs[1]["val_action_l1"]


def test_checkpoint_round_trip_weights_only(tmp_path):
    pairs = synthetic_pairs(num_demos=10, steps=20, seed=3)
    train, val = pairs.split_by_demo(0.2, seed=0)
    module, metrics = train_mvae(train, val, {"latent_dim": 8, "hidden": 32}, {}, {}, batch_size=64, max_steps=20,
                                 out_dir=tmp_path, seed=0, trainer_kwargs={"enable_progress_bar": False}, val_every=20)
    save_artifact(tmp_path, module, metrics)
    payload = torch.load(tmp_path / "mvae.pt", weights_only=True)
    assert set(payload) == {"state_dict", "hparams"}
    art = load_artifact(tmp_path)
    assert (art.chunk, art.action_dim, art.latent_dim, art.num_tokens, art.codebook_size) == (8, 7, 8, 4, 16)
    u1 = precompute_targets(art, val)["u"]
    u0 = module.eval().compute_targets(torch.from_numpy(val.actions), torch.from_numpy(val.codes)).numpy()
    np.testing.assert_allclose(u1, u0, rtol=1e-5, atol=1e-6)
    assert evaluate_mvae(art.module(), val)["val_action_l1"] == pytest.approx(metrics["val_action_l1"], rel=1e-5)


def test_targets_mask_invalid_codes(tmp_path):
    pairs = synthetic_pairs(num_demos=4, steps=10, seed=4)
    pairs.code_valid[::3] = False
    module = MVAEModule({"chunk": 8, "action_dim": 7, "num_tokens": 4, "codebook_size": 16, "latent_dim": 8,
                         "hidden": 16}, {"q01": [-1.0] * 7, "q99": [1.0] * 7})
    save_artifact(tmp_path, module, {})
    out = precompute_targets(load_artifact(tmp_path), pairs)
    assert np.array_equal(out["valid"], pairs.code_valid)
    assert len(out["u"]) == len(pairs)


# --- bad input -------------------------------------------------------------------------------

def _pairs(**over):
    base = dict(actions=np.zeros((6, 8, 7), np.float32), codes=np.zeros((6, 4), np.int64),
                code_valid=np.ones(6, bool), demo=np.array(["T/demo_0"] * 6), t=np.arange(6),
                num_tokens=4, codebook_size=16, source="codes.npz")
    base.update(over)
    return PairedChunks(**base)


def test_rejects_nan_actions():
    a = np.zeros((6, 8, 7), np.float32)
    a[2, 1, 3] = np.nan
    with pytest.raises(PairedDataError, match=r"codes.npz: key 'actions' contains NaN/inf .*sample 2"):
        _pairs(actions=a)


def test_rejects_wrong_chunk_shape():
    with pytest.raises(PairedDataError, match=r"key 'actions' must have shape \(S, chunk, action_dim\)"):
        _pairs(actions=np.zeros((6, 56), np.float32))
    p = _pairs()
    with pytest.raises(PairedDataError, match=r"expected \(10, 7\)"):
        p.validate(chunk=10, action_dim=7)


def test_rejects_codes_out_of_range():
    c = np.zeros((6, 4), np.int64)
    c[0, 0] = 16
    with pytest.raises(PairedDataError, match=r"key 'codes' has indices in \[0, 16\], expected \[0, 16\)"):
        _pairs(codes=c)
    c[0, 0] = -1
    with pytest.raises(PairedDataError, match=r"codes"):
        _pairs(codes=c)


def test_rejects_mismatched_lengths():
    with pytest.raises(PairedDataError, match=r"key 'codes' has 5 rows but 'actions' has 6"):
        _pairs(codes=np.zeros((5, 4), np.int64))


def test_codes_file_join_missing_keys_and_rows():
    actions = np.zeros((4, 8, 7), np.float32)
    demo, t = np.array(["A/demo_0"] * 4), np.arange(4)
    with pytest.raises(PairedDataError, match=r"ext.npz: missing key 'valid'"):
        join_codes(actions, demo, t, {"demo": demo, "t": t, "codes": np.zeros((4, 4)), "num_tokens": 4,
                                      "codebook_size": 16}, "ext.npz")
    codes = {"demo": demo[:2], "t": t[:2], "codes": np.ones((2, 4), np.int64), "valid": np.ones(2, bool),
             "num_tokens": 4, "codebook_size": 16}
    p = join_codes(actions, demo, t, codes, "ext.npz")
    assert p.code_valid.tolist() == [True, True, False, False]
    with pytest.raises(PairedDataError, match=r"no \(demo, t\) key matches"):
        join_codes(actions, np.array(["B/demo_0"] * 4), t, codes, "ext.npz")
