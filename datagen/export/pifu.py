"""Shards -> the folder PIFu's own loader reads (shunsukesaito/PIFu lib/data/TrainDataset.py, EvalDataset.py;
written by its apps/render_data.py):

  OUT/RENDER/{id}/{yaw}_{pitch}_{j:02d}.jpg   the shaded view at loadSize (PIFu pads and crops assuming it)
  OUT/MASK/{id}/{yaw}_{pitch}_{j:02d}.png     coverage, 8-bit
  OUT/PARAM/{id}/{yaw}_{pitch}_{j:02d}.npy    dict: ortho_ratio, scale, center, R (np.load(allow_pickle=True))
  OUT/GEO/OBJ/{id}/{id}_100k.obj              the scan in PIFu model units (cm, feet at y = 0), + .mtl/texture
  OUT/UV_MASK/{id}/00.png, UV_POS/{id}/00.exr, UV_NORMAL/{id}/00.png, UV_RENDER/{id}/{yaw}_{pitch}_{j:02d}.jpg
  OUT/val.txt                                  held-out subject ids, one a line

yaw is PIFu's (datagen yaw t = PIFu yaw -t mod 360), j the albedo variant among views at the same angles
(PIFu's light index; its loader reads j = 00). docs/export.md says what each file holds and what is missing.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from datagen.core import encode
from datagen.core.errors import InputError
from datagen.export.common import (
    export_views,
    interpolate,
    mtl_bytes,
    obj_bytes,
    pifu_calibration,
    rasterize_uv,
    similarity,
    transform_points,
    write_file,
)
from datagen.shards.reader import SubjectRecord

# PIFu's TrainDataset: B_MIN/B_MAX (its random-point box) and --sigma 5.0 are in model units; RenderPeople
# OBJs are centimetres with the feet at y = 0 and the body on the y axis, so that is the model frame we write.
PIFU_B_MIN = np.array([-128.0, -28.0, -128.0])
PIFU_B_MAX = np.array([128.0, 228.0, 128.0])
MODEL_UNITS_PER_METRE = 100.0
JPEG_QUALITY = 95


def model_to_world(scan_vertices: np.ndarray) -> np.ndarray:
    """PIFu model frame (cm, feet at y = 0) -> canonical metres: canonical = 0.01 * model + (0, min y, 0)."""
    return similarity(1.0 / MODEL_UNITS_PER_METRE, (0.0, float(scan_vertices[:, 1].min()), 0.0))


def _jpeg(image: np.ndarray) -> bytes:
    return encode.encode_jpeg(image, JPEG_QUALITY)


def _resized(image: np.ndarray, size: int, resample) -> np.ndarray:
    if image.shape[0] == size and image.shape[1] == size:
        return image
    return np.asarray(Image.fromarray(image).resize((size, size), resample))


def _exr_rgb_float(image: np.ndarray) -> bytes:
    """float32 R,G,B (what PIFu's cv2.imread(path, 2 | 4)[:, :, ::-1] reads back as x, y, z)."""
    import OpenEXR

    planes = {c: np.ascontiguousarray(image[..., k], dtype=np.float32) for k, c in enumerate("RGB")}
    buf = io.BytesIO()
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, planes).write(buf)
    return buf.getvalue()


def _npy_dict(param: dict) -> bytes:
    buf = io.BytesIO()
    np.save(buf, param, allow_pickle=True)  # PIFu reads np.load(path, allow_pickle=True).item()
    return buf.getvalue()


def export_subject(record: SubjectRecord, out, load_size: int = 512, uv_size: int = 512) -> list[str]:
    """One subject into OUT; returns notes on what PIFu reads that this shard could not give."""
    notes: list[str] = []
    if not record.has_scan:
        raise InputError("no scan in this shard (bake with [shards] scan = true): PIFu samples the OBJ", record.path)
    scan = record.scan()
    to_world = model_to_world(scan.vertices)
    model = transform_points(np.linalg.inv(to_world), scan.vertices)
    sid = record.id
    texture = record.texture()

    tex_name = f"{sid}_dif.png"
    write_file(out / "GEO" / "OBJ" / sid / f"{sid}_100k.obj",
               obj_bytes(model, scan.faces, scan.normals, scan.uv, mtl=f"{sid}.mtl" if texture is not None else None))
    if texture is not None:
        write_file(out / "GEO" / "OBJ" / sid / f"{sid}.mtl", mtl_bytes(tex_name))
        write_file(out / "GEO" / "OBJ" / sid / tex_name, encode.encode_png(texture))

    views = export_views(record)
    yaws = {v.yaw for v in views if v.pitch == 0}
    if len(yaws) < 360:
        notes.append(f"{sid}: {len(yaws)} of PIFu's 360 yaws (its yaw_list is 0..359, pitch_list [0]): set "
                     "yaw_list to the exported yaws or bake 360 views")
    for v in views:
        view = record.view(v.index)
        stem = f"{v.yaw}_{v.pitch}_{v.variant:02d}"
        calib = pifu_calibration(record, v.index, to_world, load_size)
        write_file(out / "PARAM" / sid / f"{stem}.npy", _npy_dict(calib.param))
        write_file(out / "RENDER" / sid / f"{stem}.jpg", _jpeg(_resized(view.rgb, load_size, Image.LANCZOS)))
        mask8 = np.round(np.clip(view.mask, 0.0, 1.0) * 255).astype(np.uint8)
        write_file(out / "MASK" / sid / f"{stem}.png", encode.encode_png(_resized(mask8, load_size, Image.BILINEAR)))

    if scan.uv is None:
        notes.append(f"{sid}: no texture coordinates: UV_MASK, UV_POS, UV_NORMAL, UV_RENDER not written "
                     "(train PIFu's colour net without it: --num_sample_color 0)")
        return notes
    face_of, weights = rasterize_uv(scan.uv, scan.faces, uv_size)
    covered = face_of >= 0
    pos = interpolate(model, scan.faces, face_of, weights)
    normal = interpolate(scan.normals, scan.faces, face_of, weights)
    normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-12)
    # PIFu's UV_NORMAL is 0.5 * (n + 1) of the model-frame normal; our model frame has the canonical axes.
    normal8 = np.where(covered[..., None], np.round((normal + 1.0) * 127.5), 0).astype(np.uint8)
    write_file(out / "UV_MASK" / sid / "00.png", encode.encode_png((covered * 255).astype(np.uint8)))
    write_file(out / "UV_POS" / sid / "00.exr", _exr_rgb_float(pos))
    write_file(out / "UV_NORMAL" / sid / "00.png", encode.encode_png(normal8))
    if texture is None:
        notes.append(f"{sid}: no texture in the shard (bake with [shards] scan_texture = true): UV_RENDER not written")
        return notes
    # PIFu's UV_RENDER is the view's lit colour in texture space; ours is the unlit texture (sRGB albedo),
    # the same file for every view: the renders' lighting is not stored per texel.
    uv_render = _jpeg(_resized(texture, uv_size, Image.LANCZOS))
    for v in views:
        write_file(out / "UV_RENDER" / sid / f"{v.yaw}_{v.pitch}_{v.variant:02d}.jpg", uv_render)
    return notes


def finish(out, subjects: list[str], val: list[str]) -> list[str]:
    write_file(out / "val.txt", "".join(f"{s}\n" for s in val).encode())
    notes = []
    if len(val) == 1:
        notes.append("val.txt lists one subject: PIFu's np.loadtxt then returns a 0-d array and len() fails; "
                     "list two or none")
    return notes
