"""Colour at G_s: the texture at each point's UV (or its interpolated vertex colours), as uint8 sRGB."""

from __future__ import annotations

import numpy as np

from datagen.render.colour import linear_to_srgb8, srgb_to_linear
from datagen.sample.colour import bilinear_texture
from datagen.sample.settings import SampleSettings
from datagen.sample.subject_samples import SURFACE_COLORS_KEY, sample_subject
from datagen.subjects.record import BodyFit, ScanMesh, Subject
from tests.sample.fixtures import primitive_subject

SETTINGS = SampleSettings(surface_points=3000, occupancy_points=100, sample_sets=1)
BLOCK = 4  # texels per block side of the test texture


def plane_subject(texture=None, uv=None, vertex_colors=None) -> Subject:
    """A unit square in z = 0 (two triangles), uv = (x, y): the UV of every point is its position."""
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
    scan = ScanMesh(vertices=v, faces=f, uv=uv, texture=texture, vertex_colors=vertex_colors)
    body = BodyFit(vertices=v * 0.5, faces=f, joints=np.zeros((0, 3)), model="mesh")
    return Subject(id="plane", scan=scan, body=body, frame="canonical")


def block_texture(rng, blocks: int = 4) -> np.ndarray:
    """(blocks*BLOCK)^2 texels: a random sRGB colour per BLOCK x BLOCK block; image row 0 is v = 1."""
    colours = rng.integers(0, 256, size=(blocks, blocks, 3), dtype=np.uint8)
    return np.repeat(np.repeat(colours, BLOCK, axis=0), BLOCK, axis=1)


def test_texture_colour_at_known_uvs_on_a_plane():
    """Away from block edges the bilinear lookup is the block's own colour, exactly: a flipped v, swapped axes or
    a half-texel shift would read another block."""
    texture = block_texture(np.random.default_rng(3))
    size = texture.shape[0]
    v = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    s = sample_subject(plane_subject(texture, v), SETTINGS, seed=0).sets[0]
    colors, uv = s[SURFACE_COLORS_KEY], s["surface_points"][:, :2].astype(np.float64)
    assert colors.dtype == np.uint8 and colors.shape == (3000, 3)
    col, row = uv[:, 0] * size, (1.0 - uv[:, 1]) * size  # texel coordinates, row 0 at the top
    interior = ((col % BLOCK > 0.6) & (col % BLOCK < BLOCK - 0.6) & (row % BLOCK > 0.6) & (row % BLOCK < BLOCK - 0.6))
    assert interior.sum() > 300
    want = texture[row[interior].astype(int), col[interior].astype(int)]
    np.testing.assert_array_equal(colors[interior], want)
    # Everywhere: between the neighbouring texels (bilinear in linear RGB).
    lin = srgb_to_linear(texture).astype(np.float64)
    lo = np.minimum.reduce([lin[np.clip(row.astype(int) + dr, 0, size - 1), np.clip(col.astype(int) + dc, 0, size - 1)]
                            for dr in (-1, 0, 1) for dc in (-1, 0, 1)])
    hi = np.maximum.reduce([lin[np.clip(row.astype(int) + dr, 0, size - 1), np.clip(col.astype(int) + dc, 0, size - 1)]
                            for dr in (-1, 0, 1) for dc in (-1, 0, 1)])
    got = srgb_to_linear(colors).astype(np.float64)
    assert np.all(got >= lo - 2e-3) and np.all(got <= hi + 2e-3)


def test_bilinear_lookup_at_texel_centres_and_between():
    tex = np.arange(2 * 3 * 3, dtype=np.float64).reshape(2, 3, 3)
    centre = np.array([[(1 + 0.5) / 3, 1 - (0 + 0.5) / 2]])  # texel (row 0, col 1)
    np.testing.assert_allclose(bilinear_texture(tex, centre)[0], tex[0, 1])
    midway = np.array([[(1 + 1.0) / 3, 1 - (0 + 1.0) / 2]])  # the corner shared by texels (0..1, 1..2)
    np.testing.assert_allclose(bilinear_texture(tex, midway)[0], tex[:2, 1:3].mean(axis=(0, 1)))
    outside = np.array([[-0.5, 2.0]])  # clamped to the top-left texel, as Mitsuba's wrap_mode clamp
    np.testing.assert_allclose(bilinear_texture(tex, outside)[0], tex[0, 0])


def test_vertex_colours_interpolate_linearly():
    """Vertex colours linear in position (in linear RGB): each point's colour is that function at the point."""
    corners = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    lin = lambda p: np.stack([0.1 + 0.8 * p[:, 0], 0.9 - 0.8 * p[:, 1], 0.05 + 0.4 * (p[:, 0] + p[:, 1])], axis=1)  # noqa: E731
    # Only the corners' bytes are stored: use exactly representable linear values (sRGB byte -> linear).
    srgb = linear_to_srgb8(lin(corners))
    s = sample_subject(plane_subject(vertex_colors=srgb), SETTINGS, seed=1).sets[0]
    lc = srgb_to_linear(srgb).astype(np.float64)
    p = s["surface_points"][:, :2].astype(np.float64)
    # The corner colours are bilinear in (x, y) only along the split diagonal; per triangle they are linear.
    upper = p[:, 1] > p[:, 0]  # face (0, 2, 3)
    want = np.where(upper[:, None], lc[0] + p[:, :1] * (lc[2] - lc[3]) + p[:, 1:] * (lc[3] - lc[0]),
                    lc[0] + p[:, :1] * (lc[1] - lc[0]) + p[:, 1:] * (lc[2] - lc[1]))
    got = srgb_to_linear(s[SURFACE_COLORS_KEY]).astype(np.float64)
    assert np.abs(got - want).max() < 0.01


def test_no_appearance_no_colours():
    out = sample_subject(primitive_subject(), SampleSettings(surface_points=50, occupancy_points=50), seed=0)
    assert SURFACE_COLORS_KEY not in out.sets[0] and SURFACE_COLORS_KEY not in out.info


def test_synth_scan_with_seams_and_vn(tmp_path):
    """`datagen synth --defects seams,normals` through the loader: every G_s point reads the texture at the UV of
    the face it lies on, found again by an independent closest-point query (seam copies carry their own UVs)."""
    import igl

    from datagen.subjects.canonical import to_canonical
    from datagen.subjects.load import load_subject
    from datagen.synth.generate import SynthOptions, synthesize_dataset

    options = SynthOptions(texture_size=64, edge_length=0.05, defects=("normals", "seams"))
    subject = to_canonical(load_subject(synthesize_dataset(tmp_path, 1, 0, options)[0]))
    scan = subject.scan
    assert scan.uv is not None and scan.texture is not None and scan.vertex_normals is not None
    out = sample_subject(subject, SampleSettings(surface_points=2000, occupancy_points=100), seed=0)
    s = out.sets[0]
    assert SURFACE_COLORS_KEY in out.info
    p = s["surface_points"].astype(np.float64)
    v, f = np.asarray(scan.vertices, np.float64), np.asarray(scan.faces, np.int64)
    _, face, closest = igl.point_mesh_squared_distance(p, v, f)
    tri = v[f[face]]
    bary = igl.barycentric_coordinates(closest, tri[:, 0].copy(), tri[:, 1].copy(), tri[:, 2].copy())
    uv = np.einsum("nk,nkd->nd", bary, np.asarray(scan.uv, np.float64)[f[face]])
    want = linear_to_srgb8(bilinear_texture(srgb_to_linear(scan.texture[..., :3]).astype(np.float64), uv))
    close = np.abs(s[SURFACE_COLORS_KEY].astype(int) - want.astype(int)).max(axis=1) <= 1  # float32 points
    assert close.mean() > 0.99, f"{close.mean():.4f} of G_s colours match the texture at their UV"
    assert len(np.unique(s[SURFACE_COLORS_KEY], axis=0)) > 20  # a real texture, not one colour
