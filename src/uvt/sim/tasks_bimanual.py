"""The ``bimanual`` suite: robosuite's two-arm tasks as simulated counterparts of the paper's real tasks.

* TwoArmLift       ~ Lift Pot       (synchronisation; full success only, as in the paper)
* TwoArmHandover   ~ Plate Handover (cooperation; half = the right arm lifted the object, no handover)
* TwoArmPegInHole  ~ Close Marker   (precision; half = peg aligned in front of the hole, not inserted)

Two Pandas in robosuite's "parallel" configuration: both bases side by side on the same edge of the
table, facing the workspace, like the paper's left/right dual-arm rig (robot0 sits at -y, i.e. it is
the *right* arm seen from the robots; robot1 is the left arm). Unrotated bases also make each arm's
OSC_POSE base frame the world frame, and the front camera sees both arms.

Action dims: TwoArmLift and TwoArmHandover 14 = 2 x (OSC_POSE delta 6 + gripper 1), robot0 first;
TwoArmPegInHole 12 = 2 x OSC_POSE delta 6: robosuite's peg and hole are welded to the hands and the
robots have no grippers.

The half-success predicates below read sim state only; each threshold is a named constant.
"""

from __future__ import annotations

from uvt.sim.tasks import TaskSpec, register_task, robosuite_success

SUITE = "bimanual"
ENV_CONFIGURATION = "parallel"
ROBOTS = ("Panda", "Panda")
_EXPERTS = "uvt.sim.experts.bimanual"

# --- TwoArmHandover half success ---------------------------------------------------------------------
# robosuite's own lift threshold (env.height_threshold = 0.10 m of hammer above the table top) is used, so
# "lifted" means the same thing in the half and the full predicate.


def handover_half_success(env) -> bool:
    """Arm 0 (right) grasps the hammer and holds it lifted, but the handover is not complete."""
    arm0_grasp_any, _arm1_grasp_handle, hammer_height, table_height = env._get_task_info()
    lifted = hammer_height - table_height > env.height_threshold
    return bool(arm0_grasp_any and lifted and not env._check_success())


HANDOVER_HALF_DOC = (
    "Right arm (robot0) grasps the hammer (robosuite's _check_grasp: both finger pads touch any hammer geom) "
    "and the hammer is lifted more than env.height_threshold = 0.10 m above the table top (robosuite's own "
    "hammer-height measure), while robosuite's _check_success (left arm alone holds the handle, lifted) is false."
)

# --- TwoArmPegInHole half success --------------------------------------------------------------------
# robosuite's _compute_orientation gives t (distance along the peg axis from the peg centre to the hole
# centre), d (perpendicular distance of the hole centre from the peg axis) and cos (|cos| of the angle
# between the peg axis and the hole normal). Success is d < 0.06 and -0.12 <= t <= 0.14 and cos > 0.95.
PEG_ALIGN_MAX_D = 0.06      # m, same lateral tolerance as robosuite's success
PEG_ALIGN_MIN_COS = 0.95    # same angular tolerance as robosuite's success (about 18 deg)
PEG_INSERT_MAX_T = 0.14     # robosuite's upper bound on t for an inserted peg
PEG_PRE_INSERT_MAX_T = 0.30  # m: aligned and no further than this short of the plate (peg tip <= 0.17 m away)


def peg_half_success(env) -> bool:
    """Peg axis aligned with the hole (robosuite's d and cos tolerances), in front of it, not inserted."""
    t, d, cos = env._compute_orientation()
    aligned = d < PEG_ALIGN_MAX_D and cos > PEG_ALIGN_MIN_COS
    in_front = PEG_INSERT_MAX_T < t <= PEG_PRE_INSERT_MAX_T
    return bool(aligned and in_front and not env._check_success())


PEG_HALF_DOC = (
    "With robosuite's _compute_orientation (t: distance along the peg axis from the peg centre to the hole "
    f"centre; d: distance of the hole centre from the peg axis; cos: |cos| of the peg-axis/hole-normal angle): "
    f"d < {PEG_ALIGN_MAX_D} and cos > {PEG_ALIGN_MIN_COS} (aligned, robosuite's own tolerances) and "
    f"{PEG_INSERT_MAX_T} < t <= {PEG_PRE_INSERT_MAX_T} (in front of the plate, not yet through it), while "
    "robosuite's _check_success is false."
)

_COMMON = dict(env_kwargs={"env_configuration": ENV_CONFIGURATION})

TWO_ARM_LIFT = register_task(TaskSpec(
    name="TwoArmLift",
    suite=SUITE,
    env_name="TwoArmLift",
    robots=ROBOTS,
    instruction="lift the pot with both arms",
    paraphrases=(
        "grab both handles of the pot and raise it",
        "use both grippers to pick the pot up by its handles",
        "hold the pot by its two handles and lift it off the table",
        "grasp the pot's handles with the two arms and lift it up",
    ),
    horizon=200,
    expert=f"{_EXPERTS}:TwoArmLiftExpert",
    action_dim=14,
    success=robosuite_success,
    **_COMMON,
))

TWO_ARM_HANDOVER = register_task(TaskSpec(
    name="TwoArmHandover",
    suite=SUITE,
    env_name="TwoArmHandover",
    robots=ROBOTS,
    instruction="pick up the hammer with the right arm and hand it over to the left arm",
    paraphrases=(
        "lift the hammer with the right gripper and pass it to the left gripper",
        "grasp the hammer from the table, then transfer it from the right arm to the left arm",
        "hand the hammer over from the right hand to the left hand",
        "take the hammer with the right arm and give it to the left arm",
    ),
    horizon=500,
    expert=f"{_EXPERTS}:TwoArmHandoverExpert",
    action_dim=14,
    success=robosuite_success,
    half_success=handover_half_success,
    half_success_doc=HANDOVER_HALF_DOC,
    env_kwargs={"env_configuration": ENV_CONFIGURATION, "prehensile": True},
))

TWO_ARM_PEG_IN_HOLE = register_task(TaskSpec(
    name="TwoArmPegInHole",
    suite=SUITE,
    env_name="TwoArmPegInHole",
    robots=ROBOTS,
    instruction="insert the peg into the hole",
    paraphrases=(
        "align the peg with the hole in the plate and push it through",
        "bring the two arms together and put the peg through the hole",
        "line up the peg and the plate, then slide the peg into the hole",
        "fit the peg into the hole held by the other arm",
    ),
    horizon=300,
    expert=f"{_EXPERTS}:TwoArmPegInHoleExpert",
    action_dim=12,
    success=robosuite_success,
    half_success=peg_half_success,
    half_success_doc=PEG_HALF_DOC,
    **_COMMON,
))

BIMANUAL_TASKS = (TWO_ARM_LIFT, TWO_ARM_HANDOVER, TWO_ARM_PEG_IN_HOLE)

