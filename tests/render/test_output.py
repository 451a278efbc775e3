"""write_views: loose files that decode back to the arrays, camera JSON that round-trips, atomic writes."""

import json

import numpy as np
import OpenEXR
from PIL import Image

from datagen.render.camera import Camera
from datagen.render.output import write_views
from datagen.render.pipeline import render_subject
from tests.render.fixtures import recipe, sphere_subject


def read_exr(path):
    (channel,) = OpenEXR.File(str(path)).channels().values()
    return np.asarray(channel.pixels, dtype=np.float32)


def test_files_decode_back_and_are_byte_identical(tmp_path):
    r = recipe({"views": 3, "width": 48, "height": 48, "body_aovs": True}, {"albedo_variants": 2})
    views = list(render_subject(sphere_subject(), r, views=[0, 2]))
    names = write_views(views, tmp_path / "a")
    assert names == ["view_000", "view_000_v1", "view_002", "view_002_v1"]
    write_views(render_subject(sphere_subject(), r, views=[0, 2]), tmp_path / "b")
    files = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert not [f for f in files if f.startswith(".")]  # no temporaries left behind
    for name in files:  # same inputs and seed -> byte-identical outputs
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    view, folder = views[2], tmp_path / "a"
    assert np.array_equal(np.asarray(Image.open(folder / "view_002.rgb.png")), view.rgb)
    assert np.array_equal(np.asarray(Image.open(folder / "view_002.mask.png")) > 127, view.mask)
    assert np.abs(np.asarray(Image.open(folder / "view_002.alpha.png")) / 255.0 - view.alpha).max() <= 0.5 / 255 + 1e-6
    assert np.array_equal(read_exr(folder / "view_002.depth.exr"), view.aovs["depth"])  # float32, exact
    assert np.array_equal(read_exr(folder / "view_002.position.exr"), view.aovs["position"])
    assert np.abs(read_exr(folder / "view_002.normal.exr") - view.aovs["normal"]).max() < 1e-3  # half floats
    assert np.abs(read_exr(folder / "view_002.albedo.exr") - view.aovs["albedo"]).max() < 1e-3
    assert np.array_equal(read_exr(folder / "view_002.body_depth.exr"), view.body["depth"])
    meta = json.loads((folder / "view_002.json").read_text())
    assert Camera.from_dict(meta["camera"]) == view.camera and meta["variation"] == view.variation
    assert meta["index"] == 2 and meta["variant"] == 0 and "view_002.rgb.png" in meta["files"]
    assert "-z_cam" in meta["conventions"]["depth"] and "camera space" in meta["conventions"]["normal"]
