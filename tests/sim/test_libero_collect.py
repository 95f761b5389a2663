"""LIBERO demos through the one collector: the expert steps physics-only, the frames are rendered from
the saved states afterwards (the same pixels as rendering on the way), the file validates and records
the render mode, and a scene that is an evaluation init state is never kept."""

from __future__ import annotations

import dataclasses
import json

import h5py
import numpy as np
import pytest

pytest.importorskip("libero", reason="the LIBERO suites need the libero extra")

import uvt.sim.collect as C  # noqa: E402
from uvt.data.hdf5 import DemoFile  # noqa: E402
from uvt.sim.env import make_env  # noqa: E402
from uvt.sim.tasks import get_suite  # noqa: E402

TASK = get_suite("libero_spatial")[3].name     # the bowl on the cookie box: ~105 steps


def test_replay_rendered_demos_validate_and_match_their_states(tmp_path):
    path = C.collect_task(TASK, tmp_path, demos_per_task=2, image_size=32, workers=1, train_fraction=0.5,
                          progress=False, render="replay", render_mode="lite")
    with DemoFile(path) as f:
        assert len(f) == 2 and f.images("demo_0").shape[1:] == (2, 3, 32, 32)
        states, frames = f.states("demo_1"), f.images("demo_1")
        assert json.loads(f._data.attrs["env_args"])["uvt"]["render_mode"] == "lite"
    env = make_env(TASK, image_size=32, render_mode="lite")
    try:
        for t in (0, len(states) // 2, len(states) - 1):    # the frame of step t is the render of state t
            env.set_sim_state(states[t])
            assert np.array_equal(env.render_images(), frames[t])
    finally:
        env.close()


def test_an_evaluation_init_state_is_not_kept_as_a_demo(tmp_path, monkeypatch):
    spec = get_suite("libero_spatial")[3]

    def benchmark_scene(raw, seed):   # every "fresh" scene is the benchmark's init state 0
        spec.scene_reset(raw, seed)
        return spec.apply_init_state(raw, spec.init_state(0))

    held_out = dataclasses.replace(spec, scene_reset=benchmark_scene)
    with pytest.raises(RuntimeError, match="only 0 successful demos in 2 attempts"):
        C.collect_task(held_out, tmp_path / "a", demos_per_task=1, image_size=32, workers=1, progress=False,
                       render="replay", max_attempts=2)
    assert len(list((tmp_path / "a" / f"{TASK}.hdf5.part").glob("*.failed.json"))) == 2
    monkeypatch.setattr(C, "HELD_OUT_TOL_M", -1.0)   # without the check the same episodes are kept:
    path = C.collect_task(held_out, tmp_path / "b", demos_per_task=1, image_size=32, workers=1, progress=False,
                          render="replay", max_attempts=2)   # it was the check, not the expert, that refused
    with h5py.File(path, "r") as f:
        assert len([k for k in f["data"] if k.startswith("demo_")]) == 1
