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
def synth_subjects(tmp_path_factory):
    """Four synthetic clothed subjects (ANNY body fits), ids synth_0000..3."""
    import os

    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from tests.sesdf.fixtures import write_subject_folder

    return write_subject_folder(tmp_path_factory.mktemp("sesdf_subjects") / "subjects", 4)


@pytest.fixture(scope="session")
def tiny_shards(synth_subjects, tmp_path_factory):
    """The four synthetic subjects baked with the tiny recipe: real renders, real shards."""
    from datagen.run.bake import bake

    out = tmp_path_factory.mktemp("sesdf_data") / "shards"
    result = bake(synth_subjects, "render_configs/tiny.toml", out, workers=2)
    assert not result.failures
    return out


@pytest.fixture(scope="session")
def perturbed_shards(synth_subjects, tmp_path_factory):
    """Two of them (synth_0000, synth_0001) baked with the tiny recipe plus [perturb] (2 copies, ICON's pose
    noise on ANNY's 12 joints): each shard holds the exact fit and 2 perturbed ones."""
    import shutil
    from pathlib import Path

    from datagen.run.bake import bake

    root = tmp_path_factory.mktemp("sesdf_perturbed")
    for sid in ("synth_0000", "synth_0001"):
        shutil.copytree(synth_subjects / sid, root / "subjects" / sid)
    recipe = root / "perturbed.toml"
    recipe.write_text(
        Path("render_configs/tiny.toml").read_text() + "\n[perturb]\nenabled = true\ncopies = 2\n"
    )
    result = bake(root / "subjects", recipe, root / "shards", workers=2)
    assert not result.failures
    return root / "shards"
