"""VLM backbones: images (2 views) + proprio + instruction -> per-layer hidden states."""

from uvt.policy.backbones.base import BackboneOutput, VLMBackbone
from uvt.policy.backbones.paligemma import PaliGemmaBackbone
from uvt.policy.backbones.qwen import QwenBackbone

__all__ = ["BackboneOutput", "VLMBackbone", "PaliGemmaBackbone", "QwenBackbone"]
