"""VLA policies: backbone (tiny / real PaliGemma, Qwen) x head (regression, flow matching) x target
(action, two_head, uvt), composed into one LightningModule. See docs/policy.md."""

from uvt.policy.build import build_policy, load_policy
from uvt.policy.module import VLAModule

__all__ = ["VLAModule", "build_policy", "load_policy"]
