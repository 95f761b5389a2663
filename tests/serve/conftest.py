"""Session fixtures of the serving tests: one tiny regression checkpoint and its policy."""

from __future__ import annotations

from pathlib import Path

import pytest
from serve_helpers import save_ckpt, tiny_policy


@pytest.fixture(scope="session")
def ckpt(tmp_path_factory) -> Path:
    """A regression (deterministic) policy checkpoint."""
    return save_ckpt(tiny_policy("regression"), tmp_path_factory.mktemp("serve") / "policy.ckpt")


@pytest.fixture(scope="session")
def policy(ckpt):
    from uvt.policy import load_policy

    return load_policy(ckpt)
