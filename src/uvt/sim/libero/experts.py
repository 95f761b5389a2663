"""Scripted experts for LIBERO tasks, from privileged sim state (OSC_POSE deltas + gripper).

An expert is a script: a list of steps (bound methods that return one action and call ``advance()``
when done), run by ``act()``; ``plan()`` draws the episode's parameters and builds the script. What
to move where comes from the task's BDDL goal (``raw.parsed_problem["goal_state"]``), so one class
serves every task of the same kind (``PickPlaceExpert``: all of libero_spatial and libero_object and
six libero_goal tasks; ``TurnOnStoveExpert``; ``OpenDrawerExpert``).

Pick-and-place grasps are top-down. A bowl or plate is held by its rim (one finger inside, one
outside the wall, the closing axis radial), the side toward the robot unless the gripper would meet
something on its way down; any other object is held across its narrower horizontal side, a little
below its top. Carrying climbs over whatever passes under the held object; placing lowers it until
it is just over the support (the target's collision boxes under it) or stops against it, or, into a
container, lets it drop from just above the rim.

``EXPERTS`` maps task names to ``"module:Class"`` strings (what ``TaskSpec.expert`` holds).
"""

from __future__ import annotations

import mujoco
import numpy as np

from uvt.sim.experts.base import CLOSE, OPEN, Expert, nearest_symmetric, rot_z, yaw_of
from uvt.sim.libero import geometry as G

Z = np.array([0.0, 0.0, 1.0])
FINGER_BELOW_SITE = 0.013   # fingertips reach this far below the grip site
FINGER_REACH = 0.07         # an open finger's outer edge, from the grip site along the closing axis


class LiberoExpert(Expert):
    """Script runner and scene queries shared by the LIBERO experts."""

    def reset(self) -> None:
        super().reset()
        self.script: list = []
        self._fresh = True

    def advance(self, to: int | None = None) -> None:
        super().advance(to)
        self._fresh = True

    def entering(self) -> bool:
        """True on the first call of a step (each time the script enters it)."""
        fresh, self._fresh = self._fresh, False
        return fresh

    def act(self) -> np.ndarray:
        if self.phase >= len(self.script):
            return self.compose([self.arm_action(0, self.eef_pos(), self.target_rot)], [OPEN])
        return self.script[self.phase]()

    # -- scene ---------------------------------------------------------------------------------
    @property
    def raw(self):
        return self.env.raw

    def goal(self) -> list[list[str]]:
        return self.raw.parsed_problem["goal_state"]

    def body(self, name: str) -> int:
        return G.root_body(self.raw, name)

    def pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        return G.body_pose(self.sim, self.body(name))

    def aabb(self, name: str, local: bool = False):
        """World box of an object's collision geoms, or (local=True) the box in its own frame."""
        b = self.body(name)
        frame = G.body_pose(self.sim, b) if local else None
        return G.geoms_aabb(self.sim, G.collision_geoms(self.sim.model, b), frame)

    def others(self, *exclude: str) -> list[str]:
        names = [*self.raw.objects_dict, *self.raw.fixtures_dict]
        return [n for n in names if n not in exclude and n not in ("main_table", "floor", "table")]

    def clear_height(self, a_xy, b_xy, radius: float, exclude: tuple[str, ...], stop_short: float = 0.0) -> float:
        """Top of the highest object within ``radius`` of the segment a->b (xy), or -inf; ``stop_short``
        ends the segment that far before b (b's own neighbours are passed vertically)."""
        a, b = np.asarray(a_xy, dtype=np.float64)[:2], np.asarray(b_xy, dtype=np.float64)[:2]
        length = np.linalg.norm(b - a)
        end = b - (b - a) * min(stop_short / max(length, 1e-9), 1.0)
        pts = np.linspace(a, end, 12)
        top = -np.inf
        for n in self.others(*exclude):
            lo, hi = self.aabb(n)
            gap = np.maximum(np.maximum(lo[:2] - pts, pts - hi[:2]), 0.0)   # distance of each point to the box
            if np.min(np.linalg.norm(gap, axis=1)) < radius:
                top = max(top, hi[2])
        return top

    # -- motion --------------------------------------------------------------------------------
    def move(self, target, rot, speed: float, safe_z: float | None = None, gain: float | None = None) -> np.ndarray:
        """Arm delta toward ``target``; with ``safe_z``, climb to it before moving sideways and stay at or
        above it until over the target."""
        p = self.eef_pos()
        goal = np.array(target, dtype=np.float64)
        if safe_z is not None and np.linalg.norm((goal - p)[:2]) > 0.015:
            goal[2] = max(goal[2], safe_z)
            if p[2] < safe_z - 0.015:
                goal[:2] = p[:2] + np.clip(goal[:2] - p[:2], -0.005, 0.005)   # (almost) straight up first
        return self.arm_action(0, goal, rot, gain=self.gain if gain is None else gain, max_step=speed)


class PickPlaceExpert(LiberoExpert):
    """Pick the goal's first object and put it on / in the goal's target (see the module docstring).

    Class attributes override what the goal implies: ``obj``, ``target``, ``relation`` ("on" or "in").
    """

    obj: str | None = None
    target: str | None = None
    relation: str | None = None
    min_hold_opening = 0.002    # fingers closer than this hold nothing
    carry_clearance = (0.04, 0.07)

    def plan(self) -> None:
        if self.obj is None:
            rel, obj, target = self.goal()[0]
            self.obj, self.target, self.relation = obj, target, rel
        r = self.rng
        self.gain = r.uniform(1.2, 1.8)
        self.speed = r.uniform(0.8, 1.0)            # max command while travelling (1.0: ~1.5 cm/step)
        self.hover = r.uniform(0.05, 0.09)          # above the grasp point before descending
        self.close_steps = int(r.integers(2, 5))       # extra steps once the fingers stopped
        self.release_steps = int(r.integers(5, 9))
        self.clearance = r.uniform(*self.carry_clearance)
        self.place_dxy = r.uniform(-0.006, 0.006, size=2)
        self.choose_grasp()
        self.target_rot = self.top_down(self.yaw)
        self.script = [self.approach, self.descend, self.close, self.lift, self.carry, self.lower, self.release,
                       self.retreat]
        self.pick_start = 0

    # -- grasp choice --------------------------------------------------------------------------
    def rim_grasp(self) -> bool:
        """Held by the rim: bowls, and plates (too wide to close around)."""
        return any(k in self.raw.objects_dict[self.obj].category_name for k in ("bowl", "plate", "mug"))

    def choose_grasp(self) -> None:
        """Grasp point in the object's frame (``grasp_local``) and gripper yaw (``yaw``), chosen so that
        the open gripper at the grasp pose touches nothing but the object."""
        lo, hi = self.aabb(self.obj, local=True)
        pos, rot = self.pose(self.obj)
        self.obj_height = hi[2] - lo[2]
        self.obstacles = self.obstacle_boxes()
        if self.rim_grasp():
            radius = 0.5 * min(hi[0] - lo[0], hi[1] - lo[1]) - self.rng.uniform(0.005, 0.008)
            z = hi[2] - self.rng.uniform(0.010, 0.016)
            base = self.arms[0][0].composite_controller.part_controllers["right"].origin_pos
            pref = float(np.arctan2(base[1] - pos[1], base[0] - pos[0])) + self.rng.uniform(-0.5, 0.5)
            candidates = [pref + d for d in sorted(np.linspace(-np.pi, np.pi, 37)[:-1], key=abs)]
            for phi in candidates:   # the rim point toward the robot, else the nearest one that is free
                u = np.array([np.cos(phi), np.sin(phi), 0.0])
                if self.gripper_clear(pos + radius * u + (rot @ [0, 0, z])[2] * Z, phi):
                    break
            else:
                phi = pref
            u = rot.T @ np.array([np.cos(phi), np.sin(phi), 0.0])
            self.grasp_local = np.array([u[0] * radius, u[1] * radius, z])
            closing = phi   # world angle of the closing axis: radial
        else:
            centre = 0.5 * (lo + hi)
            depth = self.rng.uniform(0.012, 0.02)   # the palm is ~2.4 cm above the grip site
            z = max(hi[2] - depth, lo[2] + FINGER_BELOW_SITE + 0.002)   # fingertips stay off the support
            self.grasp_local = np.array([centre[0], centre[1], z]) + np.array([*self.rng.uniform(-0.003, 0.003, 2), 0])
            narrow_x = (hi[0] - lo[0]) <= (hi[1] - lo[1])
            closing = yaw_of(rot) + (0.0 if narrow_x else np.pi / 2)   # close across the narrower side
        # top_down(yaw) closes along world angle yaw + 90 deg; the gripper is symmetric under a half turn:
        # take the yaw nearest the hand's (kept within +-1.2 rad of the start, far from the wrist's limits)
        now = float(np.clip(yaw_of(self.eef_rot()) - np.pi / 2, -1.2, 1.2))
        self.yaw = nearest_symmetric(closing - np.pi / 2, now, np.pi)

    def obstacle_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """World boxes (lo, hi), (N, 3) each, of every collision geom of the scene's objects and fixtures
        except the held object (the table and floor are not among them)."""
        boxes = [G.geoms_aabb(self.sim, [g]) for n in self.others(self.obj)
                 for g in G.collision_geoms(self.sim.model, self.body(n))]
        if not boxes:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return np.array([b[0] for b in boxes]), np.array([b[1] for b in boxes])

    def gripper_clear(self, site, closing: float, margin: float = 0.008) -> bool:
        """The open gripper can come straight down to its grip site at ``site``, fingers closing along
        world angle ``closing``, without meeting an obstacle box: nothing stands above the fingers
        (3.5-6.8 cm out along the closing axis, from their tips) or the hand (+-10 cm, from 2.4 cm
        above the site)."""
        c = np.array([np.cos(closing), np.sin(closing), 0.0])
        n = np.array([-c[1], c[0], 0.0])
        pts = [site + a * c + w * n - FINGER_BELOW_SITE * Z for a in (-0.068, -0.05, -0.035, 0.035, 0.05, 0.068)
               for w in (-0.01, 0.0, 0.01)]
        pts += [site + a * c + w * n + 0.024 * Z for a in np.linspace(-0.1, 0.1, 9) for w in (-0.03, 0.0, 0.03)]
        p = np.asarray(pts)[:, None, :]
        lo, hi = self.obstacles
        inside = np.all((p[..., :2] > lo[None, :, :2] - margin) & (p[..., :2] < hi[None, :, :2] + margin), axis=-1)
        # the gripper comes down from above: anything over a point and under the hand's top (12.6 cm over
        # the site) blocks
        above = (hi[None, :, 2] > p[..., 2] - 0.005) & (lo[None, :, 2] < site[2] + 0.126)
        return not bool(np.any(inside & above))

    def grasp_point(self) -> np.ndarray:
        pos, rot = self.pose(self.obj)
        return pos + rot @ self.grasp_local

    def held_bottom(self) -> float:
        return self.aabb(self.obj)[0][2]

    def holding(self) -> bool:
        return self.gripper_opening() > self.min_hold_opening

    # -- script steps ----------------------------------------------------------------------------
    def approach(self) -> np.ndarray:
        g = self.grasp_point()
        target = g + self.hover * Z
        if self.entering():   # fingertips 3 cm over anything within a hand's length (+-10 cm) of the way
            # there, and over the object itself until above it (the open fingers reach 7 cm to either side);
            # the last 10 cm are passed vertically, and gripper_clear chose a grasp pose clear of them
            top = self.clear_height(self.eef_pos(), g, 0.1, (self.obj,), stop_short=0.1)
            self.safe_z = max(top, self.aabb(self.obj)[1][2]) + FINGER_BELOW_SITE + 0.03
        a = self.move(target, self.target_rot, self.speed, safe_z=max(target[2], self.safe_z))
        if (np.linalg.norm((target - self.eef_pos())[:2]) < 0.01 and abs(target[2] - self.eef_pos()[2]) < 0.02
                and self.rot_error() < 0.1) or self.phase_t > 80:
            self.advance()
        return self.compose([a], [OPEN])

    def descend(self) -> np.ndarray:
        g = self.grasp_point()
        # unit gain, slowing over the last few cm: an overshoot rams the object into the palm
        a = self.move(g, self.target_rot, float(np.clip(np.linalg.norm(g - self.eef_pos()) / 0.04, 0.2, 0.6)), gain=1.0)
        if self.reached(g, 0.006) or self.stalled() or self.phase_t > 40:
            self.advance()
        return self.compose([a], [OPEN])

    def close(self) -> np.ndarray:
        """Close until the fingers stop (on the object, or shut), then ``close_steps`` more to squeeze."""
        if self.entering():
            self.last_opening, self.still = self.gripper_opening(), 0
        a = self.move(self.grasp_point(), self.target_rot, 0.2)
        opening = self.gripper_opening()
        self.still = self.still + 1 if abs(opening - self.last_opening) < 0.0005 and self.phase_t > 2 else 0
        self.last_opening = opening
        if self.still >= self.close_steps or self.phase_t > 30:
            self.advance()
        return self.compose([a], [CLOSE])

    def lift(self) -> np.ndarray:
        if self.entering():
            place = self.place_xy()
            below = self.eef_pos()[2] - self.held_bottom()
            lo, hi = self.aabb(self.obj)
            footprint = 0.5 * float(np.max(hi[:2] - lo[:2])) + 0.005   # what passes under the held object
            top = self.clear_height(self.eef_pos(), place, footprint, (self.obj,))
            self.carry_z = max(top + below + self.clearance, self.place_top() + below + self.clearance,
                               self.eef_pos()[2] + 0.05)
            self.lift_from_z = self.eef_pos()[2]
        if not self.holding():
            return self.regrasp()
        target = np.array([*self.eef_pos()[:2], self.carry_z])
        slow = self.eef_pos()[2] < self.lift_from_z + 0.03   # ease it out of its place first
        a = self.move(target, self.target_rot, 0.4 if slow else self.speed)
        if self.eef_pos()[2] > self.carry_z - 0.02 or self.phase_t > 40:
            self.advance()
        return self.compose([a], [CLOSE])

    def carry(self) -> np.ndarray:
        if not self.holding():
            return self.regrasp()
        goal = self.eef_over_place()
        target = np.array([goal[0], goal[1], self.carry_z])
        a = self.move(target, self.target_rot, self.speed)
        if (np.linalg.norm((goal - self.eef_pos())[:2]) < 0.008 and self.eef_speed() < 0.004
                and self.rot_error() < 0.1) or self.phase_t > 100:
            self.advance()
        return self.compose([a], [CLOSE])

    def lower(self) -> np.ndarray:
        if not self.holding():
            return self.regrasp()
        goal = self.eef_over_place()
        below = self.eef_pos()[2] - self.held_bottom()
        release_z = self.release_bottom_z() + below
        target = np.array([goal[0], goal[1], release_z])
        a = self.move(target, self.target_rot, self.speed if self.eef_pos()[2] > release_z + 0.04 else 0.5)
        if self.eef_pos()[2] < release_z + 0.004 or (self.phase_t > 5 and self.stalled(4, 0.001)) \
                or self.phase_t > 60:
            self.advance()
        return self.compose([a], [CLOSE])

    def release(self) -> np.ndarray:
        if self.phase_t >= self.release_steps:
            self.retreat_to = self.eef_pos() + self.rng.uniform(0.06, 0.1) * Z
            self.advance()
        return self.compose([self.arm_action(0, self.eef_pos(), self.target_rot)], [OPEN])

    def retreat(self) -> np.ndarray:
        return self.compose([self.move(self.retreat_to, self.target_rot, 0.5)], [OPEN])

    def regrasp(self) -> np.ndarray:
        """The object slipped: plan the grasp again from where it lies now."""
        self.choose_grasp()
        self.target_rot = self.top_down(self.yaw)
        self.advance(self.pick_start)
        return self.compose([self.arm_action(0, self.eef_pos() + 0.03 * Z, self.target_rot)], [OPEN])

    # -- where to place --------------------------------------------------------------------------
    def target_is_site(self) -> bool:
        return self.target in self.raw.object_sites_dict

    def place_xy(self) -> np.ndarray:
        if self.target_is_site():
            p = np.array(self.sim.data.get_site_xpos(self.target))
        else:
            p = self.pose(self.target)[0]
        return p[:2] + self.place_dxy

    def eef_over_place(self) -> np.ndarray:
        """Where the eef must be for the held object's centre to be over the place point."""
        lo, hi = self.aabb(self.obj)
        offset = self.eef_pos()[:2] - 0.5 * (lo[:2] + hi[:2])
        return np.array([*(self.place_xy() + offset), self.eef_pos()[2]])

    def place_top(self) -> float:
        """Top of the surface the object goes on, or the rim of the container it goes into."""
        xy = self.place_xy()
        owner = self.target
        if self.target_is_site():
            owner = getattr(self.raw.object_sites_dict[self.target], "parent_name", None)
            if owner not in self.raw.objects_dict and owner not in self.raw.fixtures_dict:   # a table zone
                return G.support_z(self.sim, xy, float(self.sim.data.get_site_xpos(self.target)[2]) + 0.05)
        if self.relation == "in":
            return self.aabb(owner)[1][2]
        return G.top_near(self.sim, G.collision_geoms(self.sim.model, self.body(owner)), xy, 0.02)

    def release_bottom_z(self) -> float:
        """Height of the held object's bottom at which to open the gripper."""
        return self.place_top() + (0.015 if self.relation == "in" else 0.004)


EXPERT_MODULE = __name__
class TurnOnStoveExpert(PickPlaceExpert):
    """Grasp the stove knob's ridge across its width and turn the hand (and knob) counter-clockwise
    about the knob's axis until the knob is past LIBERO's "on" angle (0.5 rad)."""

    stove: str | None = None   # the stove fixture; None: the goal's first conjunct's

    def plan(self) -> None:
        if self.stove is None:
            self.stove = self.goal()[0][1]
        self.obj, self.target, self.relation = self.stove, None, None   # approach clears the stove's top
        r = self.rng
        self.gain = r.uniform(1.2, 1.8)
        self.speed = r.uniform(0.8, 1.0)
        self.hover = r.uniform(0.05, 0.09)
        self.close_steps = int(r.integers(2, 5))
        self.release_steps = int(r.integers(4, 8))
        self.turn_goal = r.uniform(0.8, 1.1)     # rad; "on" from 0.5, the joint stops at 2.1
        self.turn_rate = r.uniform(0.05, 0.08)   # rad per step
        m = self.sim.model
        joint = next(j for j in self.raw.fixtures_dict[self.stove].joints
                     if m.joint(j).type[0] == mujoco.mjtJoint.mjJNT_HINGE)
        self.knob_joint = m.joint_name2id(joint)
        self.knob_body = int(m.jnt_bodyid[self.knob_joint])
        self.choose_grasp()
        self.target_rot = self.top_down(self.yaw)
        self.script = [self.approach, self.descend, self.close, self.turn, self.release, self.retreat]
        self.pick_start = 0

    def choose_grasp(self) -> None:
        """The ridge: the knob's collision boxes that stand above its disc; close across its width."""
        m = self.sim.model
        geoms = G.collision_geoms(m, self.knob_body)
        tops = np.array([G.geoms_aabb(self.sim, [g])[1][2] for g in geoms])
        ridge = geoms[tops > tops.min() + 0.01]
        pos, rot = G.body_pose(self.sim, self.knob_body)
        lo, hi = G.geoms_aabb(self.sim, ridge, (pos, rot))
        along_x = (hi[0] - lo[0]) >= (hi[1] - lo[1])
        centre = 0.5 * (lo + hi)
        self.grasp_local = np.array([centre[0], centre[1], hi[2] - self.rng.uniform(0.012, 0.018)])
        ridge_angle = yaw_of(rot) + (0.0 if along_x else np.pi / 2)
        now = float(np.clip(yaw_of(self.eef_rot()) - np.pi / 2, -1.2, 1.2))
        self.yaw = nearest_symmetric(ridge_angle, now, np.pi)   # closing axis (yaw + 90 deg) across the ridge
        self.obstacles = (np.zeros((0, 3)), np.zeros((0, 3)))

    def grasp_point(self) -> np.ndarray:
        pos, rot = G.body_pose(self.sim, self.knob_body)
        return pos + rot @ self.grasp_local

    def knob_angle(self) -> float:
        return float(self.sim.data.qpos[self.sim.model.jnt_qposadr[self.knob_joint]])

    def turn(self) -> np.ndarray:
        if self.entering():
            self.turn_rot0, self.turn_pos0, self.angle = self.eef_rot(), self.eef_pos(), 0.0
        axis = np.array(self.sim.data.xanchor[self.knob_joint])
        self.angle = min(self.angle + self.turn_rate, self.turn_goal)
        rz = rot_z(self.angle)
        target = axis + rz @ (self.turn_pos0 - axis)
        target[2] = self.turn_pos0[2]
        self.target_rot = rz @ self.turn_rot0
        a = self.arm_action(0, target, self.target_rot, gain=self.gain, max_step=0.5, rot_gain=1.5)
        if self.knob_angle() > self.turn_goal - 0.15 or self.phase_t > 60:
            self.advance()
        return self.compose([a], [CLOSE])


class OpenDrawerExpert(LiberoExpert):
    """Grasp a drawer's handle bar head-on (pointing into the drawer, fingers closing vertically
    across the bar: from above, the drawer above blocks the gap behind the bar) and pull it out
    along its slide until LIBERO's "open" (14 cm of its 16 cm travel)."""

    # a BDDL site whose joints are the drawer's slide, e.g. "wooden_cabinet_1_middle_region"
    drawer: str | None = None
    OPEN_AT = -0.14               # LIBERO's is_open: slide qpos below this

    def plan(self) -> None:
        if self.drawer is None:
            self.drawer = next(g[1] for g in self.goal() if g[0] == "open")
        r = self.rng
        self.gain = r.uniform(1.2, 1.8)
        self.speed = r.uniform(0.8, 1.0)
        self.standoff = r.uniform(0.07, 0.11)     # in front of the handle before going in
        self.depth = r.uniform(-0.002, 0.004)     # how far past the bar's centre the grip site goes
        self.grasp_dz = r.uniform(-0.002, 0.002)
        self.grasp_along = r.uniform(-0.012, 0.012)
        self.close_steps = int(r.integers(2, 5))
        self.pull_speed = r.uniform(0.35, 0.5)
        self.pull_to = self.OPEN_AT - r.uniform(0.008, 0.015)
        m = self.sim.model
        self.slide = m.joint_name2id(self.raw.object_sites_dict[self.drawer].joints[0])
        self.pull_dir = -np.array(self.sim.data.xaxis[self.slide])   # opening lowers the slide's qpos
        self.choose_grasp()
        self.script = [self.approach_front, self.insert, self.close, self.pull, self.release, self.back_off]

    def slide_qpos(self) -> float:
        return float(self.sim.data.qpos[self.sim.model.jnt_qposadr[self.slide]])

    def choose_grasp(self) -> None:
        """The handle bar: the drawer body's collision box furthest out along the pull direction."""
        body = int(self.sim.model.jnt_bodyid[self.slide])
        geoms = G.collision_geoms(self.sim.model, body)
        boxes = [G.geoms_aabb(self.sim, [g]) for g in geoms]
        lo, hi = max(boxes, key=lambda b: float(np.dot(0.5 * (b[0] + b[1]), self.pull_dir)))
        along = np.cross(self.pull_dir, Z)   # the bar's length direction (horizontal, across the pull)
        centre = 0.5 * (lo + hi)
        self.grasp_offset = centre - np.array(self.sim.data.xpos[body]) + self.grasp_along * along \
            - self.depth * self.pull_dir + self.grasp_dz * Z
        self.handle_body = body
        inward = -self.pull_dir
        options = [np.column_stack([x, np.cross(inward, x), inward]) for x in (Z, -Z)]
        self.target_rot = min(options, key=lambda R: self.rot_error(0, R))

    def grasp_point(self) -> np.ndarray:
        return np.array(self.sim.data.xpos[self.handle_body]) + self.grasp_offset

    def approach_front(self) -> np.ndarray:
        target = self.grasp_point() + self.standoff * self.pull_dir
        if self.entering():   # fingers (open, +-7 cm vertically) over what lies on the way
            self.safe_z = max(target[2], self.clear_height(self.eef_pos(), target, 0.06, (), stop_short=0.03)
                              + FINGER_REACH + 0.02)
        a = self.move(target, self.target_rot, self.speed, safe_z=self.safe_z)
        if (self.reached(target, 0.012) and self.rot_error() < 0.08) or self.phase_t > 90:
            self.advance()
        return self.compose([a], [OPEN])

    def insert(self) -> np.ndarray:
        g = self.grasp_point()
        a = self.move(g, self.target_rot, float(np.clip(np.linalg.norm(g - self.eef_pos()) / 0.04, 0.2, 0.7)), gain=1.0)
        if self.reached(g, 0.005) or self.stalled() or self.phase_t > 40:
            self.advance()
        return self.compose([a], [OPEN])

    def close(self) -> np.ndarray:
        if self.entering():
            self.last_opening, self.still = self.gripper_opening(), 0
        a = self.move(self.grasp_point(), self.target_rot, 0.2, gain=1.0)
        opening = self.gripper_opening()
        self.still = self.still + 1 if abs(opening - self.last_opening) < 0.0005 and self.phase_t > 2 else 0
        self.last_opening = opening
        if self.still >= self.close_steps or self.phase_t > 30:
            self.advance()
        return self.compose([a], [CLOSE])

    def pull(self) -> np.ndarray:
        # lead the handle by a few cm along the slide: the damped drawer follows the hand
        target = self.grasp_point() + 0.04 * self.pull_dir
        a = self.move(target, self.target_rot, self.pull_speed, gain=1.0)
        if self.slide_qpos() < self.pull_to or self.phase_t > 80:
            self.advance()
        return self.compose([a], [CLOSE])

    def release(self) -> np.ndarray:
        if self.phase_t >= 5:
            self.back_to = self.eef_pos() + self.rng.uniform(0.06, 0.1) * self.pull_dir
            self.advance()
        return self.compose([self.arm_action(0, self.eef_pos(), self.target_rot)], [OPEN])

    def back_off(self) -> np.ndarray:
        return self.compose([self.move(self.back_to, self.target_rot, 0.5)], [OPEN])


class CloseDrawerExpert(OpenDrawerExpert):
    """Push an open drawer shut with the closed fingers on its handle bar, then along the slide until
    LIBERO's "closed" (the slide past its closed end). The hand comes down in front of the bar,
    top-down but pitched 35-45 degrees about the bar so that the fingertips lead: upright, the hand's
    body (3.5 cm ahead of the fingers, from 3.7 cm above their tips) meets the cabinet's face above a
    bottom drawer 3 cm before the drawer is in; pointing into the drawer, a bottom drawer's handle is
    out of the arm's reach with the hand level above the table."""

    CLOSED_AT = 0.0   # LIBERO's is_close (white and wooden cabinets): slide qpos above this

    def plan(self) -> None:
        from scipy.spatial.transform import Rotation

        if self.drawer is None:
            self.drawer = next(g[1] for g in self.goal() if g[0] == "close")
        r = self.rng
        self.gain = r.uniform(1.2, 1.8)
        self.speed = r.uniform(0.8, 1.0)
        self.standoff = r.uniform(0.04, 0.06)       # in front of the contact point before pushing
        self.hover = r.uniform(0.06, 0.09)
        self.push_dz = r.uniform(-0.004, 0.004)
        self.push_along = r.uniform(-0.02, 0.02)
        self.push_speed = r.uniform(0.4, 0.6)
        pitch = r.uniform(0.6, 0.8)
        m = self.sim.model
        self.slide = m.joint_name2id(self.raw.object_sites_dict[self.drawer].joints[0])
        self.pull_dir = -np.array(self.sim.data.xaxis[self.slide])   # opening lowers the slide's qpos
        body = int(m.jnt_bodyid[self.slide])
        boxes = [G.geoms_aabb(self.sim, [g]) for g in G.collision_geoms(m, body)]
        lo, hi = max(boxes, key=lambda b: float(np.dot(0.5 * (b[0] + b[1]), self.pull_dir)))
        along = np.cross(self.pull_dir, Z)
        closing = float(np.arctan2(along[1], along[0]))   # fingers side by side along the bar
        now = float(np.clip(yaw_of(self.eef_rot()) - np.pi / 2, -1.2, 1.2))
        upright = self.top_down(nearest_symmetric(closing - np.pi / 2, now, np.pi))
        options = [Rotation.from_rotvec(sg * pitch * along).as_matrix() @ upright for sg in (1.0, -1.0)]
        self.target_rot = max(options, key=lambda R: float(R[:, 2] @ -self.pull_dir))   # fingertips lead
        tip = FINGER_BELOW_SITE * self.target_rot[:, 2]   # grip site -> fingertips
        front = float(np.abs(0.5 * (hi - lo)) @ np.abs(self.pull_dir))   # bar centre to its front face
        self.handle_body = body
        self.contact_offset = 0.5 * (lo + hi) - np.array(self.sim.data.xpos[body]) + self.push_along * along \
            + (front + 0.012) * self.pull_dir + self.push_dz * Z - tip
        self.script = [self.hover_front, self.descend_front, self.push, self.back_off]

    def contact_point(self) -> np.ndarray:
        return np.array(self.sim.data.xpos[self.handle_body]) + self.contact_offset

    def hover_front(self) -> np.ndarray:
        target = self.contact_point() + self.standoff * self.pull_dir + self.hover * Z
        if self.entering():   # fingertips 3 cm over what lies on the way, the open drawer's walls included
            self.safe_z = max(target[2], self.clear_height(self.eef_pos(), target, 0.1, (), stop_short=0.03)
                              + FINGER_BELOW_SITE + 0.03)
        a = self.move(target, self.target_rot, self.speed, safe_z=self.safe_z)
        if (self.reached(target, 0.012) and self.rot_error() < 0.1) or self.phase_t > 90:
            self.advance()
        return self.compose([a], [CLOSE])

    def descend_front(self) -> np.ndarray:
        g = self.contact_point() + self.standoff * self.pull_dir
        a = self.move(g, self.target_rot, 0.6, gain=1.0)
        if self.reached(g, 0.008) or self.stalled() or self.phase_t > 40:
            self.advance()
        return self.compose([a], [CLOSE])

    def push(self) -> np.ndarray:
        # lead the contact point by a few cm into the drawer: the damped drawer follows the hand
        target = self.contact_point() - 0.04 * self.pull_dir
        a = self.move(target, self.target_rot, self.push_speed, gain=1.0)
        if self.slide_qpos() > self.CLOSED_AT + 0.002 or self.phase_t > 90:
            self.back_to = self.eef_pos() + self.rng.uniform(0.04, 0.06) * self.pull_dir + 0.05 * Z
            self.advance()
        return self.compose([a], [CLOSE])


GOAL_PICK_PLACE = ("push_the_plate_to_the_front_of_the_stove", "put_the_bowl_on_the_stove",
                   "put_the_bowl_on_top_of_the_cabinet", "put_the_bowl_on_the_plate",
                   "put_the_cream_cheese_in_the_bowl", "put_the_wine_bottle_on_top_of_the_cabinet")
# libero_10 tasks the goal-sequence expert (uvt.sim.libero.compose) covers; docs/libero.md says why the others are not
LONG_COVERED = (
    "LIVING_ROOM_SCENE2_put_both_the_alphabet_soup_and_the_tomato_sauce_in_the_basket",
    "LIVING_ROOM_SCENE2_put_both_the_cream_cheese_box_and_the_butter_in_the_basket",
    "KITCHEN_SCENE3_turn_on_the_stove_and_put_the_moka_pot_on_it",
    "KITCHEN_SCENE4_put_the_black_bowl_in_the_bottom_drawer_of_the_cabinet_and_close_it",
    "LIVING_ROOM_SCENE5_put_the_white_mug_on_the_left_plate_and_put_the_yellow_and_white_mug_on_the_right_plate",
    "LIVING_ROOM_SCENE6_put_the_white_mug_on_the_plate_and_put_the_chocolate_pudding_to_the_right_of_the_plate",
    "LIVING_ROOM_SCENE1_put_both_the_alphabet_soup_and_the_cream_cheese_box_in_the_basket",
    "STUDY_SCENE1_pick_up_the_book_and_place_it_in_the_back_compartment_of_the_caddy",
)


def _registry() -> dict[str, str]:
    from uvt.sim.libero.suites import task_names

    out = {name: f"{__name__}:PickPlaceExpert" for suite in ("libero_spatial", "libero_object")
           for name in task_names(suite)}
    out.update({name: f"{__name__}:PickPlaceExpert" for name in GOAL_PICK_PLACE})
    out.update({name: "uvt.sim.libero.compose:GoalSequenceExpert" for name in LONG_COVERED})
    out["turn_on_the_stove"] = f"{__name__}:TurnOnStoveExpert"
    out["open_the_middle_drawer_of_the_cabinet"] = f"{__name__}:OpenDrawerExpert"
    return out


EXPERTS: dict[str, str] = _registry()
