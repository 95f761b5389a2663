"""Serve a uvt policy over openpi's websocket protocol, and use a served policy (docs/serving.md).

    python -m uvt.serve ckpt_path=PATH [port=8000] [host=127.0.0.1]

``PolicyServer`` / ``serve_checkpoint`` (server), ``RemotePolicy`` (client with the evaluator's
policy protocol). Names load lazily, so ``import uvt.serve`` does not import torch.
"""

from __future__ import annotations

_NAMES = {"PolicyServer": "server", "serve_checkpoint": "server", "build_metadata": "server",
          "RemotePolicy": "client", "RemotePolicyError": "client", "evaluate_remote": "client",
          "ObsSpec": "protocol", "RequestError": "protocol", "pack": "protocol", "unpack": "protocol",
          "resize_with_pad": "protocol"}
__all__ = list(_NAMES)


def __getattr__(name: str):
    if name in _NAMES:
        import importlib

        return getattr(importlib.import_module(f"uvt.serve.{_NAMES[name]}"), name)
    raise AttributeError(f"module 'uvt.serve' has no attribute {name!r}")
