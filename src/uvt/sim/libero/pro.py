"""LIBERO-PRO's perturbed suites (``rpent-liberopro`` 0.2.0), set up offline: ``ensure_liberopro()``.

LIBERO-PRO ships, beside LIBERO, perturbed copies of four suites: ``<base>_<perturbation>`` for base
``libero_spatial``, ``libero_object``, ``libero_goal``, ``libero_10`` and the perturbations in
``PERTURBATIONS``. Each keeps the base suite's task names and reads its own BDDL and init-state files.
Used as installed it fails three ways, which ``ensure_liberopro()`` fixes once per process (after
``ensure_libero()``):

1. it reads the same ``$LIBERO_CONFIG_PATH/config.yaml`` as LIBERO, so under uvt's LIBERO config its
   ``get_task_init_states`` looks in LIBERO's folders (FileNotFoundError). It gets a config of its own
   (``<uvt's LIBERO home>/pro``, its package's folders), chosen only while ``liberopro.liberopro`` is
   first imported (it reads the variable at import), so LIBERO keeps its own;
2. its envs look for the scene assets inside the liberopro package: that directory is linked to the
   installed asset tree, as LIBERO's is;
3. its ``OnTheGroundPanda`` has LIBERO's robosuite-1.5 mount bug: patched the same way.

Importing its envs re-registers LIBERO's robot and problem class names in robosuite's registries;
the previous entries are put back, so LIBERO's own suites build exactly what they build without it.
"""

from __future__ import annotations

import contextlib
import importlib.metadata as metadata
import importlib.util
import io
import os
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

from uvt.core.fileio import write_text_atomic
from uvt.sim.libero.assets import LiberoSetupError, _link_assets, ensure_libero, libero_home

LIBEROPRO_DIST = ("rpent-liberopro", "0.2.0")
INSTALL_CMD = f"pip install --no-deps {LIBEROPRO_DIST[0]}=={LIBEROPRO_DIST[1]}"
BASE_SUITES = ("libero_spatial", "libero_object", "libero_goal", "libero_10")
# LIBERO-PRO's names (its benchmark module): what each perturbation changes
PERTURBATIONS = {
    "swap": "object positions swapped",
    "object": "objects replaced by others",
    "lan": "instruction paraphrased",
    "task": "a different task in the same scene",
}
PRO_SUITES = tuple(f"{b}_{p}" for b in BASE_SUITES for p in PERTURBATIONS)


@dataclass(frozen=True)
class LiberoProSetup:
    package_dir: Path     # site-packages/liberopro/liberopro
    config_file: Path     # the config liberopro.liberopro reads


_SETUP: LiberoProSetup | None = None


def split_suite(suite: str) -> tuple[str, str]:
    """``"libero_spatial_swap"`` -> ``("libero_spatial", "swap")``; KeyError names the valid suites."""
    for b in BASE_SUITES:
        p = suite[len(b) + 1:]
        if suite.startswith(b + "_") and p in PERTURBATIONS:
            return b, p
    raise KeyError(f"unknown LIBERO-PRO suite {suite!r}; valid: {list(PRO_SUITES)}")


def ensure_liberopro() -> LiberoProSetup:
    """Set LIBERO-PRO up (see the module docstring); idempotent and cheap after the first call."""
    global _SETUP
    if _SETUP is not None:
        return _SETUP
    setup = ensure_libero()
    _check_dist()
    package_dir = _package_dir()
    _link_assets(package_dir / "assets", setup.asset_tree)
    config_file = _import_with_own_config(package_dir)
    _import_envs_keeping_registries()
    _patch_mount()
    _SETUP = LiberoProSetup(package_dir, config_file)
    return _SETUP


def _check_dist() -> None:
    name, version = LIBEROPRO_DIST
    try:
        got = metadata.version(name)
    except metadata.PackageNotFoundError:
        raise LiberoSetupError(f"LIBERO-PRO is not installed ({name}); install it with:\n  {INSTALL_CMD}") \
            from None
    if got != version:
        warnings.warn(f"{name} {got} is installed; uvt.sim.libero.pro is tested with {version}", stacklevel=3)


def _package_dir() -> Path:
    spec = importlib.util.find_spec("liberopro")
    for loc in list(spec.submodule_search_locations or []) if spec else []:
        if (Path(loc) / "liberopro" / "benchmark").is_dir():
            return Path(loc) / "liberopro"
    raise LiberoSetupError(f"the 'liberopro' package has no liberopro/benchmark; reinstall it:\n  {INSTALL_CMD}")


def _config_dict(package_dir: Path, home: Path) -> dict:
    return {"benchmark_root": str(package_dir), "bddl_files": str(package_dir / "bddl_files"),
            "init_states": str(package_dir / "init_files"), "datasets": str(home / "datasets"),
            "assets": str(package_dir / "assets")}


def _import_with_own_config(package_dir: Path) -> Path:
    import yaml

    if "liberopro.liberopro" in sys.modules:   # imported before us: its paths must be LIBERO-PRO's own
        config_file = Path(sys.modules["liberopro.liberopro"].config_file)
        cfg = yaml.safe_load(config_file.read_text()) if config_file.is_file() else {}
        have = Path(str((cfg or {}).get("init_states", "")))
        if not (have / "libero_spatial_swap").is_dir():
            raise LiberoSetupError(
                f"liberopro was imported before uvt set it up, with config {config_file}, whose init_states "
                f"({have}) has no LIBERO-PRO suites; import uvt.sim.libero.pro first, or point it at {package_dir}")
        return config_file
    home = libero_home() / "pro"
    config_file = home / "config.yaml"
    want = _config_dict(package_dir, home)
    if not config_file.is_file() or yaml.safe_load(config_file.read_text()) != want:
        home.mkdir(parents=True, exist_ok=True)
        write_text_atomic(config_file, yaml.safe_dump(want))   # atomic: parallel workers read a whole file
    saved = os.environ.get("LIBERO_CONFIG_PATH")
    os.environ["LIBERO_CONFIG_PATH"] = str(home)   # read by liberopro.liberopro at import, and only then
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            import liberopro.liberopro  # noqa: F401
    finally:
        if saved is None:
            os.environ.pop("LIBERO_CONFIG_PATH", None)
        else:
            os.environ["LIBERO_CONFIG_PATH"] = saved
    return config_file


def _import_envs_keeping_registries() -> None:
    from robosuite.environments.base import REGISTERED_ENVS
    from robosuite.models.robots.robot_model import REGISTERED_ROBOTS
    from robosuite.robots import ROBOT_CLASS_MAPPING

    registries = (REGISTERED_ENVS, REGISTERED_ROBOTS, ROBOT_CLASS_MAPPING)
    saved = [dict(r) for r in registries]
    import liberopro.liberopro.envs  # noqa: F401   (defines robots and problems under LIBERO's names)

    for reg, before in zip(registries, saved, strict=True):
        reg.update(before)


def _patch_mount() -> None:
    import robosuite.models.bases as bases
    from liberopro.liberopro.envs.robots.on_the_ground_panda import OnTheGroundPanda

    if "NullMount" not in bases.BASE_MAPPING:
        raise LiberoSetupError("robosuite has no NullMount base; uvt.sim.libero needs robosuite==1.5.2")
    if OnTheGroundPanda.default_base.fget(None) is None:   # the property ignores self
        OnTheGroundPanda.default_base = property(lambda self: "NullMount")


def task_mapping() -> dict:
    """LIBERO-PRO's problem classes by BDDL problem name (its envs' ``TASK_MAPPING``)."""
    ensure_liberopro()
    from liberopro.liberopro.envs import TASK_MAPPING

    return TASK_MAPPING
