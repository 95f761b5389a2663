"""LIBERO-Plus-style perturbations for evaluation: camera pose, lighting, colours, initial state,
sensor noise and instruction paraphrase.

A perturbation is duck-typed; ``uvt.sim.env.SimEnv`` calls whichever hooks it has:

* ``on_reset(sim_env, rng)`` after every ``reset`` (the env then runs ``sim.forward()`` and re-reads
  the observation);
* ``on_obs(obs, rng) -> obs`` on every observation (``obs["images"]`` uint8 (V, 3, H, W));
* ``instruction(task, rng) -> str`` once per episode.

Every kind has a ``strength`` in [0, 1] that scales its magnitude linearly from "no change" (0) to the
maximum named in its class (1). All randomness comes from the ``rng`` the env passes (seeded by the
episode seed), so an episode replays exactly.

Perturbations that edit the MuJoCo model (camera, lighting, colours) record the original values of the
fields they touch the first time any perturbation meets a model and restore them before each new draw:
robosuite envs here use ``hard_reset=False``, so the model survives ``reset`` and edits would
otherwise pile up. ``restore(env)``
puts the model back for good (call it before reusing a live env unperturbed). A fresh env builds a
fresh model, so nothing leaks into it.

``build_perturbation({"kind": "camera", "strength": 0.5})`` or a Hydra node with ``_target_`` (see
``conf/perturbation/*.yaml``) builds one.
"""

from __future__ import annotations

import weakref
from collections.abc import Mapping, Sequence
from typing import Any

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation


def _check_strength(strength: float) -> float:
    s = float(strength)
    if not 0.0 <= s <= 1.0:
        raise ValueError(f"perturbation strength must be in [0, 1], got {strength!r}")
    return s


def _random_rotation(rng: np.random.Generator, max_angle: float) -> Rotation:
    """A rotation about a uniformly random axis by an angle uniform in [0, max_angle]."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return Rotation.from_rotvec(axis * rng.uniform(0.0, max_angle))


class Perturbation:
    """Base: no effect. Subclasses override the hooks they need."""

    kind = "none"

    def __init__(self, strength: float = 0.0):
        self.strength = _check_strength(strength)

    def on_reset(self, sim_env, rng: np.random.Generator) -> None:
        pass

    def on_obs(self, obs: dict, rng: np.random.Generator) -> dict:
        return obs

    def instruction(self, task, rng: np.random.Generator) -> str:
        return task.instruction

    def restore(self, sim_env) -> None:
        """Undo any model edit on ``sim_env`` (no-op for perturbations that edit none)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(strength={self.strength})"


class NoPerturbation(Perturbation):
    """The unperturbed evaluation, as an explicit config choice."""

    def __init__(self, strength: float = 0.0):
        super().__init__(strength)


# The model's own values of every field any perturbation has touched, keyed by the model: shared by
# all perturbation objects, so a second perturbation on an already edited env still restores the
# original scene, not the first one's edit.
_PRISTINE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


class ModelEditPerturbation(Perturbation):
    """Edits fields of ``sim.model``; records their original values the first time any perturbation
    meets the model and restores them before each draw.

    Subclasses list the fields they touch in ``fields`` (dotted for nested ones, e.g.
    ``vis.headlight.ambient``) and implement ``apply``.
    """

    fields: tuple[str, ...] = ()

    def _model(self, sim_env):
        return sim_env.raw.sim.model

    def restore(self, sim_env) -> None:
        model = self._model(sim_env)
        pristine = _PRISTINE.get(model, {})
        for name in self.fields:
            if name in pristine:
                _set_field(model, name, pristine[name])

    def on_reset(self, sim_env, rng: np.random.Generator) -> None:
        model = self._model(sim_env)
        pristine = _PRISTINE.setdefault(model, {})
        for name in self.fields:
            pristine.setdefault(name, np.array(_get_field(model, name)))
        self.restore(sim_env)
        if self.strength > 0.0:
            self.apply(sim_env, model, rng)

    def apply(self, sim_env, model, rng: np.random.Generator) -> None:
        raise NotImplementedError


def _get_field(model, name: str):
    obj = model
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


def _set_field(model, name: str, value) -> None:
    *path, last = name.split(".")
    obj = model
    for part in path:
        obj = getattr(obj, part)
    getattr(obj, last)[...] = value


class CameraPose(ModelEditPerturbation):
    """Moves and turns fixed cameras (LIBERO-Plus "camera viewpoint").

    At strength 1: position offset uniform in +-``max_shift`` m per axis, a rotation of up to
    ``max_angle`` rad about a random axis, field of view +-``max_fovy`` deg. ``cameras=None`` takes
    every camera the env renders that is fixed in the world (eye-in-hand cameras move with the robot
    and are left alone).
    """

    kind = "camera"
    fields = ("cam_pos", "cam_quat", "cam_fovy")

    def __init__(self, strength: float = 0.5, cameras: Sequence[str] | None = None, max_shift: float = 0.10,
                 max_angle: float = 0.26, max_fovy: float = 8.0):
        super().__init__(strength)
        self.cameras = None if cameras is None else tuple(cameras)
        self.max_shift, self.max_angle, self.max_fovy = float(max_shift), float(max_angle), float(max_fovy)

    def _camera_ids(self, sim_env, model) -> list[int]:
        m = model._model
        if self.cameras is None:
            ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, c) for c in getattr(sim_env, "cameras", ())]
            return [i for i in ids if i >= 0 and m.cam_bodyid[i] == 0]   # body 0: the world
        ids = []
        for name in self.cameras:
            cid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, name)
            if cid < 0:
                valid = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(m.ncam)]
                raise ValueError(f"CameraPose: no camera {name!r} in the model; valid: {valid}")
            ids.append(cid)
        return ids

    def apply(self, sim_env, model, rng):
        s = self.strength
        for cid in self._camera_ids(sim_env, model):
            model.cam_pos[cid] += rng.uniform(-1.0, 1.0, 3) * s * self.max_shift
            w, x, y, z = model.cam_quat[cid]
            rot = _random_rotation(rng, s * self.max_angle) * Rotation.from_quat([x, y, z, w])
            x, y, z, w = rot.as_quat()
            model.cam_quat[cid] = (w, x, y, z)
            model.cam_fovy[cid] += rng.uniform(-1.0, 1.0) * s * self.max_fovy


class Lighting(ModelEditPerturbation):
    """Changes light intensity, colour, direction and position (LIBERO-Plus "light conditions").

    robosuite's arena lights are unnamed, which robosuite's LightingModder cannot address, so the
    light arrays are edited by index. At strength 1: diffuse intensity scaled by a factor in
    [1/``max_gain``, ``max_gain``] with a per-channel tint of +-``max_tint``, direction turned by up
    to ``max_angle`` rad, position moved +-``max_shift`` m, and the headlight's ambient/diffuse
    scaled by the same kind of factor.
    """

    kind = "lighting"
    fields = ("light_diffuse", "light_ambient", "light_specular", "light_dir", "light_pos",
              "vis.headlight.ambient", "vis.headlight.diffuse")

    def __init__(self, strength: float = 0.5, max_gain: float = 3.0, max_tint: float = 0.3,
                 max_angle: float = 0.6, max_shift: float = 0.5):
        super().__init__(strength)
        if max_gain < 1.0:
            raise ValueError(f"Lighting: max_gain must be >= 1, got {max_gain}")
        self.max_gain, self.max_tint = float(max_gain), float(max_tint)
        self.max_angle, self.max_shift = float(max_angle), float(max_shift)

    def _gain(self, rng, size=None):
        return np.exp(rng.uniform(-1.0, 1.0, size) * self.strength * np.log(self.max_gain))

    def apply(self, sim_env, model, rng):
        s = self.strength
        for i in range(model.nlight):
            tint = 1.0 + rng.uniform(-1.0, 1.0, 3) * s * self.max_tint
            model.light_diffuse[i] = np.clip(model.light_diffuse[i] * self._gain(rng) * tint, 0.0, 1.0)
            model.light_specular[i] = np.clip(model.light_specular[i] * self._gain(rng), 0.0, 1.0)
            model.light_dir[i] = _random_rotation(rng, s * self.max_angle).apply(model.light_dir[i])
            model.light_pos[i] += rng.uniform(-1.0, 1.0, 3) * s * self.max_shift
        head = model.vis.headlight
        head.ambient[:] = np.clip(np.asarray(head.ambient) * self._gain(rng), 0.0, 1.0)
        head.diffuse[:] = np.clip(np.asarray(head.diffuse) * self._gain(rng), 0.0, 1.0)


class Colors(ModelEditPerturbation):
    """Recolours the table, arena and objects (LIBERO-Plus "background / object textures").

    robosuite's TextureModder refuses mujoco != 3.1.1, so colours go through ``geom_rgba`` (geoms
    without a material), ``mat_rgba`` (a material's tint, which multiplies its texture) and
    ``mat_texid``. Every scene element not belonging to a robot, gripper or mount gets its own random
    colour c ~ U(0, 1)^3 and its rgb becomes ``(1 - strength) * rgb + strength * c``. A tint alone can
    only darken a texture (a red pot stays red), so each textured material also loses its texture with
    probability ``strength`` and then shows the flat colour. Strength 1: every element a random flat colour.
    """

    kind = "color"
    fields = ("geom_rgba", "mat_rgba", "mat_texid")
    robot_prefixes = ("robot", "gripper", "mount")

    def __init__(self, strength: float = 0.5):
        super().__init__(strength)
        self._targets: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    def _scene_targets(self, model) -> tuple[np.ndarray, np.ndarray]:
        """(geom ids without material, material ids) of the non-robot scene; materials a robot geom
        also uses are left out."""
        if model not in self._targets:
            m = model._model
            geoms, mats, robot_mats = [], set(), set()
            for g in range(m.ngeom):
                body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g]) or ""
                matid = int(m.geom_matid[g])
                if body.startswith(self.robot_prefixes):
                    robot_mats.add(matid)
                elif matid >= 0:
                    mats.add(matid)
                else:
                    geoms.append(g)
            self._targets[model] = (np.array(geoms, dtype=int), np.array(sorted(mats - robot_mats), dtype=int))
        return self._targets[model]

    def apply(self, sim_env, model, rng):
        geoms, mats = self._scene_targets(model)
        s = self.strength
        model.geom_rgba[geoms, :3] = (1 - s) * model.geom_rgba[geoms, :3] + s * rng.uniform(0.0, 1.0, (len(geoms), 3))
        model.mat_rgba[mats, :3] = (1 - s) * model.mat_rgba[mats, :3] + s * rng.uniform(0.0, 1.0, (len(mats), 3))
        drop = mats[rng.random(len(mats)) < s]
        model.mat_texid[drop] = -1
        self._sync_render_context(sim_env)

    def restore(self, sim_env) -> None:
        super().restore(sim_env)
        self._sync_render_context(sim_env)

    @staticmethod
    def _sync_render_context(sim_env) -> None:
        # The offscreen context copies material->texture ids when it is made; rgba is read each frame.
        ctx = getattr(sim_env.raw.sim, "_render_context_offscreen", None)
        if ctx is not None:
            texid = np.asarray(sim_env.raw.sim.model.mat_texid).reshape(-1)
            ctx.con.mat_texid[:texid.size] = texid


class InitStateNoise(Perturbation):
    """Perturbs the initial scene after robosuite's reset (LIBERO-Plus "robot initial state" and
    "object layout").

    At strength 1: every free-floating object is moved +-``max_xy`` m in x and y and turned +-``max_yaw``
    rad about the world z axis (its height is kept, so it stays on its support); every robot arm joint
    is offset +-``max_joint`` rad. Velocities are zeroed. The env runs ``sim.forward()`` afterwards.
    """

    kind = "init_state"

    def __init__(self, strength: float = 0.5, max_xy: float = 0.05, max_yaw: float = 0.5, max_joint: float = 0.1):
        super().__init__(strength)
        self.max_xy, self.max_yaw, self.max_joint = float(max_xy), float(max_yaw), float(max_joint)

    def on_reset(self, sim_env, rng):
        if self.strength == 0.0:
            return
        raw = sim_env.raw
        m, d = raw.sim.model._model, raw.sim.data._data
        s = self.strength
        for j in range(m.njnt):
            if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE:
                continue
            a = m.jnt_qposadr[j]
            d.qpos[a:a + 2] += rng.uniform(-1.0, 1.0, 2) * s * self.max_xy
            w, x, y, z = d.qpos[a + 3:a + 7]
            yaw = Rotation.from_euler("z", rng.uniform(-1.0, 1.0) * s * self.max_yaw)
            x, y, z, w = (yaw * Rotation.from_quat([x, y, z, w])).as_quat()
            d.qpos[a + 3:a + 7] = (w, x, y, z)
            d.qvel[m.jnt_dofadr[j]:m.jnt_dofadr[j] + 6] = 0.0
        for robot in raw.robots:
            idx = np.asarray(robot._ref_joint_pos_indexes)
            lo, hi = m.jnt_range[robot._ref_joint_indexes].T
            noisy = d.qpos[idx] + rng.uniform(-1.0, 1.0, len(idx)) * s * self.max_joint
            limited = m.jnt_limited[robot._ref_joint_indexes].astype(bool)
            d.qpos[idx] = np.where(limited, np.clip(noisy, lo, hi), noisy)
            d.qvel[np.asarray(robot._ref_joint_vel_indexes)] = 0.0
        raw.sim.forward()


class SensorNoise(Perturbation):
    """Corrupts the camera images (LIBERO-Plus "sensor noise").

    ``mode="gaussian"``: additive N(0, (strength * ``max_sigma``)^2) per pixel and channel, in uint8
    intensity units. ``mode="salt_pepper"``: a fraction strength * ``max_fraction`` of pixels set to
    black or white. ``mode="both"``: Gaussian, then salt-and-pepper. ``obs["raw"]`` (privileged
    state for experts) is left as it is.
    """

    kind = "sensor_noise"
    modes = ("gaussian", "salt_pepper", "both")

    def __init__(self, strength: float = 0.5, mode: str = "gaussian", max_sigma: float = 40.0,
                 max_fraction: float = 0.1):
        super().__init__(strength)
        if mode not in self.modes:
            raise ValueError(f"SensorNoise: unknown mode {mode!r}; valid: {self.modes}")
        self.mode, self.max_sigma, self.max_fraction = mode, float(max_sigma), float(max_fraction)

    def on_obs(self, obs, rng):
        if self.strength == 0.0:
            return obs
        images = obs["images"]
        if images.dtype != np.uint8 or images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(
                f"SensorNoise: obs['images'] must be uint8 (V, 3, H, W), got {images.dtype} {images.shape}")
        img = images.astype(np.float32)
        if self.mode in ("gaussian", "both"):
            img += rng.normal(0.0, self.strength * self.max_sigma, img.shape).astype(np.float32)
        if self.mode in ("salt_pepper", "both"):
            v, _, h, w = img.shape
            hit = rng.random((v, 1, h, w)) < self.strength * self.max_fraction
            salt = rng.random((v, 1, h, w)) < 0.5
            img = np.where(hit, np.where(salt, 255.0, 0.0), img)
        out = dict(obs)
        out["images"] = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        return out


# Phrasings never used in training (task paraphrases are used by augmentation): the held-out
# language perturbation wraps the instruction in one of these.
HELD_OUT_TEMPLATES = (
    "please {}",
    "could you {}?",
    "robot, {} now",
    "your job is to {}",
    "i need you to {}",
    "go ahead and {}",
)


class InstructionParaphrase(Perturbation):
    """Rewords the instruction (LIBERO-Plus "language variations").

    With probability ``strength`` an episode gets a reworded instruction, otherwise the canonical one.
    ``mode="paraphrase"``: one of the task's registered paraphrases. ``mode="template"``: the canonical
    instruction wrapped in a held-out template (``HELD_OUT_TEMPLATES``).
    """

    kind = "language"
    modes = ("paraphrase", "template")

    def __init__(self, strength: float = 1.0, mode: str = "paraphrase", templates: Sequence[str] = HELD_OUT_TEMPLATES):
        super().__init__(strength)
        if mode not in self.modes:
            raise ValueError(f"InstructionParaphrase: unknown mode {mode!r}; valid: {self.modes}")
        bad = [t for t in templates if t.count("{}") != 1]
        if bad or not templates:
            raise ValueError(f"InstructionParaphrase: each template needs exactly one '{{}}', got {bad or templates}")
        self.mode, self.templates = mode, tuple(templates)

    def instruction(self, task, rng):
        if self.strength == 0.0 or rng.random() >= self.strength:
            return task.instruction
        if self.mode == "paraphrase":
            return str(task.paraphrases[rng.integers(len(task.paraphrases))])
        return self.templates[rng.integers(len(self.templates))].format(task.instruction)


class Compose(Perturbation):
    """Several perturbations at once, applied in the given order (instruction: the last one that rewords)."""

    kind = "compose"

    def __init__(self, perturbations: Sequence[Perturbation | Mapping[str, Any]]):
        self.parts = [p if isinstance(p, Perturbation) else build_perturbation(p) for p in perturbations]
        super().__init__(max((p.strength for p in self.parts), default=0.0))

    def on_reset(self, sim_env, rng):
        for p in self.parts:
            p.on_reset(sim_env, rng)

    def on_obs(self, obs, rng):
        for p in self.parts:
            obs = p.on_obs(obs, rng)
        return obs

    def instruction(self, task, rng):
        out = task.instruction
        for p in self.parts:
            new = p.instruction(task, rng)
            out = new if new != task.instruction else out
        return out

    def restore(self, sim_env):
        for p in reversed(self.parts):
            p.restore(sim_env)

    def __repr__(self) -> str:
        return f"Compose({self.parts})"


KINDS: dict[str, type[Perturbation]] = {
    cls.kind: cls for cls in (NoPerturbation, CameraPose, Lighting, Colors, InitStateNoise, SensorNoise,
                              InstructionParaphrase)
}


def build_perturbation(cfg: Perturbation | Mapping[str, Any] | None) -> Perturbation:
    """A perturbation from ``None`` (none), an instance, ``{"kind": ..., "strength": ..., **kwargs}``,
    ``{"compose": [cfg, ...]}``, or a Hydra node with ``_target_``."""
    if cfg is None:
        return NoPerturbation()
    if isinstance(cfg, Perturbation):
        return cfg
    if not isinstance(cfg, Mapping):
        raise TypeError(f"perturbation config must be a mapping, a Perturbation or None, got {type(cfg).__name__}")
    cfg = dict(cfg)
    if "_target_" in cfg:
        from hydra.utils import instantiate

        out = instantiate(cfg)
        if not isinstance(out, Perturbation):
            raise TypeError(
                f"perturbation _target_ {cfg['_target_']!r} built a {type(out).__name__}, not a Perturbation")
        return out
    if "compose" in cfg:
        return Compose(cfg["compose"])
    kind = cfg.pop("kind", None)
    if kind not in KINDS:
        raise ValueError(
            f"perturbation config needs 'kind' (or '_target_'); got {kind!r}; valid kinds: {sorted(KINDS)}")
    return KINDS[kind](**cfg)


def image_change_table(task: str = "Lift", strengths: Sequence[float] = (0.25, 0.5, 1.0),
                       seeds: Sequence[int] = (0, 1, 2), image_size: int = 64) -> dict[str, dict[float, float]]:
    """Mean absolute uint8 change of the first reset's images, per kind and strength, against the
    unperturbed env at the same seeds (the language kind changes no pixel and is left out)."""
    from uvt.sim.env import make_env

    env = make_env(task, image_size=image_size, seed=0)
    try:
        clean = {s: env.reset(seed=s)["images"].astype(np.float32) for s in seeds}
        table: dict[str, dict[float, float]] = {}
        for kind in ("camera", "lighting", "color", "init_state", "sensor_noise"):
            table[kind] = {}
            for strength in strengths:
                pert = build_perturbation({"kind": kind, "strength": strength})
                env.perturbation = pert
                diffs = [np.abs(env.reset(seed=s)["images"] - clean[s]).mean() for s in seeds]
                env.perturbation = None
                pert.restore(env)
                table[kind][strength] = float(np.mean(diffs))
        return table
    finally:
        env.close()


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="How much each perturbation changes the rendered images.")
    ap.add_argument("--task", default="Lift")
    ap.add_argument("--strengths", type=float, nargs="+", default=[0.25, 0.5, 1.0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = ap.parse_args()
    tab = image_change_table(args.task, args.strengths, args.seeds)
    print("| kind | " + " | ".join(f"strength {s}" for s in args.strengths) + " |")
    print("| --- |" + " --- |" * len(args.strengths))
    for kind, row in tab.items():
        print(f"| {kind} | " + " | ".join(f"{row[s]:.1f}" for s in args.strengths) + " |")
