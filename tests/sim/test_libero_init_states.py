"""LIBERO's init-state files load with numpy-only globals: a numpy array saved with torch.save (LIBERO's
format, pickle protocol 2, and LIBERO-PRO's protocol 4) loads; any other pickled object is refused
before it is built."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from uvt.sim.libero.suites import _load_init_states

RAN: list[str] = []


def _side_effect(msg: str) -> str:
    RAN.append(msg)
    return msg


class Payload:
    """What a malicious file would hold: unpickling it calls a function."""

    def __reduce__(self):
        return _side_effect, ("unpickled code ran",)


@pytest.mark.parametrize("protocol", [2, 4])
def test_numpy_array_saved_as_libero_does_loads(tmp_path, protocol):
    states = np.random.default_rng(0).normal(size=(50, 71))
    path = tmp_path / f"task_{protocol}.pruned_init"
    torch.save(states, path, pickle_protocol=protocol)
    got = _load_init_states(str(path))
    assert got.dtype == np.float64 and np.array_equal(got, states)


@pytest.mark.parametrize("protocol", [2, 4])
def test_pickled_object_that_is_not_numpy_is_refused_unbuilt(tmp_path, protocol):
    path = tmp_path / f"bad_{protocol}.pruned_init"
    torch.save({"states": np.zeros((2, 3)), "x": Payload()}, path, pickle_protocol=protocol)
    RAN.clear()
    with pytest.raises(ValueError, match=r"holds a pickled .*_side_effect.*refused"):
        _load_init_states(str(path))
    assert RAN == []


def test_a_file_of_something_else_than_an_array_is_refused(tmp_path):
    path = tmp_path / "dict.pruned_init"
    torch.save({"states": [1.0, 2.0]}, path)
    with pytest.raises(ValueError, match="holds a dict, not a numeric array"):
        _load_init_states(str(path))
