"""`datagen export SHARDS OUT --format pifu|icon`: shards into the folder layouts PIFu's and ICON's own
loaders read (docs/export.md). One subject's failure is recorded and the others go on."""

from __future__ import annotations

import time
from pathlib import Path

from datagen.core import encode
from datagen.core.errors import ConfigError, DatagenError, InputError
from datagen.export.common import ExportResult, open_shards, prepare_output, write_file

FORMATS = ("pifu", "icon")
SUMMARY_NAME = "export.json"


def export(shards: str | Path, out: str | Path, format: str, *, val: tuple[str, ...] = (),
           load_size: int = 512, progress=None) -> ExportResult:
    """Export every subject of a shard folder. val: held-out subject ids (PIFu's val.txt, ICON's val/test).
    load_size: PIFu's --loadSize, the side its RENDER/MASK images are written at (even)."""
    if format not in FORMATS:
        raise ConfigError(f"unknown export format {format!r}; use one of: {', '.join(FORMATS)}")
    if load_size <= 0 or load_size % 2:
        raise ConfigError(f"--load-size must be a positive even number, got {load_size}")
    dataset = open_shards(shards)
    unknown = sorted(set(val) - set(dataset.subject_ids))
    if unknown:
        raise InputError(f"--val names subjects not in the shards: {', '.join(unknown)}", dataset.root)
    out = prepare_output(out)
    result = ExportResult(out=out, format=format)
    extra: dict = {}
    for sid in dataset.subject_ids:
        start = time.perf_counter()
        try:
            record = dataset.subject(sid)
            if format == "pifu":
                from datagen.export import pifu

                notes = pifu.export_subject(record, out, load_size=load_size)
            else:
                from datagen.export import icon

                notes, folder, scale = icon.export_subject(record, out)
                extra.setdefault("icon_render_folders", set()).add(folder)
                extra.setdefault("icon_dataset_scales", set()).add(round(scale, 9))
        except DatagenError as e:
            result.failures[sid] = str(e)
        else:
            result.subjects.append(sid)
            result.notes.extend(notes)
        result.seconds[sid] = time.perf_counter() - start
        if progress is not None:
            progress(sid, result)
    if format == "pifu":
        from datagen.export import pifu

        result.notes.extend(pifu.finish(out, result.subjects, list(val)))
    else:
        from datagen.export import icon

        result.notes.extend(icon.finish(out, result.subjects, list(val)))
    summary = {
        "format": format,
        "shards": dataset.root.name,
        "subjects": result.subjects,
        "failures": result.failures,
        "val": list(val),
        "notes": result.notes,
        **({"load_size": load_size} if format == "pifu" else {}),
        **{k: sorted(v) for k, v in extra.items()},
    }
    write_file(out / SUMMARY_NAME, encode.encode_json(summary))
    return result
