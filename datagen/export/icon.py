"""Shards -> the folders ICON's loader reads (YuliangXiu/ICON lib/dataset/PIFuDataset.py; written by its
scripts/render_single.py and scripts/vis_single.py):

  OUT/{dataset}/all.txt, train.txt, val.txt, test.txt      ids ("{dataset}/{id}" in the split files)
  OUT/{dataset}/scans/{id}/{id}.obj (+ material0.mtl/.png)  the scan in its SOURCE frame and units
  OUT/{dataset}/fits/{id}/smplx_param.pkl                   SMPL-X parameters as given (SMPL-X fits only)
  OUT/{dataset}_{N}views/{id}/render/{rot:03d}.png          RGBA: the shaded view, alpha = coverage (ICON's mask)
                              calib/{rot:03d}.txt           8x4: extrinsic (4x4) over intrinsic (4x4)
                              normal_F/, normal_B/          scan normals, front / farthest surface, RGBA PNG
                              T_normal_F/, T_normal_B/      the body fit's, the same way
                              vis/{rot:03d}.pt              torch (Nb, 1) float: body vertex visible

rot is ICON's rotation (make_rotate(0, rot, 0), as PIFu's yaw: -our yaw mod 360). ICON multiplies scan and
fit by the config's dataset.scales (100 for THUman2.0's metres); the export picks the scale that makes
source units centimetres and reports it. docs/export.md lists what is missing and why.
"""

from __future__ import annotations

import io
import pickle

import numpy as np

from datagen.core import encode
from datagen.core.errors import InputError
from datagen.export.common import (
    export_views,
    mtl_bytes,
    obj_bytes,
    pifu_calibration,
    similarity,
    transform_points,
    write_file,
)
from datagen.shards.reader import SubjectRecord

DATASET = "thuman2"  # ICON's PIFuDataset sets scans/fits folders only for a dataset of this name
CM_PER_METRE = 100.0
# (ICON folder, shard AOV, back view?) for the normal images.
NORMAL_IMAGES = (
    ("normal_F", "normal", False),
    ("normal_B", "normal_back", True),
    ("T_normal_F", "body_normal", False),
    ("T_normal_B", "body_normal_back", True),
)


def icon_scale(source_to_canonical: np.ndarray) -> float:
    """ICON's dataset scale for this source: source units * scale = centimetres."""
    metres_per_unit = float(np.linalg.det(np.asarray(source_to_canonical)[:3, :3])) ** (1.0 / 3.0)
    return CM_PER_METRE * metres_per_unit


def normal_image(normals: np.ndarray, back: bool) -> np.ndarray:
    """A camera-space normal AOV (0 on background) as ICON's RGBA PNG: rgb = (n + 1) / 2, alpha = covered.

    ICON renders normal_B with the SAME camera and the depth test reversed (the farthest surface, in the front
    camera's pixels and axes). Ours is rendered by the opposite camera (axes x' = -x, y' = y, z' = -z; pixel
    column u' = W - u), so it is mirrored left-right and its x and z flipped.
    """
    n = np.asarray(normals, dtype=np.float32)
    if back:
        n = n[:, ::-1] * np.array([-1.0, 1.0, -1.0], dtype=np.float32)
    covered = np.any(n != 0.0, axis=-1)
    rgba = np.empty(n.shape[:2] + (4,), dtype=np.uint8)
    rgba[..., :3] = (np.clip(n, -1.0, 1.0) + 1.0) * 127.5 + 0.5  # rounded
    rgba[..., :3][~covered] = 0
    rgba[..., 3] = covered * 255
    return rgba


def calib_text(param: dict, render_size: int) -> bytes:
    """ICON's calib file (its opengl_util.load_calib): extrinsic over intrinsic; calib = intrinsic @ extrinsic."""
    R, center = np.asarray(param["R"]), np.asarray(param["center"])
    extrinsic = np.eye(4)
    extrinsic[:3, :3], extrinsic[:3, 3] = R, -R @ center
    s = param["scale"] / param["ortho_ratio"]
    intrinsic = np.diag([1.0 / (render_size // 2)] * 3 + [1.0]) @ np.diag([s, -s, s, 1.0])
    buf = io.BytesIO()
    np.savetxt(buf, np.vstack([extrinsic, intrinsic]))
    return buf.getvalue()


def _torch_bytes(visibility: np.ndarray) -> bytes:
    import torch

    buf = io.BytesIO()
    torch.save(torch.from_numpy(np.asarray(visibility, dtype=np.float32).reshape(-1, 1)), buf)
    return buf.getvalue()


def export_subject(record: SubjectRecord, out, dataset: str = DATASET) -> tuple[list[str], str, float]:
    """One subject into OUT; returns notes on what ICON reads that this shard could not give, the render
    folder's name ({dataset}_{N}views) and the dataset scale ICON must multiply the scan by."""
    notes: list[str] = []
    sid = record.id
    if not record.has_scan:
        raise InputError("no scan in this shard (bake with [shards] scan = true): ICON samples the scan", record.path)
    scan = record.scan()
    body = record.body_model()
    scale = icon_scale(body["source_to_canonical"])
    to_world = body["source_to_canonical"] @ similarity(1.0 / scale)  # ICON model units (scaled source) -> canonical
    source = transform_points(np.linalg.inv(body["source_to_canonical"]), scan.vertices)
    source_normals = scan.normals @ np.linalg.inv(body["source_to_canonical"][:3, :3]).T
    source_normals /= np.maximum(np.linalg.norm(source_normals, axis=1, keepdims=True), 1e-12)

    texture = record.texture()
    scan_dir = out / dataset / "scans" / sid
    write_file(scan_dir / f"{sid}.obj", obj_bytes(source, scan.faces, source_normals, scan.uv,
                                                  mtl="material0.mtl" if texture is not None else None))
    if texture is not None:
        write_file(scan_dir / "material0.mtl", mtl_bytes("material0.png"))
        write_file(scan_dir / "material0.png", encode.encode_png(texture))
    if body["model"] == "smplx" and body["params"]:
        params = {k: np.asarray(v, dtype=np.float32) for k, v in body["params"].items()}
        write_file(out / dataset / "fits" / sid / "smplx_param.pkl", pickle.dumps(params, protocol=4))
    else:
        notes.append(f"{sid}: body fit is {body['model']!r}, not SMPL-X parameters: no fits/{sid}/smplx_param.pkl "
                     "(ICON builds its body prior from it)")

    views = [v for v in export_views(record) if v.pitch == 0 and v.variant == 0]
    skipped = record.num_views - len(views)
    if skipped:
        notes.append(f"{sid}: {skipped} views at other pitches or albedo variants left out (ICON names views by yaw)")
    folder = f"{dataset}_{len(views)}views"
    view_dir = out / folder / sid
    missing: set[str] = set()
    for v in views:
        view = record.view(v.index, aovs=True)
        name = f"{v.yaw:03d}"
        size = view.rgb.shape[1]
        calib = pifu_calibration(record, v.index, to_world, size)
        write_file(view_dir / "calib" / f"{name}.txt", calib_text(calib.param, size))
        alpha = np.round(np.clip(view.mask, 0.0, 1.0) * 255).astype(np.uint8)
        write_file(view_dir / "render" / f"{name}.png", encode.encode_png(np.dstack([view.rgb, alpha])))
        for icon_name, aov, back in NORMAL_IMAGES:
            if aov in view.aovs:
                write_file(view_dir / icon_name / f"{name}.png", encode.encode_png(normal_image(view.aovs[aov], back)))
            else:
                missing.add(f"{icon_name} (AOV {aov})")
        if "body_visibility" in view.arrays:
            write_file(view_dir / "vis" / f"{name}.pt", _torch_bytes(view.arrays["body_visibility"]))
        else:
            missing.add("vis (array body_visibility)")
    if missing:
        notes.append(f"{sid}: not in the shards, not written: {', '.join(sorted(missing))}; bake with [render] "
                     "aovs including 'normal', back_normals, body_aovs, body_back, body_visibility")
    expected = set(np.arange(0, 360, 360 / max(len(views), 1)).astype(np.int32).tolist())
    if {v.yaw for v in views} != expected:
        notes.append(f"{sid}: views are not ICON's rotation list for {len(views)} views (0, {360 / max(len(views), 1):g}, "
                     "...): set its dataset.rotation_num and rotations to match")
    return notes, folder, scale


def finish(out, subjects: list[str], val: list[str], dataset: str = DATASET) -> list[str]:
    root = out / dataset
    train = [s for s in subjects if s not in val]
    write_file(root / "all.txt", "".join(f"{s}\n" for s in subjects).encode())
    write_file(root / "train.txt", "".join(f"{dataset}/{s}\n" for s in train).encode())
    held = "".join(f"{dataset}/{s}\n" for s in val).encode()
    write_file(root / "val.txt", held)
    write_file(root / "test.txt", held)
    notes = []
    if any(len(x) == 1 for x in (train, val)):
        notes.append("a split file lists one subject: ICON's np.loadtxt(...).tolist() then returns a string, "
                     "not a list; give each split two subjects or more")
    return notes
