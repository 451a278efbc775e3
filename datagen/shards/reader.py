"""Read shards: random access by subject, one shard at a time for streaming workers, cheap single views.

Every read opens the file, reads one member at its indexed offset and closes it, so no file handle is
shared across a fork (readers opened before a fork gave corrupted reads in workers, issue 4) and a view
decodes without touching the other views. Every member read is checked against its SHA-256 in the index;
`verify()` checks a whole folder (tars, indexes, counts) at once.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datagen.core import encode
from datagen.core.camera import Camera
from datagen.core.errors import InputError
from datagen.shards import layout
from datagen.subjects.record import BodyFit


@dataclass(frozen=True)
class View:
    index: int
    yaw_deg: float
    pitch_deg: float
    camera: Camera
    rgb: np.ndarray  # (H, W, 3) uint8
    mask: np.ndarray  # (H, W) float32 in [0, 1], anti-aliased coverage
    variation: dict
    aovs: dict[str, np.ndarray]  # only when asked for: view(i, aovs=True)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)  # the view's per-view arrays (.npy members)


@dataclass(frozen=True)
class Scan:
    """The scan in the canonical frame as it was rendered and sampled."""

    vertices: np.ndarray  # float64 (V, 3)
    faces: np.ndarray  # int64 (F, 3)
    normals: np.ndarray  # float64 (V, 3), the ground-truth normals of the samples
    uv: np.ndarray | None  # float64 (V, 2), OBJ convention (origin bottom-left); None if untextured


class SubjectRecord:
    """One subject's shard, located by its index; members are read on demand."""

    def __init__(self, index_file: str | Path):
        self.index_file = Path(index_file)
        try:
            self.index = encode.decode_json(self.index_file.read_bytes())
        except (OSError, ValueError) as e:
            raise InputError(f"cannot read the shard index ({e})", self.index_file) from None
        layout.check_shard_format(self.index.get("format"), self.index_file)
        self.path = self.index_file.with_name(self.index["shard"])
        self.id: str = self.index["subject"]
        self._members = {m["name"]: m for m in self.index["members"]}

    def read_member(self, name: str) -> bytes:
        m = self._members.get(name)
        if m is None:
            raise KeyError(f"{self.path}: no member {name!r}")
        with open(self.path, "rb") as f:
            f.seek(m["offset"])
            data = f.read(m["size"])
        if len(data) != m["size"]:
            raise InputError(f"truncated shard: member {name} ends past the end of the file", self.path)
        # Checked on every read (SHA-256 runs at ~0.4 GB/s): a flipped byte is one line naming shard and
        # member, not a silent wrong value or a decoder's traceback.
        if hashlib.sha256(data).hexdigest() != m["sha256"]:
            raise InputError(f"corrupt shard: member {name} does not match its SHA-256 in the index; re-bake it", self.path)
        return data

    @functools.cached_property
    def meta(self) -> dict:
        return encode.decode_json(self.read_member(layout.subject_member(self.id)))

    @property
    def num_views(self) -> int:
        return int(self.meta["num_views"])

    @property
    def yaws_deg(self) -> np.ndarray:
        return np.asarray(self.meta["yaws_deg"], dtype=np.float64)

    @property
    def num_sample_sets(self) -> int:
        return int(self.meta["num_sample_sets"])

    @property
    def body_height(self) -> float:
        return float(self.meta["samples"]["body_height_m"])

    @functools.cached_property
    def _body(self) -> dict[str, np.ndarray]:
        return encode.decode_npz(self.read_member(layout.body_member(self.id)))

    @property
    def body_vertices(self) -> np.ndarray:
        return self._body["vertices"]

    @property
    def body_faces(self) -> np.ndarray:
        return self._body["faces"].astype(np.int64)  # int64: torch indexes with it

    def body_model(self) -> dict:
        """What re-posing or re-fitting the body needs: model ('smplx'|'smpl'|'anny'|'mesh'), gender ('' if
        unknown), joints (J, 3) canonical, pelvis_index (-1 if none), source_to_canonical (4, 4) and the
        parameters as given (name -> float64 array)."""
        b = self._body
        return {
            "model": str(b["model"]),
            "gender": str(b["gender"]),
            "joints": b["joints"].astype(np.float64),
            "pelvis_index": int(b["pelvis_index"]),
            "source_to_canonical": b["source_to_canonical"],
            "params": {k[len("param_") :]: v for k, v in b.items() if k.startswith("param_")},
        }

    def body_fit(self) -> BodyFit:
        """The exact fit as a BodyFit (canonical frame; joints and model as stored), e.g. for keypoints on it."""
        b = self.body_model()
        pelvis = b["pelvis_index"]
        return BodyFit(self.body_vertices.astype(np.float64), self.body_faces, b["joints"], b["model"], b["params"],
                       None if pelvis < 0 else pelvis)  # fmt: skip

    @property
    def has_scan(self) -> bool:
        return layout.scan_member(self.id) in self._members

    def scan(self) -> Scan:
        if not self.has_scan:
            raise KeyError(f"{self.path}: no scan stored (bake with [shards] scan = true)")
        a = encode.decode_npz(self.read_member(layout.scan_member(self.id)))
        uv = a.get("uv")
        return Scan(
            vertices=a["vertices"].astype(np.float64),
            faces=a["faces"].astype(np.int64),
            normals=a["normals"].astype(np.float64),
            uv=None if uv is None else uv.astype(np.float64),
        )

    def texture(self) -> np.ndarray | None:
        """The scan's texture, uint8 (H, W, 3) sRGB, or None where the bake did not store it."""
        name = layout.texture_member(self.id)
        return encode.decode_image(self.read_member(name)) if name in self._members else None

    @property
    def num_perturbed_fits(self) -> int:
        """Perturbed copies of the body fit stored beside the exact one (0 unless baked with [perturb])."""
        return int(self.meta.get("perturbed_fits", {}).get("count", 0))

    def body_vertices_of(self, fit: int | None = None) -> np.ndarray:
        """The vertices of the exact body fit (fit None) or of perturbed copy `fit`; the faces are `body_faces`."""
        c = self._fit_no(fit)
        if c is None:
            return self.body_vertices
        return encode.decode_npz(self.read_member(layout.perturbed_body_member(self.id, c)))["vertices"]

    def samples(self, k: int, fit: int | None = None) -> dict[str, np.ndarray]:
        """Sample set k; its body features (`*_body_sdf`, `*_body_normals`, `*_body_closest_points`) are the
        exact fit's (fit None) or perturbed copy `fit`'s, at the same points."""
        if not 0 <= k < self.num_sample_sets:
            raise IndexError(f"{self.id}: sample set {k} out of range (has {self.num_sample_sets})")
        c = self._fit_no(fit)
        arrays = encode.decode_npz(self.read_member(layout.samples_member(self.id, k)))
        if c is not None:
            arrays.update(encode.decode_npz(self.read_member(layout.perturbed_samples_member(self.id, k, c))))
        return arrays

    def _fit_no(self, fit) -> int | None:
        if fit is None:
            return None
        n = self.num_perturbed_fits
        if isinstance(fit, bool) or not isinstance(fit, int | np.integer) or not 0 <= fit < n:
            hint = "" if n else "; bake with [perturb] enabled = true to store perturbed fits"
            raise IndexError(f"{self.id}: perturbed body fit {fit!r} out of range (has {n}{hint})")
        return int(fit)

    def view_meta(self, i: int) -> dict:
        return encode.decode_json(self.read_member(layout.view_member(self.id, self._view_no(i), "json")))

    def view(self, i: int, aovs: bool = False) -> View:
        i = self._view_no(i)
        meta = self.view_meta(i)
        ext = "rgb.jpg" if self.meta["image_format"] == "jpeg" else "rgb.png"
        rgb = encode.decode_image(self.read_member(layout.view_member(self.id, i, ext)))
        mask = encode.decode_mask(self.read_member(layout.view_member(self.id, i, "mask.png")))
        floats = {}
        if aovs:
            for name in meta["aovs"]:
                floats[name] = encode.decode_exr(
                    self.read_member(layout.view_member(self.id, i, f"{name}.exr"))
                )
        arrays = {
            name: encode.decode_npy(self.read_member(layout.view_member(self.id, i, f"{name}.npy")))
            for name in meta.get("arrays", [])
        }
        return View(
            index=i,
            yaw_deg=float(meta["yaw_deg"]),
            pitch_deg=float(meta["pitch_deg"]),
            camera=Camera.from_dict(meta["camera"]),
            rgb=rgb,
            mask=mask,
            variation=meta["variation"],
            aovs=floats,
            arrays=arrays,
        )

    def _view_no(self, i: int) -> int:
        if not 0 <= i < self.num_views:
            raise IndexError(f"{self.id}: view {i} out of range (has {self.num_views})")
        return int(i)

    def __repr__(self) -> str:
        return f"SubjectRecord({self.id!r}, {self.path})"


class ShardDataset:
    """A finished shard folder (one with manifest.json). Split `shard_paths` across loader workers."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        manifest_file = self.root / layout.MANIFEST_NAME
        if not manifest_file.is_file():
            raise InputError(
                f"no {layout.MANIFEST_NAME}: not a finished shard folder (bake it, or resume the bake)",
                self.root,
            )
        try:
            self.manifest: dict = encode.decode_json(manifest_file.read_bytes())
        except ValueError as e:
            raise InputError(f"manifest is not valid JSON ({e})", manifest_file) from None
        # Folders baked before the key existed hold format 1 shards.
        layout.check_shard_format(self.manifest.get("shard_format", "datagen-shard/1"), manifest_file)
        self._shards = {s["subject"]: s for s in self.manifest["shards"]}

    @property
    def subject_ids(self) -> list[str]:
        return sorted(self._shards)

    @property
    def shard_paths(self) -> list[Path]:
        return [self.root / self._shards[sid]["shard"] for sid in self.subject_ids]

    def subject(self, subject_id: str) -> SubjectRecord:
        entry = self._shards.get(subject_id)
        if entry is None:
            raise KeyError(f"{self.root}: no subject {subject_id!r}")
        return SubjectRecord(self.root / entry["index"])

    def iter_shard(self, path: str | Path) -> Iterator[SubjectRecord]:
        """The records of one shard file, in order (one subject per shard in this format)."""
        yield SubjectRecord(layout.index_for_shard(Path(path)))

    def __iter__(self) -> Iterator[SubjectRecord]:
        for path in self.shard_paths:
            yield from self.iter_shard(path)

    def __len__(self) -> int:
        return len(self._shards)

    def verify(self):
        from datagen.shards.verify import verify_shards

        return verify_shards(self.root)
