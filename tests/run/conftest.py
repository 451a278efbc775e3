from __future__ import annotations

import pytest

from tests.run.fixtures import write_dataset
from tests.subjects.smplx_model import write_smplx_model


@pytest.fixture(scope="session")
def good_dataset(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("dataset"), 5)


@pytest.fixture(scope="session")
def reference_bake(good_dataset, tmp_path_factory):
    """One uninterrupted bake of the good dataset (tiny recipe), the reference for the other tests."""
    from datagen.run.bake import bake

    out = tmp_path_factory.mktemp("reference") / "shards"
    result = bake(good_dataset, "render_configs/tiny.toml", out, workers=1)
    assert not result.failures
    return out


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    """An SMPL-X-format model file (the real key names, shapes and dtypes) for parameter fits."""
    return write_smplx_model(tmp_path_factory.mktemp("model") / "SMPLX_NEUTRAL.npz")
