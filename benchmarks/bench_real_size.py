"""The real-size path on this machine: uvt_pi05 (PaliGemma-3B-pt-224 + the gemma_300m-sized expert) and
uvt_vla_adapter (Qwen2.5-0.5B + SigLIP-B/16 + VLA-Adapter's bridge head), each against the same
backbone in plain transformers + peft, measured in the same run (docs/scaleout.md#real-size).

Every measurement runs in its own child process, one at a time, so each peak RSS is that job's own;
a watchdog kills a child when the machine's available memory falls under --reserve-gib (the row then
says so). Per family:

* ``ref`` / ``uvt`` x ``fp32`` / ``bf16`` (CPU autocast): load from the local directories, then
  --steps AdamW steps at 224 px, batch --batch, 2 views; the first step is counted with torch's
  FlopCounterMode (not timed), the others are timed. Parameters total / trainable, peak RSS.
* ``ckpt``: uvt's checkpoint (hparams + state_dict, what policy.ckpt holds): size, save and
  load_policy time, then one predict_action chunk (the first call and a second one).
* ``serve``: ``python -m uvt.serve`` on that checkpoint: time to the open socket, one request through
  openpi's websocket client, the server's peak RSS.

Without --dirs nothing heavy runs: the FSDP auto-wrap units and parameter counts of the real models
are listed from the meta device (no memory), and --paper adds the projections (FLOPs per step,
memory per GPU, H100-hours) from a results file of a measured run.

    python scripts/make_real_size_dirs.py --out /tmp/models                   # once (about 6 GB of disk)
    python benchmarks/bench_real_size.py --dirs /tmp/models --out benchmarks/results/real_size.json
    python benchmarks/bench_real_size.py --paper benchmarks/results/real_size.json
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import resource
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
K, D, P, IMG, N_TOK, CB = 8, 7, 9, 224, 4, 16      # LIBERO's chunk and action width, uvt's 9-d proprio
INSTR = "pick up the black bowl between the plate and the ramekin and place it on the plate"
FAMILIES = ("vla_adapter", "pi05")       # the small one first: it fits beside other jobs
# Available memory (GiB) a job of the family waits for before it starts: the 3B PaliGemma step needs
# 13-18 GiB (the reference numbers), the 0.5B Qwen one a few.
MIN_FREE = {"pi05": 20.0, "vla_adapter": 8.0}
LM_PROJECTIONS = ["q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj"]
# PaliGemma: openpi's gemma_2b_lora (rank 16, alpha 16, attention + FFN); VLA-Adapter: rank 64 (conf/backbone).
LORA = {"pi05": {"r": 16, "alpha": 16}, "vla_adapter": {"r": 64, "alpha": 64}}


def conf(group: str, name: str) -> dict:
    import yaml

    return yaml.safe_load((ROOT / "conf" / group / f"{name}.yaml").read_text())


def gib(n_bytes: float) -> float:
    return n_bytes / 2**30


def peak_rss_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 2**30   # Linux: kB


# --- the uvt policies -------------------------------------------------------------------------------

def uvt_configs(family: str, dirs: Path) -> tuple[dict, dict]:
    lora = {**LORA[family], "dropout": 0.0, "target_modules": "all-linear"}
    if family == "pi05":
        bb = {**conf("backbone", "paligemma"), "pretrained_path": str(dirs / "paligemma-3b-pt-224"),
              "freeze_vision": True, "lora": lora}   # as the reference: adapters on the LM, the tower frozen
        return bb, conf("head", "flow_matching_real")
    bb = {**conf("backbone", "qwen25_0p5b"), "lm_path": str(dirs / "qwen2.5-0.5b"),
          "vision_path": str(dirs / "siglip-base-patch16-224"), "lora": lora}
    return bb, conf("head", "regression_real")


def mvae_artifact():
    import torch

    from uvt.mvae.artifact import MVAEArtifact
    from uvt.mvae.model import MVAE

    torch.manual_seed(0)
    hp = {**conf("mvae", "release")["model"], "chunk": K, "action_dim": D, "num_tokens": N_TOK, "codebook_size": CB}
    stats = {"q01": [-1.0] * D, "q99": [1.0] * D}
    return MVAEArtifact(MVAE(**hp), stats, K, D, hp["latent_dim"], N_TOK, CB, {"model": hp})


def build_uvt(family: str, dirs: Path, target: str = "uvt"):
    from uvt.policy import build_policy

    bb, head = uvt_configs(family, dirs)
    return build_policy(bb, head, conf("target", target), action_stats={"q01": [-1.0] * D, "q99": [1.0] * D},
                        proprio_stats={"q01": [-1.0] * P, "q99": [1.0] * P}, chunk=K, action_dim=D, proprio_dim=P,
                        num_views=2, image_size=IMG, instructions=[INSTR], mvae_artifact=mvae_artifact())


def uvt_batch(batch: int) -> dict:
    import torch

    g = torch.Generator().manual_seed(0)
    return {"images": torch.randint(0, 256, (batch, 2, 3, IMG, IMG), dtype=torch.uint8, generator=g),
            "proprio": torch.rand(batch, P, generator=g) * 2 - 1, "instruction": [INSTR] * batch,
            "actions": torch.rand(batch, K, D, generator=g) * 2 - 1,
            "action_mask": torch.ones(batch, K, dtype=torch.bool),
            "uvt": torch.randn(batch, 32, generator=g), "uvt_valid": torch.ones(batch, dtype=torch.bool)}


# --- the references: the same backbone in plain transformers + peft ----------------------------------

def build_reference(family: str, dirs: Path):
    """(model, loss_fn) for the plain-transformers step: the LM's own next-token loss on the prompt,
    after the same two 224 px views, LoRA from peft on the same LM projections."""
    import torch
    from peft import LoraConfig, get_peft_model
    from torch import nn
    from transformers import AutoTokenizer

    r = LORA[family]
    if family == "pi05":
        from transformers import PaliGemmaForConditionalGeneration

        path = dirs / "paligemma-3b-pt-224"
        model = PaliGemmaForConditionalGeneration.from_pretrained(path, local_files_only=True, dtype=torch.float32)
        # The language model's seven projections only (names alone would also match SigLIP's q/k/v).
        target = rf".*language_model.*\.({'|'.join(LM_PROJECTIONS)})"
        model = get_peft_model(model, LoraConfig(r=r["r"], lora_alpha=r["alpha"], target_modules=target))
        tok = AutoTokenizer.from_pretrained(path, local_files_only=True)
        n_img = model.config.text_config.num_image_tokens if hasattr(model.config.text_config, "num_image_tokens") \
            else (IMG // model.config.vision_config.patch_size) ** 2

        def loss_fn(batch: int):
            text = tok([INSTR] * batch, return_tensors="pt")["input_ids"]
            img = torch.full((batch, 2 * n_img), model.config.image_token_id, dtype=torch.long)
            ids = torch.cat([img, text], dim=1)
            labels = torch.cat([torch.full_like(img, -100), text], dim=1)
            # PaliGemma's prefix-LM: images bidirectional (0), the prompt causal with the loss (1).
            types = torch.cat([torch.zeros_like(img), torch.ones_like(text)], dim=1)
            pixels = torch.rand(batch * 2, 3, IMG, IMG) * 2 - 1
            return model(input_ids=ids, pixel_values=pixels, attention_mask=torch.ones_like(ids),
                         token_type_ids=types, labels=labels).loss
        return model, loss_fn

    from transformers import Qwen2ForCausalLM, SiglipVisionModel

    lm = Qwen2ForCausalLM.from_pretrained(dirs / "qwen2.5-0.5b", local_files_only=True, dtype=torch.float32)
    lm = get_peft_model(lm, LoraConfig(r=r["r"], lora_alpha=r["alpha"], target_modules="all-linear"))
    vision = SiglipVisionModel.from_pretrained(dirs / "siglip-base-patch16-224", local_files_only=True,
                                               dtype=torch.float32)
    width = lm.config.hidden_size
    projector = nn.Sequential(nn.Linear(vision.config.hidden_size, width), nn.GELU(), nn.Linear(width, width))
    model = nn.ModuleDict({"lm": lm, "vision": vision, "projector": projector})   # the tower trains, as uvt's
    tok = AutoTokenizer.from_pretrained(dirs / "qwen2.5-0.5b", local_files_only=True)

    def loss_fn(batch: int):
        text = tok([INSTR] * batch, return_tensors="pt")["input_ids"]
        pixels = torch.rand(batch * 2, 3, IMG, IMG) * 2 - 1
        vis = projector(vision(pixel_values=pixels).last_hidden_state).reshape(batch, -1, width)
        embeds = torch.cat([vis, lm.get_input_embeddings()(text)], dim=1)
        labels = torch.cat([torch.full(vis.shape[:2], -100, dtype=torch.long), text], dim=1)
        return lm(inputs_embeds=embeds, labels=labels).loss
    return model, loss_fn


# --- child jobs ----------------------------------------------------------------------------------------

def count(model) -> dict:
    params = {id(p): p for p in model.parameters()}.values()
    return {"params_total": sum(p.numel() for p in params),
            "params_trainable": sum(p.numel() for p in params if p.requires_grad)}


def job_step(family: str, impl: str, precision: str, dirs: Path, steps: int, batch: int) -> dict:
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    t0 = time.perf_counter()
    if impl in ("uvt", "action"):   # uvt's policy with the uvt target, or with the plain action target
        from uvt.policy.optim import build_optimizer

        model = build_uvt(family, dirs, target=impl)
        data = uvt_batch(batch)
        opt = build_optimizer(model.backbone, [model.head, model.target],
                              {**model.optim_cfg, "warmup_steps": 0}, total_steps=steps)["optimizer"]

        def loss_fn(b):
            return model._step(data)[2]["loss"]
    else:
        model, loss_fn = build_reference(family, dirs)
        opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=3e-4,
                                betas=(0.9, 0.95), weight_decay=0.0)
    out = {"load_s": time.perf_counter() - t0, "rss_after_load_gib": peak_rss_gib(), **count(model)}
    model.train()
    torch.manual_seed(0)
    times = []
    for i in range(steps):
        # The first step is counted (forward and backward apart), the later ones timed.
        fwd, bwd = (FlopCounterMode(display=False), FlopCounterMode(display=False)) if i == 0 else (nullcontext(),) * 2
        t = time.perf_counter()
        with fwd, torch.autocast("cpu", torch.bfloat16, enabled=precision == "bf16"):
            loss = loss_fn(batch)
        with bwd:
            loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)
        if i == 0:
            out["flops_forward"], out["flops_backward"] = fwd.get_total_flops(), bwd.get_total_flops()
        else:
            times.append(time.perf_counter() - t)
        out["loss"] = float(loss.detach())
    out["step_s"] = times
    out["peak_rss_gib"] = peak_rss_gib()
    return out


def job_layer_flops(family: str, dirs: Path) -> dict:
    """FLOPs of one uvt step at full depth from a 1-layer build (make_real_size_dirs.py --layers 1; the
    head keeps its real depth): forward per module, so each extra vision / LM layer adds what layer 0
    costs; backward in total, plus one forward per extra LM layer (LoRA: the frozen layers pass
    activation gradients back; their adapters' own weight gradients, rank 16-64, are not added). The
    vision tower is frozen in pi05 (no backward through it); vla_adapter trains it, so it adds two."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from uvt.policy.backbones.published import published_config

    model = build_uvt(family, dirs)
    model.train()
    fwd, bwd = FlopCounterMode(display=False), FlopCounterMode(display=False)
    torch.manual_seed(0)
    with fwd:
        loss = model._step(uvt_batch(1))[2]["loss"]
    with bwd:
        loss.backward()
    per = {k: sum(v.values()) for k, v in fwd.get_flop_counts().items()}
    vis = next(v for k, v in per.items() if k.endswith("encoder.layers.0"))
    lm = next(v for k, v in per.items() if k.endswith("language_model.layers.0") or k.endswith("lm.layers.0"))
    if family == "pi05":
        cfg = published_config("paligemma-3b-pt-224")
        lv, lt, vis_bwd = cfg.vision_config.num_hidden_layers, cfg.text_config.num_hidden_layers, 0
    else:
        lv = published_config("siglip-base-patch16-224").num_hidden_layers
        lt, vis_bwd = published_config("qwen2.5-0.5b").num_hidden_layers, 2
    f, b = fwd.get_total_flops(), bwd.get_total_flops()
    # The head's blocks (full depth here): what their K/V projections of the backbone states cost.
    blocks = {k: v for k, v in per.items() if ".blocks." in k and k.count(".") == 2}
    kv = sum(v for k, v in per.items() if ".blocks." in k and (k.endswith("attn.kv.0") or k.endswith("_attn.kv.0")))
    return {"reduced_forward": f, "reduced_backward": b, "vision_layer_forward": vis, "lm_layer_forward": lm,
            "head_blocks_forward": sum(blocks.values()), "head_backbone_kv_forward": kv,
            "flops_forward": f + (lv - 1) * vis + (lt - 1) * lm,
            "flops_backward": b + (lt - 1) * lm + (lv - 1) * vis * vis_bwd, "extrapolated_to_layers": [lv, lt],
            "peak_rss_gib": peak_rss_gib()}


def job_ckpt(family: str, dirs: Path, ckpt: Path) -> dict:
    import torch

    from uvt.policy import load_policy

    model = build_uvt(family, dirs)
    t = time.perf_counter()
    torch.save({"hyper_parameters": dict(model.hparams), "state_dict": model.state_dict()}, ckpt)
    out = {"save_s": time.perf_counter() - t, "ckpt_gib": gib(ckpt.stat().st_size)}
    del model
    gc.collect()
    t = time.perf_counter()
    policy = load_policy(ckpt)
    out["load_policy_s"] = time.perf_counter() - t
    obs = {k: (v.numpy() if hasattr(v, "numpy") else v) for k, v in uvt_batch(1).items()
           if k in ("images", "proprio", "instruction")}
    for key in ("predict_first_s", "predict_s"):
        t = time.perf_counter()
        actions = policy.predict_action(obs)
        out[key] = time.perf_counter() - t
    out["chunk_shape"] = list(actions.shape)
    out["peak_rss_gib"] = peak_rss_gib()
    return out


# --- the parent: children one at a time, under a memory watchdog -----------------------------------

def available_gib() -> float:
    import psutil

    return gib(psutil.virtual_memory().available)


def wait_for_memory(min_free: float, max_wait_s: float) -> bool:
    deadline = time.monotonic() + max_wait_s
    while available_gib() < min_free:
        if time.monotonic() > deadline:
            return False
        time.sleep(15)
    return True


def run_child(args: list[str], threads: int, reserve: float, timeout_s: float) -> dict:
    import psutil

    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "UVT_BENCH_THREADS": str(threads)}
    with tempfile.NamedTemporaryFile("r", suffix=".json") as res:
        proc = subprocess.Popen([sys.executable, __file__, "--child", res.name, *args], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        t0, low = time.monotonic(), None
        while proc.poll() is None:
            if available_gib() < reserve:
                low = f"killed: the machine's available memory fell under {reserve} GiB"
            elif time.monotonic() - t0 > timeout_s:
                low = f"killed: ran past {timeout_s:.0f} s"
            if low:
                rss = gib(psutil.Process(proc.pid).memory_info().rss)
                proc.kill()
                proc.wait()
                return {"error": f"{low} (child RSS {rss:.1f} GiB)"}
            time.sleep(0.5)
        err = proc.stderr.read()
        if proc.returncode:
            return {"error": f"exit {proc.returncode}: {err.strip().splitlines()[-1] if err.strip() else ''}"}
        return json.loads(Path(res.name).read_text())


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def measure_serve(ckpt: Path, threads: int, reserve: float, timeout_s: float) -> dict:
    import psutil
    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    port = free_port()
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "uvt.serve", f"ckpt_path={ckpt}", f"port={port}",
                             f"num_threads={threads}", "device=cpu"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    ps = psutil.Process(proc.pid)
    try:
        while True:
            if proc.poll() is not None:
                return {"error": f"server exited {proc.returncode}: {proc.stderr.read()[-500:]}"}
            if available_gib() < reserve or time.perf_counter() - t0 > timeout_s:
                return {"error": f"killed while starting (available {available_gib():.1f} GiB)"}
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.5)
        out = {"ready_s": time.perf_counter() - t0}
        rng = np.random.default_rng(0)
        obs = {"observation/image": rng.integers(0, 256, (IMG, IMG, 3), dtype=np.uint8),
               "observation/wrist_image": rng.integers(0, 256, (IMG, IMG, 3), dtype=np.uint8),
               "observation/state": rng.uniform(-1, 1, P), "prompt": INSTR}
        client = WebsocketClientPolicy("127.0.0.1", port)
        for key in ("request_first_s", "request_s"):
            t = time.perf_counter()
            reply = client.infer(obs)
            out[key] = time.perf_counter() - t
        out["actions_shape"] = list(np.asarray(reply["actions"]).shape)
        out["server_infer_ms"] = reply.get("server_timing", {}).get("infer_ms")
        hwm = [ln for ln in Path(f"/proc/{proc.pid}/status").read_text().splitlines() if ln.startswith("VmHWM")]
        out["peak_rss_gib"] = int(hwm[0].split()[1]) * 1024 / 2**30 if hwm else gib(ps.memory_info().rss)
        return out
    finally:
        proc.terminate()
        proc.wait(60)


def measure(dirs: Path, families: list[str], threads: int, steps: int, batch: int, reserve: float,
            min_free_all: float | None, wait_s: float, timeout_s: float, out: Path | None) -> dict:
    """Every job, one at a time; ``out`` is rewritten after each one, so a run stopped early keeps
    what it measured. The bf16 jobs come last: on a CPU without bf16 units they are the slow ones."""
    result = {"machine": machine(), "threads": threads, "steps": steps, "batch": batch, "image_size": IMG,
              "views": 2, "instruction": INSTR, "dirs": str(dirs), "families": {f: {} for f in families}}

    def record(family: str, name: str, row: dict) -> None:
        result["families"][family][name] = row
        print(f"[{family}] {name}: {json.dumps(row)}", flush=True)
        if out:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(json.dumps(result, indent=2) + "\n")

    def step(family: str, impl: str, precision: str) -> None:
        min_free = min_free_all if min_free_all is not None else MIN_FREE[family]
        if not wait_for_memory(min_free, wait_s):
            return record(family, f"{impl}-{precision}", {"error": f"not run: available memory stayed under "
                                                                   f"{min_free} GiB for {wait_s:.0f} s"})
        record(family, f"{impl}-{precision}", run_child(["step", family, impl, precision, str(dirs), str(steps),
                                                         str(batch)], threads, reserve, timeout_s))

    for family in families:
        # The action target in fp32 only: the UVT / action ratio is the MVAE decoder's overhead.
        for impl in ("ref", "uvt", "action"):
            step(family, impl, "fp32")
        min_free = min_free_all if min_free_all is not None else MIN_FREE[family]
        with tempfile.TemporaryDirectory(dir=os.environ.get("UVT_BENCH_TMP")) as tmp:
            ckpt = Path(tmp) / "policy.ckpt"
            if wait_for_memory(min_free, wait_s):
                record(family, "ckpt", run_child(["ckpt", family, str(dirs), str(ckpt)], threads, reserve, timeout_s))
                if ckpt.is_file() and wait_for_memory(min_free, wait_s):
                    record(family, "serve", measure_serve(ckpt, threads, reserve, timeout_s))
    for family in families:
        for impl in ("ref", "uvt"):
            step(family, impl, "bf16")
    return result


def machine() -> dict:
    import platform

    import torch

    flags = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").is_file() else ""
    return {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(), "torch": torch.__version__,
            "avx512_bf16": "avx512_bf16" in flags, "amx_bf16": "amx_bf16" in flags,
            "mem_total_gib": round(gib(__import__("psutil").virtual_memory().total), 1),
            "load_avg_at_start": os.getloadavg()}


def child_main(out_path: str, argv: list[str]) -> None:
    import torch

    torch.set_num_threads(int(os.environ.get("UVT_BENCH_THREADS", "2")))
    kind, family, *rest = argv
    if kind == "step":
        impl, precision, dirs, steps, batch = rest
        res = job_step(family, impl, precision, Path(dirs), int(steps), int(batch))
    elif kind == "layer-flops":
        res = job_layer_flops(family, Path(rest[0]))
    else:
        dirs, ckpt = rest
        res = job_ckpt(family, Path(dirs), Path(ckpt))
    Path(out_path).write_text(json.dumps(res))


def main() -> None:
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        return child_main(sys.argv[2], sys.argv[3:])
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dirs", type=Path, help="the directories of scripts/make_real_size_dirs.py")
    ap.add_argument("--families", nargs="+", default=list(FAMILIES), choices=FAMILIES)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=2, help="AdamW steps per job: the first counted, the rest timed")
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--reserve-gib", type=float, default=1.5, help="kill a child under this much free memory")
    ap.add_argument("--min-free-gib", type=float, default=None,
                    help=f"start a job only with this much available (default per family: {MIN_FREE})")
    ap.add_argument("--wait-s", type=float, default=1800, help="how long to wait for that memory per job")
    ap.add_argument("--timeout-s", type=float, default=1200, help="per job")
    ap.add_argument("--out", type=Path, help="results JSON (also printed)")
    ap.add_argument("--layer-flops", type=Path, metavar="DIRS_1_LAYER",
                    help="count FLOPs at 1 layer (dirs of make_real_size_dirs.py --layers 1) and extrapolate to "
                         "the published depth; added to --out as the families' 'layer-flops' rows")
    ap.add_argument("--paper", type=Path, help="a results JSON: print the on-paper projections from it")
    args = ap.parse_args()
    from real_size_paper import fsdp_units_table, paper_tables

    if args.dirs:
        if args.steps < 2:
            ap.error("--steps must be >= 2 (the first step is counted, not timed)")
        measure(args.dirs, args.families, args.threads, args.steps, args.batch, args.reserve_gib,
                args.min_free_gib, args.wait_s, args.timeout_s, args.out)
    if args.layer_flops:
        res = json.loads(args.out.read_text()) if args.out and args.out.is_file() else {"families": {}}
        for family in args.families:
            row = run_child(["layer-flops", family, str(args.layer_flops)], args.threads, args.reserve_gib,
                            args.timeout_s)
            res["families"].setdefault(family, {})["layer-flops"] = row
            print(f"[{family}] layer-flops: {json.dumps(row)}", flush=True)
        if args.out:
            args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(fsdp_units_table())
    if args.paper:
        print(paper_tables(json.loads(args.paper.read_text())))


if __name__ == "__main__":
    main()
