"""Policy heads: VLA-Adapter-style regression (bridge attention) and pi0.5-style flow matching."""

from uvt.policy.heads.flow_matching import ExpertReadout, FlowMatchingHead
from uvt.policy.heads.regression import RegressionHead

__all__ = ["RegressionHead", "FlowMatchingHead", "ExpertReadout"]
