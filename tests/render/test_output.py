"""write_views: loose files that decode back to the arrays, camera JSON that round-trips, atomic writes."""

import json

import numpy as np
import OpenEXR
from PIL import Image

from datagen.core.camera import Camera
from datagen.render.output import write_subject_record, write_views
from datagen.render.pipeline import render_subject
from datagen.run.worker import shard_view
from datagen.shards import layout
from datagen.shards.reader import SubjectRecord
from datagen.shards.writer import ShardWriter
from tests.render.fixtures import recipe, sphere_subject


def read_exr(path):
    """Plain OpenEXR, by the conventional channel names: Z (depth) or Y, X,Y,Z (vectors) or R,G,B (colours)."""
    channels = OpenEXR.File(str(path), separate_channels=True).channels()
    if len(channels) == 1:
        (channel,) = channels.values()
        return np.asarray(channel.pixels, dtype=np.float32)
    order = "XYZ" if "X" in channels else "RGB"
    return np.stack([np.asarray(channels[c].pixels, dtype=np.float32) for c in order], axis=-1)


def test_files_decode_back_and_are_byte_identical(tmp_path):
    r = recipe({"views": 3, "width": 48, "height": 48, "body_aovs": True}, {"albedo_variants": 2})
    views = list(render_subject(sphere_subject(), r, views=[0, 2]))
    names = write_views(views, tmp_path / "a")
    assert names == ["view_0000", "view_0000_v1", "view_0002", "view_0002_v1"]
    write_views(render_subject(sphere_subject(), r, views=[0, 2]), tmp_path / "b")
    files = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert not [f for f in files if f.startswith(".")]  # no temporaries left behind
    for name in files:  # same inputs and seed -> byte-identical outputs
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    view, folder = views[2], tmp_path / "a"
    assert np.array_equal(np.asarray(Image.open(folder / "view_0002.rgb.png")), view.rgb)
    assert np.array_equal(np.asarray(Image.open(folder / "view_0002.aov_mask.png")) > 127, view.mask)
    assert np.abs(np.asarray(Image.open(folder / "view_0002.mask.png")) / 255.0 - view.alpha).max() <= 0.5 / 255 + 1e-6
    assert not (folder / "view_0002.alpha.png").exists()
    assert np.array_equal(read_exr(folder / "view_0002.depth.exr"), view.aovs["depth"])  # float32, exact
    assert np.array_equal(read_exr(folder / "view_0002.position.exr"), view.aovs["position"])
    assert np.abs(read_exr(folder / "view_0002.normal.exr") - view.aovs["normal"]).max() < 1e-3  # half floats
    assert np.abs(read_exr(folder / "view_0002.albedo.exr") - view.aovs["albedo"]).max() < 1e-3
    assert np.array_equal(read_exr(folder / "view_0002.body_depth.exr"), view.body["depth"])
    meta = json.loads((folder / "view_0002.json").read_text())
    assert Camera.from_dict(meta["camera"]) == view.camera and meta["variation"] == view.variation
    assert meta["index"] == 2 and meta["variant"] == 0 and "view_0002.rgb.png" in meta["files"]
    assert "-z_cam" in meta["conventions"]["depth"] and "camera space" in meta["conventions"]["normal"]
    assert "coverage" in meta["conventions"]["mask"] and "pixel centre" in meta["conventions"]["aov_mask"]


def test_mask_png_is_the_same_file_as_a_shards(tmp_path):
    """One name, one meaning: `datagen render`'s mask.png and a shard's mask.png hold the same bytes."""
    r = recipe({"views": 2, "width": 40, "height": 40})
    (view,) = render_subject(sphere_subject(), r, views=[1])
    assert 0 < np.count_nonzero((view.alpha > 0) & (view.alpha < 1))  # anti-aliased edges: binary would differ
    write_views([view], tmp_path / "loose")
    (tmp_path / "shards").mkdir()
    with ShardWriter(tmp_path / "shards", "s") as writer:
        writer.add_body(np.zeros((3, 3)), np.array([[0, 1, 2]]))
        writer.write_subject({}, r.digest(), [view.yaw_deg], [view.pitch_deg])
        writer.add_view(shard_view(view))
        writer.finish()
    shard_mask = SubjectRecord(layout.index_path(tmp_path / "shards", "s")).read_member("s/view_0000.mask.png")
    assert (tmp_path / "loose" / "view_0001.mask.png").read_bytes() == shard_mask


def test_render_output_saves_source_to_canonical(tmp_path):
    cm_z_up = np.array([[0.01, 0, 0, 0.1], [0, 0, 0.01, 0], [0, -0.01, 0, 0.2], [0, 0, 0, 1]])
    subject = sphere_subject().transformed(cm_z_up, "canonical")
    write_subject_record(subject, tmp_path)
    saved = json.loads((tmp_path / "subject.json").read_text())
    assert saved["source_to_canonical"] == cm_z_up.tolist() and saved["body_model"] == subject.body.model
