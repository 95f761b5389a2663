"""The ``single_arm`` suite: five robosuite Panda tasks, judged by robosuite's own ``_check_success``.

Horizons are at least 1.7x the scripted expert's longest successful episode over 50 seeds
(docs/sim.md), so a slower policy has slack but a stalled one times out.
"""

from __future__ import annotations

from uvt.sim.tasks import TaskSpec, register_task

SUITE = "single_arm"
_EXPERTS = "uvt.sim.experts.single_arm"

register_task(TaskSpec(
    name="Lift", suite=SUITE, env_name="Lift", robots=("Panda",),
    instruction="lift the red cube",
    paraphrases=("pick up the red block", "grab the red cube and raise it",
                 "raise the red cube off the table", "lift the small red block up"),
    horizon=120, expert=f"{_EXPERTS}:LiftExpert",
))

register_task(TaskSpec(
    name="Stack", suite=SUITE, env_name="Stack", robots=("Panda",),
    instruction="stack the red cube on the green cube",
    paraphrases=("put the red block on top of the green block", "place the red cube onto the green one",
                 "pick up the red cube and set it on the green cube", "stack red on green"),
    horizon=250, expert=f"{_EXPERTS}:StackExpert",
))

register_task(TaskSpec(
    name="PickPlaceCan", suite=SUITE, env_name="PickPlaceCan", robots=("Panda",),
    instruction="put the can in its bin",
    paraphrases=("move the soda can into the matching bin", "pick up the can and place it in the right bin",
                 "place the red can into its compartment", "transfer the can to its bin"),
    horizon=350, expert=f"{_EXPERTS}:PickPlaceCanExpert",
))

register_task(TaskSpec(
    name="NutAssemblyRound", suite=SUITE, env_name="NutAssemblyRound", robots=("Panda",),
    instruction="put the round nut on the round peg",
    paraphrases=("fit the round nut onto the round peg", "place the ring nut over the round peg",
                 "slide the round nut down the round peg", "assemble the round nut on its peg"),
    horizon=400, expert=f"{_EXPERTS}:NutAssemblyRoundExpert",
))

register_task(TaskSpec(
    name="Door", suite=SUITE, env_name="Door", robots=("Panda",),
    instruction="open the door",
    paraphrases=("turn the handle and pull the door open", "pull the door open",
                 "open the door by its handle", "swing the door open"),
    horizon=250, expert=f"{_EXPERTS}:DoorExpert",
))
