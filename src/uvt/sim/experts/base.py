"""Scripted-expert base: phase machines over privileged sim state that emit OSC_POSE deltas.

An expert is a policy to the runner (``reset()``, ``predict_action(obs) -> (1, 1, d)``), so
collection and evaluation drive it exactly like a learned policy. It reads object poses from the
live sim (``env.raw.sim``), never from the images. Demos vary because every episode draws its own
waypoint offsets, speed and action noise from the expert's ``rng``.

Subclasses implement ``plan()`` (draw this episode's parameters; called on the first action of an
episode, i.e. after ``env.reset``) and ``act() -> (d,)`` (one action for the current phase; call
``advance()`` to move to the next phase). ``arm_action`` turns a world-frame pose target into the
controller's scaled delta; ``compose`` lays arm and gripper commands out in robosuite's action order.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

# Top-down grasp: eef z points down, eef x (the finger-closing axis) along world +y.
R_DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
OPEN, CLOSE = -1.0, 1.0


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of(rot: np.ndarray) -> float:
    """Heading of a body's x axis in the world xy plane."""
    return float(np.arctan2(rot[1, 0], rot[0, 0]))


def wrap_angle(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def nearest_symmetric(angle: float, reference: float, period: float) -> float:
    """The angle ``angle + k * period`` closest to ``reference`` (grasp yaw for a symmetric object)."""
    k = np.round((reference - angle) / period)
    return float(angle + k * period)


class Expert:
    """Base class for scripted experts. See the module docstring."""

    max_noise: float = 0.05   # per-episode action-noise std is drawn from U(0, max_noise), scaled units

    def __init__(self, env, rng: np.random.Generator):
        self.env = env
        self.rng = rng
        # (robot, arm name) for every arm, in robosuite's action order
        self.arms = [(robot, arm) for robot in env.raw.robots for arm in robot.arms]
        self.reset()

    # -- policy protocol -------------------------------------------------------------------------
    def reset(self) -> None:
        self._started = False
        self.phase = 0
        self.t = 0
        self.phase_t = 0
        self._eef_hist: list[np.ndarray] = []

    def predict_action(self, obs: dict | None = None) -> np.ndarray:
        """One action as a chunk of length one: (1, 1, d) float32 in robot units."""
        if not self._started:
            self._started = True
            self.noise_std = float(self.rng.uniform(0.0, self.max_noise))
            self.plan()
        self._eef_hist = (self._eef_hist + [np.concatenate([self.eef_pos(i) for i in range(len(self.arms))])])[-8:]
        a = np.asarray(self.act(), dtype=np.float64)
        self.t += 1
        self.phase_t += 1
        a = a + self._noise_mask() * self.rng.normal(0.0, self.noise_std, size=a.shape)
        return np.clip(a, -1.0, 1.0).astype(np.float32)[None, None]

    # -- to implement ----------------------------------------------------------------------------
    def plan(self) -> None:
        """Draw this episode's randomised parameters (the scene is already reset)."""

    def act(self) -> np.ndarray:
        raise NotImplementedError

    # -- phase machine ---------------------------------------------------------------------------
    def advance(self, to: int | None = None) -> None:
        self.phase = self.phase + 1 if to is None else to
        self.phase_t = 0
        self._eef_hist = []

    # -- privileged state ------------------------------------------------------------------------
    @property
    def sim(self):
        """The live MjSim (looked up each time: ``reset_from_xml_string`` replaces it)."""
        return self.env.raw.sim

    def eef_pos(self, i: int = 0) -> np.ndarray:
        robot, arm = self.arms[i]
        return np.array(self.sim.data.site_xpos[robot.eef_site_id[arm]])

    def eef_rot(self, i: int = 0) -> np.ndarray:
        robot, arm = self.arms[i]
        return np.array(self.sim.data.site_xmat[robot.eef_site_id[arm]]).reshape(3, 3)

    def gripper_opening(self, i: int = 0) -> float:
        """Finger joint separation (m); about 0.08 open, near 0 fully closed on nothing."""
        robot, arm = self.arms[i]
        q = self.sim.data.qpos[robot._ref_gripper_joint_pos_indexes[arm]]
        return float(np.sum(np.abs(q)))

    def body_pos(self, name: str) -> np.ndarray:
        return np.array(self.sim.data.body_xpos[self.sim.model.body_name2id(name)])

    def body_rot(self, name: str) -> np.ndarray:
        return np.array(self.sim.data.body_xmat[self.sim.model.body_name2id(name)]).reshape(3, 3)

    def site_pos(self, name: str) -> np.ndarray:
        return np.array(self.sim.data.site_xpos[self.sim.model.site_name2id(name)])

    def joint_qpos(self, name: str) -> float:
        return float(self.sim.data.qpos[self.sim.model.get_joint_qpos_addr(name)])

    # -- commands --------------------------------------------------------------------------------
    def arm_action(self, i: int, target_pos, target_rot=None, gain: float = 1.5, max_step: float = 1.0,
                   rot_gain: float = 1.0) -> np.ndarray:
        """Scaled OSC_POSE delta (6,) that moves arm ``i`` toward a world-frame pose.

        ``gain`` maps the position error to the commanded delta (1.0: aim the controller goal at the
        target); ``max_step`` caps each axis in the controller's input units (1.0 = 5 cm/step).
        ``target_rot=None`` holds the orientation the arm has now.
        """
        robot, arm = self.arms[i]
        ctrl = robot.composite_controller.part_controllers[arm]
        base_rot = np.asarray(ctrl.origin_ori)  # deltas are read in the controller's base frame
        scale = np.asarray(ctrl.output_max, dtype=np.float64) / np.asarray(ctrl.input_max, dtype=np.float64)
        scale = np.broadcast_to(scale, (6,))
        d_pos = base_rot.T @ (gain * (np.asarray(target_pos, dtype=np.float64) - self.eef_pos(i)))
        if target_rot is None:
            d_rot = np.zeros(3)
        else:
            err = Rotation.from_matrix(np.asarray(target_rot) @ self.eef_rot(i).T).as_rotvec()
            d_rot = base_rot.T @ (rot_gain * err)
        out = np.concatenate([d_pos, d_rot]) / scale
        return np.clip(out, -max_step, max_step)

    def compose(self, arm_actions, grippers) -> np.ndarray:
        """Full action vector from per-arm (6,) deltas and per-arm gripper commands (-1 open, +1 close)."""
        if len(arm_actions) != len(self.arms) or len(grippers) != len(self.arms):
            raise ValueError(f"need one arm action and one gripper command per arm ({len(self.arms)})")
        per_robot: dict[int, dict] = {}
        for (robot, arm), a, g in zip(self.arms, arm_actions, grippers):
            d = per_robot.setdefault(id(robot), {"robot": robot, "parts": {}})
            d["parts"][arm] = np.asarray(a, dtype=np.float64)
            d["parts"][f"{arm}_gripper"] = np.array([g], dtype=np.float64)
        vec = [d["robot"].composite_controller.create_action_vector(d["parts"]) for d in per_robot.values()]
        return np.concatenate(vec)

    def _noise_mask(self) -> np.ndarray:
        """Noise on arm dims only: a jittered gripper command would drop objects."""
        parts = [(np.ones(6), np.zeros(1)) for _ in self.arms]
        return self.compose([p[0] for p in parts], [0.0 for _ in parts])

    # -- helpers for subclasses --------------------------------------------------------------------
    def reached(self, target_pos, tol: float = 0.01, i: int = 0) -> bool:
        return bool(np.linalg.norm(np.asarray(target_pos) - self.eef_pos(i)) < tol)

    def stalled(self, steps: int = 6, tol: float = 0.002) -> bool:
        """The arms moved less than ``tol`` over the last ``steps`` steps of this phase (blocked by
        contact, or settled short of a target the controller cannot reach)."""
        if self.phase_t < steps or len(self._eef_hist) < steps:
            return False
        h = np.asarray(self._eef_hist[-steps:])
        return bool(np.max(np.linalg.norm(h - h[-1], axis=1)) < tol)

    def eef_speed(self, i: int = 0) -> float:
        """Distance (m) arm ``i`` moved over the last step."""
        if len(self._eef_hist) < 2:
            return 0.0
        sl = slice(3 * i, 3 * i + 3)
        return float(np.linalg.norm(self._eef_hist[-1][sl] - self._eef_hist[-2][sl]))

    def rot_error(self, i: int = 0, target_rot=None) -> float:
        """Angle (rad) between arm ``i``'s gripper and ``target_rot`` (default ``self.target_rot``)."""
        target_rot = self.target_rot if target_rot is None else target_rot
        return float(Rotation.from_matrix(np.asarray(target_rot) @ self.eef_rot(i).T).magnitude())

    def top_down(self, yaw: float) -> np.ndarray:
        """Gripper pointing down, rotated by ``yaw`` about world z."""
        return rot_z(yaw) @ R_DOWN
