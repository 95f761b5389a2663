"""Latent action models (LAMs): z_t = LAM(v_t, v_{t+k}), trained here, and the codes artifact.

Public API: ``train_lam``, ``load_lam``, ``build_lam``, ``save_lam``, ``extract_codes``,
``write_codes_artifact``, ``lam_quality_metrics``, the protocol ``LatentActionModel`` and its checks.
"""

from .build import build_lam, load_lam, save_lam
from .extract import extract_codes, write_codes_artifact
from .metrics import codebook_stats, lam_quality_metrics
from .models import FeatureLAM, LAMBase, PixelLAM
from .protocol import LatentActionModel, check_codes_match, check_frames, check_indices
from .train import train_lam

__all__ = [
    "FeatureLAM", "LAMBase", "LatentActionModel", "PixelLAM", "build_lam", "check_codes_match",
    "check_frames", "check_indices", "codebook_stats", "extract_codes", "lam_quality_metrics",
    "load_lam", "save_lam", "train_lam", "write_codes_artifact",
]
