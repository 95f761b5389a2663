"""Scripted experts: privileged-state phase machines that act through the same policy protocol as a
learned policy. ``base.Expert`` is the shared machinery; ``single_arm`` and ``bimanual`` hold one
expert per task (``TaskSpec.expert`` names them). ``python -m uvt.sim.experts`` measures their
success rates."""

from uvt.sim.experts.base import Expert

__all__ = ["Expert"]
