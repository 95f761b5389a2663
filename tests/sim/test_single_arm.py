"""single_arm suite, env factory, runner and scripted experts (uvt.sim)."""

from __future__ import annotations

import dataclasses
import importlib

import mujoco
import numpy as np
import pytest

from uvt.sim.env import make_env
from uvt.sim.runner import EpisodeResult, episode_seed, expert_rng, rollout
from uvt.sim.tasks import get_suite, get_task

SUITE = ["Lift", "Stack", "PickPlaceCan", "NutAssemblyRound", "Door"]


@pytest.fixture(scope="module")
def lift64():
    env = make_env("Lift", image_size=64)
    yield env
    env.close()


@pytest.fixture(scope="module")
def lift_physics():
    env = make_env("Lift", render=False)
    yield env
    env.close()


# -- registry --------------------------------------------------------------------------------------
def test_suite_lists_the_five_tasks_with_instructions_and_experts():
    specs = get_suite("single_arm")
    assert [s.name for s in specs] == SUITE
    for s in specs:
        assert s.robots == ("Panda",) and s.action_dim == 7 and s.horizon > 0
        assert len(s.paraphrases) >= 3 and s.instruction not in s.paraphrases
        module, _, cls = s.expert.partition(":")
        assert callable(getattr(importlib.import_module(module), cls))
    assert get_task("PickPlaceCan").env_name == "PickPlaceCan"


# -- env: observation contract ----------------------------------------------------------------------
def test_render_obs_follow_the_contract_at_64(lift64):
    obs = lift64.reset(seed=0)
    assert obs["images"].shape == (2, 3, 64, 64) and obs["images"].dtype == np.uint8
    assert obs["proprio"].shape == (9,) and obs["proprio"].dtype == np.float32
    raw = obs["raw"]
    np.testing.assert_allclose(obs["proprio"][:3], raw["robot0_eef_pos"], rtol=1e-6)
    np.testing.assert_allclose(obs["proprio"][7:], raw["robot0_gripper_qpos"], rtol=1e-6)
    assert "cube_pos" in raw   # privileged state for experts
    obs2, reward, done, info = lift64.step(np.zeros(7))
    assert obs2["images"].shape == (2, 3, 64, 64) and isinstance(reward, float) and done is False
    assert lift64.image_keys == ["agentview_image", "robot0_eye_in_hand_image"]
    assert lift64.proprio_keys == ["robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"]


def test_images_are_upright_and_in_camera_order(lift64):
    obs = lift64.reset(seed=1)
    for i, cam in enumerate(("agentview", "robot0_eye_in_hand")):
        # MuJoCo renders bottom row first (OpenGL); the stored image must be its vertical flip
        gl = lift64.raw.sim.render(camera_name=cam, width=64, height=64)
        np.testing.assert_array_equal(obs["images"][i].transpose(1, 2, 0), gl[::-1])


def test_128_px_images_and_fast_render_is_a_switch():
    env = make_env("Lift", image_size=128, cameras=("agentview",), fast_render=False)
    try:
        obs = env.reset(seed=0)
        assert obs["images"].shape == (1, 3, 128, 128) and obs["images"].dtype == np.uint8
        assert obs["images"].std() > 5   # a real scene, not a blank frame
        assert env.raw.sim.model.vis.quality.offsamples > 0   # robosuite's defaults kept
        assert env.raw.sim._render_context_offscreen.scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] == 1
    finally:
        env.close()


def test_fast_render_settings_survive_reset(lift64):
    lift64.reset(seed=2)
    ctx = lift64.raw.sim._render_context_offscreen
    assert lift64.raw.sim.model.vis.quality.offsamples == 0
    for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX):
        assert ctx.scn.flags[flag] == 0


def test_render_false_gives_empty_images_and_same_physics(lift_physics, lift64):
    obs = lift_physics.reset(seed=5)
    assert obs["images"].shape == (0, 3, 64, 64)
    lift64.reset(seed=5)
    np.testing.assert_array_equal(lift_physics.sim_state(), lift64.sim_state())


def test_reset_seed_reproduces_the_scene(lift_physics):
    a = lift_physics.reset(seed=11)["raw"]["cube_pos"].copy()
    lift_physics.step(np.ones(7))
    b = lift_physics.reset(seed=11)["raw"]["cube_pos"]
    c = lift_physics.reset(seed=12)["raw"]["cube_pos"]
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_env_args_rebuild_the_same_env(lift_physics):
    args = lift_physics.env_args()
    assert args["env_name"] == "Lift" and args["type"] == 1
    assert args["env_kwargs"]["controller_configs"]["body_parts"]["right"]["type"] == "OSC_POSE"
    env = make_env(**args["uvt"])
    try:
        for field in ("geom_size", "body_mass", "geom_friction", "body_pos"):   # the same physical model
            np.testing.assert_array_equal(getattr(env.raw.sim.model, field), getattr(lift_physics.raw.sim.model, field))
    finally:
        env.close()


def test_bad_inputs_fail_early(lift_physics):
    with pytest.raises(KeyError, match="unknown task"):
        make_env("NoSuchTask")
    with pytest.raises(ValueError, match="image_size"):
        make_env("Lift", image_size=0)
    with pytest.raises(ValueError, match="controller"):
        make_env("Lift", render=False, controller="OSC_FANCY")
    lift_physics.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        lift_physics.step(np.zeros(6))
    with pytest.raises(ValueError, match="non-finite"):
        lift_physics.step(np.full(7, np.nan))


class _RecordingPerturbation:
    def __init__(self):
        self.resets = 0

    def on_reset(self, sim_env, rng):
        self.resets += 1
        sim_env.raw.sim.model.cam_pos[0] += 0.0   # perturbations may touch the model

    def on_obs(self, obs, rng):
        obs = dict(obs)
        obs["proprio"] = obs["proprio"] + rng.normal(0.0, 1.0, obs["proprio"].shape).astype(np.float32)
        return obs

    def instruction(self, task, rng):
        return task.paraphrases[int(rng.integers(len(task.paraphrases)))]


def test_perturbation_hooks_are_called_when_given():
    pert = _RecordingPerturbation()
    env = make_env("Lift", render=False, perturbation=pert)
    try:
        obs = env.reset(seed=4)
        assert pert.resets == 1
        assert not np.allclose(obs["proprio"][:3], obs["raw"]["robot0_eef_pos"])   # sensor noise applied
        assert env.instruction in env.task.paraphrases
        first = env.instruction
        env.reset(seed=4)
        assert env.instruction == first   # same seed, same paraphrase
    finally:
        env.close()


# -- runner ---------------------------------------------------------------------------------------
class _ChunkPolicy:
    """Returns a constant chunk of k zero actions; counts its calls."""

    def __init__(self, k=4, value=0.0, d=7):
        self.k, self.value, self.d, self.calls, self.resets = k, value, d, 0, 0

    def reset(self):
        self.resets += 1

    def predict_action(self, obs):
        assert obs["images"].ndim == 5 and obs["proprio"].shape == (1, 9) and len(obs["instruction"]) == 1
        self.calls += 1
        return np.full((1, self.k, self.d), self.value, dtype=np.float32)


def test_runner_executes_the_first_n_steps_of_each_chunk_then_replans(lift_physics):
    pol = _ChunkPolicy(k=4)
    res = rollout(lift_physics, pol, max_steps=10, execute_steps=3)
    assert isinstance(res, EpisodeResult)
    assert (res.steps, res.reason, res.success) == (10, "timeout", False)
    assert pol.calls == 4 and pol.resets == 1     # 3 + 3 + 3 + 1
    pol = _ChunkPolicy(k=4)
    rollout(lift_physics, pol, max_steps=10)      # default: the whole chunk
    assert pol.calls == 3


def test_runner_records_in_the_hdf5_layout(lift64):
    res = rollout(lift64, _ChunkPolicy(k=2), max_steps=5, record=True, seed=0)
    assert res.actions.shape == (5, 7) and res.actions.dtype == np.float32
    assert res.states.shape[0] == 5 and res.states.dtype == np.float64
    assert res.rewards.shape == (5,) and res.dones.tolist() == [0, 0, 0, 0, 1]
    assert res.obs["agentview_image"].shape == (5, 64, 64, 3) and res.obs["agentview_image"].dtype == np.uint8
    assert res.obs["robot0_eef_quat"].shape == (5, 4)
    assert res.model_file.startswith("<mujoco")
    lift64.reset(seed=0)
    np.testing.assert_array_equal(res.states[0], lift64.sim_state())   # state before the first action


def test_runner_rejects_bad_chunks_and_flags_nonfinite_actions(lift_physics):
    with pytest.raises(ValueError, match=r"\(1, k, 7\)"):
        rollout(lift_physics, _ChunkPolicy(d=6), max_steps=3)
    res = rollout(lift_physics, _ChunkPolicy(value=np.nan), max_steps=3)
    assert (res.reason, res.steps, res.success) == ("nonfinite_action", 0, False)


def test_runner_reports_half_success_when_the_task_defines_it():
    spec = dataclasses.replace(get_task("Lift"), name="LiftHalf", half_success=lambda env: env.timestep >= 2,
                               half_success_doc="two steps survived (test predicate)")
    env = make_env(spec, render=False)
    try:
        assert rollout(env, _ChunkPolicy(), max_steps=4).half_success
        assert not rollout(env, _ChunkPolicy(), max_steps=1).half_success
    finally:
        env.close()


def test_episode_seeds_are_stable_and_distinct():
    assert episode_seed(0, "Lift", 3) == episode_seed(0, "Lift", 3)
    seeds = {episode_seed(0, t, i) for t in SUITE for i in range(20)}
    assert len(seeds) == 100


# -- experts (physics only) -----------------------------------------------------------------------
def _expert_successes(task: str, episodes: int, seed: int = 0) -> list[EpisodeResult]:
    spec = get_task(task)
    env = make_env(spec, render=False, seed=seed)
    try:
        out = []
        for i in range(episodes):
            s = episode_seed(seed, task, i)
            out.append(rollout(env, spec.make_expert(env, expert_rng(s)), seed=s))
        return out
    finally:
        env.close()


@pytest.mark.parametrize("task", ["Lift", "Stack", "Door"])
def test_expert_succeeds_fast(task):
    res = _expert_successes(task, 1)
    assert all(r.success and r.reason == "success" for r in res), [(r.reason, r.steps) for r in res]


def test_expert_demos_vary_with_the_seed(lift_physics):
    spec = lift_physics.task
    acts = []
    for i in range(2):
        s = episode_seed(0, "Lift", i)
        acts.append(rollout(lift_physics, spec.make_expert(lift_physics, expert_rng(s)), seed=s, record=True).actions)
    assert acts[0].shape != acts[1].shape or not np.allclose(acts[0], acts[1])


def test_expert_is_deterministic_for_a_seed(lift_physics):
    spec = lift_physics.task
    s = episode_seed(0, "Lift", 7)
    a = rollout(lift_physics, spec.make_expert(lift_physics, expert_rng(s)), seed=s, record=True).actions
    b = rollout(lift_physics, spec.make_expert(lift_physics, expert_rng(s)), seed=s, record=True).actions
    np.testing.assert_array_equal(a, b)


@pytest.mark.slow
@pytest.mark.parametrize("task", SUITE)
def test_expert_succeeds_on_five_seeded_episodes(task):
    res = _expert_successes(task, 5, seed=1)
    assert sum(r.success for r in res) >= 4, [(r.reason, r.steps) for r in res]
