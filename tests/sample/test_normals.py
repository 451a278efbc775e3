"""Ground-truth normals on real-scan meshes: texture seams (split vertices), the OBJ's own `vn`, degenerate faces."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import trimesh

from datagen.render.appearance import smooth_normals
from datagen.sample.settings import SampleSettings
from datagen.sample.subject_samples import sample_subject
from datagen.sample.surface import NORMALS_COMPUTED, NORMALS_FROM_SCAN, SurfaceSampler, vertex_normals
from datagen.subjects.meshio import read_scan
from datagen.subjects.record import ScanMesh
from datagen.subjects.topology import mesh_topology, position_count, weld_by_position
from tests.sample.fixtures import anny_subject, split_along_seam


def angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.einsum("ij,ij->i", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def seamed_anny():
    """The ANNY scan fixture, and the same scan with a texture seam down its middle (x = 0 plane)."""
    subject = anny_subject()
    v, f = subject.scan.vertices, subject.scan.faces
    split_v, split_f = split_along_seam(v, f, v[f].mean(axis=1)[:, 0] > 0.0)
    return subject, replace(subject, scan=ScanMesh(vertices=split_v, faces=split_f))


def test_welding_maps_seam_copies_to_one_position():
    subject, seamed = seamed_anny()
    n = len(subject.scan.vertices)
    weld = weld_by_position(seamed.scan.vertices)
    assert len(seamed.scan.vertices) > n + 100  # the seam split many vertices
    assert np.array_equal(weld[:n], np.arange(n)) and position_count(weld) == n
    assert np.array_equal(weld[seamed.scan.faces], subject.scan.faces)
    # -0.0 and 0.0 are one position
    assert position_count(weld_by_position(np.array([[0.0, -0.0, 1.0], [-0.0, 0.0, 1.0]]))) == 1
    a, b = mesh_topology(subject.scan.vertices, subject.scan.faces), mesh_topology(seamed.scan.vertices,
                                                                                     seamed.scan.faces)
    assert a == b and a.vertices == n  # vertex, hole and component counts see through the seam


def test_seam_split_scan_gives_the_welded_scans_surface_normals():
    """A scan split along a texture seam samples the same G_s normals as the welded scan (once: 26 deg off)."""
    subject, seamed = seamed_anny()
    settings = SampleSettings(surface_points=20_000, occupancy_points=200, sample_sets=1)
    welded = sample_subject(subject, settings, seed=0).sets[0]
    split = sample_subject(seamed, settings, seed=0).sets[0]
    np.testing.assert_array_equal(split["surface_points"], welded["surface_points"])  # same faces, same draws
    assert angles_deg(split["surface_normals"], welded["surface_normals"]).max() < 0.5
    # ... and the renderer's normals at the seam copies are the welded ones too
    n = len(subject.scan.vertices)
    render_n = smooth_normals(seamed.scan.vertices, seamed.scan.faces)
    copies = weld_by_position(seamed.scan.vertices)[n:]
    assert angles_deg(render_n[n:], render_n[copies]).max() < 1e-3
    assert angles_deg(render_n[:n], smooth_normals(subject.scan.vertices, subject.scan.faces)).max() < 1e-3


def test_degenerate_faces_give_finite_normals():
    """Zero-area faces (repeated corners, collinear corners) made libigl's normals NaN at their corners."""
    sphere = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces, dtype=np.int64)
    rng = np.random.default_rng(0)
    a, b = f[rng.integers(0, len(f), 300), 0], f[rng.integers(0, len(f), 300), 1]
    midpoints = 0.5 * (v[f[:300, 0]] + v[f[:300, 1]])  # collinear with an edge: zero area, no NaN in the input
    m = len(v) + np.arange(300)
    v_all = np.concatenate([v, midpoints])
    f_all = np.concatenate([f, np.stack([a, a, b], axis=1), np.stack([f[:300, 0], m, f[:300, 1]], axis=1),
                            [[m[0], m[0], m[0]]]])
    normals, source = vertex_normals(v_all, f_all, None)
    assert source == NORMALS_COMPUTED and np.all(np.isfinite(normals))
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    clean, _ = vertex_normals(v, f, None)
    assert angles_deg(normals[: len(v)], clean).max() < 1e-5  # the degenerate faces change nothing
    assert np.all(np.isfinite(smooth_normals(v_all, f_all)))
    g_s = SurfaceSampler(v_all, f_all, normals).sample(5000, rng)
    assert np.all(np.isfinite(g_s.normals))


def test_given_normals_are_averaged_over_the_copies_of_a_position():
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])  # rows 0 and 3: one point
    f = np.array([[0, 1, 2], [3, 2, 1]])
    given = np.array([[0.0, 0.3, 1.0], [0.0, 0.0, 2.0], [0.0, 0.0, 1.0], [0.0, -0.3, 1.0]])
    normals, source = vertex_normals(v, f, given)
    assert source == NORMALS_FROM_SCAN
    np.testing.assert_allclose(normals[[0, 3]], [[0.0, 0.0, 1.0]] * 2, atol=1e-12)
    np.testing.assert_allclose(normals[1], [0.0, 0.0, 1.0], atol=1e-12)  # unit length


def twisted_field(points: np.ndarray) -> np.ndarray:
    """A smooth unit field visibly unlike the sphere's geometric normals (up to ~20 deg off)."""
    n = points / np.linalg.norm(points, axis=1, keepdims=True) + np.array([0.35, 0.0, 0.0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def write_obj_with_vn(path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """An OBJ as scanners write them: a UV seam (x > 0 faces use their own `vt`), and `vn` listed in another order
    than `v`, so each corner's vn index differs from its v index (`f v/vt/vn`)."""
    n = len(vertices)
    perm = np.random.default_rng(5).permutation(n)  # vn row k holds the normal of vertex perm[k]
    vn_of = np.argsort(perm)
    side = vertices[faces].mean(axis=1)[:, 0] > 0.0
    lines = [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in vertices]
    uv = 0.5 + 0.5 * vertices[:, :2]
    lines += [f"vt {u:.6f} {t:.6f}" for u, t in np.concatenate([uv, uv * 0.5])]
    lines += [f"vn {x:.9f} {y:.9f} {z:.9f}" for x, y, z in twisted_field(vertices)[perm]]
    for face, s in zip(faces, side, strict=True):
        lines.append("f " + " ".join(f"{a + 1}/{a + 1 + n * s}/{vn_of[a] + 1}" for a in face))
    path.write_text("\n".join(lines) + "\n")


def test_obj_vn_are_read_used_for_g_s_and_recorded(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces, dtype=np.int64)
    write_obj_with_vn(tmp_path / "scan.obj", v, f)
    scan, _ = read_scan(tmp_path / "scan.obj")
    assert len(scan.vertices) > len(v)  # split along the UV seam
    assert scan.vertex_normals is not None
    normals, source = vertex_normals(scan.vertices, scan.faces, scan.vertex_normals)
    assert source == NORMALS_FROM_SCAN
    assert angles_deg(normals, twisted_field(scan.vertices)).max() < 1e-4  # per vertex, through the vn indices
    # G_s interpolates the file's normals, not the geometry's (which are up to ~20 deg away)
    g_s = SurfaceSampler(scan.vertices, scan.faces, normals).sample(5000, np.random.default_rng(0))
    assert angles_deg(g_s.normals, twisted_field(g_s.points)).max() < 1.0
    computed, _ = vertex_normals(scan.vertices, scan.faces, None)
    assert angles_deg(computed, twisted_field(scan.vertices)).max() > 10.0
    # ... and recorded in the samples' metadata, through a subject
    subject = replace(anny_subject(), scan=scan)
    info = sample_subject(subject, SampleSettings(surface_points=100, occupancy_points=100, sample_sets=1), 0).info
    assert info["surface_normals"] == NORMALS_FROM_SCAN
    # Without `vn` (and `f v/vt`) the file has no normals: computed, and recorded so
    lines = (tmp_path / "scan.obj").read_text().splitlines()
    no_vn = [" ".join(c.rsplit("/", 1)[0] for c in ln.split()) if ln.startswith("f ") else ln for ln in lines]
    (tmp_path / "no_vn.obj").write_text("\n".join(ln for ln in no_vn if not ln.startswith("vn ")) + "\n")
    bare, _ = read_scan(tmp_path / "no_vn.obj")
    assert bare.vertex_normals is None
    assert vertex_normals(bare.vertices, bare.faces, bare.vertex_normals)[1] == NORMALS_COMPUTED


def test_rendered_normal_aov_is_seamless():
    """The normal AOV of a scan split along a texture seam is the welded scan's: it once showed the seam
    (7.9 deg median error at seam vertices on a real scan)."""
    from datagen.render.pipeline import render_subject
    from tests.render.fixtures import anny_subject as textured_anny
    from tests.render.fixtures import recipe

    subject = textured_anny()
    v, f = subject.scan.vertices, subject.scan.faces
    split_v, split_f = split_along_seam(v, f, v[f].mean(axis=1)[:, 0] > 0.0)
    uv = np.concatenate([subject.scan.uv, subject.scan.uv[weld_by_position(split_v)[len(v):]]])
    seamed = replace(subject, scan=replace(subject.scan, vertices=split_v, faces=split_f, uv=uv))
    r = recipe({"views": 4, "width": 96, "height": 96, "spp": 1, "aovs": ["normal"]})
    welded_views = list(render_subject(subject, r, views=[0], backend="mitsuba"))
    seamed_views = list(render_subject(seamed, r, views=[0], backend="mitsuba"))
    for a, b in zip(welded_views, seamed_views, strict=True):
        on = a.mask & b.mask
        assert on.sum() > 500
        assert angles_deg(a.aovs["normal"][on], b.aovs["normal"][on]).max() < 0.5


def test_synth_scan_with_seams_vn_and_self_intersecting_fit(tmp_path):
    """`datagen synth --defects seams,normals,self_intersecting` through the loader: the OBJ's `vn` reach the
    samples (recorded), seam copies share their normal, and the body SDF's sign is the winding number's."""
    import igl

    from datagen.subjects.canonical import to_canonical
    from datagen.subjects.load import load_subject
    from datagen.synth.generate import SynthOptions, synthesize_dataset

    options = SynthOptions(texture_size=64, edge_length=0.05, defects=("normals", "seams", "self_intersecting"))
    folder = synthesize_dataset(tmp_path, 1, 0, options)[0]
    subject = to_canonical(load_subject(folder))
    scan = subject.scan
    weld = weld_by_position(scan.vertices)
    assert position_count(weld) < len(scan.vertices) and scan.vertex_normals is not None
    samples = sample_subject(subject, SampleSettings(surface_points=3000, occupancy_points=3000, sample_sets=1), 0)
    assert samples.info["surface_normals"] == NORMALS_FROM_SCAN
    normals, _ = vertex_normals(scan.vertices, scan.faces, scan.vertex_normals)
    first = np.zeros(position_count(weld), dtype=np.int64)
    first[weld[::-1]] = np.arange(len(weld))[::-1]
    assert np.array_equal(normals, normals[first[weld]])  # every copy of a position: one normal
    occ = samples.sets[0]
    inside = igl.winding_number(subject.body.vertices, subject.body.faces,
                                occ["occupancy_points"].astype(np.float64)) > 0.5
    assert np.array_equal(occ["occupancy_body_sdf"] < 0, inside)
