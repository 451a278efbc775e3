"""Shard stream -> training batches, through `datagen.api.ShardDataset` only (the shard contract).

- The shard files are split into `max(workers, 1)` streams (stream i: shards i, i + W, ...); each stream is
  read by its own worker process, which opens the dataset itself (readers opened before a fork break).
- A stream visits its shards in an order drawn per epoch and passes records through a shuffle buffer, so
  every record is read exactly once per epoch (no duplicates, none missing).
- Batches are taken from the streams in turn (round-robin, skipping finished ones). Everything random is
  drawn from generators seeded by (seed, epoch, stream, batch), never from process timing, so the batch
  sequence depends only on the config and the shards: workers = 0 (in-process) and 1 give the same batches.
- The position (epoch, batches taken per stream, whose turn it is) is saved in checkpoints; resuming
  restarts each stream and skips its consumed batches without decoding their images.
- Per record: one sample set, `surface_points` of G_s and `occupancy_points` of G_o drawn from it, one body
  fit (`data.body_fit`: the exact one, or a perturbed copy from a [perturb] bake) for every body input,
  `views` random views, augmented consistently with their cameras (sesdf/augment.py); with several views,
  the occlusion gaps of every point in every view for the paper's fusion (sesdf/occlusion.py).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import traceback
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from datagen.api import DatagenError, InputError
from sesdf.augment import prepare_view
from sesdf.config import SesdfConfig
from sesdf.occlusion import view_gaps
from sesdf.off_surface import approximate_scan_sdf

ARRAY_KEYS = (
    "images", "calib", "points", "body_sdf", "body_normals", "surface_normals", "occupancy_labels", "body_vertices",
)  # fmt: skip
OPTIONAL_KEYS = ("gaps", "occupancy_sdf")  # only when the config needs them (multi-view fusion; L_off)


def open_dataset(shards: str | Path):
    """The shard reader (imported late: the trainer's tests of model code need no shards)."""
    from datagen.api import ShardDataset

    shards = Path(shards)
    if not shards.exists():
        raise InputError("shard folder not found", shards)
    return ShardDataset(shards)


# --- one record -> one training example ------------------------------------------------------------------
def _pick(n: int, m: int, rng: np.random.Generator) -> np.ndarray:
    if n == 0:
        raise InputError("a record has an empty sample set")
    return rng.choice(n, size=m, replace=m > n)


def perturbed_fit_count(rec, setting: str, value: str) -> int:
    """The record's perturbed body fits; a setting that asks for them on a shard without any is one InputError."""
    n = rec.num_perturbed_fits
    if n == 0:
        raise InputError(
            f"{setting} is '{value}' but this shard has no perturbed body fits "
            "(bake it with a recipe that has [perturb] enabled = true)",
            rec.path,
        )
    return n


def pick_body_fit(rec, mode: str, rng: np.random.Generator) -> int | None:
    """The body fit of one example: None = the exact fit, c = perturbed copy c (see DataConfig.body_fit)."""
    if mode == "exact":
        return None  # draws nothing: exact-fit examples are what they were before the setting existed
    n = perturbed_fit_count(rec, "data.body_fit", mode)
    if mode == "perturbed":
        return int(rng.integers(n))
    c = int(rng.integers(n + 1))  # mixed: the exact fit or any copy, uniformly
    return None if c == 0 else c - 1


def needs_gaps(cfg: SesdfConfig, views: int) -> bool:
    return views > 1 and cfg.model.fusion in ("occlusion", "visibility")


def make_example(rec, cfg: SesdfConfig, rng: np.random.Generator, train: bool = True) -> dict:
    """Arrays for one record: G_s then G_o in `points`, the chosen views, their NDC calibrations. One body fit
    (`data.body_fit`) gives the body vertices, the occlusion gaps and the body SDF/normals of the example."""
    d = cfg.data
    k = int(rng.integers(rec.num_sample_sets))
    fit = pick_body_fit(rec, d.body_fit, rng)
    s = rec.samples(k, fit)
    si = _pick(len(s["surface_points"]), d.surface_points, rng)
    oi = _pick(len(s["occupancy_points"]), d.occupancy_points, rng)
    points = np.concatenate([s["surface_points"][si], s["occupancy_points"][oi]]).astype(np.float32)
    views = rng.choice(rec.num_views, size=d.views, replace=d.views > rec.num_views)
    images, calibs, raw = [], [], []
    for i in views:
        view = rec.view(int(i))
        ndc = view.camera.ndc_calibration()
        image, calib = prepare_view(
            view.rgb, view.mask, ndc, cfg.model.image_size, cfg.augment if train else None, rng
        )
        images.append(image)
        calibs.append(calib)
        raw.append(ndc)
    body_v = np.asarray(rec.body_vertices_of(fit), dtype=np.float32)
    out = {
        "id": rec.id,
        "views": [int(i) for i in views],
        "body_fit": fit,  # None = exact, else the perturbed copy (not collated: for tracing and tests)
        "images": np.stack(images),
        "calib": np.stack(calibs).astype(np.float32),
        "points": points,
        "body_sdf": np.concatenate([s["surface_body_sdf"][si], s["occupancy_body_sdf"][oi]]).astype(
            np.float32
        ),
        "body_normals": np.concatenate(
            [s["surface_body_normals"][si], s["occupancy_body_normals"][oi]]
        ).astype(np.float32),
        "surface_normals": s["surface_normals"][si].astype(np.float32),
        "occupancy_labels": s["occupancy_labels"][oi].astype(np.float32),
        "body_vertices": body_v,
    }
    if needs_gaps(cfg, d.views):
        out["gaps"] = view_gaps(body_v, rec.body_faces, np.stack(raw), points).astype(np.float32)
    if cfg.loss.lambda_off > 0:  # L_off's target (computed from the whole sample set; draws nothing)
        out["occupancy_sdf"] = approximate_scan_sdf(
            s["occupancy_points"][oi], s["occupancy_labels"][oi], s["surface_points"], s["surface_normals"]
        )
    return out


def collate(examples: list[dict]) -> dict:
    """Stack examples; body vertex sets of different sizes are padded by repeating their own vertices
    (repeats change neither the bounding cube nor a voxel's max-pool, and mean pools only by weighting)."""
    out: dict = {"ids": [e["id"] for e in examples], "views": [e["views"] for e in examples]}
    nb = max(len(e["body_vertices"]) for e in examples)
    for key in ARRAY_KEYS:
        if key == "body_vertices":
            out[key] = np.stack([e[key][np.arange(nb) % len(e[key])] for e in examples])
        else:
            out[key] = np.stack([e[key] for e in examples])
    for key in OPTIONAL_KEYS:
        if key in examples[0]:
            out[key] = np.stack([e[key] for e in examples])
    out["num_surface"] = examples[0]["surface_normals"].shape[0]
    return out


@dataclass
class Batch:
    """One training step's tensors (B subjects, V views, N = Ns + No points: G_s first)."""

    images: torch.Tensor  # (B, V, 3, S, S)
    calib: torch.Tensor  # (B, V, 4, 4) NDC calibrations
    points: torch.Tensor  # (B, N, 3)
    body_sdf: torch.Tensor  # (B, N)
    body_normals: torch.Tensor  # (B, N, 3)
    surface_normals: torch.Tensor  # (B, Ns, 3)
    occupancy_labels: torch.Tensor  # (B, No)
    body_vertices: torch.Tensor  # (B, Nb, 3)
    gaps: torch.Tensor | None  # (B, V, N)
    num_surface: int
    ids: list[str] = field(default_factory=list)
    occupancy_sdf: torch.Tensor | None = None  # (B, No): L_off's target (sesdf/off_surface.py)

    @classmethod
    def from_arrays(cls, a: dict) -> Batch:
        t = {k: torch.from_numpy(np.ascontiguousarray(a[k])) for k in ARRAY_KEYS}
        optional = {k: torch.from_numpy(a[k]) if k in a else None for k in OPTIONAL_KEYS}
        return cls(**t, **optional, num_surface=int(a["num_surface"]), ids=list(a["ids"]))

    @property
    def size(self) -> int:
        return len(self.ids)

    def to(self, device) -> Batch:
        if torch.device(device).type == "cpu":
            return self
        moved = {k: getattr(self, k).to(device, non_blocking=True) for k in ARRAY_KEYS}
        for k in OPTIONAL_KEYS:
            t = getattr(self, k)
            moved[k] = None if t is None else t.to(device, non_blocking=True)
        return Batch(**moved, num_surface=self.num_surface, ids=self.ids)


# --- one stream: its shards, shuffled, batched ------------------------------------------------------------
def stream_shards(paths: list[Path], streams: int) -> list[list[Path]]:
    return [list(paths[i::streams]) for i in range(streams)]


def _shuffled_records(ds, paths: list[Path], buffer: int, rng: np.random.Generator, holdout=()) -> Iterator:
    held: list = []
    for shard in [paths[i] for i in rng.permutation(len(paths))]:
        for rec in ds.iter_shard(shard):
            if rec.id in holdout:
                continue
            if len(held) < buffer:
                held.append(rec)
                continue
            j = int(rng.integers(len(held)))
            held[j], rec = rec, held[j]
            yield rec
    while held:
        yield held.pop(int(rng.integers(len(held))))


def stream_batches(shards: str | Path, paths: list[Path], cfg: SesdfConfig, epoch: int, stream: int, skip: int = 0,
                   train: bool = True) -> Iterator[dict]:  # fmt: skip
    """The batches of one stream in one epoch, the first `skip` of them passed over (not decoded)."""
    ds = open_dataset(shards)
    seed = cfg.train.seed
    rng = np.random.default_rng([seed, 0, epoch, stream])
    records = _shuffled_records(ds, paths, cfg.data.shuffle_buffer, rng, set(cfg.data.holdout))
    index, pending = 0, []
    for rec in records:
        pending.append(rec)
        if len(pending) == cfg.data.batch_size:
            if index >= skip:
                yield _build_batch(pending, cfg, seed, epoch, stream, index, train)
            index, pending = index + 1, []
    if pending and index >= skip:
        yield _build_batch(pending, cfg, seed, epoch, stream, index, train)


def _build_batch(
    records: list, cfg: SesdfConfig, seed: int, epoch: int, stream: int, index: int, train: bool
) -> dict:
    rng = np.random.default_rng([seed, 1, epoch, stream, index])
    batch = collate([make_example(r, cfg, rng, train) for r in records])
    batch["stream"], batch["index"], batch["epoch"] = stream, index, epoch
    return batch


# --- the loader: streams in worker processes, taken in turn ----------------------------------------------
@dataclass
class LoaderPosition:
    epoch: int = 0
    consumed: list[int] = field(default_factory=list)  # batches taken from each stream this epoch
    finished: list[bool] = field(default_factory=list)
    turn: int = 0  # the stream to take from next

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> LoaderPosition:
        return cls(
            int(d["epoch"]), [int(x) for x in d["consumed"]], [bool(x) for x in d["finished"]], int(d["turn"])
        )


class LoaderError(DatagenError):
    """A worker failed while reading or preparing records."""


def _exit_if_orphaned(owner: int) -> None:
    """A worker whose trainer is gone (killed) leaves at once: nothing it holds or has queued is wanted,
    and a normal exit could block flushing a queue nobody reads."""
    try:
        os.kill(owner, 0)
    except ProcessLookupError:
        os._exit(0)
    except PermissionError:
        pass


def _put(results, item, owner: int) -> None:
    while True:
        try:
            results.put(item, timeout=1.0)
            return
        except queue.Full:
            _exit_if_orphaned(owner)


def _worker_main(
    shards: str, paths: list[str], cfg: SesdfConfig, stream: int, commands, results, owner: int
) -> None:
    torch.set_num_threads(1)
    while True:
        try:
            cmd = commands.get(timeout=1.0)
        except queue.Empty:
            _exit_if_orphaned(owner)
            continue
        if cmd is None:
            return
        epoch, skip = cmd
        try:
            for batch in stream_batches(shards, [Path(p) for p in paths], cfg, epoch, stream, skip):
                _put(results, ("batch", batch), owner)
            _put(results, ("end", None), owner)
        except DatagenError as e:
            _put(results, ("error", str(e)), owner)
        except Exception:
            _put(results, ("error", f"loader stream {stream} failed:\n{traceback.format_exc()}"), owner)


class ShardLoader:
    """Iterate `epoch_batches()` for the batches of the current epoch from the current position."""

    def __init__(self, shards: str | Path, cfg: SesdfConfig, position: LoaderPosition | None = None):
        self.shards = Path(shards)
        self.cfg = cfg
        ds = open_dataset(self.shards)
        paths = list(ds.shard_paths)
        if not paths:
            raise InputError("the shard folder has no shards", self.shards)
        self.streams = stream_shards(paths, max(cfg.data.workers, 1))
        n = len(self.streams)
        self.position = position or LoaderPosition(0, [0] * n, [False] * n, 0)
        if len(self.position.consumed) != n:
            raise InputError(
                f"the checkpoint's loader position has {len(self.position.consumed)} streams but this config has {n} "
                "(keep data.workers when resuming)",
                self.shards,
            )
        unknown = sorted(set(cfg.data.holdout) - set(ds.subject_ids))
        if unknown:
            raise InputError(f"data.holdout names {unknown[0]!r}, which is not in these shards", self.shards)
        trained = sorted(set(ds.subject_ids) - set(cfg.data.holdout))
        self.num_records = len(trained)
        if self.num_records == 0:
            raise InputError("every subject is held out: nothing to train on", self.shards)
        if cfg.data.body_fit != "exact":  # fail before any worker starts, not at the first batch
            for sid in trained:
                perturbed_fit_count(ds.subject(sid), "data.body_fit", cfg.data.body_fit)
        self._procs: list = []
        self._commands: list = []
        self._results: list = []

    # Worker processes are started once and reused for every epoch. They fork from a fresh forkserver that
    # has imported this module, never from the training process (no torch thread state is forked).
    def _start_workers(self) -> None:
        if self._procs or self.cfg.data.workers == 0:
            return
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(["sesdf.data"])
        for i, paths in enumerate(self.streams):
            commands, results = ctx.Queue(), ctx.Queue(maxsize=self.cfg.data.prefetch)
            p = ctx.Process(
                target=_worker_main,
                args=(str(self.shards), [str(x) for x in paths], self.cfg, i, commands, results, os.getpid()),
                daemon=True,
            )  # fmt: skip
            p.start()
            self._procs.append(p)
            self._commands.append(commands)
            self._results.append(results)

    def _sources(self, epoch: int) -> list:
        pos = self.position
        if self.cfg.data.workers == 0:
            return [
                None
                if pos.finished[i]
                else stream_batches(self.shards, paths, self.cfg, epoch, i, pos.consumed[i])
                for i, paths in enumerate(self.streams)
            ]
        self._start_workers()
        self._drain()
        for i, c in enumerate(self._commands):
            if not pos.finished[i]:
                c.put((epoch, pos.consumed[i]))
        return [None if pos.finished[i] else i for i in range(len(self.streams))]

    def _next_from(self, source) -> dict | None:
        if isinstance(source, int):
            while True:
                try:
                    kind, payload = self._results[source].get(timeout=5.0)
                    break
                except queue.Empty:
                    if not self._procs[source].is_alive():
                        raise LoaderError(
                            f"loader worker {source} died (exit code {self._procs[source].exitcode})"
                        ) from None
            if kind == "error":
                raise LoaderError(payload)
            return payload if kind == "batch" else None
        return next(source, None)

    def epoch_batches(self) -> Iterator[dict]:
        """Batches (numpy dicts) of the current epoch; when all streams end, the position moves to the next epoch.

        Each batch is yielded after the position counts it, so a checkpoint taken while handling it
        resumes at the batch after it."""
        pos = self.position
        epoch = pos.epoch
        sources = self._sources(epoch)
        n = len(sources)
        while not all(pos.finished):
            i = pos.turn
            if pos.finished[i]:
                pos.turn = (i + 1) % n
                continue
            batch = self._next_from(sources[i])
            if batch is None:
                pos.finished[i] = True
                pos.turn = (i + 1) % n
                continue
            pos.consumed[i] += 1
            pos.turn = (i + 1) % n
            yield batch
        self.position = LoaderPosition(epoch + 1, [0] * n, [False] * n, 0)

    def _drain(self) -> None:
        """Drop anything a previous, abandoned epoch left queued (there is none in normal use)."""
        for r in self._results:
            while True:
                try:
                    r.get_nowait()
                except queue.Empty:
                    break

    def close(self) -> None:
        for c in self._commands:
            c.put(None)
        for p in self._procs:
            p.join(timeout=0.5)
            if p.is_alive():  # still inside an epoch we stopped early: nothing of its output is wanted
                p.terminate()
                p.join(timeout=5.0)
        self._procs, self._commands, self._results = [], [], []

    def __enter__(self) -> ShardLoader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
