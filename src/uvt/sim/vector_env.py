"""Parallel robosuite workers: one subprocess per slot, each owning the envs it needs.

The parent sends requests over a pipe and never touches MuJoCo; a worker builds its envs with
``uvt.sim.env.make_env`` exactly as collection does (same image size, cameras, controller and
construction seed), one per task, lazily, and keeps them. Requests:

* ``("prepare", task)``: build the task's env now (so start-up is not charged to the first episode);
* ``("reset", EpisodeRequest)``: start an episode; replies with the first observation;
* ``("step", actions (n, d))``: execute up to ``n`` actions (fewer if the episode ends); replies with
  the last observation, or with the result once the episode is over;
* ``("episode", EpisodeRequest)``: run a whole episode with a policy built inside the worker (a
  scripted expert needs the live env), replies with the result.

A worker that dies (killed, segfault) or raises is reported as a ``crash``; one that does not answer
before its deadline is killed and reported as a ``timeout``; either way the slot is restarted with a
fresh process and the caller goes on. ``num_workers=0`` runs one slot in-process (no pickling, no
crash isolation) for debugging.
"""

from __future__ import annotations

import multiprocessing as mp
import multiprocessing.connection as mpc
import os
import time
import traceback
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from uvt.core.protocols import require_policy
from uvt.sim.env import DEFAULT_CAMERAS
from uvt.sim.episode import Episode, drive
from uvt.sim.runner import expert_rng


class Reply(NamedTuple):
    status: str        # ok | error | crash | timeout
    payload: Any       # the worker's answer (ok), its traceback (error) or a message (crash, timeout)
    elapsed_s: float   # time from sending the request to receiving the reply


@dataclass(frozen=True)
class EnvSpec:
    """How every worker builds its envs (``make_env`` arguments other than the task)."""

    image_size: int = 64
    cameras: tuple[str, ...] = DEFAULT_CAMERAS
    controller: str = "OSC_POSE"
    env_seed: int = 0          # construction seed: collection uses data.seed, so the models match
    fast_render: bool = True
    render_mode: str = "standard"   # standard | lite (LIBERO's decimated meshes, uvt.sim.env.RENDER_MODES)
    # Envs a worker keeps built, least recently used closed first. Trials arrive task by task, so two cover
    # a task change; keeping every task's env got LIBERO workers OOM-killed (benchmarks/bench_worker_memory.py).
    max_envs: int = 2

    def __post_init__(self):
        if int(self.max_envs) < 1:
            raise ValueError(f"EnvSpec.max_envs must be >= 1, got {self.max_envs}")


@dataclass
class EpisodeRequest:
    task: str
    seed: int
    max_steps: int
    perturbation: str = "none"           # name: one perturbation object per name per worker
    perturbation_cfg: Any = None         # uvt.sim.perturb.build_perturbation config; None = unperturbed
    video: bool = False                  # return the agentview frames with the result
    local_policy: Any = None             # "expert" or a picklable factory(env, seed) -> policy ("episode")
    execute_steps: int | None = None     # chunk steps per query of a local policy (None: whole chunk)
    init_state: int | None = None        # index into the task's fixed initial states (LIBERO's protocol)


def _reply(ep: Episode) -> dict:
    out = {"steps": ep.steps, "done": ep.done, "instruction": ep.instruction}
    if ep.done:
        res = ep.result()
        out["result"] = {"success": res.success, "half_success": res.half_success, "steps": res.steps,
                         "reason": res.reason, "instruction": res.instruction}
        out["frames"] = res.frames
    else:
        out["obs"] = {"images": ep.obs["images"], "proprio": ep.obs["proprio"]}
    return out


def _check_local_chunk(chunk) -> np.ndarray:
    chunk = np.asarray(chunk)
    if chunk.ndim != 3 or chunk.shape[0] != 1:
        raise ValueError(f"local policy must return (1, k, d) chunks, got {chunk.shape}")
    return chunk


def _local_policy(spec: Any, env, seed: int):
    if spec == "expert":
        return env.task.make_expert(env, expert_rng(seed))   # the expert's stream, as in collection
    if callable(spec):
        return spec(env, seed)
    raise ValueError(f"local policy must be 'expert' or a factory(env, seed), got {spec!r}")


class WorkerCore:
    """What a worker does with a request; runs in the subprocess (or in-process for ``num_workers=0``)."""

    def __init__(self, spec: EnvSpec):
        self.spec = spec
        self.envs: OrderedDict[str, Any] = OrderedDict()    # least recently used first
        self.perturbations: dict[str, Any] = {}
        self.episode: Episode | None = None

    def env(self, task: str):
        if task in self.envs:
            self.envs.move_to_end(task)
            return self.envs[task]
        from uvt.sim.env import make_env

        while len(self.envs) >= self.spec.max_envs:
            _close_quietly(self.envs.popitem(last=False)[1])
        s = self.spec
        self.envs[task] = make_env(task, image_size=s.image_size, cameras=s.cameras, render=True,
                                   seed=s.env_seed, controller=s.controller, fast_render=s.fast_render,
                                   render_mode=s.render_mode)
        return self.envs[task]

    def _set_perturbation(self, env, name: str, cfg: Any) -> None:
        new = None
        if cfg is not None:
            if name not in self.perturbations:
                from uvt.sim.perturb import build_perturbation

                self.perturbations[name] = build_perturbation(cfg)
            new = self.perturbations[name]
        old = env.perturbation
        if old is not new:
            if old is not None and hasattr(old, "restore"):
                old.restore(env)   # model edits survive reset (hard_reset=False): undo before switching
            env.perturbation = new

    def handle(self, cmd: str, payload: Any) -> Any:
        if cmd == "prepare":
            self.env(payload)
            return {"pid": os.getpid()}
        if cmd == "reset":
            return _reply(self.reset(payload))
        if cmd == "step":
            if self.episode is None or self.episode.done:
                raise RuntimeError("step without a running episode (send reset first)")
            self.episode.execute(payload)
            return _reply(self.episode)
        if cmd == "episode":
            return self.run_episode(payload)
        if cmd == "sleep":   # diagnostics and tests of the hang timeout
            time.sleep(float(payload))
            return {}
        raise ValueError(f"unknown worker command {cmd!r}")

    def reset(self, req: EpisodeRequest) -> Episode:
        env = self.env(req.task)
        self._set_perturbation(env, req.perturbation, req.perturbation_cfg)
        init = None if req.init_state is None else env.task.init_state(int(req.init_state))
        self.episode = Episode(env, max_steps=req.max_steps, seed=int(req.seed), init_state=init, video=req.video)
        return self.episode

    def run_episode(self, req: EpisodeRequest) -> dict:
        ep = self.reset(req)
        policy = require_policy(_local_policy(req.local_policy, ep.env, int(req.seed)), "local policy")
        return _reply(drive(ep, policy, req.execute_steps, _check_local_chunk))

    def close(self) -> None:
        for env in self.envs.values():
            _close_quietly(env)
        self.envs.clear()


def _close_quietly(env) -> None:
    try:
        env.close()
    except Exception:  # noqa: BLE001 - closing a broken env must not hide the real error
        pass


def _worker_main(conn, spec: EnvSpec) -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    core = WorkerCore(spec)
    try:
        while True:
            try:
                cmd, payload = conn.recv()
            except (EOFError, OSError):
                break   # the parent went away
            if cmd == "close":
                break
            try:
                reply = ("ok", core.handle(cmd, payload))
            except Exception:  # noqa: BLE001 - every failure goes back to the parent, with its traceback
                reply = ("error", traceback.format_exc())
            conn.send(reply)
    finally:
        core.close()


class _ProcessSlot:
    def __init__(self, ctx, spec: EnvSpec, index: int):
        self.ctx, self.spec, self.index = ctx, spec, index
        self.proc = self.conn = None
        self.restarts = 0
        self.start()

    def start(self) -> None:
        parent, child = self.ctx.Pipe()
        self.proc = self.ctx.Process(target=_worker_main, args=(child, self.spec), daemon=True,
                                     name=f"uvt-env-worker-{self.index}")
        self.proc.start()
        child.close()   # so the parent sees EOF when the worker dies
        self.conn = parent

    def send(self, cmd: str, payload: Any) -> None:
        self.conn.send((cmd, payload))

    def kill(self) -> None:
        if self.proc is not None and self.proc.is_alive():
            self.proc.kill()
        if self.proc is not None:
            self.proc.join(timeout=10)
        if self.conn is not None:
            self.conn.close()

    def restart(self) -> None:
        self.kill()
        self.restarts += 1
        self.start()

    def close(self) -> None:
        try:
            self.conn.send(("close", None))
            self.proc.join(timeout=10)
        except (OSError, ValueError, BrokenPipeError):
            pass
        self.kill()


class _InlineSlot:
    """One in-process 'worker': requests run synchronously on ``send``."""

    def __init__(self, spec: EnvSpec):
        self.core = WorkerCore(spec)
        self.restarts = 0
        self.proc = None
        self._reply = None

    def send(self, cmd: str, payload: Any) -> None:
        try:
            self._reply = ("ok", self.core.handle(cmd, payload))
        except Exception:  # noqa: BLE001 - reported like a worker's error
            self._reply = ("error", traceback.format_exc())

    def take(self):
        r, self._reply = self._reply, None
        return r

    def restart(self) -> None:
        self.core.close()
        self.core = WorkerCore(self.core.spec)
        self.restarts += 1

    def close(self) -> None:
        self.core.close()


class VectorEnv:
    """``num_workers`` env worker slots (0: one in-process slot). See the module docstring.

    ``submit(i, cmd, payload)`` sends a request to slot ``i``; ``wait(slots, deadlines)`` collects
    replies as ``{slot: Reply}`` with status ``ok``, ``error`` (the worker raised; payload is the
    traceback), ``crash`` (it died) or ``timeout`` (no reply by its deadline; it was killed).
    After ``error``/``crash``/``timeout`` the slot has been restarted and takes new requests.
    """

    def __init__(self, num_workers: int, spec: EnvSpec = EnvSpec(), start_method: str = "spawn"):
        if num_workers < 0:
            raise ValueError(f"num_workers must be >= 0 (0 = in-process), got {num_workers}")
        self.spec = spec
        self.inline = num_workers == 0
        if self.inline:
            self.slots: list = [_InlineSlot(spec)]
        else:
            ctx = mp.get_context(start_method)
            self.slots = [_ProcessSlot(ctx, spec, i) for i in range(num_workers)]
        self._busy: dict[int, float] = {}   # slot -> time its request was sent

    def __len__(self) -> int:
        return len(self.slots)

    def pid(self, i: int) -> int | None:
        p = self.slots[i].proc
        return None if p is None else p.pid

    def restarts(self) -> int:
        return sum(s.restarts for s in self.slots)

    def submit(self, i: int, cmd: str, payload: Any = None) -> None:
        if i in self._busy:
            raise RuntimeError(f"worker {i} already has a request in flight")
        self._busy[i] = time.monotonic()
        try:
            self.slots[i].send(cmd, payload)
        except (BrokenPipeError, OSError, EOFError):
            pass   # died before we could send: wait() reports the crash
        except Exception as e:  # pickling the payload failed: the caller's bug, not the worker's
            del self._busy[i]
            raise TypeError(f"cannot send {cmd!r} to a worker process (payload must pickle): {e}") from e

    def wait(self, slots: Sequence[int], deadlines: dict[int, float] | None = None,
             return_when: str = "all") -> dict[int, Reply]:
        """Replies of ``slots`` (each must have a request in flight). ``deadlines``: absolute
        ``time.monotonic()`` per slot (default: none). ``return_when``: ``"all"`` waits for every slot,
        ``"any"`` returns once at least one has answered."""
        if return_when not in ("all", "any"):
            raise ValueError(f"return_when must be 'all' or 'any', got {return_when!r}")
        pending = set(slots)
        missing = pending - set(self._busy)
        if missing:
            raise RuntimeError(f"wait on workers {sorted(missing)} with no request in flight")
        deadlines = deadlines or {}
        out: dict[int, Reply] = {}
        if self.inline:
            for i in pending:
                out[i] = self._finish(i, self.slots[i].take())
            return out
        while pending and not (return_when == "any" and out):
            now = time.monotonic()
            for i in sorted(pending):
                if deadlines.get(i, float("inf")) <= now:
                    pending.discard(i)
                    out[i] = self._finish(i, ("timeout", f"worker {i} (pid {self.pid(i)}) gave no reply within "
                                                         f"its deadline; killed"))
            if not pending:
                break
            conns = {self.slots[i].conn: i for i in pending}
            timeout = min(deadlines.get(i, float("inf")) for i in pending) - now
            ready = mpc.wait(list(conns), timeout=None if timeout == float("inf") else max(0.0, timeout))
            for c in ready:
                i = conns[c]
                pending.discard(i)
                try:
                    msg = c.recv()
                except (EOFError, OSError):
                    proc = self.slots[i].proc
                    proc.join(timeout=5)
                    msg = ("crash", f"worker {i} (pid {proc.pid}) died (exit code {proc.exitcode})")
                out[i] = self._finish(i, msg)
        return out

    def _finish(self, i: int, msg: tuple[str, Any]) -> Reply:
        sent = self._busy.pop(i)
        status, payload = msg
        if status != "ok":
            self.slots[i].restart()   # a fresh process (and fresh envs) for the next request
        return Reply(status, payload, time.monotonic() - sent)

    def close(self) -> None:
        for s in self.slots:
            s.close()
        self._busy.clear()

    def __enter__(self) -> VectorEnv:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


