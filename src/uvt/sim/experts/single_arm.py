"""Scripted experts for the ``single_arm`` suite (Panda, OSC_POSE deltas).

Each is a short phase machine over privileged sim state. Per episode they draw approach heights,
grasp offsets, speeds and action noise from ``rng`` so that demonstrations differ.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from uvt.sim.experts.base import CLOSE, OPEN, Expert, nearest_symmetric, rot_z, wrap_angle, yaw_of

Z_AXIS = np.array([0.0, 0.0, 1.0])


class PickExpert(Expert):
    """Shared pick phases: hover over the object, descend, close, lift; subclasses add the rest.

    Subclasses set ``obj_body`` and ``symmetry`` (yaw period of the grasp; 0 = any yaw works) and
    may override ``grasp_point`` / ``grasp_yaw``.
    """

    obj_body: str = ""
    symmetry: float = np.pi / 2
    carry_speed: tuple[float, float] = (0.8, 1.0)   # range of the per-episode max step while holding
    min_hold_opening: float = 0.006   # fingers closer than this hold nothing: the object slipped
    HOVER, DESCEND, GRASP, LIFT = 0, 1, 2, 3

    def plan(self) -> None:
        r = self.rng
        self.hover = r.uniform(0.06, 0.12)        # height above the grasp point before descending
        self.grasp_dz = r.uniform(-0.008, 0.004)  # grasp height offset from the object's grasp point
        self.grasp_dxy = r.uniform(-0.004, 0.004, size=2)
        self.gain = r.uniform(1.2, 2.0)
        self.close_steps = int(r.integers(6, 11))
        self.lift_height = r.uniform(0.08, 0.15)
        self.speed = r.uniform(*self.carry_speed)
        self.rest_z = self.grasp_point()[2]     # the object's height resting on its support
        self.yaw = self.grasp_yaw()
        self.target_rot = self.top_down(self.yaw)
        self.carry_rot_set = False   # PlaceExpert picks its carry orientation once the object is held

    # -- what to grasp -----------------------------------------------------------------------
    def grasp_point(self) -> np.ndarray:
        return self.body_pos(self.obj_body)

    def grasp_yaw(self) -> float:
        """Fingers close along eef x; for yaw ψ of ``top_down`` that is world angle ψ + 90°."""
        if not self.symmetry:
            return 0.0
        obj_yaw = yaw_of(self.body_rot(self.obj_body))
        return wrap_angle(nearest_symmetric(obj_yaw, 0.0, self.symmetry))

    def _grasp_target(self) -> np.ndarray:
        p = self.grasp_point()
        return p + np.array([self.grasp_dxy[0], self.grasp_dxy[1], self.grasp_dz])

    # -- phases ---------------------------------------------------------------------------------
    def pick(self) -> np.ndarray | None:
        """Action for the pick phases, or None once the object is lifted (phase > LIFT)."""
        grasp = self._grasp_target()
        if self.phase == self.HOVER:
            target = grasp + self.hover * Z_AXIS
            a = self.arm_action(0, target, self.target_rot, gain=self.gain)
            if (np.linalg.norm((target - self.eef_pos())[:2]) < 0.01 and abs(target[2] - self.eef_pos()[2]) < 0.02) \
                    or self.phase_t > 60:
                self.advance()
            return self.compose([a], [OPEN])
        if self.phase == self.DESCEND:
            a = self.arm_action(0, grasp, self.target_rot, gain=self.gain, max_step=0.6)
            if self.reached(grasp, 0.008) or self.stalled() or self.phase_t > 40:
                self.advance()
            return self.compose([a], [OPEN])
        if self.phase == self.GRASP:
            a = self.arm_action(0, grasp, self.target_rot, gain=self.gain, max_step=0.3)
            if self.phase_t >= self.close_steps:
                self.lift_from = self.eef_pos()
                self.advance()
            return self.compose([a], [CLOSE])
        if self.gripper_opening() < self.min_hold_opening:
            self.regrasp()
            return self.pick()
        if self.phase == self.LIFT:
            target = self.lift_from + self.lift_height * Z_AXIS
            a = self.arm_action(0, target, self.target_rot, gain=self.gain, max_step=self.speed)
            if target[2] - self.eef_pos()[2] < 0.02 or self.phase_t > 40:
                self.carry_from = self.eef_pos()
                self.advance()
            return self.compose([a], [CLOSE])
        return None

    def regrasp(self) -> None:
        """The object slipped out: start the pick over from where it lies now."""
        self.yaw = self.grasp_yaw()
        self.target_rot = self.top_down(self.yaw)
        self.carry_rot_set = False
        self.advance(self.HOVER)

    def hold(self, grip: float = CLOSE) -> np.ndarray:
        return self.compose([self.arm_action(0, self.eef_pos(), self.target_rot)], [grip])


class LiftExpert(PickExpert):
    obj_body = "cube_main"

    def act(self) -> np.ndarray:
        a = self.pick()
        return a if a is not None else self.hold()


class PlaceExpert(PickExpert):
    """Pick, carry the object over a place point, lower, release, back off.

    Subclasses define ``place_point()`` (where the object's ``place_ref`` point, by default its
    grasp point, should end up) and may set ``release_height`` (how far above it to let go),
    ``min_carry_z``, ``carry_tol`` and ``carry_rots``.
    """

    CARRY, LOWER, RELEASE, RETREAT = 4, 5, 6, 7
    release_height: float = 0.0
    min_carry_z: float = 0.0   # lowest eef height while carrying (clears walls on the way)
    carry_tol: float = 0.008   # xy alignment over the place point before lowering

    def place_ref(self) -> np.ndarray:
        """The point of the held object that must end up on ``place_point``."""
        return self.grasp_point()

    def place_point(self) -> np.ndarray:
        raise NotImplementedError

    def carry_rots(self) -> list[np.ndarray]:
        """Gripper orientations to pass through while carrying, the last one held for placing
        (default: keep the grasp orientation). The controller turns the short way to each one."""
        return [self.target_rot]

    def plan(self) -> None:
        super().plan()
        self.carry_height = self.rng.uniform(0.06, 0.12)
        self.place_dxy = self.rng.uniform(-0.004, 0.004, size=2)
        self.release_steps = int(self.rng.integers(8, 14))

    def _eef_for_place(self) -> np.ndarray:
        """Where the eef must be for the held object's ``place_ref`` to sit on the place point."""
        offset = self.eef_pos() - self.place_ref()   # measured live: the object sits in the hand as grasped
        return self.place_point() + offset + np.array([*self.place_dxy, 0.0])

    def act(self) -> np.ndarray:
        a = self.pick()
        if a is not None:
            return a
        if self.phase == self.CARRY:
            if not self.carry_rot_set:   # once per carry: the hook measures the object as held now
                self.carry_rot_set = True
                self.rot_waypoints = self.carry_rots()
            if len(self.rot_waypoints) > 1 and self.rot_error(0, self.rot_waypoints[0]) < 0.3:
                self.rot_waypoints.pop(0)
            self.target_rot = self.rot_waypoints[0]
            goal = self._eef_for_place()
            z = max(goal[2] + self.carry_height, self.carry_from[2], self.min_carry_z)
            target = np.array([goal[0], goal[1], z])
            if self.eef_pos()[2] < z - 0.03:   # climb before moving sideways
                target[:2] = self.eef_pos()[:2]
            a = self.arm_action(0, target, self.target_rot, gain=self.gain, max_step=self.speed)
            aligned = (np.linalg.norm((goal - self.eef_pos())[:2]) < self.carry_tol and len(self.rot_waypoints) == 1
                       and self.rot_error() < 0.08
                       and self.eef_speed() < 0.002)   # settled, or it overshoots while lowering
            if aligned or self.phase_t > 150:
                self.hold_z = self.eef_pos()[2]
                self.advance()
            return self.compose([a], [CLOSE])
        if self.phase == self.LOWER:
            target = self._eef_for_place() + self.release_height * Z_AXIS
            centred = np.linalg.norm((target - self.eef_pos())[:2]) <= 2 * self.carry_tol
            if centred:
                self.hold_z = min(self.hold_z, self.eef_pos()[2])
            else:
                target[2] = self.hold_z   # off the place point: re-centre at this height before going lower
            a = self.arm_action(0, target, self.target_rot, gain=self.gain, max_step=0.5)
            if self.reached(target, 0.008) or (centred and self.stalled()) or self.phase_t > 80:
                self.advance()
            return self.compose([a], [CLOSE])
        if self.phase == self.RELEASE:
            if self.phase_t >= self.release_steps:
                self.retreat_to = self.eef_pos() + 0.1 * Z_AXIS
                self.advance()
            return self.hold(OPEN)
        a = self.arm_action(0, self.retreat_to, self.target_rot, gain=self.gain)
        return self.compose([a], [OPEN])


class StackExpert(PlaceExpert):
    obj_body = "cubeA_main"
    release_height = 0.01

    def place_point(self) -> np.ndarray:
        env = self.env.raw
        half_a = env.cubeA.size[2]
        half_b = env.cubeB.size[2]
        return self.body_pos("cubeB_main") + (half_a + half_b) * Z_AXIS


class PickPlaceCanExpert(PlaceExpert):
    obj_body = "Can_main"
    symmetry = 0.0   # a cylinder: any yaw grasps it
    release_height = 0.02

    def plan(self) -> None:
        super().plan()
        env = self.env.raw
        self.min_carry_z = env.bin2_pos[2] + self.rng.uniform(0.2, 0.25)   # over the bin walls
        self.bin_margin = self.rng.uniform(0.05, 0.08)                      # can radius is ~3.3 cm

    def place_point(self) -> np.ndarray:
        """The point of the can's compartment nearest the robot, ``bin_margin`` inside its walls: the
        compartment's centre (far corner of the table) is at the edge of the arm's reach."""
        env = self.env.raw
        centre = np.asarray(env.target_bin_placements[env.object_to_id["can"]][:2])
        half = np.asarray(env.bin_size[:2]) / 4            # a compartment is a quarter of the bin
        base = np.asarray(self.arms[0][0].composite_controller.part_controllers["right"].origin_pos[:2])
        xy = np.clip(base, centre - half + self.bin_margin, centre + half - self.bin_margin)
        # both bins have the same floor height, so the can rests at the height it started at
        return np.array([xy[0], xy[1], self.rest_z])


class NutAssemblyRoundExpert(PlaceExpert):
    """Grasp the round nut by its handle, bring the ring's centre over the round peg, drop it down."""

    obj_body = "RoundNut_main"
    max_noise = 0.03        # the ring clears the peg by a few mm only
    carry_speed = (0.5, 0.7)  # held by its handle the nut is a lever: fast moves shake it loose
    carry_tol = 0.003
    release_height = 0.0

    def plan(self) -> None:
        super().plan()
        peg_top = self.body_pos("peg2")[2] + self.env.raw.sim.model.geom_size[self._peg_geom()][1]
        # the handle is level with the ring, so the eef carries it 5-8 cm above the peg top
        self.min_carry_z = peg_top + self.rng.uniform(0.05, 0.08)
        self.handle_cone = self.rng.uniform(np.pi / 6, np.pi / 3)

    def _peg_geom(self) -> int:
        m = self.env.raw.sim.model
        peg = m.body_name2id("peg2")
        return next(g for g in range(m.ngeom) if m.geom_bodyid[g] == peg and m.geom_contype[g])

    def grasp_point(self) -> np.ndarray:
        return self.site_pos("RoundNut_handle_site")

    def place_ref(self) -> np.ndarray:
        return self.site_pos("RoundNut_center_site")

    def grasp_yaw(self) -> float:
        """Fingers close across the handle: perpendicular to the centre->handle direction."""
        d = self.grasp_point() - self.place_ref()
        handle_dir = float(np.arctan2(d[1], d[0]))
        return wrap_angle(nearest_symmetric(handle_dir, 0.0, np.pi))

    def carry_rots(self) -> list[np.ndarray]:
        """Turn the nut so its handle points back toward the robot (within +-``handle_cone``, drawn per
        episode): with the handle on the far side the ring over the peg is out of the arm's reach.

        Of the turns that do this, the smallest one that keeps the wrist joint (Panda joint 7, which
        turns by about minus the gripper's yaw change) 0.7 rad inside its limits; a turn past the limit
        leaves the arm stuck short of the peg. Turns over 2.5 rad go through a halfway orientation
        so the controller takes them the way chosen here.
        """
        d = self.grasp_point() - self.place_ref()
        handle_dir = float(np.arctan2(d[1], d[0]))
        robot = self.arms[0][0]
        j7 = robot._ref_joint_indexes[-1]
        q7 = float(self.sim.data.qpos[robot._ref_joint_pos_indexes[-1]])
        lo, hi = self.sim.model.jnt_range[j7] + np.array([0.7, -0.7])   # the swing to the peg moves it ~0.4 more
        turns = [wrap_angle(want - handle_dir) + k * 2 * np.pi
                 for want in np.pi + np.linspace(-self.handle_cone, self.handle_cone, 9) for k in (-1, 0, 1)]
        overshoot = [max(lo - (q7 - t), (q7 - t) - hi, 0.0) for t in turns]
        turn = min(zip(overshoot, np.abs(turns), turns))[2]
        if abs(turn) > 2.5:
            return [rot_z(turn / 2) @ self.target_rot, rot_z(turn) @ self.target_rot]
        return [rot_z(turn) @ self.target_rot]

    def place_point(self) -> np.ndarray:
        peg = self.body_pos("peg2")
        return np.array([peg[0], peg[1], self.env.raw.table_offset[2] + 0.01])


class DoorExpert(Expert):
    """Grasp the lever, turn it until the latch clears the frame, swing the door open about its hinge.

    The gripper approaches the lever head-on (pointing into the door, fingers closing vertically
    across the bar): a top-down hand is 20 cm wide and hits the door panel. The latch clears the
    frame over the first 0.15 rad of door swing only once the lever is turned past ~1.25 rad (either
    way; checked kinematically); the expert turns it downwards. Both the turn and the pull are arcs
    about the live joint axes (``xanchor``/``xaxis``), stepped a little ahead of the current joint
    angle, with the gripper rotated along.
    """

    HOVER, DESCEND, GRASP, TURN, PULL = 0, 1, 2, 3, 4
    LATCH_CLEAR = 1.35     # rad of lever turn at which the latch clears the frame (joint limit 1.57)

    def plan(self) -> None:
        r = self.rng
        self.standoff = r.uniform(0.07, 0.11)       # in front of the lever before going in
        self.grasp_depth = r.uniform(0.0, 0.01)     # how far past the handle site the fingers reach
        self.grasp_dz = r.uniform(-0.004, 0.004)
        self.grasp_along = r.uniform(-0.01, 0.02)   # where on the lever bar, from the handle site outward
        self.gain = r.uniform(1.2, 1.8)
        self.close_steps = int(r.integers(6, 11))
        self.turn_step = r.uniform(0.12, 0.2)
        self.pull_step = r.uniform(0.06, 0.1)
        m = self.sim.model
        self.latch_j = m.joint_name2id("Door_latch_joint")
        self.hinge_j = m.joint_name2id("Door_hinge")
        latch_rot = self.body_rot("Door_latch")
        self.inward = latch_rot[:, 1]               # from the lever toward the door panel (horizontal)
        self.lever_dir = latch_rot[:, 0]            # from the pivot out along the lever
        # eef z (approach) into the door, eef x (finger closing) vertical: up or down, whichever
        # is the smaller turn from the current hand (the other one winds the wrist half a turn)
        options = [np.column_stack([x, np.cross(self.inward, x), self.inward])
                   for x in (np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0]))]
        self.target_rot = min(options, key=lambda R: self.rot_error(0, R))
        self.turn_sign = self._down_sign()

    # -- joint geometry --------------------------------------------------------------------------
    def _axis(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.sim.data.xanchor[j]), np.array(self.sim.data.xaxis[j])

    def _arc(self, j: int, angle: float, point: np.ndarray) -> tuple[np.ndarray, Rotation]:
        anchor, axis = self._axis(j)
        rot = Rotation.from_rotvec(axis * angle)
        return anchor + rot.apply(point - anchor), rot

    def _down_sign(self) -> float:
        """The lever-turn direction (+-1 about the latch axis) that moves the lever end downwards."""
        p, _ = self._arc(self.latch_j, 0.1, self.site_pos("Door_handle"))
        return 1.0 if p[2] < self.site_pos("Door_handle")[2] else -1.0

    def latch_angle(self) -> float:
        return self.joint_qpos("Door_latch_joint") * self.turn_sign

    def _grasp_target(self) -> np.ndarray:
        return (self.site_pos("Door_handle") + self.grasp_along * self.lever_dir + self.grasp_depth * self.inward
                + np.array([0.0, 0.0, self.grasp_dz]))

    # -- phases ---------------------------------------------------------------------------------
    def act(self) -> np.ndarray:
        if self.phase == self.HOVER:
            target = self._grasp_target() - self.standoff * self.inward
            a = self.arm_action(0, target, self.target_rot, gain=self.gain)
            if (self.reached(target, 0.015) and self.rot_error() < 0.1) or self.phase_t > 60:
                self.advance()
            return self.compose([a], [OPEN])
        if self.phase == self.DESCEND:
            target = self._grasp_target()
            a = self.arm_action(0, target, self.target_rot, gain=self.gain, max_step=0.6)
            if self.reached(target, 0.008) or self.stalled() or self.phase_t > 40:
                self.advance()
            return self.compose([a], [OPEN])
        if self.phase == self.GRASP:
            a = self.arm_action(0, self._grasp_target(), self.target_rot, gain=self.gain, max_step=0.3)
            if self.phase_t >= self.close_steps:
                self.advance()
            return self.compose([a], [CLOSE])
        if self.phase == self.TURN:
            step = float(np.clip(self.LATCH_CLEAR + 0.1 - self.latch_angle(), 0.0, self.turn_step))
            pos, rot = self._arc(self.latch_j, self.turn_sign * step, self.eef_pos())
            a = self.arm_action(0, pos, rot.as_matrix() @ self.eef_rot(), gain=self.gain)
            if self.latch_angle() > self.LATCH_CLEAR or self.phase_t > 60:
                self.advance()
            return self.compose([a], [CLOSE])
        # PULL: swing about the hinge; keep the lever turned while the latch is still near the frame
        pos, rot = self._arc(self.hinge_j, self.pull_step, self.eef_pos())
        target_rot = rot.as_matrix() @ self.eef_rot()
        if self.latch_angle() < self.LATCH_CLEAR:
            extra = float(np.clip(self.LATCH_CLEAR + 0.1 - self.latch_angle(), 0.0, self.turn_step))
            pos, rot2 = self._arc(self.latch_j, self.turn_sign * extra, pos)
            target_rot = rot2.as_matrix() @ target_rot
        a = self.arm_action(0, pos, target_rot, gain=self.gain)
        return self.compose([a], [CLOSE])
