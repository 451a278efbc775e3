from __future__ import annotations

import numpy as np
import pytest
import trimesh
from PIL import Image

from datagen.core.errors import InputError
from datagen.subjects.meshio import read_mesh_geometry, read_scan, read_texture
from tests.subjects.fixtures import person, write_obj, write_ply, write_texture


def test_obj_with_mtl_and_texture(tmp_path):
    v, f, uv = person()
    write_obj(tmp_path / "scan.obj", v, f, uv, mtl="scan.mtl", texture="tex.jpeg")
    write_texture(tmp_path / "tex.jpeg", size=(8, 6))
    scan, texture_file = read_scan(tmp_path / "scan.obj")
    np.testing.assert_allclose(scan.vertices, v)
    np.testing.assert_array_equal(scan.faces, f)
    np.testing.assert_allclose(scan.uv, uv)
    assert scan.texture.shape == (6, 8, 3) and scan.texture.dtype == np.uint8
    assert texture_file == tmp_path / "tex.jpeg"
    assert scan.vertex_colors is None


def test_texture_override_and_png_with_alpha(tmp_path):
    v, f, uv = person()
    write_obj(tmp_path / "scan.obj", v, f, uv)
    Image.fromarray(np.full((4, 5, 4), 77, np.uint8), "RGBA").save(tmp_path / "t.png")
    scan, _ = read_scan(tmp_path / "scan.obj", texture=tmp_path / "t.png")
    assert scan.texture.shape == (4, 5, 3) and int(scan.texture[0, 0, 0]) == 77


def test_ply_vertex_colours(tmp_path):
    v, f, _ = person()
    colors = np.tile(np.array([[10, 20, 30, 255]], np.uint8), (len(v), 1))
    write_ply(tmp_path / "scan.ply", v, f, colors)
    scan, texture_file = read_scan(tmp_path / "scan.ply")
    assert texture_file is None
    np.testing.assert_array_equal(scan.vertex_colors[0], [10, 20, 30])
    assert scan.texture is None and scan.uv is None
    np.testing.assert_allclose(scan.vertices, v, atol=1e-6)  # PLY stores float32


def test_glb_embedded_texture_and_node_transform(tmp_path):
    v, f, uv = person()
    mesh = trimesh.Trimesh(v, f, process=False)
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(np.full((3, 7, 3), 200, np.uint8)))
    scene = trimesh.Scene()
    scene.add_geometry(mesh, transform=trimesh.transformations.translation_matrix([0.0, 0.5, 0.0]))
    scene.export(tmp_path / "scan.glb")
    scan, texture_file = read_scan(tmp_path / "scan.glb")
    assert texture_file is None  # embedded in the GLB
    assert scan.texture.shape == (3, 7, 3)
    assert scan.vertices[:, 1].min() == pytest.approx(v[:, 1].min() + 0.5, abs=1e-6)
    assert scan.uv.shape == (len(scan.vertices), 2)


def test_body_mesh_keeps_vertex_order(tmp_path):
    v, f, _ = person()
    order = np.random.default_rng(0).permutation(len(v))
    inverse = np.argsort(order)
    write_obj(tmp_path / "body.obj", v[order], inverse[f])
    vertices, faces = read_mesh_geometry(tmp_path / "body.obj")
    np.testing.assert_allclose(vertices, v[order])
    np.testing.assert_array_equal(faces, inverse[f])


def test_missing_texture_names_the_texture(tmp_path):
    v, f, uv = person()
    write_obj(tmp_path / "scan.obj", v, f, uv, mtl="scan.mtl", texture="gone.jpeg")
    with pytest.raises(InputError) as err:
        read_scan(tmp_path / "scan.obj")
    assert err.value.path == str(tmp_path / "gone.jpeg")
    assert "not found" in err.value.problem and "scan.obj" in err.value.problem


def test_unreadable_texture(tmp_path):
    v, f, uv = person()
    write_obj(tmp_path / "scan.obj", v, f, uv, mtl="scan.mtl", texture="bad.jpeg")
    (tmp_path / "bad.jpeg").write_bytes(b"not a jpeg at all")
    with pytest.raises(InputError, match="cannot be read as an image") as err:
        read_scan(tmp_path / "scan.obj")
    assert err.value.path == str(tmp_path / "bad.jpeg")
    with pytest.raises(InputError, match="not found"):
        read_texture(tmp_path / "none.png")


def test_missing_mtl_names_the_mtl(tmp_path):
    v, f, uv = person()
    write_obj(tmp_path / "scan.obj", v, f, uv, mtl="scan.mtl", texture="t.png")
    (tmp_path / "scan.mtl").unlink()
    with pytest.raises(InputError, match="material file") as err:
        read_scan(tmp_path / "scan.obj")
    assert err.value.path == str(tmp_path / "scan.mtl")


def test_two_textures_are_refused(tmp_path):
    (tmp_path / "scan.obj").write_text(
        "mtllib a.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nusemtl m1\nf 1 2 3\nusemtl m2\nf 1 2 4\n")
    (tmp_path / "a.mtl").write_text("newmtl m1\nmap_Kd one.png\nnewmtl m2\nmap_Kd two.png\n")
    with pytest.raises(InputError, match="2 textures"):
        read_scan(tmp_path / "scan.obj")


def test_unsupported_missing_and_garbage_files(tmp_path):
    (tmp_path / "scan.stl").write_text("solid x\nendsolid x\n")
    with pytest.raises(InputError, match="unsupported format '.stl'"):
        read_scan(tmp_path / "scan.stl")
    with pytest.raises(InputError, match="scan mesh not found"):
        read_scan(tmp_path / "nothing.obj")
    (tmp_path / "junk.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\nend_header\n\x00")
    with pytest.raises(InputError, match="cannot be read") as err:
        read_scan(tmp_path / "junk.ply")
    assert err.value.path == str(tmp_path / "junk.ply")
    (tmp_path / "points.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(InputError, match="empty"):
        read_scan(tmp_path / "points.obj")


def test_ply_uvs_without_a_texture_file_get_no_invented_texture(tmp_path):
    v, f, uv = person()
    mesh = trimesh.Trimesh(v, f, visual=trimesh.visual.TextureVisuals(uv=uv), process=False)
    mesh.export(tmp_path / "scan.ply")
    scan, _ = read_scan(tmp_path / "scan.ply")
    assert scan.uv is not None and scan.texture is None  # validation then asks for scan.texture
    write_texture(tmp_path / "t.png")
    assert read_scan(tmp_path / "scan.ply", texture=tmp_path / "t.png")[0].texture.shape == (6, 8, 3)
