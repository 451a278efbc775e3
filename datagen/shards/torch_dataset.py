"""A shard folder as a torch dataset: one record (subject) per item, decoded into tensors.

`TorchShardDataset` (IterableDataset) splits the shards across DDP ranks, then across the DataLoader's
workers, so every record is read exactly once per epoch; `TorchShardMapDataset` is the map-style variant
(for a DistributedSampler). Both read through `SubjectRecord`, whose every member read is checked against
the index's SHA-256: a corrupt member is one InputError line naming shard and member (`on_error="skip"`
skips the record and counts it in `skipped` instead). docs/loading.md has the examples.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from datagen.core.camera_convert import to_opencv
from datagen.core.errors import ConfigError, InputError
from datagen.core.seeding import subject_seed
from datagen.shards.reader import ShardDataset, SubjectRecord

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RecordOptions:
    """What one record returns. views: "all", n (n distinct views drawn per record and epoch from a generator
    seeded by (seed, epoch, subject)), or a sequence of yaws in degrees; sample_set: "random", k, or "all"
    (stacked, K first); rgb: "float" ([0, 1] float32) or "uint8"; aovs: decode the float AOVs (EXR); scan: add
    the scan (scan_vertices, scan_faces int64, scan_normals, scan_uv, and texture uint8 where stored)."""

    views: str | int | Sequence[float] = "all"
    sample_set: str | int = "random"
    rgb: str = "float"
    aovs: bool = True
    scan: bool = False
    seed: int = 0

    def __post_init__(self):
        v = self.views
        if not (v == "all" or _is_int(v) and v > 0 or isinstance(v, Sequence) and not isinstance(v, str) and v):
            raise ConfigError(f"views must be 'all', a positive count or a list of yaws, got {v!r}")
        if not (self.sample_set in ("random", "all") or _is_int(self.sample_set) and self.sample_set >= 0):
            raise ConfigError(f"sample_set must be 'random', 'all' or a set number, got {self.sample_set!r}")
        if self.rgb not in ("float", "uint8"):
            raise ConfigError(f"rgb must be 'float' or 'uint8', got {self.rgb!r}")


def _is_int(x) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool)


def record_rng(seed: int, epoch: int, subject_id: str) -> np.random.Generator:
    """The draws of one record in one epoch: independent of worker count, rank and read order."""
    return np.random.default_rng([seed, epoch, subject_seed(subject_id)])


def chosen_views(rec: SubjectRecord, views, rng: np.random.Generator) -> list[int]:
    if views == "all":
        return list(range(rec.num_views))
    if _is_int(views):
        if views > rec.num_views:
            raise ConfigError(f"views = {views} but this shard has {rec.num_views} views", rec.path)
        return sorted(int(i) for i in rng.choice(rec.num_views, size=int(views), replace=False))
    yaws = rec.yaws_deg
    picked = []
    for yaw in views:
        hit = np.flatnonzero(np.abs((yaws - float(yaw) + 180.0) % 360.0 - 180.0) < 1e-6)
        if not len(hit):
            raise ConfigError(f"no view at yaw {yaw} (the views' yaws run {yaws.min()}..{yaws.max()})", rec.path)
        picked.append(int(hit[0]))
    return picked


def _tensor(a: np.ndarray) -> torch.Tensor:
    a = np.ascontiguousarray(a)
    # Decoded arrays can be read-only views of the member's bytes; a tensor must own writable memory.
    return torch.from_numpy(a if a.flags.writeable else a.copy())


def _channels_first(a: np.ndarray) -> np.ndarray:
    return a[None] if a.ndim == 2 else np.moveaxis(a, -1, 0)


def _cameras(cameras: list) -> dict[str, torch.Tensor]:
    """Each view's camera as matrices: ours (world_to_camera; calib = ndc_calibration, orthographic only) and
    OpenCV's K, R, t, P (datagen.core.camera_convert.to_opencv, integer pixel centres)."""
    cv = [to_opencv(c) for c in cameras]
    out = {
        "world_to_camera": np.stack([c.world_to_camera() for c in cameras]),
        "K": np.stack([c.K for c in cv]),
        "R": np.stack([c.R for c in cv]),
        "t": np.stack([c.t for c in cv]),
        "P": np.stack([c.P for c in cv]),
    }
    if all(c.projection == "orthographic" for c in cameras):
        out["calib"] = np.stack([c.ndc_calibration() for c in cameras])
    return {k: _tensor(v.astype(np.float32)) for k, v in out.items()}


def _samples(rec: SubjectRecord, which, rng: np.random.Generator) -> tuple[int | None, dict]:
    if which == "all":
        sets = [rec.samples(k) for k in range(rec.num_sample_sets)]
        return None, {key: _tensor(np.stack([s[key] for s in sets])) for key in sets[0]}
    k = int(rng.integers(rec.num_sample_sets)) if which == "random" else int(which)
    if k >= rec.num_sample_sets:
        raise ConfigError(f"sample_set = {k} but this shard has {rec.num_sample_sets} sets", rec.path)
    return k, {key: _tensor(a) for key, a in rec.samples(k).items()}


def record_tensors(rec: SubjectRecord, opts: RecordOptions, epoch: int = 0) -> dict:
    """One record as tensors: per view (V first) rgb (V, 3, H, W), mask (V, H, W), the AOVs (V, C, H, W), the
    view's arrays (V, ...), the cameras; the sample set(s); the body fit (faces int64); optionally the scan."""
    rng = record_rng(opts.seed, epoch, rec.id)
    picked = chosen_views(rec, opts.views, rng)
    views = [rec.view(i, aovs=opts.aovs) for i in picked]
    rgb = np.stack([np.moveaxis(v.rgb, -1, 0) for v in views])
    k, samples = _samples(rec, opts.sample_set, rng)
    out = {
        "id": rec.id,
        "view_index": torch.tensor(picked, dtype=torch.int64),
        "yaw_deg": torch.tensor([v.yaw_deg for v in views], dtype=torch.float32),
        "rgb": _tensor(rgb.astype(np.float32) / 255.0 if opts.rgb == "float" else rgb),
        "mask": _tensor(np.stack([v.mask for v in views])),
        "aovs": {name: _tensor(np.stack([_channels_first(v.aovs[name]) for v in views])) for name in views[0].aovs},
        "arrays": {name: _tensor(np.stack([v.arrays[name] for v in views])) for name in views[0].arrays},
        **_cameras([v.camera for v in views]),
        "sample_set": -1 if k is None else k,
        "samples": samples,
        "body_vertices": _tensor(np.asarray(rec.body_vertices, dtype=np.float32)),
        "body_faces": _tensor(np.asarray(rec.body_faces, dtype=np.int64)),
    }
    if opts.scan:
        if not rec.has_scan:
            raise ConfigError("scan = True but this shard holds no scan (bake with [shards] scan = true)", rec.path)
        scan = rec.scan()
        out["scan_vertices"] = _tensor(np.asarray(scan.vertices, dtype=np.float32))
        out["scan_faces"] = _tensor(np.asarray(scan.faces, dtype=np.int64))
        out["scan_normals"] = _tensor(np.asarray(scan.normals, dtype=np.float32))
        if scan.uv is not None:
            out["scan_uv"] = _tensor(np.asarray(scan.uv, dtype=np.float32))
        texture = rec.texture()  # stored with [shards] scan_texture = true
        if texture is not None:
            out["texture"] = _tensor(texture)
    return out


def one_storage(record: dict) -> dict:
    """The record with every tensor moved into one shared buffer (in place; nested dicts too).

    A DataLoader worker sends each tensor storage through its own shared-memory file: ~9 ms for a record's
    ~23 tensors on the dev VM, as long as decoding it. One storage costs ~3 ms (scripts/bench_loader.py)."""
    found: list[tuple[dict, str, torch.Tensor]] = []

    def collect(d: dict) -> None:
        for key, value in d.items():
            if isinstance(value, torch.Tensor):
                found.append((d, key, value))
            elif isinstance(value, dict):
                collect(value)

    collect(record)
    starts, end = [], 0
    for _, _, t in found:
        end = -(-end // 8) * 8  # 8-byte aligned, so each slice can be viewed as its dtype
        starts.append(end)
        end += t.numel() * t.element_size()
    buffer = torch.empty(end, dtype=torch.uint8)
    for (d, key, t), start in zip(found, starts, strict=True):
        moved = buffer[start : start + t.numel() * t.element_size()].view(t.dtype).view(t.shape)
        moved.copy_(t)
        d[key] = moved
    return record


def split_shards(paths: Sequence[Path], rank: int, world_size: int, worker: int, num_workers: int) -> list[Path]:
    """This rank's share (every world_size-th shard from `rank`), then this worker's share of it."""
    return list(paths[rank::world_size][worker::num_workers])


def _rank_and_world(rank: int | None, world_size: int | None) -> tuple[int, int]:
    if (rank is None) != (world_size is None):
        raise ConfigError("give both rank and world_size, or neither (then torch.distributed's are used)")
    if rank is None:
        dist = torch.distributed
        if dist.is_available() and dist.is_initialized():
            return dist.get_rank(), dist.get_world_size()
        return 0, 1
    if not 0 <= rank < world_size:
        raise ConfigError(f"rank must be in [0, world_size), got rank {rank} of world_size {world_size}")
    return int(rank), int(world_size)


class TorchShardDataset(torch.utils.data.IterableDataset):
    """Records of a shard folder, each exactly once per epoch across all ranks and DataLoader workers.

    rank / world_size: this process's share (default: torch.distributed's when initialised, else all);
    ranks get whole shards, so their record counts differ by at most one. shuffle: visit the shards in an
    order drawn from (seed, epoch), the same on every rank; `set_epoch(e)` before each epoch changes it and
    the per-record draws. on_error: "raise" (default) or "skip": a record with a corrupt or unreadable member
    is left out, logged, and counted in `skipped` (summed over the workers, since creation).
    Other options: see RecordOptions (views, sample_set, rgb, aovs, scan, seed).
    """

    def __init__(self, root: str | Path, *, rank: int | None = None, world_size: int | None = None,
                 shuffle: bool = False, on_error: str = "raise", **options):  # fmt: skip
        if on_error not in ("raise", "skip"):
            raise ConfigError(f"on_error must be 'raise' or 'skip', got {on_error!r}")
        self.root = Path(root)
        self.options = RecordOptions(**options)
        self.rank, self.world_size = _rank_and_world(rank, world_size)
        self.shuffle = shuffle
        self.on_error = on_error
        self._paths = ShardDataset(self.root).shard_paths
        # Shared memory: the workers' skips show in the parent, and set_epoch reaches persistent workers.
        self._skipped = mp.Value("q", 0)
        self._epoch = mp.Value("q", 0)

    @property
    def skipped(self) -> int:
        return int(self._skipped.value)

    @property
    def epoch(self) -> int:
        return int(self._epoch.value)

    def set_epoch(self, epoch: int) -> None:
        """Call before iterating the DataLoader for that epoch."""
        self._epoch.value = int(epoch)

    def shard_paths(self, worker: int = 0, num_workers: int = 1) -> list[Path]:
        paths = self._paths
        if self.shuffle:
            order = np.random.default_rng([self.options.seed, self.epoch]).permutation(len(paths))
            paths = [paths[i] for i in order]
        return split_shards(paths, self.rank, self.world_size, worker, num_workers)

    def __iter__(self) -> Iterator[dict]:
        info = torch.utils.data.get_worker_info()
        worker, num_workers = (0, 1) if info is None else (info.id, info.num_workers)
        ds = ShardDataset(self.root)  # opened in the worker: no reader state crosses the fork
        epoch = self.epoch
        for path in self.shard_paths(worker, num_workers):
            try:
                records = [record_tensors(rec, self.options, epoch) for rec in ds.iter_shard(path)]
            except InputError as e:
                if self.on_error == "raise":
                    raise
                with self._skipped.get_lock():
                    self._skipped.value += 1
                log.warning("skipped %s", e)
                continue
            for record in records:
                yield record if info is None else one_storage(record)


class TorchShardMapDataset(torch.utils.data.Dataset):
    """Map-style: item i is the record of the i-th subject (sorted ids); use a DistributedSampler for DDP.
    Corrupt members raise (skipping would change the length). Options: see RecordOptions."""

    def __init__(self, root: str | Path, **options):
        self.root = Path(root)
        self.options = RecordOptions(**options)
        self.epoch = 0
        self.subject_ids = ShardDataset(self.root).subject_ids
        self._ds: ShardDataset | None = None

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.subject_ids)

    def __getitem__(self, i: int) -> dict:
        if self._ds is None:
            self._ds = ShardDataset(self.root)  # holds no open file: safe to carry across a fork
        record = record_tensors(self._ds.subject(self.subject_ids[i]), self.options, self.epoch)
        return record if torch.utils.data.get_worker_info() is None else one_storage(record)


def collate_records(records: list[dict]) -> dict:
    """A DataLoader collate_fn for batch_size > 1: tensors of one shape are stacked; those whose shape differs
    between subjects (body and scan vertices and faces, sample sets of different sizes) stay lists."""
    out: dict = {}
    for key, first in records[0].items():
        values = [r[key] for r in records]
        if isinstance(first, dict):
            out[key] = collate_records(values)
        elif isinstance(first, torch.Tensor) and all(v.shape == first.shape for v in values):
            out[key] = torch.stack(values)
        else:
            out[key] = values
    return out
