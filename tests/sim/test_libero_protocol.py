"""LIBERO's evaluation protocol in our runners: trial i starts from the benchmark's init state i, the 10
no-op wait steps are run first and neither counted nor judged, episodes stop at the suite's step limit,
and collected demos are refused when their scene is one of the evaluation init states."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("libero", reason="the LIBERO suites need the libero extra")

from uvt.eval.runner import run  # noqa: E402
from uvt.sim.collect import HELD_OUT_TOL_M, held_out_distance  # noqa: E402
from uvt.sim.env import make_env  # noqa: E402
from uvt.sim.episode import Episode  # noqa: E402
from uvt.sim.tasks import get_suite  # noqa: E402
from uvt.sim.vector_env import EnvSpec, EpisodeRequest, WorkerCore  # noqa: E402

SUITE = "libero_spatial"


@pytest.fixture(scope="module")
def task():
    return get_suite(SUITE)[0]


@pytest.fixture(scope="module")
def env(task):
    e = make_env(task.name, image_size=32)
    yield e
    e.close()


class Hold:
    """Holds still with the gripper open, in chunks of ``k``."""

    def __init__(self, k: int = 8):
        self.k = k

    def reset(self):
        pass

    def predict_action(self, obs):
        a = np.zeros((len(obs["instruction"]), self.k, 7), np.float32)
        a[..., -1] = -1.0
        return a


def test_the_suite_carries_the_protocol(task):
    assert task.horizon == 220 and task.wait_steps == 10 and task.noop == (0, 0, 0, 0, 0, 0, -1)
    assert task.init_states().shape[0] == 50 and task.mirror_images
    with pytest.raises(IndexError, match=r"init state 50 requested, it has 50 \(0\.\.49\)"):
        task.init_state(50)


def test_an_episode_waits_then_runs_to_the_step_limit(env, task):
    state = task.init_state(3)
    ep = Episode(env, init_state=state)
    assert np.allclose(ep.initial_state[1:], state[1:])      # started from init state 3 (time aside)
    assert env.steps == task.wait_steps and ep.steps == 0      # the wait steps ran, uncounted
    while not ep.done:
        ep.execute(Hold(k=64).predict_action({"instruction": [""]})[0])
    assert (ep.steps, ep.reason, ep.success) == (task.horizon, "timeout", False)
    assert env.steps == task.horizon + task.wait_steps


def test_trial_i_of_the_evaluator_starts_from_init_state_i(task):
    core = WorkerCore(EnvSpec(image_size=32))
    try:
        for i in (0, 7):
            ep = core.reset(EpisodeRequest(task=task.name, seed=123, max_steps=5, init_state=i))
            assert np.allclose(ep.initial_state[1:], task.init_state(i)[1:])
    finally:
        core.close()
    with pytest.raises(ValueError, match="has 50 fixed initial states .* trials_per_task=51"):
        run(Hold(), [task.name], 51, workers=0, image_size=32, progress=False)


def test_demos_from_an_evaluation_init_state_are_refused(env, task):
    assert held_out_distance(env, task.init_state(5)) < HELD_OUT_TOL_M    # that scene is held out
    env.reset(seed=1)                                                      # a freshly sampled scene
    assert held_out_distance(env, env.sim_state()) > HELD_OUT_TOL_M
