"""A uvt policy behind openpi's websocket protocol (``uvt.serve.protocol``; docs/serving.md).

Threads: the asyncio event loop does only socket I/O; decoding, validation and image resizing run
in a small thread pool; inference runs in exactly one worker thread (torch modules are not safe to
call from several threads at once), fed by a bounded queue. A request that finds the queue full is
refused at once with a ``busy:`` text frame instead of waiting without bound. Each connection has at
most one request in flight (frames a client sends ahead wait in its socket, answered in order).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import http
import logging
import queue
import signal
import threading
import time
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Self

import numpy as np

from uvt.core.protocols import SERVED_ATTRIBUTES, ServedPolicy
from uvt.serve.protocol import (
    BAD_REQUEST,
    BUSY,
    DEFAULT_CAMERAS,
    PROTOCOL_VERSION,
    RESET_KEY,
    SEED_KEY,
    SERVER_ERROR,
    ObsSpec,
    Prepared,
    RequestError,
    check_keys,
    pack,
    request_seed,
    unpack,
)

log = logging.getLogger(__name__)
SERVER_ERROR_CLOSE = 1011   # websocket close code "internal error", as openpi's server uses


@dataclass
class _Conn:
    """Per-connection state: its own sampling-noise stream, so a flow policy's actions for one
    client do not depend on what other clients ask (reset with a ``{RESET_KEY: True}`` request).
    A reset that carries ``SEED_KEY`` pins the stream: it restarts from that seed, and its draws stay
    this client's own also when its requests are merged with others'."""
    peer: str
    generator: Any = None
    seed: int | None = None       # the pinning reset's seed (the generator is made from it on first use)

    @property
    def pinned(self) -> bool:
        return self.seed is not None


@dataclass(frozen=True)
class _Reset:
    seed: int | None


@dataclass
class _Item:
    conn: _Conn
    req: Prepared
    future: asyncio.Future
    t_enqueue: float


@dataclass
class Counters:
    """What the server did since it started (read by tests and the benchmark)."""
    connections: int = 0
    served: int = 0           # requests answered with actions
    refused_busy: int = 0
    bad_requests: int = 0
    server_errors: int = 0
    dropped: int = 0          # requests whose client left before the answer
    calls: int = 0            # predict_action calls (fewer than served when requests are merged)


def _tokenizer_info(policy: Any) -> dict:
    state = dict(getattr(getattr(policy, "tokenizer", None), "state", None) or {})
    info: dict[str, Any] = {"tokenizer": state.get("kind"), "max_tokens": state.get("max_length")}
    if state.get("kind") == "word":
        # A word-level policy maps every unknown word to [UNK]: tell the client which words it knows.
        from tokenizers import Tokenizer

        vocab = Tokenizer.from_str(state["json"]).get_vocab()
        info["vocabulary"] = sorted(w for w in vocab if not w.startswith("["))
    return info


def pins_noise(policy: Any) -> bool:
    """Whether a client can pin the policy's sampling noise (``SEED_KEY``): a VLAModule can."""
    return callable(getattr(policy, "noise_generator", None)) and callable(getattr(policy, "draw_noise", None))


def build_metadata(policy: Any, spec: ObsSpec, *, instructions: Sequence[str] | None = None,
                   max_queue: int, merge_requests: bool, name: str | None = None) -> dict:
    """The frame a client gets on connect (plain msgpack types only)."""
    hp = dict(getattr(policy, "hparams", None) or {})
    act = hp.get("action_stats") or {}
    meta = {
        "server": "uvt", "protocol_version": PROTOCOL_VERSION,
        "policy": {"name": name, "backbone": (hp.get("backbone") or {}).get("name"),
                   "head": (hp.get("head") or {}).get("name"), "target": (hp.get("target") or {}).get("name"),
                   "seed": hp.get("seed")},
        "action_dim": int(policy.action_dim), "action_chunk": int(policy.chunk),
        "action_units": "robot (denormalised with the training statistics)",
        "action_range": {"q01": list(act["q01"]), "q99": list(act["q99"])} if act else None,
        "state_dim": spec.state_dim,
        "image_size": list(spec.image_hw), "image_format": "uint8 HWC RGB at any size, resized with pad on the server",
        "cameras": list(spec.cameras),
        "keys": spec.keys,
        "instruction": {"key": spec.prompt_key, "default": spec.default_prompt,
                        "examples": list(instructions or []), **_tokenizer_info(policy)},
        "batched_requests": True, "max_batch": spec.max_batch,
        "reset_request": {RESET_KEY: True},
        # SEED_KEY in a request or a reset pins a sampling policy's noise (None: this policy cannot)
        "seed_key": SEED_KEY if pins_noise(policy) else None,
        "max_queue": int(max_queue), "merge_requests": bool(merge_requests),
    }
    return meta


def check_limits(max_queue: int, max_batch: int, max_message_mb: float) -> None:
    for name, v in (("max_queue", max_queue), ("max_batch", max_batch), ("max_message_mb", max_message_mb)):
        if not float(v) > 0 or (name != "max_message_mb" and int(v) != v):
            raise ValueError(f"{name} must be a positive {'number' if name == 'max_message_mb' else 'integer'}, "
                             f"got {v!r}")


class PolicyServer:
    """Serve ``policy`` (a ``VLAModule``, or anything with ``predict_action``, ``chunk``,
    ``action_dim``, ``proprio_dim``, ``num_views``, ``image_hw``) over openpi's websocket protocol.

    keys: ``{"images": [one request key per camera], "state": key, "prompt": key}`` (default:
    openpi's LIBERO example). max_queue: requests waiting for the worker (beyond the running call)
    before new ones are refused. max_batch: observations per batched request, and per
    predict_action call when merge_requests stacks queued requests of different clients into one
    call (more throughput; a sampling policy's noise is then shared by the merged requests).
    """

    def __init__(self, policy: Any, *, host: str = "127.0.0.1", port: int = 8000,
                 cameras: Sequence[str] = DEFAULT_CAMERAS, keys: Mapping | None = None,
                 default_prompt: str | None = None, instructions: Sequence[str] | None = None,
                 max_queue: int = 8, max_batch: int = 32, merge_requests: bool = False,
                 max_message_mb: float = 32.0, name: str | None = None):
        if not isinstance(policy, ServedPolicy):
            missing = [a for a in SERVED_ATTRIBUTES if not hasattr(policy, a)]
            raise TypeError(f"{type(policy).__name__} has no {missing} of uvt.core.protocols.ServedPolicy: serve a "
                            f"uvt VLAModule (uvt.policy.load_policy) or an object with the same attributes")
        check_limits(max_queue, max_batch, max_message_mb)
        self.policy = policy
        self.host, self.port = str(host), int(port)
        self.spec = ObsSpec.build(num_views=policy.num_views, image_hw=policy.image_hw,
                                  state_dim=policy.proprio_dim, cameras=cameras, keys=keys,
                                  default_prompt=default_prompt, max_batch=max_batch)
        self.max_queue, self.merge = int(max_queue), bool(merge_requests)
        self.pins_noise = pins_noise(policy)
        self.max_size = int(float(max_message_mb) * 2 ** 20)
        self.metadata = build_metadata(policy, self.spec, instructions=instructions, max_queue=self.max_queue,
                                       merge_requests=self.merge, name=name)
        self._meta_frame = pack(self.metadata)
        self.counters = Counters()
        self._queue: queue.Queue = queue.Queue(maxsize=self.max_queue)
        self._shared = _Conn("merged")   # noise stream of merged calls
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._halt = threading.Event()
        self._error: BaseException | None = None

    # -- inference worker (one thread) -------------------------------------------------------------
    def _work(self) -> None:
        import torch

        carry = None
        while not self._halt.is_set():
            if carry is not None:
                item, carry = carry, None
            else:
                try:
                    item = self._queue.get(timeout=0.2)
                except queue.Empty:
                    continue
            items, n = [item], len(item.req.proprio)
            while self.merge and n < self.spec.max_batch:
                try:
                    nxt = self._queue.get_nowait()
                except queue.Empty:
                    break
                if n + len(nxt.req.proprio) > self.spec.max_batch:
                    carry = nxt   # first in the next call, so arrival order is kept
                    break
                items.append(nxt)
                n += len(nxt.req.proprio)
            items = [it for it in items if not it.future.done()]   # clients that left: skip their work
            # Pinned requests (a request seed, or a connection reset with one) get their own noise, drawn per
            # request; the others are one call as always, so unpinned clients see no change.
            pinned = [it for it in items if it.req.seed is not None or it.conn.pinned]
            for group in (pinned, [it for it in items if not (it.req.seed is not None or it.conn.pinned)]):
                if group:
                    self._infer(group, torch, pinned=group is pinned)

    def _noise(self, items: list[_Item], torch):
        """The initial noise of a call of pinned requests: each request's own rows, drawn from a generator
        of its seed or from its connection's pinned stream (None for a deterministic policy)."""
        parts = []
        for it in items:
            if it.req.seed is not None:
                gen = self.policy.noise_generator(it.req.seed)
            else:
                if it.conn.generator is None:
                    it.conn.generator = self.policy.noise_generator(it.conn.seed)
                gen = it.conn.generator
            parts.append(self.policy.draw_noise(len(it.req.proprio), gen))
        return None if parts[0] is None else torch.cat(parts)

    def _infer(self, items: list[_Item], torch, pinned: bool = False) -> None:
        n = sum(len(it.req.proprio) for it in items)
        t0 = time.monotonic()
        owner = items[0].conn if len({id(it.conn) for it in items}) == 1 else self._shared
        try:
            batch = {"images": np.concatenate([it.req.images for it in items]),
                     "proprio": np.concatenate([it.req.proprio for it in items]),
                     "instruction": [s for it in items for s in it.req.instruction]}
            with torch.inference_mode():
                noise = self._noise(items, torch) if pinned else None
                if noise is not None:
                    out = self.policy.predict_action(batch, noise=noise)
                else:
                    self.policy._generator = owner.generator    # the connection's own noise stream (VLAModule)
                    out = self.policy.predict_action(batch)
                    owner.generator = getattr(self.policy, "_generator", None)
            out = np.asarray(out, dtype=np.float32)
            if out.shape != (n, self.policy.chunk, self.policy.action_dim):
                raise RuntimeError(f"predict_action returned {out.shape}, expected "
                                   f"({n}, {self.policy.chunk}, {self.policy.action_dim})")
            results, i = [], 0
            for it in items:
                b = len(it.req.proprio)
                results.append(("ok", out[i:i + b] if it.req.batched else out[i]))
                i += b
        except Exception:  # noqa: BLE001 - every failure goes back to its clients, with its traceback
            results = [("error", traceback.format_exc())] * len(items)   # logged per client by _fail
        t1 = time.monotonic()
        self.counters.calls += 1
        for it, res in zip(items, results):
            timing = {"queue_ms": (t0 - it.t_enqueue) * 1e3, "infer_ms": (t1 - t0) * 1e3, "batch": n}
            self._loop.call_soon_threadsafe(_resolve, it.future, (*res, timing))

    # -- connections -------------------------------------------------------------------------------
    async def _handler(self, ws) -> None:
        import websockets

        loop = asyncio.get_running_loop()
        peer = str(ws.remote_address)
        conn = _Conn(peer)
        self.counters.connections += 1
        log.info("connection from %s opened", peer)
        closed = asyncio.ensure_future(ws.wait_closed())
        fut = None
        try:
            await ws.send(self._meta_frame)
            prev_total_ms = None
            while True:
                frame = await ws.recv()
                t0 = time.monotonic()
                try:
                    req = await loop.run_in_executor(self._prep, self._prepare, frame)
                except RequestError as e:
                    self.counters.bad_requests += 1
                    log.warning("bad request from %s: %s", peer, e)
                    await ws.send(f"{BAD_REQUEST}: {e}")
                    continue
                except Exception:  # noqa: BLE001 - a bug of ours on this input: tell the client, keep serving others
                    await self._fail(ws, "reading the request failed", traceback.format_exc())
                    return
                if isinstance(req, _Reset):   # the next request draws from a fresh stream (of req.seed if given)
                    conn.generator, conn.seed = None, req.seed
                    await ws.send(pack({"reset": True}))
                    continue
                fut = loop.create_future()
                try:
                    self._queue.put_nowait(_Item(conn, req, fut, time.monotonic()))
                except queue.Full:
                    self.counters.refused_busy += 1
                    await ws.send(f"{BUSY}: {self.max_queue} requests are already waiting for the policy "
                                  f"(max_queue={self.max_queue}); this one was not run, send it again later")
                    continue
                await asyncio.wait({fut, closed}, return_when=asyncio.FIRST_COMPLETED)
                if not fut.done():   # the client left while its request waited or ran
                    fut.cancel()
                    self.counters.dropped += 1
                    return
                status, payload, timing = fut.result()
                if status == "error":
                    await self._fail(ws, "inference failed", payload)
                    return
                timing = {**timing, "prepare_ms": (time.monotonic() - t0) * 1e3 - timing["queue_ms"]
                          - timing["infer_ms"]}
                if prev_total_ms is not None:
                    timing["prev_total_ms"] = prev_total_ms
                self.counters.served += 1   # before the send: a client may read counters once it has the reply
                await ws.send(pack({"actions": payload, "server_timing": timing}))
                prev_total_ms = (time.monotonic() - t0) * 1e3
        except websockets.ConnectionClosed:
            if fut is not None and not fut.done():
                fut.cancel()
                self.counters.dropped += 1
        finally:
            closed.cancel()
            log.info("connection from %s closed", peer)

    async def _fail(self, ws, what: str, tb: str) -> None:
        """openpi's server-error path: the traceback as a text frame, then close (1011)."""
        self.counters.server_errors += 1
        log.error("%s (%s):\n%s", what, ws.remote_address, tb)
        await ws.send(f"{SERVER_ERROR}: {what}; the connection is closed.\n{tb}")
        await ws.close(SERVER_ERROR_CLOSE, f"{what}; traceback in the previous frame")

    def _prepare(self, frame) -> Prepared | _Reset:
        if isinstance(frame, str):
            raise RequestError("expected a binary msgpack frame, got a text frame")
        obs = unpack(frame)
        if isinstance(obs, dict) and SEED_KEY in obs and not self.pins_noise:
            raise RequestError(f"{SEED_KEY!r}: this server's {type(self.policy).__name__} cannot pin its noise "
                               f"(no noise_generator / draw_noise); send requests without it")
        if isinstance(obs, dict) and RESET_KEY in obs:
            return _Reset(request_seed(obs))
        return self.spec.prepare(obs)

    # -- running -----------------------------------------------------------------------------------
    async def serve(self) -> None:
        """Serve until ``stop()`` (or the task is cancelled)."""
        from websockets.asyncio.server import serve

        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        self._prep = concurrent.futures.ThreadPoolExecutor(max_workers=2, thread_name_prefix="uvt-serve-prep")
        worker = threading.Thread(target=self._work, name="uvt-serve-infer", daemon=True)
        worker.start()
        try:
            async with serve(self._handler, self.host, self.port, compression=None, max_size=self.max_size,
                             process_request=_health) as server:
                self.port = server.sockets[0].getsockname()[1]
                log.info("serving %s on ws://%s:%d (%s)", self.metadata["policy"]["name"], self.host, self.port,
                         "loopback only" if self.host in ("127.0.0.1", "localhost", "::1") else "EXPOSED")
                self._ready.set()
                await self._stop.wait()
        finally:
            # the loop keeps running until the worker is out, so its last results can still be posted
            self._halt.set()
            await asyncio.get_running_loop().run_in_executor(None, worker.join, 30)
            self._prep.shutdown(wait=False)

    def serve_forever(self) -> None:
        """Serve in this (main) thread until Ctrl-C or SIGTERM, then close the connections cleanly."""
        async def main():
            loop = asyncio.get_running_loop()
            task = asyncio.ensure_future(self.serve())
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, lambda: self._stop.set() if self._stop else task.cancel())
            await task

        asyncio.run(main())
        log.info("stopped")

    def start(self, timeout_s: float = 30.0) -> PolicyServer:
        """Serve from a background thread (tests, benchmarks); returns once the port is bound."""
        def target():
            try:
                asyncio.run(self.serve())
            except BaseException as e:  # noqa: BLE001 - surfaced by start()
                self._error = e
                self._ready.set()

        self._thread = threading.Thread(target=target, name="uvt-serve-loop", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s) or self._error is not None:
            raise RuntimeError(f"server did not start on {self.host}:{self.port}") from self._error
        return self

    def stop(self, timeout_s: float = 30.0) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(timeout_s)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def _resolve(fut: asyncio.Future, value) -> None:
    if not fut.done():
        fut.set_result(value)


def _health(connection, request):
    if request.path == "/healthz":
        return connection.respond(http.HTTPStatus.OK, "OK\n")
    return None


def serve_checkpoint(ckpt_path: str | Path, *, device: str = "auto", **kwargs) -> PolicyServer:
    """A server for a uvt checkpoint (``uvt.policy.load_policy``), on ``device`` (auto: cuda if any)."""
    ckpt_path = Path(ckpt_path)
    if not ckpt_path.is_file():
        raise FileNotFoundError(f"checkpoint {ckpt_path} not found")
    # config errors before the slow load
    check_keys(kwargs.get("cameras", DEFAULT_CAMERAS), kwargs.get("keys"))
    check_limits(kwargs.get("max_queue", 8), kwargs.get("max_batch", 32), kwargs.get("max_message_mb", 32.0))
    import torch

    from uvt.policy.build import load_policy

    dev = ("cuda" if torch.cuda.is_available() else "cpu") if device == "auto" else device
    policy = load_policy(ckpt_path).to(dev).eval()
    kwargs.setdefault("name", ckpt_path.name)
    return PolicyServer(policy, **kwargs)
