"""`datagen verify SHARDS/`: every checksum and count, reported per file (and per member where it helps)."""

from __future__ import annotations

import hashlib
import tarfile
from dataclasses import dataclass, field
from pathlib import Path

from datagen.core import encode
from datagen.core.atomic import is_temporary
from datagen.core.errors import InputError
from datagen.shards import layout

_CHUNK = 1 << 20


@dataclass
class VerifyReport:
    root: Path
    shards: int = 0
    members: int = 0
    records: int = 0
    bytes: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def verify_shards(root: str | Path) -> VerifyReport:
    root = Path(root)
    manifest_file = root / layout.MANIFEST_NAME
    if not manifest_file.is_file():
        raise InputError(f"no {layout.MANIFEST_NAME} here: not a finished shard folder", root)
    try:
        manifest = encode.decode_json(manifest_file.read_bytes())
    except ValueError as e:
        raise InputError(f"manifest is not valid JSON ({e})", manifest_file) from None
    # Folders baked before the key existed hold format 1 shards.
    layout.check_shard_format(manifest.get("shard_format", "datagen-shard/1"), manifest_file)
    report = VerifyReport(root=root)
    listed = set()
    for entry in manifest.get("shards", []):
        listed.update({entry["shard"], entry["index"]})
        _verify_shard(root, entry, report)
    ok_ids = {s["id"] for s in manifest.get("subjects", []) if s.get("status") == "ok"}
    if ok_ids != {e["subject"] for e in manifest.get("shards", [])}:
        report.problems.append(f"{manifest_file}: subjects marked ok do not match the shards listed")
    totals = manifest.get("totals", {})
    if totals.get("records") != sum(e["records"] for e in manifest.get("shards", [])):
        report.problems.append(f"{manifest_file}: total record count does not match the shards listed")
    for p in sorted(root.iterdir()):
        if p.name == layout.MANIFEST_NAME or p.name in listed:
            continue
        report.problems.append(f"{p}: {_stray(p)}")
    return report


def _stray(path: Path) -> str:
    """Why a name in a finished shard folder (which holds the manifest and its listed shards only) is wrong."""
    if is_temporary(path):
        return "leftover temporary file from an interrupted write"
    if path.name == layout.LOCK_NAME:
        return "a bake's lock: a bake is running here, or one was killed (rerun it to finish)"
    if path.name.endswith((layout.SHARD_SUFFIX, layout.INDEX_SUFFIX)):
        return f"not listed in {layout.MANIFEST_NAME}"
    kind = "folder" if path.is_dir() else "file"
    return f"stray {kind}: a shard folder holds {layout.MANIFEST_NAME} and the shards it lists only"


def _verify_shard(root: Path, entry: dict, report: VerifyReport) -> None:
    shard, index_file = root / entry["shard"], root / entry["index"]
    for path in (shard, index_file):
        if not path.is_file():
            report.problems.append(f"{path}: missing")
            return
    index_bytes = index_file.read_bytes()
    if hashlib.sha256(index_bytes).hexdigest() != entry["index_sha256"]:
        report.problems.append(f"{index_file}: SHA-256 does not match the manifest")
        return
    index = encode.decode_json(index_bytes)
    if index.get("format") != layout.SHARD_FORMAT:
        report.problems.append(f"{index_file}: format {index.get('format')!r}, the manifest says {layout.SHARD_FORMAT}")
    report.shards += 1
    size = shard.stat().st_size
    report.bytes += size
    if size != entry["bytes"] or size != index["bytes"]:
        report.problems.append(f"{shard}: {size} bytes, manifest says {entry['bytes']}")
    if file_sha256(shard) != entry["sha256"] or entry["sha256"] != index["sha256"]:
        report.problems.append(f"{shard}: SHA-256 does not match the manifest")
    views = 0
    with open(shard, "rb") as f:
        for m in index["members"]:
            report.members += 1
            f.seek(m["offset"])
            data = f.read(m["size"])
            if len(data) != m["size"] or hashlib.sha256(data).hexdigest() != m["sha256"]:
                report.problems.append(f"{shard}: member {m['name']} is corrupt (SHA-256 mismatch)")
            if m["name"].endswith(".mask.png"):
                views += 1
    if views != entry["records"] or index["records"] != entry["records"]:
        report.problems.append(f"{shard}: {views} views, manifest says {entry['records']}")
    report.records += views
    _verify_tar_structure(shard, index, report)


def _verify_tar_structure(shard: Path, index: dict, report: VerifyReport) -> None:
    """The tar's own headers must list the same members at the same offsets as the index."""
    try:
        with tarfile.open(shard, mode="r:") as tar:
            found = [(t.name, t.offset_data, t.size) for t in tar.getmembers()]
    except (tarfile.TarError, OSError) as e:
        report.problems.append(f"{shard}: not a readable tar ({e})")
        return
    expected = [(m["name"], m["offset"], m["size"]) for m in index["members"]]
    if found != expected:
        report.problems.append(f"{shard}: tar headers do not match its index")
