"""Perturbations: each one changes what the policy sees, strength 0 changes nothing, model edits are
re-applied consistently at reset and never leak into a fresh env."""

from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from uvt.core.config import to_plain
from uvt.sim.env import make_env
from uvt.sim.perturb import (
    HELD_OUT_TEMPLATES,
    KINDS,
    CameraPose,
    Colors,
    Compose,
    InitStateNoise,
    InstructionParaphrase,
    Lighting,
    NoPerturbation,
    SensorNoise,
    build_perturbation,
)
from uvt.sim.tasks import get_task

CONF = Path(__file__).resolve().parents[2] / "conf" / "perturbation"
TASK = "Lift"      # the perturbations are task-agnostic; the cheapest scene keeps the test fast
SEED = 3
VISUAL = ("camera", "lighting", "color", "init_state", "sensor_noise")


@pytest.fixture(scope="module")
def env():
    e = make_env(TASK, image_size=64, seed=0)
    yield e
    e.close()


@pytest.fixture(scope="module")
def clean(env):
    """Images, proprio and instruction of the unperturbed env at SEED."""
    env.perturbation = None
    obs = env.reset(seed=SEED)
    return {"images": obs["images"].copy(), "proprio": obs["proprio"].copy(), "instruction": env.instruction}


def _reset_with(env, pert):
    env.perturbation = pert
    try:
        obs = env.reset(seed=SEED)
        return obs["images"].copy(), obs["proprio"].copy(), env.instruction
    finally:
        env.perturbation = None


@pytest.mark.parametrize("kind", VISUAL)
def test_perturbation_changes_images_reapplies_and_restores(env, clean, kind):
    pert = build_perturbation({"kind": kind, "strength": 1.0})
    images, _, _ = _reset_with(env, pert)
    assert images.dtype == np.uint8 and images.shape == clean["images"].shape
    assert np.abs(images.astype(int) - clean["images"]).mean() > 1.0, f"{kind} left the images unchanged"
    # Same seed again: the same draw on top of the restored model, not an edit piled on the last one.
    again, _, _ = _reset_with(env, pert)
    np.testing.assert_array_equal(again, images)
    pert.restore(env)
    back, _, _ = _reset_with(env, None)
    np.testing.assert_array_equal(back, clean["images"])


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_strength_zero_changes_nothing(env, clean, kind):
    pert = build_perturbation({"kind": kind, "strength": 0.0})
    images, proprio, instruction = _reset_with(env, pert)
    np.testing.assert_array_equal(images, clean["images"])
    np.testing.assert_array_equal(proprio, clean["proprio"])
    assert instruction == clean["instruction"]


def test_init_state_noise_moves_robot_and_objects(env, clean):
    _, proprio, _ = _reset_with(env, InitStateNoise(strength=1.0))
    assert not np.allclose(proprio[:3], clean["proprio"][:3], atol=1e-4)   # eef moved with the joints
    cube = env.raw.sim.data.body_xpos[env.raw.cube_body_id].copy()
    _reset_with(env, None)
    clean_cube = env.raw.sim.data.body_xpos[env.raw.cube_body_id]
    assert 1e-4 < np.linalg.norm(cube[:2] - clean_cube[:2]) <= np.sqrt(2) * 0.05 + 1e-6
    assert abs(cube[2] - clean_cube[2]) < 1e-6                                  # still on the table


def test_language_perturbation_rewords_instruction(env, clean):
    task = get_task(TASK)
    _, _, instruction = _reset_with(env, InstructionParaphrase(strength=1.0, mode="paraphrase"))
    assert instruction in task.paraphrases
    _, _, instruction = _reset_with(env, InstructionParaphrase(strength=1.0, mode="template"))
    assert instruction in {t.format(task.instruction) for t in HELD_OUT_TEMPLATES}
    rng = np.random.default_rng(0)
    half = InstructionParaphrase(strength=0.5)
    draws = [half.instruction(task, rng) for _ in range(200)]
    assert 50 < sum(d != task.instruction for d in draws) < 150


def test_a_second_perturbation_restores_the_original_scene(env, clean):
    _reset_with(env, CameraPose(1.0))                     # left applied, never restored
    other = CameraPose(0.5)
    moved, _, _ = _reset_with(env, other)
    assert not np.array_equal(moved, clean["images"])
    other.restore(env)
    back, _, _ = _reset_with(env, None)
    np.testing.assert_array_equal(back, clean["images"])


@pytest.fixture(scope="module")
def second_env():
    # Built on demand, closed at module teardown: closing a robosuite env frees its EGL context and
    # leaves no context current, so a live env closed mid-module would spoil the other env's renders.
    made = []
    yield lambda: made.append(make_env(TASK, image_size=64, seed=0)) or made[-1]
    for e in made:
        e.close()


def test_model_edits_never_leak_into_a_fresh_env(env, clean, second_env):
    # Leave every model-editing perturbation applied on `env`, then build a new unperturbed env.
    mixed = Compose([CameraPose(1.0), Lighting(1.0), Colors(1.0)])
    perturbed, _, _ = _reset_with(env, mixed)
    assert not np.array_equal(perturbed, clean["images"])
    fresh = second_env()
    np.testing.assert_array_equal(fresh.reset(seed=SEED)["images"], clean["images"])
    still, _, _ = _reset_with(env, None)       # the live env keeps its edits until restored
    assert not np.array_equal(still, clean["images"])
    mixed.restore(env)
    back, _, _ = _reset_with(env, None)
    np.testing.assert_array_equal(back, clean["images"])


def test_sensor_noise_modes_on_synthetic_images():
    rng = np.random.default_rng(0)
    obs = {"images": np.full((2, 3, 16, 16), 128, dtype=np.uint8), "proprio": np.zeros(9, np.float32)}
    gauss = SensorNoise(1.0, mode="gaussian").on_obs(obs, rng)["images"]
    assert gauss.dtype == np.uint8 and 20 < gauss.astype(float).std() < 60
    sp = SensorNoise(1.0, mode="salt_pepper").on_obs(obs, rng)["images"]
    hit = (sp != 128).any(axis=1)
    assert 0.05 < hit.mean() < 0.15 and set(np.unique(sp)) <= {0, 128, 255}
    assert (obs["images"] == 128).all()                      # the input is not modified in place
    with pytest.raises(ValueError, match="uint8"):
        SensorNoise(0.5).on_obs({"images": np.zeros((2, 16, 16, 3), np.float32)}, rng)


def test_every_config_file_builds_its_kind():
    files = sorted(CONF.glob("*.yaml"))
    assert {f.stem for f in files} == set(KINDS)
    for f in files:
        pert = build_perturbation(to_plain(OmegaConf.load(f), resolve=False))
        assert pert.kind == f.stem and 0.0 <= pert.strength <= 1.0


def test_build_perturbation_inputs_and_errors():
    assert isinstance(build_perturbation(None), NoPerturbation)
    cam = CameraPose(0.2)
    assert build_perturbation(cam) is cam
    lit = build_perturbation({"kind": "lighting", "strength": 0.3, "max_gain": 2.0})
    assert isinstance(lit, Lighting) and lit.strength == 0.3 and lit.max_gain == 2.0
    both = build_perturbation({"compose": [{"kind": "camera", "strength": 0.5}, {"kind": "language", "strength": 1.0}]})
    assert [p.kind for p in both.parts] == ["camera", "language"]
    with pytest.raises(ValueError, match="valid kinds"):
        build_perturbation({"kind": "fog", "strength": 0.5})
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        build_perturbation({"kind": "camera", "strength": 1.5})
    with pytest.raises(ValueError, match="valid"):
        SensorNoise(0.5, mode="blur")


def test_unknown_camera_is_named(env):
    with pytest.raises(ValueError, match="no camera 'nope'"):
        _reset_with(env, CameraPose(0.5, cameras=("nope",)))
