"""UVT construction: encoders, weighted product-of-experts fusion, decoders, training, u_t precompute."""

from uvt.mvae.model import MVAE, kl_standard_normal, poe_fuse

__all__ = ["MVAE", "poe_fuse", "kl_standard_normal", "load_artifact", "MVAEArtifact"]


def __getattr__(name):  # lazy: keeps `import uvt.mvae` free of Lightning for users who want the math
    if name in ("load_artifact", "MVAEArtifact", "train_mvae", "precompute_targets", "save_artifact"):
        from uvt.mvae import artifact
        return getattr(artifact, name)
    raise AttributeError(name)
