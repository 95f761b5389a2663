"""Demo collection (uvt.sim.collect): valid files, replayable states, determinism, resume, failures."""

from __future__ import annotations

import dataclasses

import h5py
import numpy as np
import pytest

from uvt.data.hdf5 import DemoFileError, validate_file
from uvt.sim.collect import collect_task, main
from uvt.sim.env import make_env
from uvt.sim.experts.single_arm import LiftExpert
from uvt.sim.runner import episode_seed, expert_rng
from uvt.sim.tasks import get_task

SETTINGS = dict(demos_per_task=2, image_size=16, cameras=("agentview", "robot0_eye_in_hand"), seed=0,
                workers=1, progress=False)
KEYS = ("actions", "states", "rewards", "dones", "obs/agentview_image", "obs/robot0_eye_in_hand_image",
        "obs/robot0_eef_pos", "obs/robot0_eef_quat", "obs/robot0_gripper_qpos")


@pytest.fixture(scope="module")
def lift_file(tmp_path_factory):
    """Two Lift demos collected in one uninterrupted run."""
    return collect_task("Lift", tmp_path_factory.mktemp("full"), **SETTINGS)


def _demos(path):
    with h5py.File(path, "r") as f:
        return {d: {k: f["data"][d][k][()] for k in KEYS} | {"seed": int(f["data"][d].attrs["seed"])}
                for d in sorted(f["data"]) if d.startswith("demo_")}


def test_collected_file_passes_the_validator(lift_file):
    assert lift_file.name == "Lift.hdf5" and lift_file.exists()
    assert not lift_file.with_name("Lift.hdf5.part").exists()
    s = validate_file(lift_file)
    assert (s.task, s.suite, s.num_demos, s.action_dim, s.proprio_dim) == ("Lift", "single_arm", 2, 7, 9)
    assert s.image_shape == (16, 16)
    with h5py.File(lift_file, "r") as f:
        attrs = f["data"].attrs
        assert attrs["attempts"] == 2 + attrs["failures"]
        assert attrs["instruction"] == get_task("Lift").instruction
        # demos are successful attempts in attempt order, each stored with its attempt's seed
        attempt_of = {episode_seed(0, "Lift", a): a for a in range(int(attrs["attempts"]))}
        idx = [attempt_of[int(f["data"][f"demo_{i}"].attrs["seed"])] for i in range(2)]
    assert idx == sorted(idx)


def test_replaying_the_recorded_states_reproduces_success(lift_file):
    env = make_env("Lift", render=False)
    try:
        with h5py.File(lift_file, "r") as f:
            for name in ("demo_0", "demo_1"):
                g = f["data"][name]
                env.raw.reset_from_xml_string(g.attrs["model_file"])
                states, actions = g["states"][()], g["actions"][()]
                env.set_sim_state(states[-1])
                assert not env.check_success()            # the last state is before the last action...
                env.raw.step(actions[-1])
                assert env.check_success()                # ...which completes the task
                env.set_sim_state(states[0])
                assert not env.check_success()
    finally:
        env.close()


def test_interrupted_collection_resumes_to_the_same_demos(lift_file, tmp_path):
    part = collect_task("Lift", tmp_path, stop_after=1, **SETTINGS)     # "killed" after one attempt
    assert part.name == "Lift.hdf5.part" and not (tmp_path / "Lift.hdf5").exists()
    with pytest.raises(DemoFileError, match="unfinished"):
        validate_file(part)                                              # never mistaken for a finished file
    resumed = collect_task("Lift", tmp_path, **SETTINGS)
    assert resumed == tmp_path / "Lift.hdf5"
    a, b = _demos(lift_file), _demos(resumed)
    assert a.keys() == b.keys()
    for d in a:
        assert a[d]["seed"] == b[d]["seed"]
        for k in KEYS:
            np.testing.assert_array_equal(a[d][k], b[d][k], err_msg=f"{d}/{k}")


def test_finished_file_is_reused_and_mismatched_settings_are_refused(lift_file):
    assert collect_task("Lift", lift_file.parent, **SETTINGS) == lift_file
    with pytest.raises(ValueError, match="different env settings"):
        collect_task("Lift", lift_file.parent, **(SETTINGS | {"image_size": 24}))
    with pytest.raises(ValueError, match="3 requested"):
        collect_task("Lift", lift_file.parent, **(SETTINGS | {"demos_per_task": 3}))


class DudOrLiftExpert(LiftExpert):
    """Decides per episode, from its rng, to do nothing (a failure) or to lift."""

    def __init__(self, env, rng):
        self.dud = bool(rng.random() < 0.5)
        super().__init__(env, rng)

    def act(self):
        return np.zeros(7) if self.dud else super().act()


def test_failures_are_counted_and_only_successes_kept(tmp_path):
    spec = dataclasses.replace(get_task("Lift"), name="LiftDud", horizon=50,
                               expert=f"{__name__}:DudOrLiftExpert")
    duds = [bool(expert_rng(episode_seed(0, "LiftDud", a)).random() < 0.5) for a in range(40)]
    n_ok, attempts = 0, 0
    while n_ok < 2:                       # the attempts it takes to get two successes, from the seeds alone
        n_ok += not duds[attempts]
        attempts += 1
    path = collect_task(spec, tmp_path, **(SETTINGS | {"cameras": ("agentview",)}))
    with h5py.File(path, "r") as f:
        assert int(f["data"].attrs["attempts"]) == attempts
        assert int(f["data"].attrs["failures"]) == sum(duds[:attempts])
        seeds = [int(f["data"][f"demo_{i}"].attrs["seed"]) for i in range(2)]
    assert seeds == [episode_seed(0, "LiftDud", a) for a in range(attempts) if not duds[a]]


def test_too_many_failures_stop_with_a_clear_error(tmp_path):
    spec = dataclasses.replace(get_task("Lift"), name="LiftNever", horizon=3)
    with pytest.raises(RuntimeError, match="fails too often"):
        collect_task(spec, tmp_path, max_attempts=2, **(SETTINGS | {"cameras": ("agentview",)}))
    assert (tmp_path / "LiftNever.hdf5.part").is_dir() and not (tmp_path / "LiftNever.hdf5").exists()


def test_bad_arguments_fail_early(tmp_path):
    with pytest.raises(ValueError, match="demos_per_task"):
        collect_task("Lift", tmp_path, **(SETTINGS | {"demos_per_task": 0}))
    with pytest.raises(ValueError, match="workers"):
        collect_task("Lift", tmp_path, **(SETTINGS | {"workers": 0}))
    with pytest.raises(KeyError, match="not in suite"):
        main([f"out_dir={tmp_path}", "data.tasks=[TwoArmLift]", "progress=false"])


@pytest.mark.slow
def test_worker_count_does_not_change_the_demos(lift_file, tmp_path):
    parallel = collect_task("Lift", tmp_path, **(SETTINGS | {"workers": 2}))
    a, b = _demos(lift_file), _demos(parallel)
    for d in a:
        for k in KEYS:
            np.testing.assert_array_equal(a[d][k], b[d][k], err_msg=f"{d}/{k}")


@pytest.mark.slow
def test_cli_collects_through_the_hydra_config(tmp_path):
    paths = main([f"out_dir={tmp_path}", "data.tasks=[Lift]", "data.demos_per_task=1", "data.image_size=16",
                  "data.workers=1", "progress=false"])
    assert paths == [tmp_path / "Lift.hdf5"]
    assert validate_file(paths[0]).num_demos == 1
