"""The policy protocol: what the rollout runners, the training callback and the policy server call.

A policy is anything with ``reset()`` and ``predict_action(obs) -> (B, k, d)``: learned policies
(``uvt.policy.VLAModule``), scripted experts (``uvt.sim.experts``) and remote ones (``uvt.serve``) look
the same to the runners, which never import ``uvt.policy``.

``obs`` (docs/architecture.md): ``images`` uint8 (B, V, 3, H, W) in the policy's camera order,
``proprio`` float32 (B, P), ``instruction`` list[str] of length B. The returned chunk is float
(B, k, d) in robot units, executable as is.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    def reset(self) -> None:
        """Forget per-episode state (called at every episode start)."""

    def predict_action(self, obs: Mapping[str, Any]) -> np.ndarray:
        """A (B, k, d) chunk of robot-unit actions for a batch of observations."""


@runtime_checkable
class DescribedPolicy(Policy, Protocol):
    """A policy that says what it takes, so an evaluation can refuse a mismatch before it starts."""

    image_hw: tuple[int, int]
    num_views: int


@runtime_checkable
class ServedPolicy(DescribedPolicy, Protocol):
    """What the policy server also needs to describe a policy to its clients (``uvt.serve``)."""

    chunk: int
    action_dim: int
    proprio_dim: int


SERVED_ATTRIBUTES = ("reset", "predict_action", "image_hw", "num_views", "chunk", "action_dim", "proprio_dim")


def is_policy(obj: Any) -> bool:
    """A policy object (not a class that happens to define the methods)."""
    return isinstance(obj, Policy) and not isinstance(obj, type)


def require_policy(obj: Any, what: str = "policy") -> Policy:
    """``obj`` if it follows the protocol, else a TypeError naming the missing method."""
    if isinstance(obj, type):
        raise TypeError(f"{what}: got the class {obj.__name__}, expected an instance")
    missing = [m for m in ("reset", "predict_action") if not callable(getattr(obj, m, None))]
    if missing:
        raise TypeError(f"{what}: {type(obj).__name__} lacks {' and '.join(missing)}() of the policy protocol "
                        f"(uvt.core.protocols.Policy)")
    return obj
