"""ICON's inputs: back normal maps (scan and body) from the opposite camera, and body-vertex visibility per view."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from datagen.core.encode import decode_exr, decode_npy
from datagen.core.errors import ConfigError
from datagen.render.output import view_files
from datagen.render.pipeline import render_subject
from datagen.render.views import opposite_camera, plan_views
from datagen.sample.body_features import body_vertex_normals
from tests.render.fixtures import anny_subject, recipe

ICON = {"back_normals": True, "body_aovs": True, "body_back": True}


@pytest.mark.parametrize("backend", ["mitsuba", "pyrender"])
def test_back_normals_are_the_opposite_views_front_normals(backend):
    """In a 360-degree plan, view i's normal_back (scan and body) is the front normal AOV of the view at yaw + 180."""
    views = list(render_subject(anny_subject(), recipe({**ICON, "views": 4, "width": 80, "height": 80}), backend=backend))
    for i, j in [(0, 2), (1, 3), (2, 0)]:
        front, back = views[j], views[i]
        assert back.yaw_deg == (front.yaw_deg + 180.0) % 360.0
        assert back.mask.sum() > 500 and (np.linalg.norm(back.aovs["normal_back"], axis=2) > 0.5).sum() > 500
        np.testing.assert_allclose(back.aovs["normal_back"], front.aovs["normal"], atol=1e-6)
        np.testing.assert_allclose(back.body["normal_back"], front.body["normal"], atol=1e-6)
    # Seen from behind, the back camera's normals face that camera (+z), as it renders them (not mirrored):
    # the front view's back normals are the yaw-180 view's, not view 0's normals flipped left-right.
    n = views[0].aovs["normal_back"]
    assert n[..., 2][np.linalg.norm(n, axis=2) > 0.5].mean() > 0.5
    assert not np.allclose(n, views[0].aovs["normal"][:, ::-1] * [-1, 1, -1], atol=1e-2)


def test_back_camera_with_pitch_looks_back_along_the_same_line():
    """With pitch, the back camera is yaw + 180 and pitch negated (eye mirrored through the target); normal_back is
    what that camera renders, and the view's JSON names it."""
    subject = anny_subject()
    r = recipe({**ICON, "views": 3, "width": 64, "height": 64, "pitch_range_deg": [10.0, 25.0]})
    spec = plan_views(subject, r)[1]
    (view,) = render_subject(subject, r, views=[spec])
    back = opposite_camera(spec.camera)
    np.testing.assert_allclose(back.eye(), -spec.camera.eye(), atol=1e-9)
    (direct,) = render_subject(subject, r, views=[replace(spec, camera=back)])
    np.testing.assert_allclose(view.aovs["normal_back"], direct.aovs["normal"], atol=1e-6)
    meta = view.metadata()
    assert meta["back_camera"]["yaw_deg"] == back.yaw_deg and meta["back_camera"]["pitch_deg"] == -spec.pitch_deg


def _unoccluded(subject, camera, points, normals):
    """Body vertices with nothing of the body between them and the camera (ray from just off the vertex toward
    the camera: a different query than the renderer's ray to the vertex)."""
    import mitsuba as mi

    from datagen.render.mitsuba_backend import _mesh, mitsuba_variant

    mitsuba_variant()
    b = subject.body
    scene = mi.load_dict({"type": "scene", "m": _mesh("m", b.vertices, b.faces, body_vertex_normals(b.vertices, b.faces))})
    d = np.tile(camera.rotation()[:, 2], (len(points), 1))
    start = points + 3e-3 * d
    ray = mi.Ray3f(mi.Point3f(np.ascontiguousarray(start.T, np.float32)), mi.Vector3f(np.ascontiguousarray(d.T, np.float32)))
    return ~np.array(scene.ray_test(ray))


def test_body_visibility_front_visible_back_of_torso_not():
    subject = anny_subject()
    views = list(render_subject(subject, recipe({"views": 4, "width": 64, "height": 64, "body_visibility": True})))
    v, f = subject.body.vertices, subject.body.faces
    normals = body_vertex_normals(v, f)
    torso = (np.abs(v[:, 0]) < 0.12) & (v[:, 1] > -0.25) & (v[:, 1] < 0.3)
    assert torso.sum() > 300
    for view in views:
        vis = view.arrays["body_visibility"]
        assert vis.dtype == np.uint8 and vis.shape == (len(v),) and set(np.unique(vis)) <= {0, 1}
        toward = normals @ view.camera.rotation()[:, 2]
        facing = (toward > 0.5) & _unoccluded(subject, view.camera, v, normals)
        assert facing.sum() > 1000
        assert vis[facing].mean() > 0.995, f"view {view.index}: {vis[facing].mean():.4f} of facing vertices visible"
        assert not vis[torso & (toward < -0.3)].any()  # the far side of the torso: all hidden
        # Elsewhere a few thin, creased parts (lips, eyelids, fingers) face away yet nothing hides them.
        assert vis[toward < -0.3].mean() < 0.01
    front, back = views[0].arrays["body_visibility"], views[2].arrays["body_visibility"]
    chest, spine = torso & (normals[:, 2] > 0.7), torso & (normals[:, 2] < -0.7)
    assert chest.sum() > 50 and spine.sum() > 50
    assert front[chest].all() and not front[spine].any()
    assert back[spine].all() and not back[chest].any()


def test_visibility_and_back_normals_reach_the_loose_files():
    subject = anny_subject()
    (view,) = render_subject(subject, recipe({**ICON, "body_visibility": True, "width": 32, "height": 32}), views=[0])
    files = view_files(view)
    np.testing.assert_array_equal(decode_npy(files["view_0000.body_visibility.npy"]), view.arrays["body_visibility"])
    for name, image in [("normal_back", view.aovs["normal_back"]), ("body_normal_back", view.body["normal_back"])]:
        np.testing.assert_allclose(decode_exr(files[f"view_0000.{name}.exr"]), image, atol=2e-3)  # half floats
    meta = view.metadata()
    assert meta["arrays"] == ["body_visibility"] and "ICON" in meta["conventions"]["body_visibility"]


def test_pyrender_refuses_body_visibility_in_one_line():
    r = recipe({"views": 1, "width": 16, "height": 16, "body_visibility": True})
    with pytest.raises(ConfigError) as info:
        list(render_subject(anny_subject(), r, backend="pyrender"))
    assert "body_visibility" in str(info.value) and "mitsuba" in str(info.value) and "\n" not in str(info.value)


def test_a_bake_at_icon_options_stores_them_in_the_shard(tmp_path):
    """The shard a trainer reads: back normals and body normals as EXR AOVs, body_visibility as a per-view array,
    and the colour at G_s (the fixture scan is textured)."""
    from datagen.run.bake import bake
    from datagen.shards.reader import ShardDataset
    from tests.run.fixtures import write_dataset

    data = write_dataset(tmp_path / "data", 1)
    toml = (Path(__file__).resolve().parents[2] / "render_configs" / "tiny.toml").read_text()
    recipe_path = tmp_path / "icon_tiny.toml"
    recipe_path.write_text(toml.replace("spp = 2\n", "spp = 2\nback_normals = true\nbody_aovs = true\n"
                                        "body_back = true\nbody_visibility = true\n"))
    assert not bake(data, recipe_path, tmp_path / "shards", workers=1).failures
    ds = ShardDataset(tmp_path / "shards")
    rec = ds.subject(ds.subject_ids[0])
    front, back = rec.view(0, aovs=True), rec.view(2, aovs=True)
    assert {"normal_back", "body_normal", "body_normal_back"} <= set(front.aovs)
    np.testing.assert_allclose(front.aovs["normal_back"], back.aovs["normal"], atol=1e-6)
    np.testing.assert_allclose(front.aovs["body_normal_back"], back.aovs["body_normal"], atol=1e-6)
    vis = front.arrays["body_visibility"]
    assert vis.dtype == np.uint8 and vis.shape == (len(rec.body_vertices),) and 0 < vis.mean() < 1
    colors = rec.samples(0)["surface_colors"]
    assert colors.dtype == np.uint8 and colors.shape == rec.samples(0)["surface_points"].shape
