"""Render test subjects built from real meshes, in the canonical frame (y up, metres, facing +z).

- `anny_subject`: an A-posed ANNY body as the body fit, and as the "scan" the body pushed out 1.5 cm
  along its normals, with a front-projected UV layout, a generated striped texture and a regions map.
- `sphere_subject`: a textured UV sphere (convex: no self-shadowing, so shading has a closed form).
- `sliver_subject`: a vertex-coloured ANNY scan with thousands of sliver triangles (the NaN trap).
Built by functions (cached per process), never stored as binary blobs.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import trimesh

from datagen.render.appearance import smooth_normals
from datagen.subjects.record import BodyFit, ScanMesh, Subject

# Band colours (sRGB) from the feet up; the last band is the head (skin, region 0).
_BANDS = np.array(
    [[40, 40, 45], [40, 60, 140], [40, 60, 140], [200, 60, 50], [200, 60, 50], [230, 190, 160]], dtype=np.float64
)
_BAND_REGION = np.array([1, 2, 2, 3, 3, 0], dtype=np.uint8)


def striped_texture(size: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """(texture uint8 (size, size, 3), regions uint8 (size, size)): horizontal bands plus a fine check."""
    v = 1.0 - (np.arange(size) + 0.5) / size  # image row 0 is v = 1 (OBJ convention: v up)
    u = (np.arange(size) + 0.5) / size
    band = np.minimum((v * len(_BANDS)).astype(int), len(_BANDS) - 1)
    check = ((np.floor(u * 16)[None, :] + np.floor(v * 16)[:, None]) % 2) * 2 - 1
    tex = _BANDS[band][:, None, :] + 18.0 * check[..., None]
    regions = np.broadcast_to(_BAND_REGION[band][:, None], (size, size)).copy()
    return np.clip(tex, 0, 255).astype(np.uint8), regions


def front_uv(vertices: np.ndarray) -> np.ndarray:
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return np.stack([(vertices[:, 0] - lo[0]) / (hi[0] - lo[0]), (vertices[:, 1] - lo[1]) / (hi[1] - lo[1])], axis=1)


def _canonical(vertices: np.ndarray, pelvis: np.ndarray, scan_vertices: np.ndarray) -> np.ndarray:
    """Translation to the canonical origin: pelvis x/z, middle of the scan's bounding box in y."""
    y_mid = 0.5 * (scan_vertices[:, 1].min() + scan_vertices[:, 1].max())
    return vertices - np.array([pelvis[0], y_mid, pelvis[2]])


@functools.lru_cache(maxsize=4)
def anny_subject(subject_id: str = "anny_fixture", offset: float = 0.015, texture_size: int = 256) -> Subject:
    from datagen.subjects.anny_body import anny_body, anny_model

    body = anny_body({k: np.asarray(v) for k, v in anny_model().get_apose().items()})
    normals = smooth_normals(body.vertices, body.faces).astype(np.float64)
    scan_v = body.vertices + offset * normals
    pelvis = body.joints[body.pelvis_index]
    scan_c, body_c = _canonical(scan_v, pelvis, scan_v), _canonical(body.vertices, pelvis, scan_v)
    texture, regions = striped_texture(texture_size)
    scan = ScanMesh(vertices=scan_c, faces=body.faces, uv=front_uv(scan_c), texture=texture, regions=regions)
    fit = BodyFit(vertices=body_c, faces=body.faces, joints=_canonical(body.joints, pelvis, scan_v), model="anny",
                  pelvis_index=body.pelvis_index)
    return Subject(id=subject_id, scan=scan, body=fit, frame="canonical")


@functools.lru_cache(maxsize=2)
def sphere_subject(radius: float = 0.5, subdivisions: int = 4) -> Subject:
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int64)
    texture, regions = striped_texture(64)
    scan = ScanMesh(vertices=v, faces=f, uv=front_uv(v), texture=texture, regions=regions,
                    vertex_normals=v / radius)
    small = trimesh.creation.icosphere(subdivisions=3, radius=0.8 * radius)
    fit = BodyFit(vertices=np.asarray(small.vertices), faces=np.asarray(small.faces, dtype=np.int64),
                  joints=np.zeros((1, 3)), model="mesh", pelvis_index=0)
    return Subject(id="sphere_fixture", scan=scan, body=fit, frame="canonical")


def add_slivers(vertices: np.ndarray, faces: np.ndarray, fraction: float, rng: np.random.Generator):
    """Split a fraction of the faces at a point within 1e-7..1e-3 of an edge: two thin faces plus a sliver."""
    pick = rng.choice(len(faces), int(len(faces) * fraction), replace=False)
    keep = np.ones(len(faces), bool)
    keep[pick] = False
    a, b, c = faces[pick, 0], faces[pick, 1], faces[pick, 2]
    t = rng.uniform(0.2, 0.8, len(pick))[:, None]
    eps = 10.0 ** rng.uniform(-7, -3, len(pick))[:, None]
    on_edge = vertices[a] * (1 - t) + vertices[b] * t
    new_v = on_edge + eps * (vertices[c] - on_edge)
    idx = len(vertices) + np.arange(len(pick))
    new_f = np.concatenate([np.stack([a, idx, c], 1), np.stack([idx, b, c], 1), np.stack([a, b, idx], 1)])
    return np.concatenate([vertices, new_v]), np.concatenate([faces[keep], new_f]), idx


@functools.lru_cache(maxsize=1)
def sliver_subject() -> Subject:
    base = anny_subject()
    rng = np.random.default_rng(7)
    v, f, _ = add_slivers(base.scan.vertices, base.scan.faces, 0.1, rng)
    colours = (rng.uniform(0.2, 0.9, (len(v), 3)) * 255).astype(np.uint8)
    scan = ScanMesh(vertices=v, faces=f, vertex_colors=colours)
    return Subject(id="sliver_fixture", scan=scan, body=base.body, frame="canonical")


def write_generic_subject(subject: Subject, folder) -> Path:
    """The subject in the generic layout (scan.obj + .mtl + texture.png, body.ply, subject.toml); returns the folder."""
    from PIL import Image

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    scan = subject.scan
    lines = ["mtllib scan.mtl", "usemtl skin"]
    lines += [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in scan.vertices]
    lines += [f"vt {u:.7f} {v:.7f}" for u, v in scan.uv]
    lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in scan.faces + 1]
    (folder / "scan.obj").write_text("\n".join(lines) + "\n")
    (folder / "scan.mtl").write_text("newmtl skin\nKd 1 1 1\nmap_Kd texture.png\n")
    Image.fromarray(scan.texture).save(folder / "texture.png")
    trimesh.Trimesh(subject.body.vertices, subject.body.faces, process=False).export(folder / "body.ply")
    (folder / "subject.toml").write_text(
        f'id = "{subject.id}"\nunits = "m"\nup = "y"\n[scan]\nmesh = "scan.obj"\ntexture = "texture.png"\n'
        '[body]\nmodel = "mesh"\nmesh = "body.ply"\n'
    )
    return folder


def fan_sheet(count: int = 4000, size: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A flat square (z = 0, facing +z) made only of long thin fan triangles from one corner (aspect ~count/2)."""
    h = size / 2
    t = np.linspace(0.0, 1.0, count // 2 + 1)
    top = np.stack([-h + t * size, np.full_like(t, h), np.zeros_like(t)], axis=1)
    right = np.stack([np.full_like(t, h), h - t * size, np.zeros_like(t)], axis=1)[1:]
    rim = np.concatenate([top, right])
    vertices = np.concatenate([[[-h, -h, 0.0]], rim])
    n = len(rim) - 1
    faces = np.stack([np.zeros(n, np.int64), np.arange(2, n + 2), np.arange(1, n + 1)], axis=1)
    return vertices, faces


def linear_colours(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(uint8 sRGB vertex colours, offset a, matrix B) with linear-RGB colour = a + B @ position, in [0.1, 0.9]."""
    from datagen.render.colour import linear_to_srgb, to_uint8

    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    b = np.array([[0.8, 0.0, 0.0], [0.0, 0.8, 0.0], [0.4, 0.4, 0.0]]) / span
    a = np.array([0.1, 0.1, 0.1]) - b @ lo
    return to_uint8(linear_to_srgb(vertices @ b.T + a)), a, b


@functools.lru_cache(maxsize=1)
def fan_subject() -> Subject:
    """A vertex-coloured sheet of sliver triangles: Mitsuba's `mesh_attribute` NaN trap on every pixel."""
    v, f = fan_sheet()
    colours, _, _ = linear_colours(v)
    scan = ScanMesh(vertices=v, faces=f, vertex_colors=colours, vertex_normals=np.tile([0.0, 0.0, 1.0], (len(v), 1)))
    body_v, body_f = fan_sheet(8, 0.8)
    fit = BodyFit(vertices=body_v, faces=body_f, joints=np.zeros((1, 3)), model="mesh", pelvis_index=0)
    return Subject(id="fan_fixture", scan=scan, body=fit, frame="canonical")


def recipe(render: dict | None = None, variation: dict | None = None, seed: int = 0):
    """A recipe from in-memory tables (through the real parser), small by default."""
    from datagen.run.recipe import recipe_from_dict

    base = {"views": 4, "width": 64, "height": 64, "spp": 2, "aovs": ["albedo", "normal", "depth", "position"]}
    return recipe_from_dict({"seed": seed, "render": {**base, **(render or {})}, "variation": dict(variation or {})})


# The golden-image setting (tests/render/test_golden.py; references from scripts/make_golden_render.py).
GOLDEN_RENDER = {"views": 4, "width": 40, "height": 40, "spp": 4, "pitch_range_deg": [-15.0, 15.0]}
GOLDEN_VARIATION = {"point_lights": 1, "recolor_garments": True}
GOLDEN_VIEWS = (0, 1)


def golden_renders(seeds) -> dict[int, list]:
    """View index -> one Mitsuba ViewRender per sampler seed, for the golden subject and recipe."""
    from dataclasses import replace

    from datagen.render.pipeline import render_subject
    from datagen.render.views import plan_views

    subject = anny_subject()
    r = recipe(GOLDEN_RENDER, GOLDEN_VARIATION)
    specs = [s for s in plan_views(subject, r) if s.index in GOLDEN_VIEWS]
    runs = [replace(s, variation=replace(s.variation, seed=int(seed))) for seed in seeds for s in specs]
    out: dict[int, list] = {i: [] for i in GOLDEN_VIEWS}
    for view in render_subject(subject, r, views=runs, backend="mitsuba"):
        out[view.index].append(view)
    return out
