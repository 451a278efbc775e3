import pytest
import torch


@pytest.fixture(autouse=True)
def _one_torch_thread():
    # The suite shares 2 cores; one intra-op thread keeps timings stable and results bitwise repeatable.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def tiny_shards(tmp_path_factory):
    """Four synthetic clothed subjects baked with the tiny recipe: real renders, real shards (ids synth_0000..3)."""
    import os

    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from datagen.run.bake import bake
    from tests.sesdf.fixtures import write_subject_folder

    root = tmp_path_factory.mktemp("sesdf_data")
    dataset = write_subject_folder(root / "subjects", 4)
    out = root / "shards"
    result = bake(dataset, "render_configs/tiny.toml", out, workers=2)
    assert not result.failures
    return out
