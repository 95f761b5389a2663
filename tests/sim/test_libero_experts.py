"""uvt.sim.libero experts: registry, one fast episode, and (slow) a few seeded episodes per covered task."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

pytest.importorskip("libero")

from uvt.sim.experts.base import Expert  # noqa: E402
from uvt.sim.libero import suites  # noqa: E402
from uvt.sim.libero.env import make_raw_env  # noqa: E402
from uvt.sim.libero.experts import EXPERTS  # noqa: E402
from uvt.sim.libero.rollout import RawHolder, expert_class, run_episode  # noqa: E402
from uvt.sim.runner import episode_seed  # noqa: E402

GOAL_LEFT_OUT = {"open_the_top_drawer_and_put_the_bowl_inside", "put_the_wine_bottle_on_the_rack"}


def test_registry_covers_spatial_object_and_eight_goal_tasks():
    for suite in ("libero_spatial", "libero_object"):
        assert set(suites.task_names(suite)) <= set(EXPERTS)
    goal = set(suites.task_names("libero_goal"))
    assert goal & set(EXPERTS) == goal - GOAL_LEFT_OUT
    for name, ref in EXPERTS.items():
        module, _, cls = ref.partition(":")
        assert issubclass(getattr(importlib.import_module(module), cls), Expert), name
    with pytest.raises(KeyError, match="no scripted expert"):
        expert_class("put_the_wine_bottle_on_the_rack")


def test_expert_actions_are_chunks_of_one_with_noise_on_arm_dims_only():
    task = suites.get_task(0, "libero_spatial")
    raw = make_raw_env(task, render=False)
    try:
        raw.reset()
        ex = expert_class(task.name)(RawHolder(raw), np.random.default_rng(0))
        a = ex.predict_action(None)
        assert a.shape == (1, 1, 7) and a.dtype == np.float32 and np.all(np.abs(a) <= 1)
        assert a[0, 0, 6] == -1.0   # the gripper command is exact: open while approaching
    finally:
        raw.close()


def test_one_expert_episode_succeeds_within_the_protocol_budget():
    task = suites.get_task(0, "libero_spatial")
    raw = make_raw_env(task, render=False)
    try:
        st = run_episode(raw, task.name, episode_seed(0, task.name, 0))
    finally:
        raw.close()
    assert st.success and st.steps <= task.max_steps


@pytest.mark.slow
@pytest.mark.parametrize("task", sorted(EXPERTS))
def test_expert_succeeds_on_seeded_episodes(task):
    """The first five benchmark episodes (benchmarks/libero_experts.py seeds): at least four succeed."""
    raw = make_raw_env(task, render=False)
    try:
        results = [run_episode(raw, task, episode_seed(0, task, i)) for i in range(5)]
    finally:
        raw.close()
    assert sum(r.success for r in results) >= 4, [(r.seed, r.success, r.steps) for r in results]
