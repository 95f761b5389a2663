"""uvt.sim.libero experts: registry, one fast episode, the goal-sequence expert's order, and (slow) a few
seeded episodes per covered task."""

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
LONG_LEFT_OUT = {"KITCHEN_SCENE8_put_both_moka_pots_on_the_stove",
                 "KITCHEN_SCENE6_put_the_yellow_and_white_mug_in_the_microwave_and_close_it"}


def test_registry_covers_spatial_object_and_eight_goal_tasks():
    for suite in ("libero_spatial", "libero_object"):
        assert set(suites.task_names(suite)) <= set(EXPERTS)
    goal = set(suites.task_names("libero_goal"))
    assert goal & set(EXPERTS) == goal - GOAL_LEFT_OUT
    long = set(suites.task_names("libero_10"))
    assert long & set(EXPERTS) == long - LONG_LEFT_OUT
    assert {EXPERTS[n] for n in long - LONG_LEFT_OUT} == {"uvt.sim.libero.compose:GoalSequenceExpert"}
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


def test_the_goal_sequence_fills_a_drawer_before_closing_it_and_turns_a_stove_on_first():
    from uvt.sim.libero.compose import GoalSequenceExpert
    from uvt.sim.libero.experts import CloseDrawerExpert, PickPlaceExpert

    for index, kinds in ((3, ["in", "close"]), (2, ["turnon", "on"])):
        task = suites.get_task(index, "libero_10")
        raw = make_raw_env(task, render=False)
        try:
            raw.reset()
            ex = GoalSequenceExpert(RawHolder(raw), np.random.default_rng(0))
            ex.predict_action(None)
            assert [c[0] for c in ex.conjuncts] == kinds, task.name
            assert sorted(map(str.lower, map(str, sum(raw.parsed_problem["goal_state"], [])))) == \
                sorted(map(str.lower, map(str, sum(ex.conjuncts, []))))   # every conjunct, once
            if index == 3:
                assert isinstance(ex.skill(ex.conjuncts[1]), CloseDrawerExpert)
                sub = ex.skill(ex.conjuncts[0])
                assert isinstance(sub, PickPlaceExpert) and (sub.obj, sub.relation) == ("akita_black_bowl_1", "in")
        finally:
            raw.close()


def test_one_long_episode_succeeds_within_the_protocol_budget():
    task = suites.get_task(5, "libero_10")   # the book into the caddy: one conjunct, the shortest
    raw = make_raw_env(task, render=False)
    try:
        st = run_episode(raw, task.name, episode_seed(0, task.name, 0))
    finally:
        raw.close()
    assert st.success and st.steps <= task.max_steps == 520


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


def test_the_libero_10_data_config_lists_exactly_the_covered_tasks():
    from pathlib import Path

    import yaml

    cfg = yaml.safe_load((Path(__file__).resolve().parents[2] / "conf/data/libero_10.yaml").read_text())
    long = suites.task_names("libero_10")
    assert cfg["tasks"] == [n for n in long if n in EXPERTS]   # benchmark order, collectable
