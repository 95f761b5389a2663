"""The rollout runner: experts succeed through it (which checks the runner), a random policy scores 0
within the step limit, the policy is batched across workers, a killed or hung worker fails only its
episode, and trial i is the same scene as the single-env runner's episode with the same seed."""

import multiprocessing as mp
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from uvt.eval.runner import (
    _Slot,
    check_policy_io,
    config_tasks,
    resolve_perturbations,
    run,
    run_kwargs,
)
from uvt.sim.env import make_env
from uvt.sim.episode import fit_actions
from uvt.sim.runner import episode_seed, expert_rng, rollout
from uvt.sim.tasks import get_task
from uvt.sim.vector_env import EnvSpec, VectorEnv

IMG = 32          # small renders keep the sim tests fast
SEED = 1000
ROOT = Path(__file__).resolve().parents[2]


class RandomPolicy:
    """Uniform actions, 14-d (a padded bimanual dataset's width) to exercise the slicing; records batches."""

    def __init__(self, k=4, d=14, seed=0):
        self.k, self.d, self.rng = k, d, np.random.default_rng(seed)
        self.batches, self.resets = [], 0

    def reset(self):
        self.resets += 1

    def predict_action(self, obs):
        self.batches.append({k: (np.array(v) if k != "instruction" else list(v)) for k, v in obs.items()})
        return self.rng.uniform(-1, 1, (len(obs["instruction"]), self.k, self.d)).astype(np.float32)


class KillerPolicy:
    """Zero actions; on its ``kill_at``-th call kills env worker 0 (SIGKILL), as a crash would."""

    def __init__(self, kill_at=3):
        self.kill_at, self.calls, self.killed = kill_at, 0, None

    def reset(self):
        pass

    def predict_action(self, obs):
        self.calls += 1
        if self.calls == self.kill_at:
            worker = next(p for p in mp.active_children() if p.name == "uvt-env-worker-0")
            os.kill(worker.pid, signal.SIGKILL)
            self.killed = worker.pid
        return np.zeros((len(obs["instruction"]), 2, 7), np.float32)


@pytest.fixture(scope="module")
def venv():
    """Two worker processes shared by the sim tests: each builds its Lift env once."""
    with VectorEnv(2, EnvSpec(image_size=IMG)) as v:
        yield v


@pytest.fixture(scope="module")
def expert_run(venv, tmp_path_factory):
    out = tmp_path_factory.mktemp("expert")
    return run("expert", "Lift", 4, seed=SEED, workers=venv, image_size=IMG, video_dir=out, progress=False), out


def test_scripted_expert_succeeds_through_the_runner(expert_run):
    res, out = expert_run
    assert len(res.episodes) == 4
    assert res.stats("none", task="Lift").success >= 0.9
    assert [e.index for e in res.episodes] == [0, 1, 2, 3]
    assert [e.seed for e in res.episodes] == [episode_seed(SEED, "Lift", i) for i in range(4)]
    assert res.summary()["eval/single_arm/Lift/success"] >= 0.9
    assert res.timing["env_steps"] == sum(e.steps for e in res.episodes)


def test_video_of_the_first_trial(expert_run):
    import cv2

    res, out = expert_run
    path = Path(res.videos["none/Lift"])
    assert path == out / "Lift.mp4" and path.stat().st_size > 0
    cap = cv2.VideoCapture(str(path))
    frames = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames += 1
        assert frame.shape == (IMG, IMG, 3)
    assert frames == res.episodes[0].steps + 1    # the reset frame and one per step


def test_trials_are_the_single_env_runners_episodes(expert_run):
    """Same construction (as collection builds envs) and same seeds -> the same episodes, step for step."""
    res, _ = expert_run
    env = make_env("Lift", image_size=IMG, seed=0)
    try:
        for e in res.episodes[:1]:
            ref = rollout(env, env.task.make_expert(env, expert_rng(e.seed)), seed=e.seed)
            assert (ref.success, ref.steps) == (e.success, e.steps)
    finally:
        env.close()


def test_random_policy_scores_zero_within_the_step_limit_batched_across_workers(venv):
    pol = RandomPolicy()
    pert = {"none": None, "noise": {"kind": "sensor_noise", "strength": 1.0}}
    res = run(pol, "Lift", 2, seed=SEED, workers=venv, image_size=IMG, max_steps=15, execute_steps=2,
              perturbation=pert, progress=False)
    assert len(res.episodes) == 4
    assert all(not e.success and e.steps == 15 and e.reason in ("timeout", "dropped_object") for e in res.episodes)
    assert res.perturbations == ["none", "noise"]
    assert res.summary()["eval/single_arm/Lift/success"] == 0.0
    assert res.summary()["eval/noise/single_arm/Lift/success"] == 0.0
    # lock-step batching: both workers' observations in every call, 8 replans of 2 steps per 15-step episode
    assert [len(b["instruction"]) for b in pol.batches] == [2] * 16
    b = pol.batches[0]
    assert b["images"].dtype == np.uint8 and b["images"].shape == (2, 2, 3, IMG, IMG)
    assert b["proprio"].dtype == np.float32 and b["proprio"].shape == (2, 9)
    assert b["instruction"] == [get_task("Lift").instruction] * 2
    assert pol.resets == 2    # once per wave of new episodes


def test_killed_worker_is_a_failed_episode_and_the_rest_complete(venv):
    pol = KillerPolicy(kill_at=3)
    res = run(pol, "Lift", 3, seed=SEED, workers=venv, image_size=IMG, max_steps=10, progress=False)
    assert pol.killed is not None
    reasons = [e.reason for e in res.episodes]
    assert reasons == ["worker_crash", "timeout", "timeout"]
    assert "died" in res.episodes[0].error
    assert [e.steps for e in res.episodes[1:]] == [10, 10]
    assert res.timing["restarts"] == 1
    assert res.stats().trials == 3 and res.stats().success == 0.0


def test_hung_worker_is_killed_at_its_deadline_and_replaced():
    with VectorEnv(1) as venv:
        venv.submit(0, "sleep", 60)
        t = time.monotonic()
        r = venv.wait([0], {0: time.monotonic() + 1.0})[0]
        assert r.status == "timeout" and time.monotonic() - t < 10
        venv.submit(0, "sleep", 0)            # the replacement answers
        assert venv.wait([0], {0: time.monotonic() + 60})[0].status == "ok"
        assert venv.restarts() == 1


def test_worker_exception_is_reported_with_its_traceback():
    with VectorEnv(0) as venv:                # in-process slot: same protocol, no process to spawn
        venv.submit(0, "step", np.zeros((1, 7)))
        r = venv.wait([0])[0]
        assert r.status == "error" and "step without a running episode" in r.payload


def test_temporal_ensemble_weights_oldest_first():
    slot = _Slot(trial=None)
    m = 0.5
    c0 = np.arange(4, dtype=float)[:, None] * np.ones((1, 2))       # predictions 0,1,2,3 for steps 0..3
    assert np.allclose(slot.plan(c0, None, m), c0[:1])            # one step per query under ensembling
    slot.steps = 1
    c1 = 10 + c0                                                    # predictions for steps 1..4
    a = slot.plan(c1, None, m)
    w = np.exp(-m * np.arange(2))
    assert np.allclose(a, (w[0] * c0[1] + w[1] * c1[0]) / w.sum())
    assert np.allclose(_Slot(trial=None).plan(c0, 3, None), c0[:3])   # plain chunking: n of k
    assert np.allclose(_Slot(trial=None).plan(c0, None, None), c0)


def test_actions_wider_than_the_env_are_sliced_narrower_fail():
    a = np.arange(28, dtype=float).reshape(2, 14)
    assert np.array_equal(fit_actions(a, 7, "Lift"), a[:, :7])
    with pytest.raises(ValueError, match="takes 14-d actions but the policy predicts 7-d"):
        fit_actions(a[:, :7], 14, "TwoArmLift")


def test_policy_io_mismatch_fails_clearly():
    class P:
        image_hw, num_views = (64, 64), 2

        def reset(self):
            pass

        def predict_action(self, obs):
            raise AssertionError("never called")

    check_policy_io(P(), 64, ("agentview", "robot0_eye_in_hand"))
    with pytest.raises(ValueError, match="takes \\(64, 64\\) images but the evaluation renders 32x32"):
        run(P(), "Lift", 1, image_size=32, workers=0, progress=False)
    with pytest.raises(ValueError, match="takes 2 views but the evaluation renders 1 cameras"):
        check_policy_io(P(), 64, ("agentview",))


def test_perturbation_specs():
    assert resolve_perturbations(None) == [("none", None)]
    assert [n for n, _ in resolve_perturbations({"kind": "camera", "strength": 0.3})] == ["camera"]
    names = [n for n, _ in resolve_perturbations([{"kind": "camera", "strength": 0.3},
                                                  {"kind": "camera", "strength": 1.0}])]
    assert names == ["camera", "camera@1"]
    with pytest.raises(ValueError, match="kind"):
        resolve_perturbations({"cam": {"kind": "not_a_kind"}})


def test_eval_configs_compose_and_map_onto_run():
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        smoke = compose(config_name="eval_main", overrides=["eval=smoke", "ckpt_path=x"]).eval
        pert = compose(config_name="eval_main", overrides=["eval=perturbed", "ckpt_path=x",
                                                           "eval.perturbations.camera.strength=1.0"]).eval
        none = compose(config_name="eval_main", overrides=["eval=none", "ckpt_path=x"]).eval
    assert [t.name for t in config_tasks(smoke)] == ["Lift"]
    kw = run_kwargs(smoke)
    assert (kw["trials_per_task"], kw["max_steps"], kw["seed"]) == (2, 20, 1000)
    names = [n for n, _ in resolve_perturbations(run_kwargs(pert)["perturbation"])]
    assert names[0] == "none"
    assert {"camera", "lighting", "color", "init_state", "sensor_noise", "language"} <= set(names)
    assert pert.perturbations.camera.strength == 1.0
    assert none.enabled is False
    with pytest.raises(KeyError, match="unknown eval config keys \\['trials'\\]"):
        run_kwargs({**smoke, "trials": 3})
    with pytest.raises(KeyError, match="not in suite"):
        config_tasks({"suite": "single_arm", "tasks": ["TwoArmLift"]})


# -- slow -----------------------------------------------------------------------------------------
class DropAfterLift:
    """Stack's expert until cube A is 4 cm up, then open the gripper and hold still: a dropped object."""

    def __init__(self, env, seed):
        self.env, self.expert = env, env.task.make_expert(env, expert_rng(seed))

    def reset(self):
        self.expert.reset()
        self.z0, self.released = None, False

    def _z(self):
        sim = self.env.raw.sim
        return float(sim.data.body_xpos[sim.model.body_name2id("cubeA_main")][2])

    def predict_action(self, obs):
        self.z0 = self._z() if self.z0 is None else self.z0
        self.released = self.released or self._z() - self.z0 > 0.04
        if self.released:
            return np.array([[[0, 0, 0, 0, 0, 0, -1]]], np.float32)
        return self.expert.predict_action(obs)


@pytest.mark.slow
def test_dropped_object_is_its_own_failure_reason():
    res = run(DropAfterLift, "Stack", 1, seed=SEED, workers=0, image_size=IMG, max_steps=150, progress=False)
    assert res.episodes[0].reason == "dropped_object", res.episodes[0]


def hang_factory(env, seed):
    class Hang:
        def reset(self):
            pass

        def predict_action(self, obs):
            time.sleep(3600)

    return Hang()


@pytest.mark.slow
def test_hung_worker_episode_is_a_worker_timeout():
    res = run(hang_factory, "Lift", 1, workers=1, image_size=IMG, episode_timeout_s=20, progress=False)
    assert res.episodes[0].reason == "worker_timeout"


@pytest.mark.slow
def test_eval_command_on_a_saved_checkpoint(tmp_path):
    """python eval.py on a micro VLAModule checkpoint: results table and video written; a wrong
    image size fails naming the fix."""
    from helpers import save_policy_ckpt, tiny_policy

    stats = {"q01": [-1.0] * 7, "q99": [1.0] * 7}
    m = tiny_policy("action", image_size=IMG, action_stats=stats, proprio_stats={"q01": [-1.0] * 9, "q99": [1.0] * 9},
                    chunk=4, action_dim=7, proprio_dim=9, num_views=2, instructions=[get_task("Lift").instruction])
    ckpt = save_policy_ckpt(m, tmp_path / "policy.ckpt")
    out = tmp_path / "eval"
    cmd = [sys.executable, str(ROOT / "eval.py"), f"ckpt_path={ckpt}", "eval=smoke", f"output_dir={out}",
           "eval.max_steps=8", "eval.progress=false"]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "| none | single_arm | Lift | 2 |" in (out / "results.md").read_text()
    assert (out / "results.csv").is_file() and (out / "videos" / "Lift.mp4").is_file()
    bad = subprocess.run(cmd + ["eval.image_size=64"], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert bad.returncode != 0 and "takes (32, 32) images but the evaluation renders 64x64" in bad.stderr
