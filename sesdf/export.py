"""`sesdf export`: one subject's views, masks, cameras and body mesh as plain files (the inputs of
`sesdf reconstruct`), so a held-out subject can be reconstructed from files like any user's photos."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
from PIL import Image

from datagen.api import InputError, atomic_write_bytes
from sesdf.checkpoint import atomic_write_text
from sesdf.data import open_dataset
from sesdf.evaluate import nearest_views
from sesdf.reconstruct import save_mesh


def _png(path: Path, array: np.ndarray) -> None:
    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())


def export_views(
    shards: str | Path, subject: str, yaws: tuple[float, ...], out: str | Path
) -> dict[str, list[Path]]:
    ds = open_dataset(shards)
    if subject not in ds.subject_ids:
        raise InputError(
            f"no subject {subject!r} in these shards (has {', '.join(ds.subject_ids[:5])}...)", shards
        )
    rec = ds.subject(subject)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    images, masks, cameras = [], [], []
    for i in nearest_views(rec.yaws_deg, yaws):
        view = rec.view(i)
        tag = f"yaw{view.yaw_deg:05.1f}"
        img, msk = out / f"{tag}.rgb.png", out / f"{tag}.mask.png"
        _png(img, view.rgb)
        _png(msk, np.clip(np.round(view.mask * 255), 0, 255).astype(np.uint8))
        images.append(img)
        masks.append(msk)
        cameras.append(view.camera.to_dict())
    cams = out / "cameras.json"
    atomic_write_text(cams, json.dumps(cameras, indent=1))
    body = save_mesh(out / "body.obj", rec.body_vertices.astype(np.float64), rec.body_faces)
    return {"images": images, "masks": masks, "cameras": [cams], "body": [body]}
