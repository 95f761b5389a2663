"""uvt.policy: every backbone x head x target trains and acts; UVT decoder init; checkpoints; start-up errors."""

from __future__ import annotations

import copy

import lightning as L
import numpy as np
import pytest
import torch

from helpers import conf, micro_backbone, micro_head
from uvt.mvae.artifact import MVAEArtifact
from uvt.mvae.model import MVAE
from uvt.policy import build_policy, load_policy
from uvt.policy.optim import build_optimizer
from uvt.policy.targets.base import masked_mean

B, K, D, P, N_TOK, CB, IMG = 4, 8, 7, 9, 4, 16, 32
INSTR = ["pick up the red cube", "open the top drawer", "put the bowl on the plate", "pick up the red cube"]
# Non-trivial robot-unit ranges, so a prediction left in normalised units would be caught.
ACTION_STATS = {"q01": [-0.5 - 0.1 * i for i in range(D)], "q99": [0.5 + 0.3 * i for i in range(D)]}
PROPRIO_STATS = {"q01": [-1.0] * P, "q99": [2.0] * P}
COMBOS = [(b, h, t) for b in ("tiny_paligemma", "tiny_qwen") for h in ("regression", "flow_matching")
          for t in ("action", "two_head", "uvt")]


def make_batch(seed: int = 0, b: int = B, image: int = IMG) -> dict:
    g = torch.Generator().manual_seed(seed)
    lo, hi = torch.tensor(ACTION_STATS["q01"]), torch.tensor(ACTION_STATS["q99"])
    actions = lo + (hi - lo) * (0.1 + 0.8 * torch.rand(b, K, D, generator=g))
    mask = torch.ones(b, K, dtype=torch.bool)
    mask[0, -2:] = False
    return {"images": torch.randint(0, 256, (b, 2, 3, image, image), dtype=torch.uint8, generator=g),
            "proprio": torch.rand(b, P, generator=g) * 3 - 1, "instruction": (INSTR * b)[:b],
            "actions": actions, "action_mask": mask,
            "codes": torch.randint(0, CB, (b, N_TOK), generator=g), "code_valid": torch.ones(b, dtype=torch.bool),
            "uvt": torch.randn(b, 32, generator=g), "uvt_valid": torch.ones(b, dtype=torch.bool)}


def make_artifact(seed: int = 0) -> MVAEArtifact:
    torch.manual_seed(seed)
    hp = {"chunk": K, "action_dim": D, "num_tokens": N_TOK, "codebook_size": CB, "latent_dim": 32, "hidden": 32}
    return MVAEArtifact(MVAE(**hp), ACTION_STATS, K, D, 32, N_TOK, CB, {"model": hp})


def build(backbone="tiny_paligemma", head="regression", target="action", seed=0, artifact=None, **over):
    tgt = conf("target", target)
    tgt.update(over.pop("target_over", {}))
    kw = dict(action_stats=ACTION_STATS, proprio_stats=PROPRIO_STATS, chunk=K, action_dim=D, proprio_dim=P,
              num_views=2, image_size=IMG, instructions=INSTR, mvae_artifact=artifact or make_artifact(),
              lam_meta={"num_tokens": N_TOK, "codebook_size": CB}, seed=seed)
    kw.update(over)
    return build_policy(micro_backbone(backbone), micro_head(head), tgt, **kw)


def obs_of(batch: dict) -> dict:
    return {"images": batch["images"].numpy(), "proprio": batch["proprio"].numpy(), "instruction": batch["instruction"]}


def fixed_noise_loss(m, batch, seed=123) -> float:
    """The training loss with the flow noise/time draws fixed, so before/after are comparable."""
    with torch.random.fork_rng(devices=[]), torch.no_grad():
        torch.manual_seed(seed)
        return m._step(batch)[2]["loss"].item()


def train_steps(m, batch, steps, lr=2e-3, min_lr_ratio=1.0):
    optim = build_optimizer(m.backbone, [m.head, m.target],
                            {"lr": lr, "warmup_steps": 0, "min_lr_ratio": min_lr_ratio}, total_steps=steps)
    opt, sched = optim["optimizer"], optim["lr_scheduler"]["scheduler"]
    m.train()
    torch.manual_seed(0)
    for _ in range(steps):
        loss = m._step(batch)[2]["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    return m


# --- every combination --------------------------------------------------------------------------

@pytest.mark.parametrize("backbone,head,target", COMBOS, ids=["-".join(c) for c in COMBOS])
def test_combination_trains_and_acts_in_robot_units(backbone, head, target):
    batch = make_batch()
    m = build(backbone, head, target)
    before = fixed_noise_loss(m, batch)
    train_steps(m, batch, steps=12)
    after = fixed_noise_loss(m, batch)
    assert after < before, (before, after)

    m.reset()
    a = m.predict_action(obs_of(batch))
    assert isinstance(a, np.ndarray) and a.shape == (B, K, D) and a.dtype == np.float32
    lo, hi = np.array(ACTION_STATS["q01"]), np.array(ACTION_STATS["q99"])
    assert np.all(a >= lo - 1e-5) and np.all(a <= hi + 1e-5)
    # Robot units: re-normalising gives back exactly what the target predicted in [-1, 1].
    m.reset()
    with torch.no_grad():
        feats = m.encode(batch["images"], batch["proprio"], batch["instruction"])
        gen = torch.Generator().manual_seed(m.seed)
        pred = m.target.predict(m.head, feats, gen)
    np.testing.assert_allclose(m.action_norm.normalize(torch.from_numpy(a)).numpy(), pred.clamp(-1, 1).numpy(),
                               atol=1e-5)


def test_same_seed_reproduces_weights_and_actions():
    batch = make_batch()
    m1, m2 = build(head="flow_matching", seed=3), build(head="flow_matching", seed=3)
    for (k, v1), v2 in zip(m1.state_dict().items(), m2.state_dict().values()):
        assert torch.equal(v1, v2), k
    np.testing.assert_array_equal(m1.predict_action(obs_of(batch)), m2.predict_action(obs_of(batch)))
    m3 = build(head="flow_matching", seed=4)
    assert not torch.equal(m1.head.pos, m3.head.pos)


def test_flow_policy_reset_restarts_its_noise():
    m, obs = build(head="flow_matching"), obs_of(make_batch())
    first, second = m.predict_action(obs), m.predict_action(obs)
    assert not np.allclose(first, second)          # fresh noise on each call within an episode
    m.reset()
    np.testing.assert_array_equal(m.predict_action(obs), first)


# --- UVT target --------------------------------------------------------------------------------

@pytest.mark.parametrize("head", ["regression", "flow_matching"])
def test_uvt_decoder_starts_as_an_exact_copy_of_the_mvae_decoder(head):
    art = make_artifact(seed=7)
    m = build(head=head, target="uvt", artifact=art)
    ref, got = art.model.action_decoder.state_dict(), m.target.decoder.state_dict()
    assert ref.keys() == got.keys()
    for k in ref:
        assert torch.equal(ref[k], got[k]), k
    # A copy, not shared: training the policy leaves the MVAE untouched.
    assert all(p.data_ptr() != q.data_ptr() for p, q in zip(art.model.action_decoder.parameters(),
                                                            m.target.decoder.parameters()))
    u = torch.randn(3, 32)
    torch.testing.assert_close(m.target.decode(u.view(3, 1, 32)), art.model.decode_actions(u), rtol=0, atol=0)


def test_uvt_policy_starts_with_every_module_in_training_mode():
    # The MVAE artifact loads in eval mode; its copied decoder must not keep that mode (Lightning
    # warned "Found 6 module(s) in eval mode at the start of training").
    art = make_artifact()
    art.model.eval()
    m = build(target="uvt", artifact=art)
    assert [n for n, x in m.named_modules() if not x.training] == []
    assert not art.model.action_decoder.training      # the artifact's own decoder is left as it was


def test_uvt_decode_gradient_switch():
    batch = make_batch()
    for grad_to_policy in (True, False):
        m = build(target="uvt", target_over={"decode_grad_to_policy": grad_to_policy})
        terms = m._step(batch)[2]
        terms["decode_loss"].backward()
        head_grad = sum(float(p.grad.abs().sum()) for p in m.head.parameters() if p.grad is not None)
        dec_grad = sum(float(p.grad.abs().sum()) for p in m.target.decoder.parameters() if p.grad is not None)
        assert dec_grad > 0
        assert (head_grad > 0) == grad_to_policy


def test_uvt_losses_follow_the_paper_weights_and_masks():
    batch = make_batch()
    m = build(target="uvt")  # regression: align = L2 (paper), gamma = 0.5
    assert m.target.align_loss == "l2" and m.target.decode_weight == 0.5
    with torch.no_grad():
        feats = m.encode(batch["images"], batch["proprio"], batch["instruction"])
        a_norm = m.action_norm.normalize(batch["actions"])
        terms = m.target.loss(m.head, feats, batch, a_norm)
        u_hat = m.head(feats)
        align = (u_hat.flatten(1) - batch["uvt"]).pow(2).mean()
        dec = masked_mean((m.target.decode(u_hat) - a_norm).abs(), batch["action_mask"].unsqueeze(-1))
    torch.testing.assert_close(terms["align_loss"], align)
    torch.testing.assert_close(terms["decode_loss"], dec)
    torch.testing.assert_close(terms["loss"], align + 0.5 * dec)
    # Samples without a target are left out: all invalid -> nothing to learn from.
    none_valid = {**batch, "uvt_valid": torch.zeros(B, dtype=torch.bool)}
    with torch.no_grad():
        assert m._step(none_valid)[2]["loss"].item() == 0.0


def test_uvt_regression_overfits_one_batch():
    """Decoded actions reach the batch's actions: the whole chain (u_hat -> g_a -> robot units) works."""
    art = make_artifact()
    batch = make_batch(b=2)
    batch["action_mask"][:] = True
    m = build(target="uvt", artifact=art)
    with torch.no_grad():  # u_t from the MVAE itself, as the targets stage computes it
        batch["uvt"] = art.model.targets(m.action_norm.normalize(batch["actions"]), batch["codes"])
    train_steps(m, batch, steps=200, lr=3e-3, min_lr_ratio=0.05)
    a = m.predict_action(obs_of(batch))
    err = m.action_norm.normalize(torch.from_numpy(a)) - m.action_norm.normalize(batch["actions"])
    assert err.abs().mean().item() < 0.05


@pytest.mark.slow
@pytest.mark.parametrize("backbone,head", [("tiny_paligemma", "flow_matching"), ("tiny_qwen", "flow_matching"),
                                           ("tiny_qwen", "regression")])
def test_uvt_overfits_one_batch_slow(backbone, head):
    # u_t ~ N(0, I) per sample, the scale a trained MVAE gives (KL prior); an untrained MVAE's u_t are
    # nearly identical across samples, which no sampler can tell apart.
    batch = make_batch(b=2)
    batch["action_mask"][:] = True
    m = build(backbone, head, "uvt")
    train_steps(m, batch, steps=1000, lr=2e-3, min_lr_ratio=0.05)
    m.reset()
    a = m.predict_action(obs_of(batch))
    err = m.action_norm.normalize(torch.from_numpy(a)) - m.action_norm.normalize(batch["actions"])
    assert err.abs().mean().item() < 0.05


# --- two-head and action targets ----------------------------------------------------------------

@pytest.mark.parametrize("head", ["regression", "flow_matching"])
def test_two_head_code_term_is_masked_and_weighted(head):
    batch = make_batch()
    m = build(head=head, target="two_head", target_over={"code_weight": 0.3})
    with torch.random.fork_rng(devices=[]), torch.no_grad():
        torch.manual_seed(0)
        t = m._step(batch)[2]
        torch.manual_seed(0)
        t0 = m._step({**batch, "code_valid": torch.zeros(B, dtype=torch.bool)})[2]
    assert t["code_ce"] > 0 and t0["code_ce"] == 0
    torch.testing.assert_close(t["loss"], t["action_loss"] + 0.3 * t["code_ce"])
    torch.testing.assert_close(t0["loss"], t0["action_loss"])


@pytest.mark.parametrize("target", ["action", "uvt"])
def test_padded_action_steps_and_dims_do_not_count(target):
    batch = make_batch()
    batch["action_dim_mask"] = torch.ones(B, D, dtype=torch.bool)
    batch["action_dim_mask"][1, -1] = False  # a mixed-embodiment batch: sample 1 lacks the last dim
    m = build(target=target)
    other = copy.deepcopy(batch)
    other["actions"][0, -2:] += 0.3  # only masked entries change: padded steps of sample 0 ...
    other["actions"][1, :, -1] -= 0.3  # ... and the padded dimension of sample 1
    with torch.no_grad():
        assert m._step(batch)[2]["loss"].item() == pytest.approx(m._step(other)[2]["loss"].item(), abs=1e-7)
        other["actions"][2, 0, 0] += 0.3  # a real entry does count
        assert m._step(batch)[2]["loss"].item() != pytest.approx(m._step(other)[2]["loss"].item(), abs=1e-7)


# --- backbone contract ----------------------------------------------------------------------------

@pytest.mark.parametrize("backbone", ["tiny_paligemma", "tiny_qwen"])
def test_prompt_padding_does_not_change_actions(backbone):
    m = build(backbone)
    batch = make_batch()
    alone = {k: (v[1:2] if k != "instruction" else v[1:2]) for k, v in obs_of(batch).items()}
    together = obs_of(batch)  # sample 1 is padded to the longest prompt here
    together["instruction"] = ["put the bowl on the plate and open the top drawer"] + together["instruction"][1:]
    np.testing.assert_allclose(m.predict_action(together)[1], m.predict_action(alone)[0], atol=1e-5)


@pytest.mark.parametrize("backbone,bidirectional", [("tiny_paligemma", True), ("tiny_qwen", False)])
def test_attention_layout(backbone, bidirectional):
    """PaliGemma: prefix attends bidirectionally (prefix-LM); Qwen: causal. Queries never leak into the prefix."""
    m = build(backbone).eval()
    b = make_batch()
    with torch.no_grad():
        f1 = m.encode(b["images"], b["proprio"], b["instruction"])
        q = m.head.queries.detach().clone()
        m.head.queries.data.add_(1.0)
        f2 = m.encode(b["images"], b["proprio"], b["instruction"])
        m.head.queries.data.copy_(q)
        f3 = m.encode(b["images"], b["proprio"], ["close the drawer now"] * B)
    last = f1.hidden_states[-1]
    torch.testing.assert_close(last[:, f1.prefix], f2.hidden_states[-1][:, f1.prefix])
    assert not torch.allclose(last[:, f1.queries], f2.hidden_states[-1][:, f2.queries])
    vision_changed = not torch.allclose(last[:, f1.vision], f3.hidden_states[-1][:, f3.vision])
    assert vision_changed == bidirectional
    assert len(f1.hidden_states) == m.backbone.num_layers + 1


def test_flow_sampler_integrates_from_noise_to_data():
    """With the exact velocity of a point target c, 10 Euler steps from t=1 land on c."""
    m = build(head="flow_matching")
    c = torch.randn(B, K, D)
    m.head.velocity = lambda feats, x, t: (x - c) / t.view(-1, 1, 1)
    with torch.no_grad():
        feats = m.encode(make_batch()["images"], make_batch()["proprio"], INSTR)
        x = m.head.sample(feats, torch.Generator().manual_seed(0))
    torch.testing.assert_close(x, c, atol=1e-5, rtol=0)
    t = m.head.sample_time(20000, torch.device("cpu"))
    assert t.min() >= 0.001 and t.max() <= 1.0 and abs(t.mean().item() - (0.6 * 0.999 + 0.001)) < 0.01


# --- Lightning, checkpoints ------------------------------------------------------------------------

class _Batches(torch.utils.data.Dataset):
    def __init__(self, n):
        self.items = [make_batch(seed=i) for i in range(n)]

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


def _loader(n):
    return torch.utils.data.DataLoader(_Batches(n), batch_size=None)


@pytest.mark.parametrize("backbone,head,target,ema", [("tiny_paligemma", "flow_matching", "uvt", True),
                                                      ("tiny_qwen", "regression", "two_head", False)])
def test_lightning_fit_checkpoint_reload_gives_identical_actions(tmp_path, backbone, head, target, ema):
    L.seed_everything(0, verbose=False)
    m = build(backbone, head, target, optim_cfg={"warmup_steps": 1})
    # use_buffers=False: the buffers (normalisation stats, RoPE frequencies) are constants, not weights.
    callbacks = [L.pytorch.callbacks.EMAWeightAveraging(decay=0.9, use_buffers=False)] if ema else []
    trainer = L.Trainer(max_steps=3, limit_val_batches=1, val_check_interval=3, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                        accelerator="cpu", gradient_clip_val=1.0, callbacks=callbacks)
    trainer.fit(m, _loader(3), _loader(1))
    assert "val/action_l1" in trainer.callback_metrics and "train/loss" in trainer.callback_metrics
    ckpt = tmp_path / "policy.ckpt"
    trainer.save_checkpoint(ckpt)
    raw = torch.load(ckpt, weights_only=True, map_location="cpu")  # plain values only
    assert raw["hyper_parameters"]["tokenizer"]["kind"] == "word"
    loaded = load_policy(ckpt)
    obs = obs_of(make_batch(seed=9))
    m.reset()
    loaded.reset()
    np.testing.assert_array_equal(m.predict_action(obs), loaded.predict_action(obs))


# --- start-up failures -------------------------------------------------------------------------

def test_uvt_without_mvae_artifact_fails_naming_the_fix():
    with pytest.raises(ValueError, match="mvae_artifact"):
        build_policy(micro_backbone("tiny_qwen"), micro_head("regression"), conf("target", "uvt"),
                     action_stats=ACTION_STATS, proprio_stats=PROPRIO_STATS, chunk=K, action_dim=D, proprio_dim=P,
                     num_views=2, image_size=IMG, instructions=INSTR)


def test_two_head_without_lam_meta_fails():
    with pytest.raises(ValueError, match="lam_meta"):
        build(target="two_head", lam_meta=None)


def test_flow_head_with_a_regression_align_loss_fails():
    with pytest.raises(ValueError, match="align_loss=null"):
        build(head="flow_matching", target="uvt", target_over={"align_loss": "l1"})


def test_dimension_mismatches_fail_at_start_up():
    with pytest.raises(ValueError, match="action_stats"):
        build(action_dim=6)
    with pytest.raises(ValueError, match="proprio_stats"):
        build(proprio_dim=8)
    art = make_artifact()
    art.chunk = 10
    with pytest.raises(ValueError, match="retrain the MVAE"):
        build(target="uvt", artifact=art)


def test_bad_batches_and_observations_fail_clearly():
    m = build()
    bad = make_batch()
    bad["actions"] = bad["actions"][:, :, :6]
    with pytest.raises(ValueError, match="action_dim=7"):
        m._step(bad)
    obs = obs_of(make_batch())
    with pytest.raises(ValueError, match="num_views|2, 3"):
        m.predict_action({**obs, "images": obs["images"][:, :1]})
    with pytest.raises(ValueError, match="image_size"):
        m.predict_action({**obs, "images": np.zeros((B, 2, 3, 48, 48), np.uint8)})
    with pytest.raises(KeyError, match="codes"):
        build(target="two_head")._step({k: v for k, v in make_batch().items() if k != "codes"})


def test_real_backbone_without_a_model_directory_fails(tmp_path):
    kw = dict(action_stats=ACTION_STATS, proprio_stats=PROPRIO_STATS, chunk=K, action_dim=D, proprio_dim=P,
              num_views=2, image_size=IMG, instructions=INSTR)
    with pytest.raises(ValueError, match="pretrained_path is not set"):
        build_policy(conf("backbone", "paligemma"), micro_head("regression"), conf("target", "action"), **kw)
    bad = {**conf("backbone", "qwen25_0p5b"), "lm_path": str(tmp_path)}
    with pytest.raises(FileNotFoundError, match="not a transformers model directory"):
        build_policy(bad, micro_head("regression"), conf("target", "action"), **kw)


@pytest.mark.parametrize("head", ["regression", "flow_matching"])
def test_trains_under_bf16_mixed_precision(head):
    """The GPU recipe (Lightning bf16-mixed autocast), exercised on CPU: finite losses, fp32 actions."""
    m = build("tiny_qwen", head, "uvt", optim_cfg={"warmup_steps": 1})
    trainer = L.Trainer(max_steps=2, limit_val_batches=1, val_check_interval=2, logger=False, precision="bf16-mixed",
                        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                        accelerator="cpu")
    trainer.fit(m, _loader(2), _loader(1))
    assert all(torch.isfinite(trainer.callback_metrics[k]) for k in ("train/loss", "val/loss", "val/action_l1"))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        a = m.predict_action(obs_of(make_batch()))
    assert a.dtype == np.float32 and np.isfinite(a).all()
