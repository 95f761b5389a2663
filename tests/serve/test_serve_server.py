"""uvt.serve.server through openpi's real client (openpi-client from PyPI) and raw websockets on
127.0.0.1: metadata, actions equal to in-process predict_action, bad input answered while the server
keeps serving, dropped clients, the queue bound, concurrent clients, and a responsive event loop."""

from __future__ import annotations

import socket
import threading
import time
import urllib.request

import numpy as np
import pytest
from openpi_client import image_tools
from openpi_client.websocket_client_policy import WebsocketClientPolicy
from serve_helpers import ACTION_STATS, IMG, INSTR, D, K, P, as_policy_obs, openpi_obs, tiny_policy
from websockets.sync.client import connect

from uvt.serve import PolicyServer, RemotePolicy, RemotePolicyError
from uvt.serve.protocol import RESET_KEY, SEED_KEY, pack, unpack


class Slow:
    """A policy that takes ``delay_s`` per call: the time window the load tests need."""

    def __init__(self, policy, delay_s: float):
        self.policy, self.delay_s, self.calls = policy, delay_s, []

    def __getattr__(self, name):
        return getattr(self.policy, name)

    def predict_action(self, obs):
        self.calls.append(len(obs["proprio"]))
        time.sleep(self.delay_s)
        return self.policy.predict_action(obs)


def expected(policy, obs: dict) -> np.ndarray:
    policy.reset()
    return policy.predict_action(as_policy_obs(obs))[0]


@pytest.fixture(scope="module")
def server(policy):
    with PolicyServer(policy, port=0, instructions=INSTR, name="tiny") as s:
        yield s


def test_openpi_client_gets_metadata_and_actions_in_robot_units(server, policy):
    client = WebsocketClientPolicy(host="127.0.0.1", port=server.port)
    meta = client.get_server_metadata()
    assert (meta["action_dim"], meta["action_chunk"], meta["state_dim"]) == (D, K, P)
    assert meta["image_size"] == [IMG, IMG] and meta["cameras"] == ["agentview", "robot0_eye_in_hand"]
    assert meta["keys"] == {"images": {"agentview": "observation/image",
                                       "robot0_eye_in_hand": "observation/wrist_image"},
                            "state": "observation/state", "prompt": "prompt"}
    assert meta["instruction"]["key"] == "prompt" and meta["instruction"]["examples"] == INSTR
    assert {"lift", "red", "cube"} <= set(meta["instruction"]["vocabulary"])
    assert meta["action_range"] == {"q01": pytest.approx(ACTION_STATS["q01"]),
                                    "q99": pytest.approx(ACTION_STATS["q99"])}

    rng = np.random.default_rng(1)
    for hw in [(224, 224), (480, 640), (IMG, IMG)]:        # any size: resized with pad on the server
        obs = openpi_obs(rng, hw=hw)
        out = client.infer(obs)
        a = out["actions"]
        assert a.shape == (K, D) and a.dtype == np.float32
        small = {**obs, **{k: image_tools.resize_with_pad(obs[k], IMG, IMG)
                           for k in ("observation/image", "observation/wrist_image")}}
        np.testing.assert_allclose(a, expected(policy, small), rtol=0, atol=1e-6)
        assert out["server_timing"]["infer_ms"] > 0
    # robot units: inside the training range, and not the normalised [-1, 1] values
    assert np.all(a >= np.array(ACTION_STATS["q01"]) - 1e-5) and np.all(a <= np.array(ACTION_STATS["q99"]) + 1e-5)


BAD = {
    "missing key": (lambda o: o.pop("observation/state"), "missing key 'observation/state'"),
    "float image": (lambda o: o.update({"observation/image": o["observation/image"] / 255.0}), "must be uint8"),
    "chw image": (lambda o: o.update({"observation/wrist_image": np.zeros((3, 64, 64), np.uint8)}),
                  "got shape (3, 64, 64)"),
    "state dim": (lambda o: o.update({"observation/state": np.zeros(P + 1)}), "got (10,)"),
    "negative seed": (lambda o: o.update({SEED_KEY: -1}), "'uvt/seed' must be an int in [0, 2**63), got -1"),
    "bool seed": (lambda o: o.update({SEED_KEY: True}), "'uvt/seed' must be an int"),
    "string seed": (lambda o: o.update({SEED_KEY: "7"}), "'uvt/seed' must be an int"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_answered_and_the_connection_and_server_keep_serving(server, policy, case):
    change, match = BAD[case]
    rng = np.random.default_rng(2)
    client, other = WebsocketClientPolicy("127.0.0.1", server.port), WebsocketClientPolicy("127.0.0.1", server.port)
    bad = openpi_obs(rng)
    change(bad)
    with pytest.raises(RuntimeError, match="bad_request") as e:
        client.infer(bad)
    assert match in str(e.value)
    good = openpi_obs(rng)
    np.testing.assert_allclose(client.infer(good)["actions"], expected(policy, good), atol=1e-6)   # same connection
    np.testing.assert_allclose(other.infer(good)["actions"], expected(policy, good), atol=1e-6)


def test_non_msgpack_and_text_frames_are_answered(server, policy):
    good = openpi_obs(np.random.default_rng(3))
    with connect(server.url, max_size=None) as ws:
        unpack(ws.recv())                                   # metadata
        for frame in (b"\xc1\x00 not msgpack", "a text frame", pack([1, 2, 3])):
            ws.send(frame)
            reply = ws.recv(timeout=10)
            assert isinstance(reply, str) and reply.startswith("bad_request:")
        ws.send(pack(good))
        np.testing.assert_allclose(unpack(ws.recv(timeout=10))["actions"], expected(policy, good), atol=1e-6)


def test_client_dropping_mid_request_does_not_take_the_server_down(policy):
    slow = Slow(policy, 0.5)
    with PolicyServer(slow, port=0) as s:
        obs = openpi_obs(np.random.default_rng(4))
        for _ in range(2):                                  # one dropped while running, one while queued
            ws = connect(s.url, max_size=None)
            ws.recv()
            ws.send(pack(obs))
            ws.send(pack(obs))
            time.sleep(0.1)
            ws.socket.shutdown(socket.SHUT_RDWR)            # abrupt: no closing handshake
            ws.socket.close()
        time.sleep(1.5)
        client = WebsocketClientPolicy("127.0.0.1", s.port)
        np.testing.assert_allclose(client.infer(obs)["actions"], expected(policy, obs), atol=1e-6)
        assert s.counters.dropped == 2 and s.counters.served == 1


def test_queue_bound_refuses_clearly_and_served_replies_are_right(policy):
    slow = Slow(policy, 0.6)
    n = 5
    with PolicyServer(slow, port=0, max_queue=1) as s:
        rng = np.random.default_rng(5)
        obs = [openpi_obs(rng, prompt=INSTR[i % 3]) for i in range(n)]
        socks = [connect(s.url, max_size=None) for _ in range(n)]
        for ws in socks:
            ws.recv()
        for ws, o in zip(socks, obs):                       # all arrive within one inference call
            ws.send(pack(o))
        replies = [ws.recv(timeout=30) for ws in socks]
        busy = [r for r in replies if isinstance(r, str)]
        served = [(r, o) for r, o in zip(replies, obs) if not isinstance(r, str)]
        assert len(busy) >= n - 2 and len(served) >= 1     # 1 running + max_queue=1 waiting; the rest refused
        assert all(r.startswith("busy:") and "max_queue=1" in r for r in busy)
        for r, o in served:
            np.testing.assert_allclose(unpack(r)["actions"], expected(policy, o), atol=1e-6)
        assert s.counters.refused_busy == len(busy)
        # a refused client is still connected and is served once the queue has room
        i = next(i for i, r in enumerate(replies) if isinstance(r, str))
        socks[i].send(pack(obs[i]))
        np.testing.assert_allclose(unpack(socks[i].recv(timeout=30))["actions"], expected(policy, obs[i]), atol=1e-6)
        for ws in socks:
            ws.close()


def test_concurrent_clients_get_their_own_answers(server, policy):
    rng = np.random.default_rng(6)
    clients, per = 4, 6
    obs = [[openpi_obs(rng, prompt=INSTR[c % 3]) for _ in range(per)] for c in range(clients)]
    want = [[expected(policy, o) for o in row] for row in obs]
    # a mix-up would be visible: different observations give different actions
    assert min(np.abs(want[0][0] - w).max() for row in want for w in row[1:]) > 1e-4
    got = [[None] * per for _ in range(clients)]
    errors = []

    def drive(c):
        try:
            cl = WebsocketClientPolicy("127.0.0.1", server.port)
            for i, o in enumerate(obs[c]):
                got[c][i] = cl.infer(o)["actions"]
        except Exception as e:  # noqa: BLE001 - surfaced below
            errors.append(e)

    threads = [threading.Thread(target=drive, args=(c,)) for c in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors, errors
    for c in range(clients):
        for i in range(per):
            np.testing.assert_allclose(got[c][i], want[c][i], atol=1e-6)


def test_event_loop_answers_while_a_slow_inference_runs(policy):
    with PolicyServer(Slow(policy, 1.5), port=0) as s:
        busy = connect(s.url, max_size=None)
        busy.recv()
        busy.send(pack(openpi_obs(np.random.default_rng(7))))
        time.sleep(0.2)                                     # the worker is now inside predict_action
        t = time.monotonic()
        with connect(s.url, max_size=None) as ws:
            meta = unpack(ws.recv(timeout=5))
        assert urllib.request.urlopen(f"http://127.0.0.1:{s.port}/healthz", timeout=5).status == 200
        assert time.monotonic() - t < 0.5 and meta["action_chunk"] == K
        assert not isinstance(busy.recv(timeout=10), str)
        busy.close()


def test_merged_requests_give_the_same_actions_in_fewer_calls(policy):
    slow = Slow(policy, 0.4)
    with PolicyServer(slow, port=0, merge_requests=True, max_batch=8) as s:
        rng = np.random.default_rng(8)
        obs = [openpi_obs(rng, prompt=INSTR[i % 3]) for i in range(4)]
        socks = [connect(s.url, max_size=None) for _ in obs]
        for ws in socks:
            ws.recv()
        for ws, o in zip(socks, obs):
            ws.send(pack(o))
        replies = [unpack(ws.recv(timeout=30)) for ws in socks]
        for r, o in zip(replies, obs):
            np.testing.assert_allclose(r["actions"], expected(policy, o), atol=1e-5)
        assert len(slow.calls) < len(obs) and sum(slow.calls) == len(obs)   # the queued ones ran together
        for ws in socks:
            ws.close()


def test_remote_policy_batches_and_matches_in_process(server, policy):
    rng = np.random.default_rng(9)
    batch = {"images": rng.integers(0, 256, (3, 2, 3, IMG, IMG), dtype=np.uint8),
             "proprio": rng.uniform(-1, 2, (3, P)).astype(np.float32), "instruction": INSTR}
    with RemotePolicy("127.0.0.1", server.port) as remote:
        assert (remote.image_hw, remote.num_views, remote.chunk, remote.action_dim) == ((IMG, IMG), 2, K, D)
        remote.reset()
        a = remote.predict_action(batch)
        policy.reset()
        assert a.shape == (3, K, D)
        np.testing.assert_array_equal(a, policy.predict_action(batch))
        with pytest.raises(RemotePolicyError, match="bad_request.*observation/state") as e:
            remote.predict_action({**batch, "proprio": batch["proprio"][:, :5]})
        assert e.value.kind == "bad_request"


def test_flow_policy_each_connection_has_its_own_noise_stream():
    flow = tiny_policy("flow_matching", seed=1)
    rng = np.random.default_rng(10)
    batch = {"images": rng.integers(0, 256, (2, 2, 3, IMG, IMG), dtype=np.uint8),
             "proprio": rng.uniform(-1, 2, (2, P)).astype(np.float32), "instruction": INSTR[:2]}
    flow.reset()
    local = [flow.predict_action(batch) for _ in range(3)]
    assert not np.allclose(local[0], local[1])             # a sampling policy: fresh noise each call
    with PolicyServer(flow, port=0) as s, RemotePolicy("127.0.0.1", s.port) as a, \
            RemotePolicy("127.0.0.1", s.port) as b:
        a.reset()
        b.reset()
        got_a, got_b = [], []
        for _ in range(3):                                  # interleaved: each stream is still its own
            got_a.append(a.predict_action(batch))
            got_b.append(b.predict_action(batch))
        a.reset()
        again = a.predict_action(batch)
    for x, y, z in zip(local, got_a, got_b):
        np.testing.assert_allclose(y, x, atol=1e-6)
        np.testing.assert_allclose(z, x, atol=1e-6)
    np.testing.assert_allclose(again, local[0], atol=1e-6)


class SlowFlow(Slow):
    """Slow, for a policy whose noise the server pins (predict_action takes noise=)."""

    def predict_action(self, obs, **kw):
        self.calls.append(len(obs["proprio"]))
        time.sleep(self.delay_s)
        return self.policy.predict_action(obs, **kw)


def pinned(policy, obs: dict, seed: int, draws: int = 1) -> np.ndarray:
    """In-process actions for ``obs`` whose noise is draw ``draws`` of a stream seeded with ``seed``."""
    gen = policy.noise_generator(seed)
    for _ in range(draws):
        noise = policy.draw_noise(1, gen)
    return policy.predict_action(as_policy_obs(obs), noise=noise)[0]


def test_a_request_seed_gives_the_same_flow_actions_in_every_serving():
    flow = tiny_policy("flow_matching", seed=1)
    rng = np.random.default_rng(11)
    obs = openpi_obs(rng)
    got = []
    for _ in range(2):                                      # two servings of the policy, one request each
        with PolicyServer(flow, port=0) as s:
            client = WebsocketClientPolicy("127.0.0.1", s.port)
            assert client.get_server_metadata()["seed_key"] == SEED_KEY
            client.infer(obs)                               # an unpinned request first: it changes nothing
            got.append([client.infer({**obs, SEED_KEY: 7})["actions"], client.infer({**obs, SEED_KEY: 8})["actions"]])
    np.testing.assert_array_equal(got[0][0], got[1][0])
    np.testing.assert_array_equal(got[0][1], got[1][1])
    assert not np.allclose(got[0][0], got[0][1])            # another seed, another sample
    np.testing.assert_allclose(got[0][0], pinned(flow, obs, 7), atol=1e-6)
    # a seed pins what the policy samples right after a reset: the same as an in-process policy of that seed
    flow.reset()
    np.testing.assert_allclose(pinned(flow, obs, 1), flow.predict_action(as_policy_obs(obs))[0], atol=0)


def test_pinned_flow_actions_are_each_clients_own_under_merge_requests():
    flow = tiny_policy("flow_matching", seed=1)
    slow = SlowFlow(flow, 0.4)
    rng = np.random.default_rng(12)
    obs = [openpi_obs(rng, prompt=INSTR[i % 3]) for i in range(4)]
    with PolicyServer(slow, port=0, merge_requests=True, max_batch=8) as s:
        socks = [connect(s.url, max_size=None) for _ in obs]
        for ws in socks:
            ws.recv()
        for ws, seed in zip(socks[2:], (21, 22)):            # two connections pinned by a seeded reset
            ws.send(pack({RESET_KEY: True, SEED_KEY: seed}))
            assert unpack(ws.recv(timeout=30)) == {"reset": True}
        want = []
        for rnd in range(2):
            for j, (ws, o) in enumerate(zip(socks, obs)):
                ws.send(pack({**o, SEED_KEY: 10 + j} if j < 2 else o))   # two with a request seed
            replies = [unpack(ws.recv(timeout=30))["actions"] for ws in socks]
            want = [pinned(flow, obs[0], 10), pinned(flow, obs[1], 11),
                    pinned(flow, obs[2], 21, draws=rnd + 1), pinned(flow, obs[3], 22, draws=rnd + 1)]
            for r, w in zip(replies, want):
                np.testing.assert_allclose(r, w, atol=1e-5)
        assert len(slow.calls) < 2 * len(obs) and sum(slow.calls) == 2 * len(obs)   # they were merged
        for ws in socks:
            ws.close()


def test_a_seed_for_a_policy_that_cannot_pin_noise_is_refused(policy):
    class Plain:                                           # a ServedPolicy without noise_generator / draw_noise
        chunk, action_dim, proprio_dim, num_views, image_hw = K, D, P, 2, (IMG, IMG)

        def reset(self):
            pass

        def predict_action(self, obs):
            return policy.predict_action(obs)

    with PolicyServer(Plain(), port=0) as s:
        client = WebsocketClientPolicy("127.0.0.1", s.port)
        assert client.get_server_metadata()["seed_key"] is None
        obs = openpi_obs(np.random.default_rng(13))
        with pytest.raises(RuntimeError, match="bad_request: 'uvt/seed': this server's Plain cannot pin its noise"):
            client.infer({**obs, SEED_KEY: 1})
        np.testing.assert_allclose(client.infer(obs)["actions"], expected(policy, obs), atol=1e-6)


def test_bench_serve_check_finds_no_wrong_replies_for_a_flow_policy():
    import importlib.util

    from helpers import ROOT

    spec = importlib.util.spec_from_file_location("bench_serve", ROOT / "benchmarks" / "bench_serve.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    flow = tiny_policy("flow_matching", seed=1)
    rng = np.random.default_rng(14)
    obs = [bench.observations(rng, 3, 48, P) for _ in range(2)]      # 48 px: the server resizes
    want = [[bench.expected(flow, o, IMG, bench.seed_of(c, i)) for i, o in enumerate(row)] for c, row in enumerate(obs)]
    for merge in (False, True):
        with PolicyServer(flow, port=0, merge_requests=merge) as s:
            r = bench.load(s.port, 2, 1.5, obs, want, 1e-4 if merge else 1e-5)
        assert r["served"] > 0 and r["errors"] == 0, r
        assert r["wrong_replies"] == 0, r


def test_remote_policy_retries_when_the_server_is_busy(policy):
    slow = Slow(policy, 0.3)
    rng = np.random.default_rng(11)
    batch = {"images": rng.integers(0, 256, (1, 2, 3, IMG, IMG), dtype=np.uint8),
             "proprio": rng.uniform(-1, 2, (1, P)).astype(np.float32), "instruction": INSTR[:1]}
    policy.reset()
    want = policy.predict_action(batch)
    with PolicyServer(slow, port=0, max_queue=1) as s:
        remotes = [RemotePolicy("127.0.0.1", s.port, busy_wait_s=30) for _ in range(4)]
        got, errors = [None] * 4, []

        def drive(i):
            try:
                got[i] = remotes[i].predict_action(batch)
            except Exception as e:  # noqa: BLE001 - surfaced below
                errors.append(e)

        threads = [threading.Thread(target=drive, args=(i,)) for i in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
        assert not errors, errors
        assert s.counters.refused_busy >= 1 and s.counters.served == 4   # refused at first, then served
        for g in got:
            np.testing.assert_allclose(g, want, atol=1e-6)
        for x in remotes:
            x.close()
    blocked = Slow(policy, 2.0)
    with PolicyServer(blocked, port=0, max_queue=1) as s:
        r = RemotePolicy("127.0.0.1", s.port, busy_wait_s=0)          # no retry budget: the error surfaces
        blockers = [connect(s.url, max_size=None) for _ in range(2)]    # one running, one filling the queue
        for ws, ready in zip(blockers, (lambda: blocked.calls, s._queue.full)):
            ws.recv()
            ws.send(pack(openpi_obs(rng)))
            deadline = time.monotonic() + 30   # the first runs before the second is sent (a loaded machine is slow)
            while not ready() and time.monotonic() < deadline:
                time.sleep(0.02)
        with pytest.raises(RemotePolicyError, match="busy") as e:
            r.predict_action(batch)
        assert e.value.kind == "busy"
        for ws in blockers + [r]:
            ws.close()


def test_inference_failure_reaches_that_client_and_the_server_goes_on(policy):
    class Flaky(Slow):
        fail = True

        def predict_action(self, obs):
            if self.fail:
                raise RuntimeError("CUDA out of memory (simulated)")
            return self.policy.predict_action(obs)

    flaky = Flaky(policy, 0.0)
    obs = openpi_obs(np.random.default_rng(12))
    with PolicyServer(flaky, port=0) as s:
        client = WebsocketClientPolicy("127.0.0.1", s.port)
        with pytest.raises(RuntimeError, match="server_error") as e:
            client.infer(obs)
        assert "CUDA out of memory (simulated)" in str(e.value)     # the traceback came with it
        with pytest.raises(Exception, match="1011"):                # and that connection was closed
            client.infer(obs)
        flaky.fail = False
        np.testing.assert_allclose(WebsocketClientPolicy("127.0.0.1", s.port).infer(obs)["actions"],
                                   expected(policy, obs), atol=1e-6)


def test_bad_server_settings_fail_at_start_up(policy, tmp_path):
    from uvt.serve import serve_checkpoint

    with pytest.raises(ValueError, match="max_queue must be a positive integer, got 0"):
        PolicyServer(policy, max_queue=0)
    with pytest.raises(TypeError, match=r"object has no \['reset', 'predict_action', 'image_hw'.*'proprio_dim'\] "
                                        r"of uvt.core.protocols.ServedPolicy"):
        PolicyServer(object())
    with pytest.raises(FileNotFoundError, match="not found"):
        serve_checkpoint(tmp_path / "missing.ckpt")
