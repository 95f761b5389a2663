"""The bimanual suite: registry entries, scripted experts, half-success predicates (physics only)."""

import numpy as np
import pytest

from uvt.sim.env import make_env
from uvt.sim.runner import episode_seed, expert_rng, rollout
from uvt.sim.tasks import get_suite, get_task
from uvt.sim.tasks_bimanual import PEG_INSERT_MAX_T, PEG_PRE_INSERT_MAX_T

TASKS = ("TwoArmLift", "TwoArmHandover", "TwoArmPegInHole")
ACTION_DIMS = {"TwoArmLift": 14, "TwoArmHandover": 14, "TwoArmPegInHole": 12}


class _LazyEnvs(dict):
    """Physics-only envs built on first use, one per task, shared by the module's tests."""

    def __missing__(self, name):
        self[name] = make_env(name, render=False, seed=0)
        return self[name]


@pytest.fixture(scope="module")
def envs():
    out = _LazyEnvs()
    yield out
    for env in out.values():
        env.close()


def _expert(env, name, index, seed=0):
    ep = episode_seed(seed, name, index)
    return ep, get_task(name).make_expert(env, expert_rng(ep))


class _Interrupted:
    """The expert until it enters ``phase``, then frozen in place (arms still, grippers as they were):
    an operator who stops before the last stage."""

    def __init__(self, expert, phase):
        self.expert, self.phase = expert, phase

    def reset(self):
        self.expert.reset()
        self.frozen = None

    def predict_action(self, obs):
        if self.frozen is None:
            a = self.expert.predict_action(obs)
            if self.expert.phase_name != self.phase:
                return a
            self.frozen = a.copy()
            n = self.expert.env.action_dim // 2
            for arm in range(2):   # zero the OSC deltas, keep each gripper command
                self.frozen[..., arm * n:arm * n + 6] = 0.0
        return self.frozen


def test_suite_registers_the_three_tasks_with_their_contract():
    specs = {s.name: s for s in get_suite("bimanual")}
    assert set(specs) == set(TASKS)
    for name, spec in specs.items():
        assert spec.robots == ("Panda", "Panda")
        assert spec.env_kwargs["env_configuration"] == "parallel"
        assert spec.action_dim == ACTION_DIMS[name]
        assert len(set(spec.instructions)) == len(spec.instructions) >= 4
        assert spec.expert.startswith("uvt.sim.experts.bimanual:")
    assert specs["TwoArmLift"].half_success is None          # full success only, as in the paper
    for name in ("TwoArmHandover", "TwoArmPegInHole"):
        assert specs[name].half_success is not None and specs[name].half_success_doc


@pytest.mark.parametrize("name", TASKS)
def test_action_dims_match_robosuite(envs, name):
    assert envs[name].action_dim == ACTION_DIMS[name]


@pytest.mark.parametrize("name", TASKS)
def test_expert_solves_one_seeded_episode(envs, name):
    env = envs[name]
    ep, expert = _expert(env, name, 0)
    res = rollout(env, expert, seed=ep)
    assert res.success, f"{name}: expert failed ({res.reason}, {res.steps} steps)"
    assert res.steps < get_task(name).horizon


def test_expert_is_deterministic_given_seed(envs):
    env = envs["TwoArmHandover"]
    runs = []
    for _ in range(2):
        ep, expert = _expert(env, "TwoArmHandover", 3)
        env.reset(seed=ep)
        actions = []
        for _ in range(40):
            a = expert.predict_action()[0, 0]
            actions.append(a)
            env.step(a)
        runs.append(np.array(actions))
    np.testing.assert_array_equal(runs[0], runs[1])
    ep, other = _expert(env, "TwoArmHandover", 4)
    env.reset(seed=ep)
    assert not np.allclose(other.predict_action()[0, 0], runs[0][0])


def test_handover_half_success(envs):
    env = envs["TwoArmHandover"]
    ep, expert = _expert(env, "TwoArmHandover", 1)
    env.reset(seed=ep)
    assert not env.check_half_success() and not env.check_success()      # hammer on the table
    # Stopped once the right arm holds the hammer up, before the left arm reaches for it: half.
    res = rollout(env, _Interrupted(expert, "reach"), seed=ep, max_steps=200)
    assert res.half_success and not res.success
    assert env.check_half_success()                                       # still held up at the end
    # Lifted but held by nobody: not half. Raise the hammer's free joint well clear of both grippers.
    raw = env.raw
    env.reset(seed=ep)
    qadr = raw.sim.model.get_joint_qpos_addr(raw.hammer.joints[0])[0]
    raw.sim.data.qpos[qadr + 2] += 0.3
    raw.sim.forward()
    _, _, hammer_height, table_height = raw._get_task_info()
    assert hammer_height - table_height > raw.height_threshold
    assert not env.check_half_success()


def test_peg_half_success(envs):
    env = envs["TwoArmPegInHole"]
    ep, expert = _expert(env, "TwoArmPegInHole", 1)
    env.reset(seed=ep)
    assert not env.check_half_success()                                   # arms apart, peg pointing down
    # Stopped at the stand-off in front of the hole, before the push: half.
    res = rollout(env, _Interrupted(expert, "insert"), seed=ep, max_steps=130)
    assert res.half_success and not res.success
    t, d, cos = env.raw._compute_orientation()
    assert PEG_INSERT_MAX_T < t <= PEG_PRE_INSERT_MAX_T and d < 0.06 and cos > 0.95
    assert env.check_half_success() and not env.check_success()


def test_lift_interrupted_after_grasp_fails(envs):
    env = envs["TwoArmLift"]
    ep, expert = _expert(env, "TwoArmLift", 1)
    res = rollout(env, _Interrupted(expert, "lift"), seed=ep, max_steps=80)
    assert not res.success and not res.half_success


@pytest.mark.slow
@pytest.mark.parametrize("name", TASKS)
def test_expert_success_rate(envs, name):
    env = envs[name]
    wins = 0
    for i in range(10):
        ep, expert = _expert(env, name, i)
        wins += rollout(env, expert, seed=ep).success
    assert wins >= 9, f"{name}: {wins}/10"
