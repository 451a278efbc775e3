from __future__ import annotations

import os
import pickle
import pickletools

import numpy as np
import pytest

from datagen.core.errors import InputError
from datagen.subjects.safe_pickle import load_numpy_pickle


class _RunsShell:
    """Unpickling this with the standard pickle module would run a shell command."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


class _Evaluates:
    def __reduce__(self):
        return (eval, ("1 + 1",))


@pytest.mark.parametrize("protocol", [2, 4, 5])
def test_numpy_arrays_scalars_and_containers_load(tmp_path, protocol):
    data = {
        "betas": np.arange(10, dtype=np.float32)[None],
        "body_pose": np.linspace(0, 1, 63),
        "scale": np.float64(0.9),
        "nested": [np.int64(3), (1.5, "x"), {"k": np.zeros((2, 2), np.int32)}],
        "flags": {1, 2},
    }
    path = tmp_path / "fit.pkl"
    path.write_bytes(pickle.dumps(data, protocol=protocol))
    loaded = load_numpy_pickle(path)
    np.testing.assert_array_equal(loaded["betas"], data["betas"])
    assert loaded["betas"].dtype == np.float32
    np.testing.assert_array_equal(loaded["body_pose"], data["body_pose"])
    assert loaded["scale"] == np.float64(0.9)
    assert loaded["nested"][1] == (1.5, "x")
    np.testing.assert_array_equal(loaded["nested"][2]["k"], np.zeros((2, 2)))
    assert loaded["flags"] == {1, 2}


def test_numpy1_spelling_loads_under_numpy2(tmp_path):
    # A pickle written by numpy 1 names numpy.core.multiarray; protocol 2 spells globals as plain text.
    blob = pickle.dumps({"a": np.arange(4.0)}, protocol=2)
    other = b"numpy.core" if b"numpy._core" in blob else b"numpy._core"
    this = b"numpy._core" if other == b"numpy.core" else b"numpy.core"
    path = tmp_path / "old.pkl"
    path.write_bytes(blob.replace(this, other))
    assert other in path.read_bytes()
    np.testing.assert_array_equal(load_numpy_pickle(path)["a"], np.arange(4.0))


def test_malicious_pickle_is_refused_and_not_executed(tmp_path):
    marker = tmp_path / "pwned"
    blob = pickle.dumps({"betas": np.zeros(10), "payload": _RunsShell(marker)}, protocol=2)
    # The stream really does call the shell (posix.system / nt.system) if unpickled normally.
    assert any(arg and "system" in str(arg) for _, arg, _ in pickletools.genops(blob))
    path = tmp_path / "smplx_param.pkl"
    path.write_bytes(blob)
    with pytest.raises(InputError) as err:
        load_numpy_pickle(path)
    assert not marker.exists()
    assert str(path) in str(err.value)
    assert "system" in err.value.problem and "refused" in err.value.problem


def test_eval_reduce_is_refused(tmp_path):
    path = tmp_path / "eval.pkl"
    path.write_bytes(pickle.dumps(_Evaluates()))
    with pytest.raises(InputError, match="builtins.eval"):
        load_numpy_pickle(path)


def test_corrupt_and_missing_pickles(tmp_path):
    path = tmp_path / "cut.pkl"
    path.write_bytes(pickle.dumps({"a": np.arange(100.0)})[:40])
    with pytest.raises(InputError, match="cannot be read"):
        load_numpy_pickle(path)
    with pytest.raises(InputError, match="not found"):
        load_numpy_pickle(tmp_path / "absent.pkl")
