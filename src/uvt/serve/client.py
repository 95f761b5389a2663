"""``RemotePolicy``: a policy served by ``python -m uvt.serve`` used like an in-process one.

It has the evaluator's policy protocol (``reset()``, ``predict_action(obs) -> (B, k, d)``) and the
``image_hw`` / ``num_views`` / ``chunk`` / ``action_dim`` attributes the runner checks, read from
the server's metadata. B observations travel as ONE batched request (the uvt extension of the
openpi protocol: a leading batch axis on every array, a list of prompts), so the server makes the
same ``predict_action`` call on the same batch as an in-process evaluation: the same actions, also
for a sampling policy (the connection has its own noise stream, restarted by ``reset()``; ``reset(seed)``
pins it, merged requests included), and one round trip per evaluation step instead of B. No torch import here.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Self

import numpy as np

from uvt.serve.protocol import BUSY, RESET_KEY, SEED_KEY, error_kind, pack, unpack


class RemotePolicyError(RuntimeError):
    """An error text frame from the server; ``kind`` is bad_request, busy or server_error."""

    def __init__(self, message: str, url: str = ""):
        super().__init__(f"{url}: {message}" if url else message)
        self.kind = error_kind(message)


class RemotePolicy:
    """A connection to a uvt policy server at ``host:port``; as in openpi's client, host may be a
    ``ws://`` or ``wss://`` URL (a TLS proxy) and the port, when given, is appended to it.

    api_key: sent as ``Authorization: Api-Key <key>`` (openpi's client header) for a proxy that checks
    it (default: the UVT_SERVE_API_KEY environment variable); the uvt server itself has no auth.
    timeout_s: longest wait for one reply. busy_wait_s: how long a request the server refused as
    busy (its queue was full) is retried, with backoff, before the error is raised.
    """

    def __init__(self, host: str = "127.0.0.1", port: int | None = 8000, *, api_key: str | None = None,
                 timeout_s: float = 120.0, busy_wait_s: float = 60.0, open_timeout_s: float = 10.0):
        from websockets.sync.client import connect

        self.url = host if host.startswith(("ws://", "wss://")) else f"ws://{host}"
        if port is not None:
            self.url += f":{int(port)}"
        self.timeout_s, self.busy_wait_s = float(timeout_s), float(busy_wait_s)
        api_key = api_key or os.environ.get("UVT_SERVE_API_KEY")
        headers = {"Authorization": f"Api-Key {api_key}"} if api_key else None
        try:
            self._ws = connect(self.url, compression=None, max_size=None, open_timeout=open_timeout_s,
                               additional_headers=headers)
        except (OSError, TimeoutError) as e:
            raise ConnectionError(f"no uvt policy server at {self.url} ({e}); start one with "
                                  f"`python -m uvt.serve ckpt_path=... port=...` (docs/serving.md)") from e
        meta = unpack(self._ws.recv(timeout=self.timeout_s))
        if not isinstance(meta, dict) or meta.get("server") != "uvt" or "keys" not in meta:
            self._ws.close()
            raise ConnectionError(f"{self.url} is not a uvt policy server (metadata {meta!r}); RemotePolicy needs "
                                  f"uvt's batched requests and key map")
        self.metadata: dict = meta
        self.image_hw = tuple(int(x) for x in meta["image_size"])
        self.cameras = tuple(meta["cameras"])
        self.num_views = len(self.cameras)
        self.chunk, self.action_dim = int(meta["action_chunk"]), int(meta["action_dim"])
        self.proprio_dim = int(meta["state_dim"])
        self.max_batch = int(meta["max_batch"])
        keys = meta["keys"]
        self._image_keys = [keys["images"][c] for c in self.cameras]
        self._state_key, self._prompt_key = keys["state"], keys["prompt"]
        self.last_timing: dict = {}

    # -- one exchange ------------------------------------------------------------------------------
    def _call(self, request: dict) -> dict:
        frame = pack(request)
        deadline, wait = time.monotonic() + self.busy_wait_s, 0.01
        while True:
            self._ws.send(frame)
            reply = self._ws.recv(timeout=self.timeout_s)
            if not isinstance(reply, str):
                return unpack(reply)
            err = RemotePolicyError(reply, self.url)
            if err.kind != BUSY or time.monotonic() + wait > deadline:
                raise err
            time.sleep(wait)   # the server's queue was full: it did not run the request
            wait = min(2 * wait, 1.0)

    def reset(self, seed: int | None = None) -> None:
        """Restart this connection's sampling-noise stream (as ``VLAModule.reset``); with ``seed``, from that
        seed, and pinned: the server then draws this connection's noise apart from other clients' also
        when it merges requests, so a flow policy's actions equal those of an in-process policy whose
        ``seed`` is ``seed``, just reset."""
        request = {RESET_KEY: True} if seed is None else {RESET_KEY: True, SEED_KEY: int(seed)}
        reply = self._call(request)
        if reply != {"reset": True}:
            raise RemotePolicyError(f"{self.url}: unexpected reply to a reset: {reply!r}")

    def predict_action(self, obs: Mapping) -> np.ndarray:
        """obs: images uint8 (B, V, 3, H, W), proprio (B, P), instruction list[str] -> (B, k, d) float32."""
        images = np.asarray(obs["images"])
        proprio = np.asarray(obs["proprio"], dtype=np.float32)
        instruction = list(obs["instruction"])
        if images.ndim != 5 or images.shape[1:3] != (self.num_views, 3):
            raise ValueError(f"images must be uint8 (B, {self.num_views}, 3, H, W) {list(self.cameras)}, "
                             f"got {images.dtype} {images.shape}")
        B = images.shape[0]
        out = []
        for s in range(0, B, self.max_batch):   # the server takes at most max_batch per request
            e = min(B, s + self.max_batch)
            req = {k: np.ascontiguousarray(images[s:e, v].transpose(0, 2, 3, 1))
                   for v, k in enumerate(self._image_keys)}
            req[self._state_key] = proprio[s:e]
            req[self._prompt_key] = instruction[s:e]
            reply = self._call(req)
            self.last_timing = reply.get("server_timing", {})
            out.append(np.asarray(reply["actions"], dtype=np.float32))
        actions = np.concatenate(out)
        if actions.shape != (B, self.chunk, self.action_dim):
            raise RemotePolicyError(f"{self.url}: expected actions ({B}, {self.chunk}, {self.action_dim}), got "
                                    f"{actions.shape}")
        return actions

    def close(self) -> None:
        self._ws.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def evaluate_remote(host: str, port: int | None, cfg: Mapping, output_dir: str | Path) -> Any:
    """``uvt.eval.runner.evaluate_checkpoint`` for a served policy: the same runner, the policy's
    calls going to the server. Writes the results files, videos and ``server_metadata.json``."""
    from uvt.eval.runner import run_config

    out = Path(output_dir)
    with RemotePolicy(host, port) as policy:
        cams = cfg.get("cameras")
        if cams is not None and tuple(cams) != policy.cameras:
            raise ValueError(f"the evaluation renders cameras {list(cams)} but the server's policy takes "
                             f"{list(policy.cameras)} in that order: set eval.cameras to the server's")
        res = run_config(policy, cfg, video_dir=out / "videos")
        out.mkdir(parents=True, exist_ok=True)
        (out / "server_metadata.json").write_text(json.dumps({"url": policy.url, **policy.metadata}, indent=2))
    res.write(out, "results")
    return res
