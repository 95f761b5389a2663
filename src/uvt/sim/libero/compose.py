"""Experts for multi-step LIBERO tasks (LIBERO-Long): one sub-skill per conjunct of the BDDL goal.

``GoalSequenceExpert`` reads the goal's conjunction (``raw.parsed_problem["goal_state"]``), orders its
conjuncts so that each can be done (a drawer or microwave is filled before it is closed, a stove turned
on before a pot goes on it), and runs for each the single-step expert that does that kind of conjunct
(``SKILLS``), configured for it. A sub-skill is done when its script has reached its last step (the
retreat) and held it a few steps; if its conjunct does not hold then, it is tried again from the scene
as it is, up to ``RETRIES`` times. When every sub-skill has run, conjuncts that no longer hold (a later
skill knocked an object off) are redone in the same order.
"""

from __future__ import annotations

import numpy as np

from uvt.sim.libero.experts import (
    CloseDrawerExpert,
    LiberoExpert,
    OpenDrawerExpert,
    PickPlaceExpert,
    TurnOnStoveExpert,
)

# predicate -> (order in which conjuncts are done, the single-step expert that does it)
SKILLS = {
    "open": (0, OpenDrawerExpert),
    "turnon": (1, TurnOnStoveExpert),
    "on": (2, PickPlaceExpert),
    "in": (2, PickPlaceExpert),
    "close": (3, CloseDrawerExpert),
}
RETRIES = 2        # extra tries of a conjunct that does not hold after its skill ran
SETTLE_STEPS = 6   # steps in a skill's last step (the retreat) before the next skill starts


class GoalSequenceExpert(LiberoExpert):
    """Run one sub-skill per goal conjunct, in a workable order (see the module docstring)."""

    def plan(self) -> None:
        goal = [list(g) for g in self.goal()]
        unknown = [g for g in goal if g[0] not in SKILLS]
        if unknown:
            raise ValueError(f"{type(self).__name__}: no skill for the goal conjuncts {unknown}; "
                             f"known: {sorted(SKILLS)}")
        # stable: conjuncts of one kind keep the goal's order
        self.conjuncts = sorted(goal, key=lambda g: SKILLS[g[0]][0])
        self.queue = list(range(len(self.conjuncts)))
        self.tries = [0] * len(self.conjuncts)
        self.current: LiberoExpert | None = None
        self.current_i = -1

    def holds(self, conjunct) -> bool:
        return bool(self.raw._eval_predicate(conjunct))

    def skill(self, conjunct) -> LiberoExpert:
        """The single-step expert for one conjunct, with its own random stream."""
        kind, *args = conjunct
        cls = SKILLS[kind][1]
        sub = cls(self.env, np.random.default_rng(self.rng.integers(2**63)))
        if cls is PickPlaceExpert:
            sub.obj, sub.target, sub.relation = args[0], args[1], kind
        elif cls is TurnOnStoveExpert:
            sub.stove = args[0]
        else:
            sub.drawer = args[0]
        return sub

    def finished(self, sub: LiberoExpert) -> bool:
        return sub._started and sub.phase >= len(sub.script) - 1 and sub.phase_t >= SETTLE_STEPS

    def next_skill(self) -> LiberoExpert | None:
        while self.queue:
            i = self.queue.pop(0)
            if not self.holds(self.conjuncts[i]):
                self.current_i, self.tries[i] = i, self.tries[i] + 1
                return self.skill(self.conjuncts[i])
        # all ran: redo what no longer holds, while tries are left
        redo = [i for i, c in enumerate(self.conjuncts) if not self.holds(c) and self.tries[i] <= RETRIES]
        if redo:
            self.queue = redo
            return self.next_skill()
        return None

    def predict_action(self, obs: dict | None = None) -> np.ndarray:
        if not self._started:
            self._started = True
            self.plan()
        if self.current is None or self.finished(self.current):
            if self.current is not None and not self.holds(self.conjuncts[self.current_i]) \
                    and self.tries[self.current_i] <= RETRIES:
                self.queue.insert(0, self.current_i)   # try it again, from where things lie now
            self.current = self.next_skill()
        self.t += 1
        if self.current is None:   # every conjunct holds (or is out of tries): hold still, open
            hold = self.compose([self.arm_action(0, self.eef_pos(), self.eef_rot())], [-1.0])
            return np.asarray(hold, dtype=np.float32)[None, None]
        return self.current.predict_action(obs)
