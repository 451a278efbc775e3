from __future__ import annotations

import pytest

from tests.subjects.smplx_model import write_smpl_model, write_smplx_model


@pytest.fixture(scope="session")
def smplx_model_file(tmp_path_factory):
    """A generated SMPLX_NEUTRAL.npz (real keys and shapes), written once per test session."""
    return write_smplx_model(tmp_path_factory.mktemp("smplx_model") / "SMPLX_NEUTRAL.npz")


@pytest.fixture(scope="session")
def smpl_model_file(tmp_path_factory):
    return write_smpl_model(tmp_path_factory.mktemp("smpl_model") / "SMPL_NEUTRAL.npz")
