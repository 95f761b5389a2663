import os

import pytest
import torch

import uvt  # noqa: F401  (registers the `uvt.cwd` config resolver that composed configs use)

# Tests must be deterministic and must not compete for the 2 cores with themselves.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("WANDB_MODE", "offline")
torch.set_num_threads(1)


@pytest.fixture
def cache_env(tmp_path, monkeypatch):
    """An isolated artifact cache for the test."""
    monkeypatch.setenv("UVT_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


SLOW_TEST_TIMEOUT_S = 3600   # the default (pyproject.toml, --timeout) is for the fast suite


def pytest_collection_modifyitems(items):
    for item in items:
        if item.get_closest_marker("slow") and not item.get_closest_marker("timeout"):
            item.add_marker(pytest.mark.timeout(SLOW_TEST_TIMEOUT_S))
