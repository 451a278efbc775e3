from __future__ import annotations

import numpy as np
import pytest
import trimesh

from datagen.core.errors import InputError
from datagen.subjects import write
from datagen.subjects.write import BodyFiles, ScanFiles, is_complete, write_subject


def _tetra() -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return v, f


def _subject(texture_value: int = 128) -> tuple[ScanFiles, BodyFiles]:
    v, f = _tetra()
    uv = np.array([[0.1, 0.1], [0.9, 0.1], [0.5, 0.9], [0.2, 0.7]])
    texture = np.full((8, 8, 3), texture_value, dtype=np.uint8)
    scan = ScanFiles(v * 1.1, f, uv, f, texture, np.zeros((8, 8), dtype=np.uint8))
    return scan, BodyFiles("mesh", v, f)


def test_written_files_round_trip(tmp_path):
    scan, body = _subject()
    folder = write_subject(tmp_path, "s0", scan, body, {"note": "x", "n": 3})
    assert is_complete(folder) and sorted(p.name for p in tmp_path.iterdir()) == ["s0"]
    mesh = trimesh.load(folder / "scan.obj", process=False)
    np.testing.assert_allclose(
        mesh.vertices[np.argsort(mesh.vertices[:, 0] + 2 * mesh.vertices[:, 1])][:1], [[0, 0, 0]]
    )
    assert len(mesh.faces) == 4 and mesh.visual.uv is not None
    ply = trimesh.load(folder / "body.ply", process=False)
    np.testing.assert_array_equal(ply.vertices, body.vertices)
    np.testing.assert_array_equal(ply.faces, body.faces)


def test_body_params_bytes_are_deterministic_and_loadable(tmp_path):
    arrays = {"b": np.arange(6.0).reshape(2, 3), "a": np.zeros(3)}
    scan, body = _subject()
    paths = []
    for name, params in (("one", arrays), ("two", dict(reversed(list(arrays.items()))))):
        folder = write_subject(tmp_path / name, "s0", scan, BodyFiles("mesh", body.vertices, body.faces, params))
        paths.append(folder / "body.npz")
    assert paths[0].read_bytes() == paths[1].read_bytes()
    with np.load(paths[0]) as data:
        np.testing.assert_array_equal(data["b"], arrays["b"])


def test_a_crash_leaves_no_subject_and_no_partial_folder(tmp_path, monkeypatch):
    scan, body = _subject()

    def broken(path, image):
        raise OSError("disk full")

    monkeypatch.setattr(write, "write_png", broken)
    with pytest.raises(OSError, match="disk full"):
        write_subject(tmp_path, "s0", scan, body)
    assert list(tmp_path.iterdir()) == []


def test_existing_subject_needs_overwrite_and_is_replaced_whole(tmp_path):
    scan, body = _subject(10)
    write_subject(tmp_path, "s0", scan, body)
    with pytest.raises(InputError, match="already exists"):
        write_subject(tmp_path, "s0", scan, body)
    scan2, _ = _subject(200)
    folder = write_subject(tmp_path, "s0", scan2, body, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s0"]
    assert trimesh.load(folder / "scan.obj", process=False).visual.material.image.getpixel((0, 0))[0] == 200


def test_a_folder_without_its_manifest_is_not_complete(tmp_path):
    (tmp_path / "s0").mkdir()
    (tmp_path / "s0" / "scan.obj").write_text("")
    assert not is_complete(tmp_path / "s0")
