"""The served policy in the evaluator: RemotePolicy through the same runner gives the same actions
and episodes as the in-process policy, and the command-line server works with openpi's client."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from openpi_client.websocket_client_policy import WebsocketClientPolicy
from serve_helpers import IMG, ROOT, as_policy_obs, openpi_obs

from uvt.serve import PolicyServer, RemotePolicy


class Recorder:
    """Forwards to a policy and keeps every (observation batch, actions) pair."""

    def __init__(self, policy):
        self.policy, self.calls, self.resets = policy, [], 0

    def __getattr__(self, name):
        return getattr(self.policy, name)

    def reset(self):
        self.resets += 1
        self.policy.reset()

    def predict_action(self, obs):
        a = self.policy.predict_action(obs)
        self.calls.append(({k: np.array(v, copy=True) for k, v in obs.items()}, np.array(a, copy=True)))
        return a


def test_remote_and_in_process_evaluations_give_the_same_actions(policy):
    from uvt.eval.runner import run
    from uvt.sim.vector_env import EnvSpec, VectorEnv

    venv = VectorEnv(0, EnvSpec(image_size=IMG))        # in-process env, built once for both runs
    kw = {"seed": 1000, "workers": venv, "max_steps": 8, "execute_steps": 2, "image_size": None, "progress": False}
    try:
        local = Recorder(policy)
        res_local = run(local, "Lift", 2, **kw)
        with PolicyServer(policy, port=0) as s, RemotePolicy("127.0.0.1", s.port) as remote_policy:
            remote = Recorder(remote_policy)
            res_remote = run(remote, "Lift", 2, **kw)
    finally:
        venv.close()
    assert len(local.calls) == len(remote.calls) == 2 * 4 and local.resets == remote.resets == 2
    for (o1, a1), (o2, a2) in zip(local.calls, remote.calls):
        assert np.array_equal(o1["images"], o2["images"]) and np.array_equal(o1["proprio"], o2["proprio"])
        assert list(o1["instruction"]) == list(o2["instruction"])
        np.testing.assert_allclose(a2, a1, rtol=0, atol=1e-6)
    strip = [(e.task, e.index, e.seed, e.success, e.steps, e.reason) for e in res_local.episodes]
    assert strip == [(e.task, e.index, e.seed, e.success, e.steps, e.reason) for e in res_remote.episodes]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_cli(ckpt, port, *extra):
    """The server's output goes to a file next to its checkpoint: an unread pipe would fill up and
    block the server mid-request (the client then waits forever)."""
    cmd = [sys.executable, "-m", "uvt.serve", f"ckpt_path={ckpt}", f"port={port}", "num_threads=1", *extra]
    log = Path(ckpt).with_name(f"server_{port}.log")
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, text=True)
    proc.log = log
    return proc


def wait_for(proc, port, timeout_s=120) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"server exited {proc.returncode}:\n{proc.log.read_text()[-3000:]}")
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            time.sleep(0.2)
    raise AssertionError("server did not open its port")


def test_command_line_server_with_openpis_client(ckpt, policy):
    port = free_port()
    proc = start_cli(ckpt, port, "keys.state=state", "keys.prompt=task", "default_prompt=lift the red cube")
    try:
        wait_for(proc, port)
        client = WebsocketClientPolicy("127.0.0.1", port)
        meta = client.get_server_metadata()
        assert meta["keys"]["state"] == "state" and meta["instruction"]["default"] == "lift the red cube"
        obs = openpi_obs(np.random.default_rng(0))
        want = policy.predict_action(as_policy_obs(obs))[0]
        sent = {k: obs[k] for k in ("observation/image", "observation/wrist_image")}
        sent["state"] = obs["observation/state"]            # and no prompt: the default one
        np.testing.assert_allclose(client.infer(sent)["actions"], want, atol=1e-6)
    finally:
        proc.terminate()
        proc.wait(30)
    # a key map that does not fit the policy fails at start-up, naming the fix
    bad = subprocess.run([sys.executable, "-m", "uvt.serve", f"ckpt_path={ckpt}", "keys.images=[image]"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert bad.returncode != 0 and "keys.images has 1 keys ['image'] for 2 cameras" in bad.stderr


@pytest.mark.slow
def test_eval_command_through_a_server(ckpt, tmp_path):
    """python eval.py policy=remote against python -m uvt.serve: the results of the in-process command."""
    port = free_port()
    proc = start_cli(ckpt, port)
    try:
        wait_for(proc, port)
        outs = {}
        for name, args in (("remote", ["policy=remote", f"port={port}"]), ("local", [f"ckpt_path={ckpt}"])):
            out = tmp_path / name
            cmd = [sys.executable, str(ROOT / "eval.py"), *args, "eval=smoke", f"output_dir={out}",
                   "eval.max_steps=8", "eval.workers=0", "eval.progress=false", "eval.video=false"]
            p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600, check=False)
            assert p.returncode == 0, p.stderr[-3000:]
            outs[name] = (out / "results_episodes.csv").read_text()
        assert (tmp_path / "remote" / "server_metadata.json").is_file()
    finally:
        proc.terminate()
        proc.wait(30)

    def drop_wall(csv):   # wall time differs run to run; everything else must match
        rows = [r.split(",") for r in csv.strip().splitlines()]
        col = rows[0].index("wall_s")
        return [r[:col] + r[col + 1:] for r in rows]

    assert drop_wall(outs["remote"]) == drop_wall(outs["local"])
