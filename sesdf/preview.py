"""A picture of a result next to its ground truth, from the shards alone.

Panels per yaw: the input view (shard RGB), the ground truth, the predicted mesh ray-cast
(sesdf/occlusion.py) and shaded by the mesh file's own vertex normals (a reconstruction's gradient normals,
its OBJ `vn`) or, for a file without them, by its face normals. The ground truth is the scan from the shard, ray-cast
the same way with its ground-truth normals blended smoothly; a shard baked without the scan falls back to
its G_s samples splatted with their normals (speckled where the samples are sparse). Normals are shown in
camera space (x right, y up, z towards the viewer) as colours n * 0.5 + 0.5.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from datagen.api import Camera, atomic_write_bytes, face_areas_and_normals
from sesdf.normal_images import render_normals
from sesdf.occlusion import nearest_hits


def mesh_normal_image(
    vertices: np.ndarray, faces: np.ndarray, camera: Camera, vertex_normals: np.ndarray | None = None
) -> np.ndarray:
    """(H, W, 3) uint8: the mesh seen by `camera`, coloured by camera-space normals (the faces', or
    `vertex_normals`, made unit length, blended across each face); white background."""
    if vertex_normals is not None:
        n = np.asarray(vertex_normals, dtype=np.float64)  # a file's raw vn need not be unit length
        n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        world, hit = render_normals(vertices, faces, n, camera)
        img = np.full((camera.height * camera.width, 3), 255, np.uint8)
        n = camera.normals_to_camera(world.reshape(-1, 3)[hit.ravel()])
        img[hit.ravel()] = np.clip((n * 0.5 + 0.5) * 255, 0, 255).astype(np.uint8)
        return img.reshape(camera.height, camera.width, 3)
    pix = camera.pixel_centers()
    # Points on the camera's far side along each pixel's ray: the nearest hit is the visible surface.
    far = camera.unproject(pix, np.full(len(pix), 2 * camera.distance))
    depth, face = nearest_hits(vertices, faces, camera.calibration(), far)
    img = np.full((len(pix), 3), 255, np.uint8)
    if len(faces):
        _, fn = face_areas_and_normals(np.asarray(vertices, np.float64), np.asarray(faces, np.int64))
        hit = face >= 0
        n = camera.normals_to_camera(fn[face[hit]])
        img[hit] = np.clip((n * 0.5 + 0.5) * 255, 0, 255).astype(np.uint8)
    return img.reshape(camera.height, camera.width, 3)


def points_normal_image(
    points: np.ndarray, normals: np.ndarray, camera: Camera, radius: int = 1
) -> np.ndarray:
    """(H, W, 3) uint8: oriented samples splatted as (2 radius + 1)^2 squares, nearest wins (z-buffer)."""
    uv, depth = camera.project(points)
    n = camera.normals_to_camera(normals)
    facing = n[:, 2] > 0  # only samples that face the camera are on the visible side
    colour = np.clip((n * 0.5 + 0.5) * 255, 0, 255).astype(np.uint8)
    zbuf = np.full(camera.height * camera.width, np.inf)
    img = np.full((camera.height * camera.width, 3), 255, np.uint8)
    j0, i0 = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    for di in range(-radius, radius + 1):
        for dj in range(-radius, radius + 1):
            i, j = i0 + di, j0 + dj
            ok = facing & (i >= 0) & (i < camera.height) & (j >= 0) & (j < camera.width)
            flat = i[ok] * camera.width + j[ok]
            d = depth[ok]
            order = np.argsort(-d)  # farthest first, so nearer samples overwrite
            flat, d, c = flat[order], d[order], colour[ok][order]
            nearer = d < zbuf[flat]
            zbuf[flat[nearer]] = d[nearer]
            img[flat[nearer]] = c[nearer]
    return img.reshape(camera.height, camera.width, 3)


def comparison_sheet(rows: list[list[np.ndarray]]) -> np.ndarray:
    """Rows of equally sized panels -> one image with 4-pixel grey gutters."""
    h, w = rows[0][0].shape[:2]
    gap = 4
    cols = max(len(r) for r in rows)
    sheet = np.full((len(rows) * (h + gap) + gap, cols * (w + gap) + gap, 3), 200, np.uint8)
    for r, row in enumerate(rows):
        for c, panel in enumerate(row):
            y, x = gap + r * (h + gap), gap + c * (w + gap)
            sheet[y : y + h, x : x + w] = panel
    return sheet


def save_png(path: str | Path, image: np.ndarray) -> Path:
    import io

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())
    return path


def result_picture(
    rec, vertices: np.ndarray, faces: np.ndarray, view_indices: list[int], size: int = 256,
    vertex_normals: np.ndarray | None = None,
) -> np.ndarray:
    """Rows: one per view index of the shard record: input | ground truth (the scan, or the G_s samples of a
    shard without it) | prediction (shaded by `vertex_normals` where given, e.g. a reconstruction's gradient
    normals, else by its faces)."""
    rows = []
    for i in view_indices:
        view = rec.view(i)
        cam = view.camera
        scale = size / cam.height
        big = Camera(int(round(cam.width * scale)), size, cam.yaw_deg, cam.pitch_deg, cam.projection, cam.half_height,
                     cam.fov_deg, cam.distance, cam.target)  # fmt: skip
        rgb = np.asarray(Image.fromarray(view.rgb).resize((big.width, big.height), Image.BILINEAR))
        rows.append([rgb, ground_truth_image(rec, big), mesh_normal_image(vertices, faces, big, vertex_normals)])
    return comparison_sheet(rows)


def ground_truth_image(rec, camera: Camera) -> np.ndarray:
    """The ground-truth panel: the shard's scan with its normals, or its G_s samples splatted."""
    if rec.has_scan:
        scan = rec.scan()
        return mesh_normal_image(scan.vertices, scan.faces, camera, scan.normals)
    sets = [rec.samples(k) for k in range(rec.num_sample_sets)]
    gt_p = np.concatenate([s["surface_points"] for s in sets]).astype(np.float64)
    gt_n = np.concatenate([s["surface_normals"] for s in sets]).astype(np.float64)
    return points_normal_image(gt_p, gt_n, camera, max(1, int(round(camera.height / 256))))


def preview_file(mesh: str | Path, shards: str | Path, subject: str, out: str | Path, yaws: tuple[float, ...],
                 size: int) -> Path:  # fmt: skip
    """The `sesdf preview` command."""
    from datagen.api import InputError, read_mesh_with_normals
    from sesdf.data import open_dataset
    from sesdf.evaluate import nearest_views

    ds = open_dataset(shards)
    if subject not in ds.subject_ids:
        raise InputError(f"no subject {subject!r} in these shards", shards)
    rec = ds.subject(subject)
    v, f, normals = read_mesh_with_normals(mesh, "mesh")  # the reconstruction's vn (gradient normals) if saved
    return save_png(out, result_picture(rec, v, f, nearest_views(rec.yaws_deg, yaws), size, normals))
