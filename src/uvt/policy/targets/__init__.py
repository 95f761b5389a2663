"""Prediction targets: the action baseline, action + LAM-code two-head, and UVT."""

from uvt.policy.targets.action import ActionTarget
from uvt.policy.targets.base import Target
from uvt.policy.targets.two_head import TwoHeadTarget
from uvt.policy.targets.uvt import UVTTarget

__all__ = ["Target", "ActionTarget", "TwoHeadTarget", "UVTTarget"]
