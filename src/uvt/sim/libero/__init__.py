"""LIBERO's scenes for uvt: the offline asset setup (``assets``), the suites and their protocol
(``suites``), the robosuite env of a BDDL task (``env``), scripted experts (``experts``) and the opt-in
lite render mode (``lite``). The tasks are registered as uvt tasks by ``uvt.sim.tasks_libero``.

Importing this package imports gym (LIBERO needs it) with its "gym is unmaintained" banner silenced:
LIBERO only uses gym's vector-env base class, which that notice is not about."""

import contextlib
import io

with contextlib.redirect_stderr(io.StringIO()):
    try:
        import gym  # noqa: F401
    except ImportError:   # without the libero extra: ensure_libero names the install command
        pass
