"""Checks that name the problem before a job trains anything."""

from __future__ import annotations

from omegaconf import DictConfig

CHOICE_GROUPS = ("backbone", "head", "target", "lam", "eval")


def check_choices(cfg: DictConfig, overrides: list[str] | tuple[str, ...] = ()) -> None:
    """A sweep (top-level ``sweep:`` node) and a ``conf/variant`` option (``variant:``) name the group
    choices they stand for. Fail if a config composed after them replaced one (typically
    ``+experiment=...`` written after ``+sweep=...``): the job would silently compare something else.
    A choice given on the command line (``overrides``, e.g. ``head=flow_matching``) is deliberate."""
    given = {o.split("=", 1)[0].lstrip("+~") for o in overrides if "=" in o}
    for node_key in ("sweep", "variant"):
        node = cfg.get(node_key)
        if not node:
            continue
        for group in CHOICE_GROUPS:
            want = node.get(group)
            if want is None or group in given:
                continue
            got = cfg[group].get("name") if group in cfg else None
            if got != want:
                raise ValueError(
                    f"{node_key} {node.get('name')!r} stands for {group}={want}, but the composed config has "
                    f"{group}={got}: a config composed after the {node_key} replaced it (an +experiment=... written "
                    f"after +sweep=... does). Put +experiment=... before +sweep=... on the command line, or choose "
                    f"{group}=... on the command line.")


def check_benchmark(cfg: DictConfig) -> None:
    b = cfg.get("benchmark")
    if not b:
        return
    early, late = int(b.early_steps), int(b.late_steps)
    if not 0 < early < late:
        raise ValueError(f"benchmark.early_steps={early} must be in (0, benchmark.late_steps={late})")


