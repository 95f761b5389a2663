"""LIBERO-PRO's perturbed suites as uvt suites: registered under the base suite's protocol, their init
states the ones LIBERO-PRO's own benchmark API returns (once its paths are right), evaluation only,
and uvt's privileged expert solving perturbed scenes of a covered base task in uvt's env."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("libero", reason="the LIBERO suites need the libero extra")
pytest.importorskip("liberopro", reason="LIBERO-PRO's suites need rpent-liberopro")

from uvt.sim import tasks as T  # noqa: E402
from uvt.sim.collect import collect_suite, collect_task  # noqa: E402
from uvt.sim.env import make_env  # noqa: E402
from uvt.sim.libero import pro, suites  # noqa: E402
from uvt.sim.runner import expert_rng, rollout  # noqa: E402

BASE = "libero_spatial"


def _liberopro_benchmark(suite: str):
    pro.ensure_liberopro()
    from liberopro.liberopro import benchmark

    return benchmark.get_benchmark_dict()[suite]()


def test_the_suite_lists_agree_with_liberopro():
    assert T.LIBERO_PRO_SUITES == pro.PRO_SUITES
    assert T.LIBERO_PRO_PERTURBATIONS == tuple(pro.PERTURBATIONS)
    assert T.SUITE_GROUPS[f"{BASE}_pro"] == (BASE, *(f"{BASE}_{p}" for p in pro.PERTURBATIONS))
    assert set(pro.PRO_SUITES) <= set(T.suite_names())


def test_perturbed_tasks_carry_the_base_suites_protocol_and_are_evaluation_only():
    base = {t.name: t for t in T.get_suite(BASE)}
    for perturbation in pro.PERTURBATIONS:
        specs = T.get_suite(f"{BASE}_{perturbation}")
        left_out = suites.PRO_EMPTY.get(f"{BASE}_{perturbation}", ())
        assert len(specs) == 10 - len(left_out)
        for s in specs:
            name, _, p = s.name.rpartition("__")
            b = base[name]
            assert p == perturbation and s.suite == f"{BASE}_{perturbation}"
            assert (s.horizon, s.wait_steps, s.noop, s.mirror_images) == (b.horizon, b.wait_steps, b.noop, True)
            assert s.init_states().shape[0] == 50 and s.evaluation_only and not b.evaluation_only
            assert s.expert == b.expert   # privileged: it reads the perturbed goal
            if perturbation in ("swap", "object"):   # the scene changes, the words do not
                assert s.instruction == b.instruction
    lan = T.get_suite(f"{BASE}_lan")[0]
    assert lan.instruction != base[lan.name.rpartition("__")[0]].instruction   # paraphrased
    assert lan.instruction == suites.get_task(lan.name).instruction.strip()   # LIBERO-PRO's BDDL :language
    group = T.get_suite(f"{BASE}_pro")
    assert [s.suite for s in group][:10] == [BASE] * 10
    assert len(group) == 10 + sum(len(T.get_suite(f"{BASE}_{p}")) for p in pro.PERTURBATIONS)


def test_init_states_equal_liberopros_own_api():
    for perturbation in pro.PERTURBATIONS:
        suite = f"{BASE}_{perturbation}"
        bench = _liberopro_benchmark(suite)
        ours = {t.index: t for t in suites.suite_tasks(suite)}
        assert set(ours) == set(range(bench.get_num_tasks())) - set(suites.PRO_EMPTY.get(suite, ()))
        for i, t in ours.items():
            theirs = np.asarray(bench.get_task_init_states(i), dtype=np.float64)
            assert t.benchmark_name == bench.get_task(i).name
            assert t.bddl_file == bench.get_task_bddl_file_path(i)
            np.testing.assert_array_equal(suites.init_states(suite, t.name), theirs)
        for i in suites.PRO_EMPTY.get(suite, ()):   # why those are left out
            assert len(bench.get_task_init_states(i)) == 0


def test_liberopro_leaves_liberos_config_and_registries_alone():
    pro.ensure_liberopro()
    import liberopro.liberopro as lp
    from libero.libero import get_libero_path
    from libero.libero.envs.robots import OnTheGroundPanda
    from robosuite.models.robots.robot_model import REGISTERED_ROBOTS

    assert get_libero_path("init_states").rstrip("/").endswith("libero/libero/init_files")
    assert lp.get_libero_path("init_states").rstrip("/").endswith("liberopro/liberopro/init_files")
    assert REGISTERED_ROBOTS["OnTheGroundPanda"] is OnTheGroundPanda   # LIBERO's, as without LIBERO-PRO


def test_collecting_a_perturbed_suite_is_refused_before_any_work(tmp_path):
    spec = T.get_suite(f"{BASE}_swap")[0]
    with pytest.raises(ValueError, match=r"evaluation only.*train on libero_spatial's demos"):
        collect_task(spec.name, tmp_path / "a", demos_per_task=1, workers=1)
    with pytest.raises(ValueError, match=r"38 task\(s\) of suite 'libero_spatial_swap' are for evaluation only"):
        collect_suite(f"{BASE}_pro", tmp_path / "b", demos_per_task=1, workers=1)   # the base tasks neither
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


# (perturbed suite, task index): the ones the issue found solved with LIBERO-PRO's own env
SOLVED = [("libero_spatial_swap", 0), ("libero_spatial_object", 0), ("libero_object_swap", 0)]


@pytest.mark.parametrize(("suite", "index"), SOLVED)
def test_the_expert_solves_perturbed_init_states_in_uvts_env(suite, index):
    spec = T.get_task(suites.get_task(index, suite).name)
    env = make_env(spec, render=False)   # uvt's env, physics only: the expert needs no frames
    try:
        for i in (0, 1):   # LIBERO-PRO's init states 0 and 1, with the protocol's wait steps
            res = rollout(env, spec.make_expert(env, expert_rng(i)), init_state=spec.init_state(i))
            assert res.success, f"{spec.name}: init state {i} failed after {res.steps} steps"
    finally:
        env.close()


def test_lite_mode_redirects_liberopros_asset_paths_and_restores_them():
    from uvt.sim.libero import lite

    pro.ensure_liberopro()
    mods, bbd = lite._libero_modules("liberopro.liberopro")
    before = [m.absolute_path for m in mods], bbd.DIR_PATH
    assets = lite.build_lite_assets(lite.LiteSettings())   # cached after the first build
    with lite.lite_assets(assets):
        assert all(str(m.absolute_path) == str(assets.libero_root) for m in mods)
        assert bbd.DIR_PATH == str(assets.libero_root / "envs")
    assert ([m.absolute_path for m in mods], bbd.DIR_PATH) == before
