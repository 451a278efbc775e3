"""Mitsuba back end: calibration round trip, NaN-free slivers, determinism, no per-view re-JIT, albedo atlas."""

from dataclasses import replace

import numpy as np
import pytest

from datagen.core.camera import Camera
from datagen.render.colour import srgb_to_linear
from datagen.render.pipeline import render_subject
from datagen.render.views import plan_views
from tests.render.fixtures import anny_subject, fan_subject, linear_colours, recipe


def visible_vertices(subject, camera: Camera, facing: float = 0.5) -> np.ndarray:
    """Scan vertices that face the camera (cos >= `facing`; grazing ones sit on the silhouette, where a pixel
    centre can miss the surface) with nothing between them and the camera, by Mitsuba ray queries."""
    import mitsuba as mi

    from datagen.render.appearance import smooth_normals
    from datagen.render.mitsuba_backend import _mesh, mitsuba_variant

    mitsuba_variant()
    v = subject.scan.vertices
    scene = mi.load_dict({"type": "scene", "m": _mesh("m", v, subject.scan.faces,
                                                      smooth_normals(v, subject.scan.faces))})
    eye = camera.eye()
    if camera.projection == "orthographic":
        d = np.tile(camera.rotation()[:, 2], (len(v), 1))  # toward the eye plane, along the camera axis
        far = np.full(len(v), 2.0 * camera.distance)
    else:
        d = eye - v
        far = np.linalg.norm(d, axis=1)
        d = d / far[:, None]
    start = v + 2e-3 * d  # leave the vertex's own faces
    ray = mi.Ray3f(mi.Point3f(np.ascontiguousarray(start.T, np.float32)), mi.Vector3f(np.ascontiguousarray(d.T, np.float32)))
    ray.maxt = mi.Float(np.ascontiguousarray(far, np.float32))
    cos = np.einsum("ij,ij->i", smooth_normals(v, subject.scan.faces), d)
    return ~np.array(scene.ray_test(ray)) & (cos >= facing)


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_calibration_round_trip(projection):
    """Projecting the scan with the SAVED camera lands visible vertices in the mask at their own depth."""
    subject = anny_subject()
    size = 256
    r = recipe({"views": 8, "width": size, "height": size, "projection": projection, "pitch_range_deg": [-20.0, 20.0]})
    views = list(render_subject(subject, r, views=[0, 3, 6]))
    for view in views:
        camera = Camera.from_dict(view.metadata()["camera"])  # what a consumer reads back
        assert camera == view.camera
        uv, z = camera.project(subject.scan.vertices)
        if projection == "orthographic":  # the saved 4x4 calibration gives the same pixels and depth
            h = np.c_[subject.scan.vertices, np.ones(len(z))] @ np.array(view.metadata()["camera"]["calibration"]).T
            assert np.allclose(h[:, :2], uv, atol=1e-9) and np.allclose(h[:, 2], z, atol=1e-9)
        vis = visible_vertices(subject, camera) & (uv >= 0).all(axis=1) & (uv < size).all(axis=1)
        assert vis.sum() > 1500
        col, row = np.floor(uv[vis]).astype(int).T
        inside = view.mask[row, col]
        assert inside.mean() >= 0.995, f"view {view.index}: {inside.mean():.4f} of visible vertices in the mask"
        # depth is -z_cam, not the ray length (off by cm to dm in perspective): the depth map, bilinearly
        # interpolated between the pixel centres around each vertex, gives the vertex's camera depth
        x, y = uv[vis, 0] - 0.5, uv[vis, 1] - 0.5
        x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
        ok = (x0 >= 0) & (y0 >= 0) & (x0 < size - 1) & (y0 < size - 1)
        x, y, x0, y0, zv = x[ok], y[ok], x0[ok], y0[ok], z[vis][ok]
        around = [(y0, x0), (y0, x0 + 1), (y0 + 1, x0), (y0 + 1, x0 + 1)]
        full = np.all([view.mask[r_, c_] for r_, c_ in around], axis=0)
        fx, fy = x - x0, y - y0
        weights = [(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy]
        depth = sum(w * view.aovs["depth"][r_, c_] for w, (r_, c_) in zip(weights, around, strict=True))
        err = np.abs(depth - zv)[full]
        # pixel size in metres at the orbit centre; a quarter-pixel misregistration doubles the median error
        pixel = 2 * camera.half_height / size
        if projection == "perspective":
            pixel = 2 * camera.distance * np.tan(np.radians(camera.fov_deg) / 2) / size
        assert full.sum() > 1000
        assert np.median(err) < 0.12 * pixel and err.mean() < 0.3 * pixel, (np.median(err), err.mean(), pixel)
        # the position AOV is the canonical point, consistent with depth through the same camera
        pts = view.aovs["position"][view.mask]
        assert np.allclose(-camera.to_camera(pts)[:, 2], view.aovs["depth"][view.mask], atol=1e-5)


def test_sliver_triangles_render_nan_free():
    """Every pixel of the fan sheet lands on a sliver; the vertex-colour atlas keeps all outputs finite."""
    r = recipe({"views": 2, "width": 64, "height": 64, "spp": 2, "body_aovs": True})
    views = list(render_subject(fan_subject(), r))
    for view in views:
        assert view.mask.sum() > 1000
        assert not any("nonfinite" in k for k in view.stats), view.stats  # nothing needed repairing
        for name, a in [*view.aovs.items(), *view.body.items(), ("alpha", view.alpha)]:
            assert np.isfinite(a).all(), name
        assert view.rgb[view.mask].max() > 0


def test_sliver_fixture_is_a_real_nan_trap():
    """Control: Mitsuba's own per-vertex colour path (`mesh_attribute`) gives NaN on the same sheet.

    If this starts failing, Mitsuba fixed the bug and appearance.py's atlas workaround may be dropped.
    """
    import drjit as dr
    import mitsuba as mi

    from datagen.render.mitsuba_backend import mitsuba_variant, sensor_to_world

    mitsuba_variant()
    scan = fan_subject().scan
    props = mi.Properties()
    props["bsdf"] = mi.load_dict({"type": "diffuse", "reflectance": {"type": "mesh_attribute", "name": "vertex_color"}})
    mesh = mi.Mesh("fan", len(scan.vertices), len(scan.faces), props=props, has_vertex_normals=True)
    mesh.add_attribute("vertex_color", 3, srgb_to_linear(scan.vertex_colors).ravel())
    p = mi.traverse(mesh)
    p["vertex_positions"] = dr.ravel(mi.Point3f(np.ascontiguousarray(scan.vertices.T, np.float32)))
    p["faces"] = dr.ravel(mi.Vector3u(np.ascontiguousarray(scan.faces.T, np.uint32)))
    p["vertex_normals"] = dr.ravel(mi.Normal3f(np.ascontiguousarray(scan.vertex_normals.T, np.float32)))
    p.update()
    camera = plan_views(fan_subject(), recipe({"views": 1}))[0].camera
    sensor = mi.load_dict({"type": "orthographic", "to_world": mi.ScalarTransform4f(sensor_to_world(camera)),
                           "film": {"type": "hdrfilm", "width": 64, "height": 64, "rfilter": {"type": "box"}},
                           "sampler": {"type": "stratified", "sample_count": 1, "jitter": False}})
    aov = np.array(mi.render(mi.load_dict({"type": "scene", "m": mesh}), sensor=sensor,
                             integrator=mi.load_dict({"type": "aov", "aovs": "a:albedo,d:depth"}), spp=1))
    assert np.isnan(aov).any(axis=-1).sum() > 10


def test_vertex_colour_atlas_interpolates_linearly():
    """The atlas reproduces barycentric interpolation of linear-RGB vertex colours: colour = a + B p."""
    subject = fan_subject()
    _, a, b = linear_colours(subject.scan.vertices)
    r = recipe({"views": 1, "width": 64, "height": 64}, {"brightness": [1, 1], "saturation": [1, 1], "hue_shift_deg": [0, 0]})
    (view,) = render_subject(subject, r)
    m = view.mask
    expected = view.aovs["position"][m] @ b.T + a
    err = np.abs(view.aovs["albedo"][m] - expected)
    assert np.percentile(err, 99) < 6e-3 and err.max() < 0.02  # 8-bit vertex colours, nothing more


@pytest.mark.parametrize("recolor", [False, True])
def test_same_seed_same_arrays_and_views_do_not_rejit(recolor):
    import drjit as dr

    subject = anny_subject()
    r = recipe({"views": 6, "width": 48, "height": 48, "spp": 4}, {"point_lights": 1, "recolor_garments": recolor})
    first = list(render_subject(subject, r, views=[0, 1]))
    again, kernels = [], []
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
        dr.kernel_history()  # clear
        for view in render_subject(subject, r, views=[0, 1, 2, 3]):
            again.append(view)
            kernels.append({k["hash"] for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT})
    for x, y in zip(first, again, strict=False):
        assert np.array_equal(x.rgb, y.rgb) and np.array_equal(x.alpha, y.alpha) and np.array_equal(x.mask, y.mask)
        for name in x.aovs:
            assert np.array_equal(x.aovs[name], y.aovs[name]), name
        assert x.variation == y.variation
    assert not np.array_equal(again[0].rgb, again[1].rgb)
    # Every view runs the very same kernels: per-view values (camera, lights, albedo matrix) travel as
    # opaque arrays. A value baked in as a literal would give each view new kernel hashes (and a re-JIT).
    assert kernels[1] and all(k == kernels[1] for k in kernels[2:]) and kernels[1] <= kernels[0]


def test_albedo_variants_share_geometry():
    r = recipe({"views": 2, "width": 48, "height": 48}, {"albedo_variants": 2, "hue_shift_deg": [-90.0, 90.0]})
    v0, v1 = list(render_subject(anny_subject(), r, views=[1]))
    assert (v0.index, v0.variant, v1.index, v1.variant) == (1, 0, 1, 1) and v1.name == "view_0001_v1"
    assert np.array_equal(v0.mask, v1.mask) and np.array_equal(v0.aovs["depth"], v1.aovs["depth"])
    assert np.abs(v0.aovs["albedo"] - v1.aovs["albedo"]).max() > 0.05


def test_spp_changes_noise_not_the_mean():
    """4x the samples: the same image on average (same lighting), closer to a 64-spp reference."""
    subject = anny_subject()
    specs = plan_views(subject, recipe({"views": 1, "width": 48, "height": 48, "spp": 4}))
    ref = next(render_subject(subject, recipe({"views": 1, "width": 48, "height": 48, "spp": 64}), views=specs))
    lo = next(render_subject(subject, recipe({"views": 1, "width": 48, "height": 48, "spp": 4}), views=specs))
    hi = next(render_subject(subject, recipe({"views": 1, "width": 48, "height": 48, "spp": 16}),
                             views=[replace(specs[0], variation=replace(specs[0].variation, seed=5))]))
    m = ref.mask
    lin = [srgb_to_linear(v.rgb)[m] for v in (ref, lo, hi)]
    assert abs(lin[1].mean() - lin[0].mean()) < 0.02 * lin[0].mean()
    assert np.abs(lin[2] - lin[0]).mean() < np.abs(lin[1] - lin[0]).mean()


def test_garment_recolouring_leaves_skin_alone():
    """Same seed with and without re-colouring: skin (region 0) keeps its albedo, garment regions change."""
    from tests.render.fixtures import sphere_subject

    subject = sphere_subject()
    base = {"hue_shift_deg": [0.0, 0.0], "garment_hue_shift_deg": [120.0, 120.0], "garment_saturation": [1.0, 1.0]}
    plain = next(render_subject(subject, recipe({"views": 1}, base), views=[0]))
    recoloured = next(render_subject(subject, recipe({"views": 1}, {**base, "recolor_garments": True}), views=[0]))
    y = plain.aovs["position"][..., 1]
    v = (y - subject.scan.vertices[:, 1].min()) / np.ptp(subject.scan.vertices[:, 1])
    band = np.minimum((v * 6).astype(int), 5)  # the fixture's stripes: band 5 (the top) is skin
    m = plain.mask & recoloured.mask
    skin, garment = m & (band == 5) & (v < 0.98), m & (band <= 3) & (band >= 1)
    diff = np.abs(plain.aovs["albedo"] - recoloured.aovs["albedo"]).max(axis=-1)
    assert skin.sum() > 20 and garment.sum() > 200
    assert np.median(diff[skin]) < 1e-4 and np.median(diff[garment]) > 0.05
