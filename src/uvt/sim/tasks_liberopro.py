"""LIBERO-PRO's perturbed suites as uvt tasks, for evaluation only (docs/libero.md#libero-pro).

``libero_{spatial,object,goal,10}_{swap,object,lan,task}`` (``uvt.sim.tasks.LIBERO_PRO_SUITES``):
LIBERO-PRO's BDDL scenes and init states (``uvt.sim.libero.pro``), evaluated under the base suite's
protocol (its init states are the perturbed suite's own, 10 wait steps, the base suite's step limit,
BDDL success), exactly as ``uvt.sim.tasks_libero`` registers the base suites. Training stays on the
base suite's demos: every task here is ``evaluation_only``, so the collector refuses it. Registered on
first use of one of these suites (or of a ``<base>_pro`` group), since it needs ``rpent-liberopro``.
"""

from __future__ import annotations

from uvt.sim.tasks import LIBERO_PRO_SUITES, TaskSpec, register_task
from uvt.sim.tasks_libero import _import_libero, task_spec


def evaluation_only(base_suite: str) -> str:
    return (f"LIBERO-PRO's perturbed suites are evaluation benchmarks: train on {base_suite}'s demos "
            f"(data={base_suite}) and evaluate here (eval=liberopro)")


def register_suites() -> list[TaskSpec]:
    suites = _import_libero()
    try:
        from uvt.sim.libero.assets import LiberoSetupError
        from uvt.sim.libero.pro import ensure_liberopro

        ensure_liberopro()
    except (ImportError, LiberoSetupError) as e:   # rpent-liberopro is not installed
        raise ImportError(str(e)) from e
    return [register_task(task_spec(t, suites, evaluation_only=evaluation_only(t.base_suite)))
            for suite in LIBERO_PRO_SUITES for t in suites.suite_tasks(suite)]


register_suites()
