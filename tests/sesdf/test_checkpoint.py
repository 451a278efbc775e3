import pytest
import torch

from datagen.core.errors import InputError
from sesdf.checkpoint import latest_checkpoint, list_checkpoints, load_checkpoint, save_checkpoint


def test_save_keep_last_and_reload(tmp_path):
    for step in (1, 2, 3, 10):
        save_checkpoint(tmp_path, {"step": step, "w": torch.full((3,), float(step))}, keep_last=2)
    assert [p.name for p in list_checkpoints(tmp_path)] == ["step_00000003.pt", "step_00000010.pt"]
    state = load_checkpoint(tmp_path)  # a folder means its latest
    assert state["step"] == 10 and torch.equal(state["w"], torch.full((3,), 10.0))
    assert latest_checkpoint(tmp_path).name == "step_00000010.pt"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_truncated_or_foreign_checkpoints_are_one_line_errors(tmp_path):
    path = save_checkpoint(tmp_path, {"step": 5, "w": torch.zeros(1000)}, keep_last=3)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="not a readable checkpoint") as e:
        load_checkpoint(path)
    assert "\n" not in str(e.value)
    other = tmp_path / "step_00000006.pt"
    torch.save({"hello": 1}, other)
    with pytest.raises(InputError, match="not a sesdf checkpoint"):
        load_checkpoint(other)
    with pytest.raises(InputError, match="checkpoint not found"):
        load_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no checkpoint"):
        load_checkpoint(tmp_path / "empty")
