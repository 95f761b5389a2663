"""SimEnv rendering: frames are rendered only when observed, equal robosuite's own camera observations,
and several envs in one process (an env worker holds one per task) each render their own scene."""

import numpy as np
import pytest

from uvt.sim.env import DEFAULT_CAMERAS, _robosuite, apply_fast_render, make_env, robosuite_kwargs
from uvt.sim.tasks import get_task


def test_frames_equal_robosuites_camera_observations():
    spec = get_task("Lift")
    ref = _robosuite().make(seed=0, **robosuite_kwargs(spec, 32, DEFAULT_CAMERAS, True, "OSC_POSE"))
    apply_fast_render(ref)
    env = make_env("Lift", image_size=32)
    try:
        env.reset(seed=3)
        ref.rng.bit_generator.state = np.random.default_rng(3).bit_generator.state
        ref.reset()
        apply_fast_render(ref)
        a = np.zeros(7)
        for _ in range(3):
            obs, *_ = env.step(a)
            raw, *_ = ref.step(a)
        want = np.stack([raw[f"{c}_image"] for c in DEFAULT_CAMERAS]).transpose(0, 3, 1, 2)
        assert np.array_equal(obs["images"], want)
    finally:
        env.close()
        ref.close()


def test_unobserved_steps_render_nothing_and_observe_renders_the_current_state():
    env = make_env("Lift", image_size=32)
    twin = make_env("Lift", image_size=32)
    try:
        env.reset(seed=5)
        twin.reset(seed=5)
        a = np.full(7, 0.3)
        obs, *_ = env.step(a, observe=False)
        assert obs["images"] is None and obs["proprio"].shape == (9,)
        seen = env.observe()
        want, *_ = twin.step(a)
        assert np.array_equal(seen["images"], want["images"]) and np.allclose(seen["proprio"], want["proprio"])
    finally:
        env.close()
        twin.close()


def test_envs_built_after_another_do_not_change_its_frames():
    lift = make_env("Lift", image_size=32)
    first = lift.reset(seed=1)["images"]
    door = make_env("Door", image_size=32)
    try:
        door.reset(seed=1)
        again = lift.reset(seed=1)["images"]      # Door's GL context was made last
        assert np.array_equal(again, first)
        assert lift.model_xml() != door.model_xml()
    finally:
        door.close()
        lift.close()


def test_a_worker_keeps_at_most_max_envs_and_a_rebuilt_env_draws_the_same_frames():
    from uvt.sim.vector_env import EnvSpec, WorkerCore

    core = WorkerCore(EnvSpec(image_size=32, max_envs=1))
    try:
        lift = core.env("Lift")
        first = lift.reset(seed=1)["images"]
        assert core.env("Lift") is lift                      # kept while it is the one in use
        core.env("Door").reset(seed=1)
        assert list(core.envs) == ["Door"]                   # Lift's env was closed to make room
        again = core.env("Lift")
        assert again is not lift and list(core.envs) == ["Lift"]
        assert np.array_equal(again.reset(seed=1)["images"], first)
    finally:
        core.close()
    with pytest.raises(ValueError, match="max_envs must be >= 1"):
        EnvSpec(max_envs=0)

