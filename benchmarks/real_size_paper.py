"""What bench_real_size.py reports beyond its measurements: the FSDP auto-wrap units of the real-size
policies (built on the meta device, nothing allocated) and the on-paper projections from a measured
results file (FLOPs per step, memory per GPU, H100-hours for the paper's 10k steps).

Constants that are not measured here, with their sources:
* H100 SXM dense bf16 tensor throughput 989.4 TFLOP/s (NVIDIA H100 datasheet, without sparsity);
  RTX A6000 154.8 TFLOP/s (NVIDIA RTX A6000 datasheet, bf16 tensor, without sparsity).
* MFU 40 %: an assumed utilisation for a well-fed bf16 transformer step (not measured on any GPU here).
* The paper: "10k steps (around 8 GPU hours on A6000)"; its batch size is not given.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
H100_BF16 = 989.4e12
A6000_BF16 = 154.8e12
MFU = 0.40
PAPER_STEPS, PAPER_A6000_HOURS = 10_000, 8.0
GPUS = 8
GIB = 2**30


def _conf(group: str, name: str) -> dict:
    import yaml

    return yaml.safe_load((ROOT / "conf" / group / f"{name}.yaml").read_text())


def meta_policy(family: str, tmp: Path):
    """The real-size uvt policy of ``family`` on the meta device, from config-only directories."""
    import torch
    from bench_real_size import CB, IMG, INSTR, N_TOK, D, K, P, mvae_artifact, uvt_configs

    from uvt.policy.backbones.offline_dirs import train_bpe_tokenizer
    from uvt.policy.backbones.published import published_config
    from uvt.policy.module import VLAModule
    from uvt.policy.tokenizer import tokenizer_state

    names = ["paligemma-3b-pt-224"] if family == "pi05" else ["qwen2.5-0.5b", "siglip-base-patch16-224"]
    for name in names:
        published_config(name).save_pretrained(tmp / name)
        train_bpe_tokenizer([INSTR], 256, add_bos=name.startswith("paligemma")).save_pretrained(tmp / name)
    bb, head = uvt_configs(family, tmp)
    model_dir = bb.get("pretrained_path") or bb.get("lm_path")
    hp = mvae_artifact().hparams["model"]
    stats = {"q01": [-1.0] * D, "q99": [1.0] * D}
    with torch.device("meta"):
        return VLAModule(backbone=bb, head=head, target=_conf("target", "uvt"),
                         tokenizer=tokenizer_state(bb["tokenizer"], None, model_dir), action_stats=stats,
                         proprio_stats={"q01": [-1.0] * P, "q99": [1.0] * P}, chunk=K, action_dim=D, proprio_dim=P,
                         num_views=2, image_size=IMG, mvae_config=hp, lam_meta={"num_tokens": N_TOK,
                                                                                  "codebook_size": CB},
                         optim=head["optim"], load_pretrained=False)


def fsdp_units(model) -> dict:
    """The units ``trainer=fsdp`` makes: one per instance of a class in its auto_wrap_policy, the rest
    (embeddings, projectors, proprio, head, target decoder) in the root unit."""
    from hydra.utils import get_class

    classes = tuple(get_class(p) for p in _conf("trainer", "fsdp")["strategy"]["auto_wrap_policy"])
    units: dict[str, dict] = {}
    wrapped = 0
    for module in model.modules():
        if isinstance(module, classes):
            n = sum(p.numel() for p in module.parameters())
            u = units.setdefault(type(module).__name__, {"count": 0, "params_each": n})
            u["count"] += 1
            wrapped += n
    total = sum(p.numel() for p in model.parameters())
    trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    head = sum(p.numel() for m in (model.head, model.target) for p in m.parameters())
    return {"units": units, "root_params": total - wrapped, "total": total, "trainable": trainable,
            "head_and_decoder": head, "largest_unit": max(u["params_each"] for u in units.values())}


def all_units() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        return {family: fsdp_units(meta_policy(family, Path(tmp))) for family in ("pi05", "vla_adapter")}


def fsdp_units_table(units: dict | None = None) -> str:
    units = units or all_units()
    lines = ["| policy | FSDP unit (auto_wrap_policy class) | units | params each | root unit params | total | "
             "trainable (LoRA + head) |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for family, u in units.items():
        for i, (cls, v) in enumerate(u["units"].items()):
            tail = (f"{u['root_params'] / 1e6:.1f} M | {u['total'] / 1e9:.3f} B | {u['trainable'] / 1e6:.1f} M"
                    if i == 0 else " | | ")
            lines.append(f"| {family if i == 0 else ''} | {cls} | {v['count']} | {v['params_each'] / 1e6:.2f} M | "
                         f"{tail} |")
    return "\n".join(lines)


def _ok(row: dict | None) -> bool:
    return bool(row) and "error" not in row


def _flops(rows: dict, name: str) -> float | None:
    r = rows.get(name)
    return r["flops_forward"] + r["flops_backward"] if _ok(r) and "flops_forward" in r else None


def measured_table(res: dict) -> str:
    """The measured rows of a results file, one per job."""
    lines = ["| policy | job | params total / trainable | load | step (s) | peak RSS | other |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for family, rows in res["families"].items():
        for name, r in rows.items():
            if name == "layer-flops":
                continue
            if not _ok(r):
                lines.append(f"| {family} | {name} | {r.get('error', 'missing')} | | | | |")
                continue
            params = (f"{r['params_total'] / 1e9:.3f} B / {r['params_trainable'] / 1e6:.1f} M"
                      if "params_total" in r else "")
            load = f"{r['load_s']:.0f} s" if "load_s" in r else ""
            step = ", ".join(f"{t:.1f}" for t in r.get("step_s", []))
            if name == "ckpt":
                other = (f"{r['ckpt_gib']:.2f} GiB checkpoint, saved in {r['save_s']:.0f} s, load_policy "
                         f"{r['load_policy_s']:.0f} s, predict_action {r['predict_first_s']:.1f} s first / "
                         f"{r['predict_s']:.1f} s next, chunk {r['chunk_shape']}")
            elif name == "serve":
                other = (f"socket open after {r['ready_s']:.0f} s, one request {r['request_first_s']:.1f} s first / "
                         f"{r['request_s']:.1f} s next (server's infer {r['server_infer_ms']:.0f} ms), "
                         f"actions {r['actions_shape']}")
            else:
                other = (f"{(r['flops_forward'] + r['flops_backward']) / 1e12:.2f} TFLOP / step, loss {r['loss']:.2f}"
                         if "flops_forward" in r else "")
            lines.append(f"| {family} | {name} | {params} | {load} | {step} | {r['peak_rss_gib']:.1f} GiB | {other} |")
    return "\n".join(lines)


def paper_tables(res: dict) -> str:
    """FLOPs per step, memory per GPU and H100-hours from a results file of bench_real_size.py."""
    units = all_units()
    batch = res.get("batch", 1)
    head = [measured_table(res), ""]
    out = [f"On paper, from {res.get('dirs')} (batch {batch}, {res.get('image_size', 224)} px, 2 views); "
           f"MFU {MFU:.0%} assumed, H100 {H100_BF16 / 1e12:.1f} TFLOP/s bf16 dense.", "",
           "| policy | FLOPs / step, LoRA (fwd + bwd, FlopCounterMode) | full FT (3 x fwd) | per sample | "
           "H100-h for 10k steps at batch 1 / 32 (LoRA) | paper's 8 A6000-h imply batch |",
           "| --- | --- | --- | --- | --- | --- |"]
    for family, rows in res["families"].items():
        row, how = rows.get("uvt-fp32"), "measured"
        if not _ok(row) or "flops_forward" not in row:
            row, how = rows.get("layer-flops"), "extrapolated from 1 layer"
        if not _ok(row):
            out.append(f"| {family} | not measured ({(rows.get('uvt-fp32') or {}).get('error', 'missing')}) | | | | |")
            continue
        lora = row["flops_forward"] + row["flops_backward"]
        full = 3 * row["flops_forward"]
        per_sample = lora / batch
        h = [per_sample * b * PAPER_STEPS / (H100_BF16 * MFU) / 3600 for b in (1, 32)]
        implied = PAPER_A6000_HOURS * 3600 * A6000_BF16 * MFU / (PAPER_STEPS * per_sample)
        out.append(f"| {family} | {lora / 1e12:.2f} TFLOP ({how}) | {full / 1e12:.2f} TFLOP | "
                   f"{per_sample / 1e12:.2f} TFLOP | {h[0]:.3f} / {h[1]:.2f} | {implied:.0f} at {MFU:.0%} MFU |")
    out += ["", f"| policy | LoRA, 1 GPU | full FT, 1 GPU | full FT, FSDP over {GPUS} GPUs | CPU activations + "
            "transients at this batch (peak RSS - state) |", "| --- | --- | --- | --- | --- |"]
    for family, u in units.items():
        n, t = u["total"], u["trainable"]
        lora = 4 * n + 16 * t                       # fp32 weights; fp32 grads + AdamW (m, v) for the trainable
        full = 16 * n                               # fp32 weights, grads, m, v for everything
        # FULL_SHARD: a 1/N shard of all state, the root unit held whole through the step, and up to two
        # auto-wrapped units all-gathered at once (limit_all_gathers), fp32 (conf/trainer/fsdp.yaml).
        fsdp = full / GPUS + 4 * u["root_params"] + 2 * 4 * u["largest_unit"]
        row = res["families"].get(family, {}).get("uvt-fp32")
        act = f"{row['peak_rss_gib'] - lora / GIB:.1f} GiB" if _ok(row) else "not measured"
        out.append(f"| {family} | {lora / GIB:.1f} GiB | {full / GIB:.1f} GiB | {fsdp / GIB:.1f} GiB | {act} |")
    out += ["", "| policy | uvt / reference step, fp32 | bf16 | bf16 / fp32 (uvt) | UVT / action target, fp32 | "
            "UVT / action FLOPs | uvt / reference FLOPs |", "| --- | --- | --- | --- | --- | --- | --- |"]
    def t(rows: dict, name: str) -> float | None:
        r = rows.get(name)
        return min(r["step_s"]) if _ok(r) and r.get("step_s") else None

    for family, rows in res["families"].items():
        cells = [(t(rows, "uvt-fp32"), t(rows, "ref-fp32")), (t(rows, "uvt-bf16"), t(rows, "ref-bf16")),
                 (t(rows, "uvt-bf16"), t(rows, "uvt-fp32")), (t(rows, "uvt-fp32"), t(rows, "action-fp32"))]
        cells += [(_flops(rows, "uvt-fp32"), _flops(rows, "action-fp32")),
                  (_flops(rows, "uvt-fp32"), _flops(rows, "ref-fp32"))]
        out.append(f"| {family} | " + " | ".join(f"{a / b:.4g}" if a and b else "not measured" for a, b in cells)
                   + " |")
    return "\n".join(head + out)


if __name__ == "__main__":
    print(json.dumps(all_units(), indent=2))
    print(fsdp_units_table())
