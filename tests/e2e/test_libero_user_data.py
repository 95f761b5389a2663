"""A user's own LIBERO files (LIBERO's released HDF5 layout, written here by the test) train with the
documented command and are evaluated on the matching LIBERO suite; files of another suite, or frames of
another size than data.image_size, are refused before any work starts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from helpers import compose, train, write_libero_file

pytest.importorskip("libero", reason="the LIBERO suites need the libero extra")

from uvt.pipeline.checks import check_paths  # noqa: E402
from uvt.sim.tasks import get_suite  # noqa: E402


def _user_files(tmp_path, suite: str, size: int = 16, n: int = 1):
    d = tmp_path / "libero_data"
    d.mkdir(exist_ok=True)
    tasks = get_suite(suite)[:n]
    for i, t in enumerate(tasks):   # LIBERO names its files <task>_demo.hdf5
        write_libero_file(d / f"{t.name}_demo.hdf5", [12, 10, 11], rng=np.random.default_rng(i), size=size,
                          instruction=t.paraphrases[0])
    return d, [t.name for t in tasks]


def _cfg(d, *extra):
    return compose(["data=libero_spatial", f"data.demos_dir={d}", "data.key_map=libero", *extra], plain=True)


def test_a_file_of_the_suite_passes_the_checks(tmp_path):
    d, _ = _user_files(tmp_path, "libero_spatial", size=16)
    check_paths(_cfg(d, "data.image_size=16"))


def test_a_file_of_another_suite_is_refused_before_any_work(tmp_path):
    d, names = _user_files(tmp_path, "libero_object", size=16)
    with pytest.raises(ValueError, match=rf"{names[0]}_demo.hdf5: its task '{names[0]}' is a task of libero_object, "
                                         r"but data=libero_spatial"):
        check_paths(_cfg(d, "data.image_size=16"))


def test_frames_of_another_size_are_refused_naming_the_fix(tmp_path):
    d, _ = _user_files(tmp_path, "libero_spatial", size=16)
    with pytest.raises(ValueError, match=r"frames are 16x16 but data.image_size=64: set data.image_size=16"):
        check_paths(_cfg(d))


@pytest.mark.slow
def test_the_documented_command_trains_on_libero_files_and_evaluates_on_the_suite(tmp_path):
    d, names = _user_files(tmp_path, "libero_spatial", size=32)
    train(tmp_path, "+experiment=smoke", "data=libero_spatial", f"data.demos_dir={d}", "data.key_map=libero",
          "data.image_size=32", f"data.tasks=[{names[0]}]", "eval=libero", "eval.trials_per_task=1",
          "eval.max_steps=4", "eval.workers=1", "num_threads=1", "trainer.enable_progress_bar=false",
          timeout=1500)
    metrics = json.loads((tmp_path / "out" / "smoke" / "metrics.json").read_text())
    assert list(metrics["stages"]) == ["demos", "lam", "codes", "mvae", "targets", "policy"]
    assert metrics["stages"]["demos"]["hit"] and metrics["metrics"]["demos/external"] == str(d)
    table = (tmp_path / "out" / "smoke" / "eval" / "results_8.csv").read_text()
    assert f"libero_spatial,{names[0]}," in table.replace('"', "")
