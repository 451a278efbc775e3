"""Byte encodings of shard members: deterministic (no timestamps), each decodable on its own."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import OpenEXR
from PIL import Image

# zlib level 3 for images: within 10% of level 6's size at 3/4 of its time; masks are mostly flat, where
# level 6 is 20% smaller than 3 for 2 ms more (docs/shards.md has the measurements).
PNG_COMPRESS_LEVEL = 3
MASK_COMPRESS_LEVEL = 6
# Depth and positions need float32 (half spacing is 8 mm at the camera's 10 m); colours and normals do not.
FULL_PRECISION_AOVS = ("depth", "position")


def encode_json(obj, compact: bool = False) -> bytes:
    """Sorted keys, no NaN; `compact` for the per-view members (360 per subject), indented for files people read."""
    layout = {"separators": (",", ":")} if compact else {"indent": 1}
    return (json.dumps(obj, sort_keys=True, allow_nan=False, **layout) + "\n").encode("utf-8")


def decode_json(data: bytes):
    return json.loads(data.decode("utf-8"))


def encode_png(image: np.ndarray, level: int = PNG_COMPRESS_LEVEL) -> bytes:
    """uint8 (H, W) or (H, W, 3) -> PNG without time or text chunks."""
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG", compress_level=level)
    return buf.getvalue()


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def decode_image(data: bytes) -> np.ndarray:
    with Image.open(io.BytesIO(data)) as im:
        return np.asarray(im)


def encode_mask(alpha: np.ndarray) -> bytes:
    """Anti-aliased coverage in [0, 1] -> 8-bit greyscale PNG."""
    a = np.clip(np.nan_to_num(np.asarray(alpha, dtype=np.float32)), 0.0, 1.0)
    return encode_png(np.round(a * 255.0).astype(np.uint8), MASK_COMPRESS_LEVEL)


def decode_mask(data: bytes) -> np.ndarray:
    return decode_image(data).astype(np.float32) / 255.0


EXR_COMPRESSION = {
    "zip": OpenEXR.ZIP_COMPRESSION,
    "zips": OpenEXR.ZIPS_COMPRESSION,
    "piz": OpenEXR.PIZ_COMPRESSION,
    "rle": OpenEXR.RLE_COMPRESSION,
    "none": OpenEXR.NO_COMPRESSION,
}


def exr_channels(name: str, ndim_or_channels: int) -> str:
    """The conventional EXR channel names of AOV `name`: one letter per channel, in array order.

    Depth is `Z` (distance along the camera's -z), other single-channel AOVs (masks) `Y`; normals and
    positions are vectors `X`,`Y`,`Z`; colours (albedo) `R`,`G`,`B`[,`A`].
    """
    if ndim_or_channels == 1:
        return "Z" if "depth" in name else "Y"
    if ndim_or_channels == 3 and ("normal" in name or "position" in name):
        return "XYZ"
    names = {3: "RGB", 4: "RGBA"}.get(ndim_or_channels)
    if names is None:
        raise ValueError(f"AOV '{name}' has {ndim_or_channels} channels; expected 1, 3 or 4")
    return names


def encode_exr(name: str, image: np.ndarray, compression: str = "zip") -> bytes:
    """A float AOV, (H, W) or (H, W, C), as a scanline OpenEXR (`compression`: the recipe's exr_compression),
    one named channel per component (exr_channels)."""
    full = any(key in name for key in FULL_PRECISION_AOVS)
    pixels = np.asarray(image, dtype=np.float32 if full else np.float16)
    if pixels.ndim not in (2, 3):
        raise ValueError(f"AOV '{name}' has shape {pixels.shape}; expected (H, W), (H, W, 3) or (H, W, 4)")
    planes = pixels[..., None] if pixels.ndim == 2 else pixels
    letters = exr_channels(name, planes.shape[2])
    channels = {c: np.ascontiguousarray(planes[..., k]) for k, c in enumerate(letters)}
    header = {"compression": EXR_COMPRESSION[compression], "type": OpenEXR.scanlineimage}
    buf = io.BytesIO()
    OpenEXR.File(header, channels).write(buf)
    return buf.getvalue()


def decode_exr(data: bytes) -> np.ndarray:
    """float32 (H, W) for one channel, else (H, W, C) in X,Y,Z / R,G,B,A order."""
    channels = OpenEXR.File(io.BytesIO(data), separate_channels=True).channels()
    if len(channels) == 1:
        (only,) = channels.values()
        return np.asarray(only.pixels, dtype=np.float32)
    order = "XYZ" if set(channels) == set("XYZ") else "RGBA"
    names = [c for c in order if c in channels]
    if len(names) != len(channels):
        raise ValueError(f"EXR channels {sorted(channels)} are not X,Y,Z or R,G,B[,A]")
    return np.stack([np.asarray(channels[c].pixels, dtype=np.float32) for c in names], axis=-1)


def encode_npy(array: np.ndarray) -> bytes:
    """One array as a .npy file (np.load reads it); no pickles."""
    buf = io.BytesIO()
    a = np.asarray(array)  # not ascontiguousarray: it turns a 0-d array (a model name) into 1-d
    np.lib.format.write_array(buf, a if a.flags.c_contiguous else a.copy(order="C"), allow_pickle=False)
    return buf.getvalue()


def decode_npy(data: bytes) -> np.ndarray:
    return np.load(io.BytesIO(data), allow_pickle=False)


def encode_npz(arrays: dict[str, np.ndarray]) -> bytes:
    """An uncompressed .npz (np.load reads it) with fixed zip timestamps; np.savez stamps the clock."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as z:
        for key in sorted(arrays):
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            z.writestr(info, encode_npy(arrays[key]))
    return buf.getvalue()


def decode_npz(data: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
