import numpy as np

from datagen.core.camera import Camera
from sesdf.metrics import sample_mesh
from sesdf.preview import comparison_sheet, mesh_normal_image, points_normal_image
from tests.sesdf.fixtures import sphere_mesh


def test_sphere_renders_with_camera_space_normals():
    v, f = sphere_mesh(0.5, 4)
    cam = Camera(48, 48, yaw_deg=30.0, half_height=1.0)
    img = mesh_normal_image(v, f, cam)
    # the centre sees the sphere's point facing the camera: normal (0, 0, 1) in camera space
    assert np.abs(img[24, 24].astype(int) - [128, 128, 255]).max() <= 12
    assert (img[0, 0] == 255).all()  # background
    covered = (img != 255).any(axis=2).mean()
    assert abs(covered - np.pi * 0.25**2) < 0.03  # the disc covers pi r^2 of the (2 m)^2 image
    # the right edge of the disc faces camera +x: red channel high
    assert img[24, 35, 0] > 200
    s = sample_mesh(v, f, 20000, np.random.default_rng(0))
    splat = points_normal_image(s.points, s.normals, cam)
    assert np.abs(splat[24, 24].astype(int) - [128, 128, 255]).max() <= 20
    assert covered <= (splat != 255).any(axis=2).mean() < 1.4 * covered  # 3x3 splats widen the rim
    sheet = comparison_sheet([[img, splat]])
    assert sheet.shape == (48 + 8, 2 * 48 + 12, 3)


def test_preview_ground_truth_is_the_scan_without_speckle_holes(tiny_shards, tmp_path):
    from dataclasses import replace

    from PIL import Image
    from scipy import ndimage

    from datagen.api import ShardDataset
    from sesdf.preview import ground_truth_image, preview_file
    from sesdf.reconstruct import save_mesh

    rec = ShardDataset(tiny_shards).subject("synth_0002")
    assert rec.has_scan
    view = rec.view(0)
    panel = ground_truth_image(rec, view.camera)
    covered = (panel != 255).any(axis=2)
    holes = ndimage.binary_fill_holes(covered) & ~covered
    assert holes.sum() <= 0.002 * covered.sum()  # a ray-cast surface: no gaps between samples
    # The shard's own render of the scan has the same silhouette: its coverage (at spp 2 a rim pixel is
    # 0 or 0.5 covered) adds up to the panel's area, and the panel stays inside it.
    assert abs(covered.sum() - view.mask.sum()) < 0.03 * view.mask.sum()
    assert (covered & (view.mask > 0)).sum() >= 0.99 * covered.sum()
    # At the preview's default 256 px the G_s splat (the fallback for shards without the scan) is speckled;
    # the scan is not.
    big = replace(view.camera, width=256, height=256)
    scan = (ground_truth_image(rec, big) != 255).any(axis=2)
    sets = [rec.samples(k) for k in range(rec.num_sample_sets)]
    pts = np.concatenate([s["surface_points"] for s in sets])
    nrm = np.concatenate([s["surface_normals"] for s in sets])
    splat = (points_normal_image(pts, nrm, big, 1) != 255).any(axis=2)

    def speckle(m):  # background pixels a 3x3 closing fills, per covered pixel
        return (ndimage.binary_closing(m, np.ones((3, 3)), border_value=0) & ~m).sum() / m.sum()

    assert speckle(scan) < 0.02 < 0.05 < speckle(splat), (speckle(scan), speckle(splat))
    v, f = sphere_mesh(0.3, 2)
    mesh = tmp_path / "pred.obj"
    save_mesh(mesh, v, f)
    out = preview_file(mesh, tiny_shards, "synth_0002", tmp_path / "p.png", (0.0,), 64)
    sheet = np.asarray(Image.open(out).convert("RGB"))
    assert np.array_equal(sheet[4:68, 72:136], panel)  # the command's middle panel is the scan's


def test_preview_shades_a_reconstruction_by_the_normals_saved_with_it(tiny_shards, tmp_path):
    """`sesdf preview` reads the mesh file's own vn (a reconstruction's gradient normals) and shades by them; a
    file without vn is shaded by its faces. On a coarse sphere, smooth normals differ from the facets."""
    from PIL import Image

    from datagen.api import read_mesh_with_normals
    from sesdf.preview import preview_file
    from sesdf.reconstruct import save_mesh

    v, f = sphere_mesh(0.3, 1)
    n = v / np.linalg.norm(v, axis=1, keepdims=True)
    smooth, plain = save_mesh(tmp_path / "smooth.obj", v, f, n), save_mesh(tmp_path / "plain.obj", v, f)
    rv, rf, rn = read_mesh_with_normals(smooth)
    assert np.allclose(rv, v, atol=1e-6) and np.array_equal(rf, f)
    assert rn is not None and np.allclose(rn / np.linalg.norm(rn, axis=1, keepdims=True), n, atol=1e-5)
    assert read_mesh_with_normals(plain)[2] is None  # never computed where the file has none
    sheets = [np.asarray(Image.open(preview_file(m, tiny_shards, "synth_0002", tmp_path / f"{m.stem}.png", (0.0,),
                                                 64)).convert("RGB")) for m in (smooth, plain)]  # fmt: skip
    prediction = [s[4:68, 140:204].astype(int) for s in sheets]
    covered = (prediction[1] != 255).any(axis=2)
    assert covered.sum() > 200 and np.array_equal(covered, (prediction[0] != 255).any(axis=2))
    assert np.abs(prediction[0] - prediction[1])[covered].max() > 20  # smooth shading, not the facets
