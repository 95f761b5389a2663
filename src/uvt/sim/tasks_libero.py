"""LIBERO's suites as uvt tasks: libero_spatial, libero_object, libero_goal, libero_10 and libero_90.

Registered on first use of a LIBERO suite or task name (``uvt.sim.tasks``), since it needs the
``libero`` extra. Each task is a ``TaskSpec`` whose env is LIBERO's BDDL scene (``uvt.sim.libero.env``)
and whose protocol is the one published LIBERO numbers use (VLA-Adapter's and openpi's scripts): the
benchmark's 50 fixed initial states (trial i starts from state i), 10 no-op steps before the policy
acts, the suite's step limit, success = the BDDL goal predicates. docs/libero.md.

The instruction is the benchmark's ``Task.language`` (what those scripts give the policy); the BDDL
``:language`` (what LIBERO's demo files store; it differs in libero_spatial and five libero_goal tasks)
is the first paraphrase, so a policy trained on LIBERO's own files knows its words too. Frames follow
the convention of LIBERO's community data and of the ``libero`` key map: rotated 180 degrees from
MuJoCo's buffer, i.e. our upright frame mirrored left-right (``mirror_images``).
"""

from __future__ import annotations

import functools

from uvt.sim.tasks import LIBERO_SUITES, TaskSpec, register_task

EXPERTS = "uvt.sim.libero.experts"


def _import_libero():
    try:
        from uvt.sim.libero import assets, suites
    except ImportError as e:   # the libero extra is not installed
        raise ImportError(f"the LIBERO suites need the libero extra: pip install -e '.[libero]' ({e})") from e
    try:
        assets.ensure_libero()
    except assets.LiberoSetupError as e:
        raise ImportError(str(e)) from e
    return suites


def build_raw_env(spec: TaskSpec, *, image_size: int, cameras, render: bool, seed: int, controller: str,
                  render_mode: str = "standard"):
    """``TaskSpec.builder`` of a LIBERO task: its BDDL scene, the cameras rendered by SimEnv itself;
    ``render_mode=lite`` builds it from the decimated asset tree (uvt.sim.libero.lite, built once, cached)."""
    from uvt.sim.libero.env import make_raw_env

    def build():
        return make_raw_env(spec.name, image_size=image_size, cameras=cameras, render=render, seed=seed,
                            controller=controller, camera_obs=False)

    if render_mode == "standard":
        return build()
    from uvt.sim.libero import lite
    from uvt.sim.libero.suites import get_task

    if get_task(spec.name).package == "liberopro":   # set up before lite redirects its asset paths too
        from uvt.sim.libero.pro import ensure_liberopro

        ensure_liberopro()

    with lite.lite_assets(lite.LiteSettings()):   # read while the env loads its XMLs; hard_reset=False keeps them
        return build()


def _success(raw_env) -> bool:
    from uvt.sim.libero.env import check_success

    return check_success(raw_env)


def _apply_init_state(raw_env, state) -> dict:
    from uvt.sim.libero.env import set_init_state

    return set_init_state(raw_env, state)


def _scene_reset(raw_env, seed: int | None) -> dict:
    """A freshly sampled scene for ``seed``; one whose objects were placed overlapping and did not settle
    in place is redrawn (uvt.sim.libero.env.settled_reset), so a seed still names one scene."""
    from uvt.sim.libero.env import reset, settled_reset

    if seed is None:
        return reset(raw_env)
    return settled_reset(raw_env, int(seed))[0]


def _paraphrases(language: str, bddl: str) -> tuple[str, ...]:
    lang, own = language.strip(), bddl.strip()
    first = own if own.lower() != lang.lower() else f"{lang} carefully"
    return (first, f"go ahead and {lang}", f"your task: {lang}")


def _expert(name: str) -> str:
    """The scripted expert of a task (a LIBERO-PRO task: its base task's, which reads the goal from the
    perturbed BDDL), or ""."""
    try:
        from uvt.sim.libero.experts import EXPERTS as REGISTRY
    except ImportError:
        return ""
    cls = REGISTRY.get(name)
    if cls is None:
        return ""
    return cls if isinstance(cls, str) else f"{cls.__module__}:{cls.__qualname__}"


def task_spec(t, suites, evaluation_only: str = "") -> TaskSpec:
    """The uvt task of a ``uvt.sim.libero.suites.LiberoTask`` (any LIBERO or LIBERO-PRO suite)."""
    return TaskSpec(
        name=t.name, suite=t.suite, env_name=t.problem_name, robots=("Panda",),
        instruction=t.benchmark_language.strip(),
        paraphrases=_paraphrases(t.benchmark_language, t.instruction),
        horizon=t.max_steps, expert=_expert(t.benchmark_name or t.name), action_dim=7,
        # where the benchmark keeps it (relative to its bddl_files)
        env_kwargs={"bddl_file_name": f"{t.suite}/{t.benchmark_name or t.name}.bddl"},
        success=_success, wait_steps=suites.NUM_WAIT_STEPS, noop=tuple(float(x) for x in suites.WAIT_ACTION),
        init_states=functools.partial(suites.init_states, t.suite, t.name),
        apply_init_state=_apply_init_state, scene_reset=_scene_reset,
        builder=build_raw_env, mirror_images=True, evaluation_only=evaluation_only)


def register_suites() -> list[TaskSpec]:
    suites = _import_libero()
    return [register_task(task_spec(t, suites)) for suite in LIBERO_SUITES for t in suites.suite_tasks(suite)]


register_suites()
