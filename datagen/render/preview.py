"""`datagen preview`: a contact sheet of rendered views, masks outlined, for a person to look at.

Reads what `datagen render` wrote: a subject folder (view_*.rgb.png + view_*.mask.png) or a render output
root (one row per subject folder). Up to `columns` views per subject, evenly spaced over its views.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from datagen.core.atomic import atomic_write_bytes
from datagen.core.encode import encode_png
from datagen.core.errors import InputError, OutputError

OUTLINE_RGB = (60, 255, 90)
SHEET_COLUMNS = 8  # views per subject, evenly spaced
THUMB_SIZE = 160  # thumbnail side in pixels
_VIEW = re.compile(r"^(view_\d+(?:_v\d+)?)\.rgb\.png$")


def subject_views(folder: Path) -> list[str]:
    """View names in a subject folder, in index order."""
    return sorted(m.group(1) for p in folder.iterdir() if (m := _VIEW.match(p.name)))


def mask_outline(mask: np.ndarray) -> np.ndarray:
    """Pixels of the mask whose 4-neighbourhood leaves it: a one-pixel boundary."""
    m = np.pad(mask, 1)
    inner = m[1:-1, 1:-1] & m[:-2, 1:-1] & m[2:, 1:-1] & m[1:-1, :-2] & m[1:-1, 2:]
    return mask & ~inner


def thumbnail(folder: Path, view: str, size: int) -> Image.Image:
    """The view scaled to fit `size`, its mask outlined at the thumbnail's own resolution (stays crisp)."""
    image = Image.open(folder / f"{view}.rgb.png").convert("RGB")
    image.thumbnail((size, size), Image.Resampling.LANCZOS)
    rgb = np.asarray(image).copy()
    mask_path = folder / f"{view}.mask.png"
    if mask_path.is_file():
        mask = Image.open(mask_path).convert("L").resize(image.size, Image.Resampling.BOX)
        rgb[mask_outline(np.asarray(mask) > 127)] = OUTLINE_RGB
    return Image.fromarray(rgb)


def _label(folder: Path, view: str) -> str:
    try:
        meta = json.loads((folder / f"{view}.json").read_text())
        return f"{folder.name} #{meta['index']} yaw {meta['yaw_deg']:.0f}" + (f" v{meta['variant']}" if meta["variant"] else "")
    except (OSError, ValueError, KeyError):
        return f"{folder.name} {view}"


def contact_sheet(
    path: str | Path, out: str | Path, *, columns: int = SHEET_COLUMNS, size: int = THUMB_SIZE
) -> dict:
    """Write the sheet PNG; returns {"subjects", "views", "path"}."""
    path, out = Path(path), Path(out)
    if not path.is_dir():
        raise InputError("not a render output folder", path)
    folders = [path] if subject_views(path) else sorted(p for p in path.iterdir() if p.is_dir() and subject_views(p))
    if not folders:
        raise InputError("no rendered views here (expected view_*.rgb.png from `datagen render`)", path)
    rows = []
    for folder in folders:
        names = subject_views(folder)
        pick = np.unique(np.linspace(0, len(names) - 1, min(columns, len(names))).round().astype(int))
        rows.append([(folder, names[i]) for i in pick])
    label_h = 14
    sheet = Image.new("RGB", (columns * size, len(rows) * (size + label_h)), (24, 24, 24))
    draw = ImageDraw.Draw(sheet)
    for r, row in enumerate(rows):
        for c, (folder, view) in enumerate(row):
            x, y = c * size, r * (size + label_h)
            thumb = thumbnail(folder, view, size)
            sheet.paste(thumb, (x + (size - thumb.width) // 2, y + label_h + (size - thumb.height) // 2))
            draw.text((x + 3, y + 1), _label(folder, view), fill=(220, 220, 220))
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(out, encode_png(np.asarray(sheet)))
    except OSError as e:
        raise OutputError(f"cannot write the contact sheet ({e.strerror or e})", out) from None
    return {"subjects": len(rows), "views": sum(len(r) for r in rows), "path": str(out)}
