"""Scripted experts for the bimanual suite (TwoArmLift, TwoArmHandover, TwoArmPegInHole).

Each expert reads privileged sim state (object poses, end-effector poses) and walks both arms through
a short list of phases. A phase gives a goal pose (and gripper command) per arm; the expert turns the
pose error into an OSC_POSE delta action (proportional law plus a small clamped integral on position,
which OSC needs to settle on the goal). Demos vary from episode to episode
through randomised waypoint offsets, randomised gains and Gaussian action noise, all drawn from the
``rng`` the expert is built with, so the same seed replays the same episode.

Action layout (robosuite's order, robot0 then robot1): per arm ``[dx, dy, dz, dax, day, daz]`` in the
robot base frame, scaled to [-1, 1] (OSC_POSE maps 1 to 5 cm / 0.5 rad), followed by a gripper command
(-1 open, +1 closed) on arms that have one. The bimanual suite uses env_configuration="parallel", where
both bases are unrotated, so the base frame is the world frame.

Run ``python -m uvt.sim.experts.bimanual --episodes 50`` to measure each expert's success rate.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from uvt.sim.experts.base import CLOSE, OPEN, Expert, nearest_symmetric

# OSC_POSE output limit of robosuite's default Panda controller: position action 1.0 == 5 cm per step.
OSC_POS_SCALE = 0.05
INTEGRAL_GAIN = 0.1      # per step, on the position error (m)
INTEGRAL_LIMIT = 0.02    # m, anti-windup clamp per axis


def wrap_half_turn(angle: float) -> float:
    """Wrap to [-pi/2, pi/2): a parallel gripper is symmetric under a half turn about its axis."""
    return float((angle + np.pi / 2) % np.pi - np.pi / 2)


@dataclass
class ArmGoal:
    pos: np.ndarray          # world position of the grip site
    rot: np.ndarray          # world orientation (3x3) of the grip site
    grip: float = OPEN       # ignored for arms without a gripper


@dataclass
class Phase:
    name: str
    goals: Callable[[], Sequence[ArmGoal]]   # one goal per arm
    max_steps: int
    min_steps: int = 0        # e.g. let the fingers close before moving on
    pos_tol: float = 0.01     # m, every arm
    rot_tol: float = 0.05     # rad, every arm
    track: bool = False       # re-evaluate goals every step (follow a moving object) instead of once
    max_step: float = 1.0     # cap on the translation action (1.0 = 5 cm per step): slow, careful moves


class BimanualPhaseExpert(Expert):
    """Both arms walk one shared list of phases; a phase ends when every arm reached its goal (after
    ``min_steps``) or after ``max_steps``. Subclasses implement ``phases()``, called once per episode
    after the reset, with the scene in place."""

    def plan(self) -> None:
        # Per-episode gain: operators move at different speeds, so should the demos.
        self.gain = float(self.rng.uniform(1.2, 2.0))
        self._phases = self.phases()
        self._goals = self._phases[0].goals()
        self._integral = np.zeros((len(self.arms), 3))

    def phases(self) -> list[Phase]:
        raise NotImplementedError

    @property
    def phase_name(self) -> str:
        """Name of the current phase ("" before the first action of an episode)."""
        if not self._started:
            return ""
        return self._phases[min(self.phase, len(self._phases) - 1)].name

    def act(self) -> np.ndarray:
        while True:
            ph = self._phases[self.phase]
            if ph.track:
                self._goals = ph.goals()
            done = self.phase_t >= ph.max_steps or (self.phase_t >= ph.min_steps and self._reached(ph))
            if not done or self.phase == len(self._phases) - 1:
                break
            self.advance()
            self._goals = self._phases[self.phase].goals()
            self._integral[:] = 0.0
        arms = [self._move(i, g, ph.max_step) for i, g in enumerate(self._goals)]
        return self.compose(arms, [g.grip for g in self._goals])

    def _move(self, i: int, goal: ArmGoal, cap: float) -> np.ndarray:
        err = goal.pos - self.eef_pos(i)
        # OSC without an integral term settles short of the goal where gravity loads the arm (about
        # 1 cm with the arm stretched out): a small, clamped integral removes that offset.
        self._integral[i] = np.clip(self._integral[i] + INTEGRAL_GAIN * err, -INTEGRAL_LIMIT, INTEGRAL_LIMIT)
        # Scale the whole translation, not each axis: per-axis clipping bends straight-line moves
        # (a peg sliding off the hole axis).
        step = self.gain * err + self._integral[i]
        limit = cap * OSC_POS_SCALE
        if np.max(np.abs(step)) > limit:
            step *= limit / np.max(np.abs(step))
        return self.arm_action(i, self.eef_pos(i) + step, goal.rot, gain=1.0, max_step=1.0)

    def _reached(self, ph: Phase) -> bool:
        for i, g in enumerate(self._goals):
            if np.linalg.norm(g.pos - self.eef_pos(i)) > ph.pos_tol:
                return False
            if _angle_between(g.rot, self.eef_rot(i)) > ph.rot_tol:
                return False
        return True


def _angle_between(r1: np.ndarray, r2: np.ndarray) -> float:
    cos = (np.trace(r1 @ r2.T) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


# ------------------------------------------------------------------------------------------------
# TwoArmLift (~ Lift Pot): each arm grasps its handle, both lift together.
# ------------------------------------------------------------------------------------------------
class TwoArmLiftExpert(BimanualPhaseExpert):
    def phases(self) -> list[Phase]:
        env = self.env.raw
        h0 = np.array(env._handle0_xpos)
        h1 = np.array(env._handle1_xpos)
        handles = [h0, h1] if h0[1] <= h1[1] else [h1, h0]   # robot0 sits at -y, takes the -y handle
        across = handles[1] - handles[0]
        # top_down(0) closes the fingers along world y; turn them onto the handle-to-handle axis so
        # they close across each handle bar.
        yaw = wrap_half_turn(np.arctan2(across[1], across[0]) - np.pi / 2)
        rots = [self.top_down(yaw)] * 2
        hover = self.rng.uniform(0.08, 0.12)
        depth = [self.rng.uniform(-0.012, 0.0) for _ in range(2)]     # how deep on the bar
        lift = self.rng.uniform(0.22, 0.28)

        def at(dz, grip, extra=(0.0, 0.0)):
            return lambda: [ArmGoal(handles[a] + np.array([0.0, 0.0, dz + extra[a]]), rots[a], grip) for a in range(2)]

        return [
            Phase("approach", at(hover, OPEN), max_steps=80, pos_tol=0.006),
            Phase("descend", at(0.0, OPEN, depth), max_steps=60, pos_tol=0.006),
            Phase("grasp", at(0.0, CLOSE, depth), min_steps=12, max_steps=12),
            Phase("lift", at(lift, CLOSE, depth), max_steps=120, pos_tol=0.02),
            Phase("hold", at(lift, CLOSE, depth), max_steps=10_000),
        ]


# ------------------------------------------------------------------------------------------------
# TwoArmHandover (~ Plate Handover): the right arm (robot0) picks the hammer up by the handle, turns
# it so the handle points at the left arm (robot1), which grasps the free half; then robot0 lets go.
# ------------------------------------------------------------------------------------------------
HEAD_MARGIN = (0.032, 0.042)       # m, grasp-point distance from the handle's head end
FREE_END_MARGIN = (0.012, 0.02)    # m, from the bare end
HANDOVER_TILT = (0.35, 0.6)        # rad, robot1's lean about its finger-closing axis


class TwoArmHandoverExpert(BimanualPhaseExpert):
    def _handle(self):
        """Handle centre and unit axis (hammer body z, from the handle towards the head)."""
        env = self.env.raw
        centre = np.array(self.sim.data.geom_xpos[env.hammer_handle_geom_id])
        axis = np.array(self.sim.data.body_xmat[env.hammer_body_id]).reshape(3, 3)[:, 2]
        return centre, axis

    def phases(self) -> list[Phase]:
        env = self.env.raw
        half_len = env.hammer.handle_length / 2
        centre, axis = self._handle()
        # Grasp yaw closes the fingers across the handle; of the two equivalent yaws take the one in
        # [-45, 135) deg: robot0's wrist can then turn to +90 deg (handle along y) without hitting its
        # joint limit, and every turn is shorter than 180 deg (no ambiguous rotation direction).
        yaw0 = float((np.arctan2(axis[1], axis[0]) + np.pi / 4) % np.pi - np.pi / 4)
        # The hand's x axis lies along the handle; at yaw +90 deg it points at robot1 (+y). robot0 grasps
        # the half behind it, robot1 the half ahead of it.
        free = np.array([np.cos(yaw0), np.sin(yaw0), 0.0])
        toward = np.sign(free @ axis)                          # +1 when `free` runs towards the head
        # Grasp margins from the handle ends: the head end needs more room, its head and claw are
        # wider than the handle and would block the fingers.
        m0, m1 = (self.rng.uniform(*(HEAD_MARGIN if end > 0 else FREE_END_MARGIN)) for end in (-toward, toward))
        s0 = -toward * (half_len - m0)                         # robot0 grasp, along +axis from the centre
        s1 = toward * (half_len - m1)                          # robot1 grasp
        grasp0 = centre + s0 * axis
        rot0_grasp, rot0_hand = self.top_down(yaw0), self.top_down(np.pi / 2)
        home1 = self.eef_pos(1)
        hover = self.rng.uniform(0.07, 0.11)
        depth = self.rng.uniform(-0.01, 0.0)
        # Hand the hammer over midway between the bases (y = 0 between the two grasps), close to the
        # bases in x: both arms reach about 0.6 m sideways there.
        sep = abs(s1 - s0)
        meet = np.array([self.rng.uniform(-0.2, -0.1), -sep / 2 + self.rng.uniform(-0.03, 0.03),
                         self.rng.uniform(1.0, 1.08)])
        lift0 = grasp0 + np.array([0.0, 0.0, self.rng.uniform(0.12, 0.18)])

        rot1 = self.top_down(-np.pi / 2)
        # robot1 comes in tilted about its finger-closing axis, hand leaning away from robot0's hand:
        # two upright hands side by side on a short handle collide.
        tilt = self.rng.uniform(*HANDOVER_TILT)

        def robot1_goal(back, grip):
            # robot1's grasp on the handle as it is now (robot0 may sway or lag in yaw), `back` m
            # out along the approach direction
            c, a = self._handle()
            yaw1 = nearest_symmetric(float(np.arctan2(a[1], a[0])), -np.pi / 2, np.pi)
            upright = self.top_down(yaw1)
            closing, approach = upright[:, 0], upright[:, 2]
            onward = np.sign(s1 - s0) * a                      # along the handle, from robot0's grasp to robot1's
            angle = -tilt * np.sign(np.cross(closing, approach) @ onward)
            rot = Rotation.from_rotvec(closing * angle).as_matrix() @ upright
            return ArmGoal(c + s1 * a - rot[:, 2] * (back + depth), rot, grip)

        hold1 = lambda: ArmGoal(home1, rot1, OPEN)  # noqa: E731
        p0 = lambda pos, rot, g: ArmGoal(np.asarray(pos, dtype=float), rot, g)  # noqa: E731
        away0 = meet + np.array([0.0, -0.12, 0.10])
        return [
            Phase("approach", lambda: [p0(grasp0 + [0, 0, hover], rot0_grasp, OPEN), hold1()],
                  max_steps=80, pos_tol=0.006),
            Phase("descend", lambda: [p0(grasp0 + [0, 0, depth], rot0_grasp, OPEN), hold1()],
                  max_steps=60, pos_tol=0.006),
            Phase("grasp", lambda: [p0(grasp0 + [0, 0, depth], rot0_grasp, CLOSE), hold1()],
                  min_steps=15, max_steps=15),
            Phase("lift", lambda: [p0(lift0, rot0_grasp, CLOSE), hold1()], max_steps=60, pos_tol=0.02),
            Phase("present", lambda: [p0(meet, rot0_hand, CLOSE), hold1()],
                  max_steps=120, pos_tol=0.01, rot_tol=0.05),
            Phase("reach", lambda: [p0(meet, rot0_hand, CLOSE), robot1_goal(hover, OPEN)],
                  max_steps=120, pos_tol=0.015, track=True),
            Phase("take", lambda: [p0(meet, rot0_hand, CLOSE), robot1_goal(0.0, OPEN)],
                  max_steps=60, pos_tol=0.006, track=True),
            Phase("close", lambda: [p0(meet, rot0_hand, CLOSE), robot1_goal(0.0, CLOSE)],
                  min_steps=15, max_steps=15),
            Phase("release", lambda: [p0(meet, rot0_hand, OPEN), robot1_goal(0.0, CLOSE)],
                  min_steps=10, max_steps=10),
            Phase("retreat", lambda: [p0(away0, rot0_hand, OPEN), robot1_goal(0.0, CLOSE)],
                  max_steps=10_000),
        ]


# ------------------------------------------------------------------------------------------------
# TwoArmPegInHole (~ Close Marker): robosuite welds the peg to robot0's hand and the plate with the
# hole to robot1's hand. robot1 brings the hole to a meeting point, tilting the plate part of the way;
# robot0 turns the peg onto the hole axis well back from it, closes in to a stand-off in front of the
# hole, then pushes the peg in along the axis.
# ------------------------------------------------------------------------------------------------
def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector a onto unit vector b."""
    axis = np.cross(a, b)
    sin, cos = np.linalg.norm(axis), float(np.clip(a @ b, -1.0, 1.0))
    if sin < 1e-9:
        if cos > 0:
            return np.eye(3)
        normal = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return Rotation.from_rotvec(normal / np.linalg.norm(normal) * np.pi).as_matrix()   # half turn
    return Rotation.from_rotvec(axis / sin * np.arctan2(sin, cos)).as_matrix()


def _rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


# The plate's hole is centred at (0.11, 0, 0) in the plate body frame (robosuite's plate-with-hole.xml).
HOLE_CENTRE_IN_PLATE = np.array([0.11, 0.0, 0.0])
PLATE_TILT = (0.25, 0.6)                                          # rad
HOLE_MEETING_BOX = ((-0.16, -0.06), (0.03, 0.12), (1.0, 1.1))     # m, world x, y, z ranges of the hole centre


class TwoArmPegInHoleExpert(BimanualPhaseExpert):
    def _peg(self):
        env = self.env.raw
        return (np.array(self.sim.data.body_xpos[env.peg_body_id]),
                np.array(self.sim.data.body_xmat[env.peg_body_id]).reshape(3, 3)[:, 2])

    def _hole(self):
        """Hole centre and the plate normal (world)."""
        env = self.env.raw
        rot = np.array(self.sim.data.body_xmat[env.hole_body_id]).reshape(3, 3)
        return np.array(self.sim.data.body_xpos[env.hole_body_id]) + rot @ HOLE_CENTRE_IN_PLATE, rot[:, 2]

    def phases(self) -> list[Phase]:
        peg_pos, peg_axis = self._peg()
        hole, normal = self._hole()
        r0, r1 = self.eef_rot(0), self.eef_rot(1)
        peg_in_eef = r0.T @ (peg_pos - self.eef_pos(0))
        axis_in_eef = r0.T @ peg_axis
        hole_in_eef = r1.T @ (hole - self.eef_pos(1))
        # The peg points along its +axis (out of the hand); it must enter along u, the hole normal
        # oriented from robot0's side into the plate.
        sign = np.sign(normal @ (hole - peg_pos))

        # robot1: bring the hole towards the middle and tilt the plate about world x, turning its
        # normal down towards the peg (which starts pointing down), so each wrist turns part of the way.
        tilt = self.rng.uniform(*PLATE_TILT) * -np.sign(sign * normal[1])
        rot1 = _rot_x(tilt) @ r1
        hole_goal = np.array([self.rng.uniform(*r) for r in HOLE_MEETING_BOX])
        eef1_goal = hole_goal - rot1 @ hole_in_eef
        standoff = self.rng.uniform(0.22, 0.28)   # peg centre before the plate: t > 0.14, not inserted yet
        retreat = self.rng.uniform(0.08, 0.12)
        depth = self.rng.uniform(0.0, 0.06)       # final peg centre before the plate (robosuite: t <= 0.14)

        def robot0_goal(dist):
            # peg pose aligned with the hole as it is now (robot1 still settling), peg centre `dist` short of it
            h, n = self._hole()
            u = sign * n
            rot0 = _rotation_between(self.eef_rot(0) @ axis_in_eef, u) @ self.eef_rot(0)
            return ArmGoal(h - dist * u - rot0 @ peg_in_eef, rot0)

        present = ArmGoal(eef1_goal, rot1)
        return [
            # the hole must be still before robot0 lines up with it
            Phase("present", lambda: [ArmGoal(self.eef_pos(0), self.eef_rot(0)), present],
                  max_steps=80, pos_tol=0.006, rot_tol=0.03),
            # turn the peg onto the hole axis well back from the plate, so the swinging peg cannot clip it
            Phase("orient", lambda: [robot0_goal(standoff + retreat), present], max_steps=100, pos_tol=0.02,
                  rot_tol=0.05, track=True),
            Phase("align", lambda: [robot0_goal(standoff), present], max_steps=150, min_steps=5, pos_tol=0.004,
                  rot_tol=0.02, track=True),
            Phase("insert", lambda: [robot0_goal(depth), present], max_steps=10_000, track=True, max_step=0.3),
        ]


# ------------------------------------------------------------------------------------------------
# Measurement
# ------------------------------------------------------------------------------------------------
EXPERTS = {
    "TwoArmLift": TwoArmLiftExpert,
    "TwoArmHandover": TwoArmHandoverExpert,
    "TwoArmPegInHole": TwoArmPegInHoleExpert,
}


def measure(task_names: Sequence[str], episodes: int, seed: int = 0, env_instances: int = 5,
            perturbation: dict | None = None) -> dict[str, dict]:
    """Physics-only rollouts of each task's expert through the project's runner (episode seeds and
    expert streams as in collection). Episodes are spread over ``env_instances`` envs built with
    seeds ``seed + j``, because robosuite draws some object dimensions (the hammer) once per env.
    ``perturbation``: a ``uvt.sim.perturb.build_perturbation`` config (e.g. initial-state noise).
    "half_only": the half-success predicate held at some step and the episode did not succeed."""
    from uvt.sim.env import make_env
    from uvt.sim.perturb import build_perturbation
    from uvt.sim.runner import episode_seed, expert_rng, rollout
    from uvt.sim.tasks import get_task

    if episodes < 1 or env_instances < 1:
        raise ValueError(f"episodes and env_instances must be >= 1, got {episodes}, {env_instances}")
    out = {}
    for name in task_names:
        spec = get_task(name)
        rows = []
        for j in range(min(env_instances, episodes)):
            env = make_env(spec, render=False, seed=seed + j, perturbation=build_perturbation(perturbation))
            for i in range(j, episodes, env_instances):
                ep = episode_seed(seed, name, i)
                rows.append((i, rollout(env, spec.make_expert(env, expert_rng(ep)), seed=ep)))
            env.close()
        rows.sort(key=lambda r: r[0])
        res = [r for _, r in rows]
        wins = [r.steps for r in res if r.success]
        out[name] = {
            "episodes": episodes,
            "success": len(wins) / episodes,
            "half_only": float(np.mean([r.half_success and not r.success for r in res])),
            "mean_steps_success": float(np.mean(wins)) if wins else float("nan"),
            "max_steps_success": int(max(wins, default=0)),
            "failed": [(i, r.reason) for i, r in rows if not r.success],
        }
    return out


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Success rate of the bimanual scripted experts (physics only).")
    p.add_argument("--tasks", nargs="+", default=list(EXPERTS), choices=list(EXPERTS))
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=0, help="base seed (episode seeds derive from it)")
    p.add_argument("--env-instances", type=int, default=5, help="envs the episodes are spread over")
    p.add_argument("--perturb", default=None, help="perturbation kind (uvt.sim.perturb.KINDS), e.g. init_state")
    p.add_argument("--strength", type=float, default=1.0, help="strength of --perturb")
    args = p.parse_args(argv)
    pert = None if args.perturb is None else {"kind": args.perturb, "strength": args.strength}
    res = measure(args.tasks, args.episodes, args.seed, args.env_instances, pert)
    print("| task | episodes | success | half, not full | steps to success (mean / max) | failed (episode, reason) |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, r in res.items():
        print(f"| {name} | {r['episodes']} | {100 * r['success']:.0f} % | {100 * r['half_only']:.0f} % "
              f"| {r['mean_steps_success']:.0f} / {r['max_steps_success']} | {r['failed']} |")


if __name__ == "__main__":
    main()
