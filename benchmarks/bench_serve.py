"""Serving cost and load behaviour of ``python -m uvt.serve`` on 127.0.0.1 (docs/serving.md).

1. Latency: one client (openpi's ``WebsocketClientPolicy``), sequential requests, against the same
   policy's in-process ``predict_action`` (interleaved rounds, so machine load hits both alike):
   p50/p99 per request, requests/s and the remote/in-process ratio; with images already at the
   policy's size and with ``--image`` px frames the server resizes (LIBERO sends 224).
2. Load: N concurrent clients for ``--duration`` s each level (the loop stops by itself), each
   sending its own observations and checking every reply against the in-process actions for them
   (a lost or mixed-up reply is counted); each request carries a noise seed (``uvt/seed``), so a
   sampling (flow) policy's replies are checkable too; requests/s, p50/p99, busy refusals. Then the same with
   ``merge_requests=true``, and an overload run (``--overload-clients`` against ``max_queue=
   --overload-queue``) that shows the refusals.

The server runs in its own process (``--threads`` torch threads); the clients and the in-process
baseline in this one.

    python benchmarks/bench_serve.py                               # tiny_paligemma + regression, CPU
    python benchmarks/bench_serve.py --ckpt outputs/<run>/policy.ckpt --clients 1,2,4 --duration 10
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
INSTR = ["pick up the red cube and place it in the bin", "open the top drawer", "put the bowl on the plate",
         "stack the green block on the red block"]


def tiny_checkpoint(path: Path) -> Path:
    """The shipped tiny_paligemma + regression + action configs (64 px, chunk 8, 7-d actions, 9-d proprio)."""
    import torch
    import yaml

    from uvt.policy import build_policy

    def conf(group, name):
        return yaml.safe_load((ROOT / "conf" / group / f"{name}.yaml").read_text())

    d, p = 7, 9
    m = build_policy(conf("backbone", "tiny_paligemma"), conf("head", "regression"), conf("target", "action"),
                     action_stats={"q01": [-1.0] * d, "q99": [1.0] * d},
                     proprio_stats={"q01": [-1.0] * p, "q99": [1.0] * p},
                     chunk=8, action_dim=d, proprio_dim=p, num_views=2, image_size=64, instructions=INSTR)
    torch.save({"hyper_parameters": dict(m.hparams), "state_dict": m.state_dict()}, path)
    return path


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q)) if xs else float("nan")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``python -m uvt.serve`` in a subprocess."""

    def __init__(self, ckpt: Path, threads: int, device: str, **over):
        self.port = free_port()
        args = [f"ckpt_path={ckpt}", f"port={self.port}", f"num_threads={threads}", f"device={device}",
                *(f"{k}={v}" for k, v in over.items())]
        self.proc = subprocess.Popen([sys.executable, "-m", "uvt.serve", *args], cwd=ROOT,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 300
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited {self.proc.returncode}: {self.proc.stderr.read()[-2000:]}")
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=1).close()
                return
            except OSError:
                if time.monotonic() > deadline:
                    raise RuntimeError("server did not start") from None
                time.sleep(0.2)

    def close(self) -> None:
        self.proc.terminate()
        self.proc.wait(30)


def observations(rng, n: int, hw: int, p: int) -> list[dict]:
    return [{"observation/image": rng.integers(0, 256, (hw, hw, 3), dtype=np.uint8),
             "observation/wrist_image": rng.integers(0, 256, (hw, hw, 3), dtype=np.uint8),
             "observation/state": rng.uniform(-1, 1, p), "prompt": INSTR[i % len(INSTR)]} for i in range(n)]


def as_batch(obs: dict, size: int) -> dict:
    from uvt.serve.protocol import resize_with_pad

    ims = np.stack([resize_with_pad(obs[k], size, size) for k in ("observation/image", "observation/wrist_image")])
    return {"images": ims.transpose(0, 3, 1, 2)[None],
            "proprio": np.asarray(obs["observation/state"], np.float32)[None], "instruction": [obs["prompt"]]}


def seed_of(client: int, i: int) -> int:
    """The noise seed of client ``client``'s observation ``i`` (the same seed, the same flow sample)."""
    return 1000 * client + i


def expected(policy, obs: dict, size: int, seed: int) -> np.ndarray:
    """In-process actions for one observation whose noise is pinned by ``seed``, as the server draws it
    (``VLAModule.draw_noise`` from a generator of the seed; None for a deterministic head)."""
    import torch

    with torch.inference_mode():
        noise = policy.draw_noise(1, policy.noise_generator(seed))
        batch = as_batch(obs, size)
        out = policy.predict_action(batch) if noise is None else policy.predict_action(batch, noise=noise)
    return out[0]


def latency(policy, port: int, obs_by_size: dict, size: int, rounds: int, per_round: int) -> dict:
    """Interleaved rounds: in-process predict_action, then the server with each image size."""
    import torch
    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    client = WebsocketClientPolicy("127.0.0.1", port)
    times = {"in-process": []} | {f"remote {hw} px": [] for hw in obs_by_size}
    server_ms: dict[str, list] = {k: [] for k in times if k != "in-process"}
    local_batches = [as_batch(o, size) for o in obs_by_size[size]]
    for _ in range(3):   # warm-up both paths
        policy.predict_action(local_batches[0])
        client.infer(obs_by_size[size][0])
    for _ in range(rounds):
        with torch.inference_mode():
            for i in range(per_round):
                t = time.perf_counter()
                policy.predict_action(local_batches[i % len(local_batches)])
                times["in-process"].append(time.perf_counter() - t)
        for hw, obs in obs_by_size.items():
            for i in range(per_round):
                t = time.perf_counter()
                out = client.infer(obs[i % len(obs)])
                times[f"remote {hw} px"].append(time.perf_counter() - t)
                server_ms[f"remote {hw} px"].append(out["server_timing"])
    client._ws.close()
    base = statistics.median(times["in-process"])
    rows = {}
    for k, ts in times.items():
        st = server_ms.get(k) or []
        rows[k] = {"n": len(ts), "p50_ms": pct(ts, 50) * 1e3, "p99_ms": pct(ts, 99) * 1e3,
                   "req_per_s": len(ts) / sum(ts), "ratio_p50": statistics.median(ts) / base,
                   "server_infer_ms": pct([s["infer_ms"] for s in st], 50) if st else None,
                   "server_prepare_ms": pct([s["prepare_ms"] for s in st], 50) if st else None}
    return rows


def load(port: int, clients: int, duration_s: float, obs: list[list[dict]], want: list[list[np.ndarray]],
         atol: float) -> dict:
    """``clients`` threads, each its own connection and observations, for ``duration_s``."""
    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    from uvt.serve.protocol import SEED_KEY

    lat, busy, wrong, errors = [], [0], [0], []
    lock = threading.Lock()
    conns = [WebsocketClientPolicy("127.0.0.1", port) for _ in range(clients)]
    start = threading.Barrier(clients + 1)
    stop_at = [0.0]

    def drive(c: int) -> None:
        mine, n = [], 0
        start.wait()
        while time.monotonic() < stop_at[0]:
            i = n % len(obs[c])
            t = time.perf_counter()
            try:
                a = conns[c].infer({**obs[c][i], SEED_KEY: seed_of(c, i)})["actions"]
            except RuntimeError as e:
                if "busy:" in str(e):                 # refused, not run: back off a little and retry
                    with lock:
                        busy[0] += 1
                    time.sleep(0.005)
                    continue
                errors.append(str(e)[:200])
                return
            mine.append(time.perf_counter() - t)
            if not np.allclose(a, want[c][i], atol=atol):
                with lock:
                    wrong[0] += 1
            n += 1
        with lock:
            lat.extend(mine)

    threads = [threading.Thread(target=drive, args=(c,), daemon=True) for c in range(clients)]
    for t in threads:
        t.start()
    stop_at[0] = time.monotonic() + duration_s
    t0 = time.monotonic()
    start.wait()
    for t in threads:
        t.join(duration_s + 120)
    wall = time.monotonic() - t0
    for c in conns:
        c._ws.close()
    return {"clients": clients, "served": len(lat), "req_per_s": len(lat) / wall, "p50_ms": pct(lat, 50) * 1e3,
            "p99_ms": pct(lat, 99) * 1e3, "busy_refusals": busy[0], "wrong_replies": wrong[0], "errors": len(errors),
            "error_sample": errors[:1]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", default=None, help="a uvt checkpoint (default: the tiny configs, random init)")
    ap.add_argument("--image", type=int, default=224, help="client frame size the server resizes (LIBERO: 224)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--per-round", type=int, default=40, help="requests per path per latency round")
    ap.add_argument("--clients", default="1,2,4,8")
    ap.add_argument("--duration", type=float, default=5.0, help="seconds per load level")
    ap.add_argument("--overload-clients", type=int, default=8)
    ap.add_argument("--overload-queue", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1, help="torch threads, server and in-process baseline")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", default=None, help="also write the numbers here")
    args = ap.parse_args()

    import torch

    from uvt.policy import load_policy

    torch.set_num_threads(args.threads)
    tmp = tempfile.TemporaryDirectory()
    ckpt = Path(args.ckpt) if args.ckpt else tiny_checkpoint(Path(tmp.name) / "policy.ckpt")
    policy = load_policy(ckpt).to(args.device).eval()
    size, p = policy.image_hw[0], policy.proprio_dim
    rng = np.random.default_rng(0)
    levels = [int(x) for x in args.clients.split(",")]
    nmax = max(levels + [args.overload_clients])
    obs = [observations(rng, 4, args.image, p) for _ in range(nmax)]   # each client its own 4 observations
    want = [[expected(policy, o, size, seed_of(c, i)) for i, o in enumerate(row)] for c, row in enumerate(obs)]
    print(f"policy {ckpt.name}: {policy.chunk} x {policy.action_dim} actions, {size} px, {args.threads} torch "
          f"thread(s), {args.device}; {torch.__version__}")

    results: dict = {"args": vars(args)}
    server = Server(ckpt, args.threads, args.device)
    try:
        lat_obs = {size: observations(rng, 8, size, p), args.image: observations(rng, 8, args.image, p)}
        results["latency"] = latency(policy, server.port, lat_obs, size, args.rounds, args.per_round)
        print("\n| path | requests | p50 ms | p99 ms | req/s | p50 / in-process | server infer ms (p50) | "
              "server decode+check+resize ms (p50) |\n|---|---|---|---|---|---|---|---|")
        for k, r in results["latency"].items():
            si = "" if r["server_infer_ms"] is None else f"{r['server_infer_ms']:.2f}"
            sp = "" if r["server_prepare_ms"] is None else f"{r['server_prepare_ms']:.2f}"
            print(f"| {k} | {r['n']} | {r['p50_ms']:.2f} | {r['p99_ms']:.2f} | {r['req_per_s']:.1f} | "
                  f"{r['ratio_p50']:.2f} | {si} | {sp} |")
        results["load"] = [load(server.port, n, args.duration, obs, want, 1e-5) for n in levels]
    finally:
        server.close()
    server = Server(ckpt, args.threads, args.device, merge_requests="true")
    try:
        results["load_merged"] = [load(server.port, n, args.duration, obs, want, 1e-4) for n in levels]
    finally:
        server.close()
    server = Server(ckpt, args.threads, args.device, max_queue=args.overload_queue)
    try:
        results["overload"] = load(server.port, args.overload_clients, args.duration, obs, want, 1e-5)
    finally:
        server.close()

    print(f"\nLoad, {args.image} px frames, {args.duration:g} s per level; every reply checked against the "
          f"in-process actions for its observation.\n")
    print("| server | clients | served | req/s | p50 ms | p99 ms | busy refusals | wrong replies | errors |\n"
          "|---|---|---|---|---|---|---|---|---|")
    rows = [("max_queue 8", r) for r in results["load"]] + [("max_queue 8, merge", r) for r in results["load_merged"]]
    rows.append((f"max_queue {args.overload_queue}", results["overload"]))
    for name, r in rows:
        print(f"| {name} | {r['clients']} | {r['served']} | {r['req_per_s']:.1f} | {r['p50_ms']:.2f} | "
              f"{r['p99_ms']:.2f} | {r['busy_refusals']} | {r['wrong_replies']} | {r['errors']} |")
        if r["errors"]:
            print(f"  first error: {r['error_sample'][0]}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=float))


if __name__ == "__main__":
    main()
