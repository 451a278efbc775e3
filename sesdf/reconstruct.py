"""Images + body -> mesh: occupancy on a grid around the body (chunked), then marching cubes.

The grid box is the body's bounding box padded by `padding` x body height, with cubic cells and
`resolution` cells along its longest side. The field is evaluated coarse to fine (PIFu's
`eval_grid_octree` idea): exactly on a grid of about `coarse_resolution` cells, then, halving the step,
only in the cells near the iso-level; elsewhere the finer points are interpolated, which cannot create a
crossing. Body features (d', n') are computed with datagen's own body-feature code (the same the shards
were baked with) for the grid points the field is asked about, once per body, and reused for every view set.
The mesh's vertex normals (`normals = "gradient"`) are the field's own: central differences half a cell
either side of each vertex, which scored better than the marching-cubes faces and than the field's exact
(autograd) gradient (docs/benchmarks.md, "Extraction").
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import torch
from skimage import measure

from datagen.api import Camera, InputError, atomic_write_bytes, body_features, framing_half_height
from sesdf.augment import prepare_view
from sesdf.checkpoint import checkpoint_config, load_checkpoint
from sesdf.config import ReconstructConfig, SesdfConfig
from sesdf.framing import framed_to_keypoints, framed_to_masks
from sesdf.model import SeSDFNet
from sesdf.occlusion import view_gaps

if TYPE_CHECKING:
    from datagen.api import BodyFit, FrameChoice, SelfCalibSettings


@dataclass(frozen=True)
class Grid:
    lo: np.ndarray  # (3,) world position of grid index (0, 0, 0)
    cell: float
    shape: tuple[int, int, int]

    def points(self) -> np.ndarray:
        """(nx * ny * nz, 3) world points in C order of the (nx, ny, nz) grid."""
        axes = [self.lo[i] + self.cell * np.arange(self.shape[i]) for i in range(3)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def body_grid(body_vertices: np.ndarray, resolution: int, padding: float, multiple: int = 1) -> Grid:
    """`multiple`: cells per axis rounded up to a multiple of it (the coarse-to-fine step)."""
    v = np.asarray(body_vertices, dtype=np.float64)
    height = float(v[:, 1].max() - v[:, 1].min())
    lo, hi = v.min(axis=0) - padding * height, v.max(axis=0) + padding * height
    cell = float((hi - lo).max()) / resolution
    shape = tuple(int(np.ceil(np.ceil((hi[i] - lo[i]) / cell) / multiple)) * multiple + 1 for i in range(3))
    return Grid(lo, cell, shape)


def refine_step(cfg: ReconstructConfig) -> int:
    """Fine cells per coarse cell: the largest power of two keeping the coarse grid >= coarse_resolution."""
    step = 1
    while cfg.coarse_resolution and cfg.resolution // (2 * step) >= cfg.coarse_resolution:
        step *= 2
    return step


def reconstruct_grid(body_vertices: np.ndarray, cfg: ReconstructConfig) -> Grid:
    return body_grid(body_vertices, cfg.resolution, cfg.padding, refine_step(cfg))


GridFn = Callable[[np.ndarray, np.ndarray | slice], np.ndarray]


def evaluate_grid(fn: GridFn, grid: Grid, chunk: int) -> np.ndarray:
    """fn(points (n, 3), rows) -> values (n,), called chunk by chunk; returns the (nx, ny, nz) volume."""
    pts = grid.points()
    out = np.empty(len(pts), dtype=np.float32)
    for a in range(0, len(pts), chunk):
        rows = slice(a, min(a + chunk, len(pts)))
        out[rows] = fn(pts[rows], rows)
    return out.reshape(grid.shape)


def _evaluate_at(fn: GridFn, grid: Grid, index: np.ndarray, chunk: int) -> np.ndarray:
    """fn at the grid points of the (n, 3) integer indices; rows are their flat (C order) indices."""
    flat = np.ravel_multi_index(tuple(index.T), grid.shape)
    out = np.empty(len(index), dtype=np.float32)
    for a in range(0, len(index), chunk):
        rows = flat[a : a + chunk]
        out[a : a + chunk] = fn(grid.lo + grid.cell * index[a : a + chunk], rows)
    return out


def _upsample(volume: np.ndarray) -> np.ndarray:
    """Trilinear values at the midpoints: (n,) -> (2n - 1,) per axis."""
    for axis in range(3):
        shape = list(volume.shape)
        shape[axis] = 2 * shape[axis] - 1
        out = np.empty(shape, dtype=volume.dtype)
        even = [slice(None)] * 3
        odd = [slice(None)] * 3
        even[axis], odd[axis] = slice(0, None, 2), slice(1, None, 2)
        out[tuple(even)] = volume
        lo = volume[tuple(slice(0, -1) if a == axis else slice(None) for a in range(3))]
        hi = volume[tuple(slice(1, None) if a == axis else slice(None) for a in range(3))]
        out[tuple(odd)] = 0.5 * (lo + hi)
        volume = out
    return volume


def _near_level(volume: np.ndarray, level: float) -> np.ndarray:
    """Cells (n - 1 per axis) whose corners straddle `level`, dilated by one cell: a crossing the coarse
    corners miss next to a seen one is still refined."""
    from scipy.ndimage import binary_dilation

    corners = [volume[i : i + volume.shape[0] - 1, j : j + volume.shape[1] - 1, k : k + volume.shape[2] - 1]
               for i in (0, 1) for j in (0, 1) for k in (0, 1)]  # fmt: skip
    lo, hi = np.minimum.reduce(corners), np.maximum.reduce(corners)
    return binary_dilation((lo <= level) & (hi >= level), np.ones((3, 3, 3), bool))


def coarse_to_fine_grid(fn: GridFn, grid: Grid, step: int, level: float, chunk: int) -> np.ndarray:
    """The (nx, ny, nz) volume evaluated exactly every `step` points and, step halving, at every point of the
    cells near `level`; the rest interpolated. Each axis must have a multiple of `step` cells."""
    if any((n - 1) % step for n in grid.shape):
        raise ValueError(f"grid {grid.shape} is not a multiple of the coarse step {step}")
    axes = [np.arange(0, n, step) for n in grid.shape]
    index = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    volume = _evaluate_at(fn, grid, index, chunk).reshape([len(a) for a in axes])
    while step > 1:
        cells = _near_level(volume, level)
        volume, step = _upsample(volume), step // 2
        # Points of a refined cell not yet exact: those with an odd index on some axis of the new lattice.
        fine = np.zeros(volume.shape, dtype=bool)
        for di in (0, 1, 2):
            for dj in (0, 1, 2):
                for dk in (0, 1, 2):
                    fine[di : di + 2 * cells.shape[0] : 2, dj : dj + 2 * cells.shape[1] : 2,
                         dk : dk + 2 * cells.shape[2] : 2] |= cells  # fmt: skip
        fine[::2, ::2, ::2] = False
        todo = np.argwhere(fine)
        volume[tuple(todo.T)] = _evaluate_at(fn, grid, todo * step, chunk)
    return volume


def field_volume(fn: GridFn, grid: Grid, cfg: ReconstructConfig, level: float) -> np.ndarray:
    """The field on the grid, coarse to fine where the grid allows the config's step, else dense."""
    step = refine_step(cfg)
    while step > 1 and any((n - 1) % step for n in grid.shape):
        step //= 2
    if step == 1:
        return evaluate_grid(fn, grid, cfg.chunk)
    return coarse_to_fine_grid(fn, grid, step, level, cfg.chunk)


def extract_mesh(volume: np.ndarray, grid: Grid, level: float) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes of an inside-high field; faces wound so normals point outwards. Empty if no crossing."""
    if not (volume.min() < level < volume.max()):
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    verts, faces, _, _ = measure.marching_cubes(volume, level=level, spacing=(grid.cell,) * 3)
    # skimage winds faces towards the side where the field is high (inside): reverse them to face outwards.
    return verts + grid.lo, faces[:, ::-1].astype(np.int64)


def largest_component(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The connected piece with the most faces (pieces share vertices through faces), re-indexed."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if len(faces) == 0:
        return vertices, faces
    n = len(vertices)
    a = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    b = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    _, label = connected_components(coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n)), directed=False)
    face_label = label[faces[:, 0]]
    keep_faces = faces[face_label == np.bincount(face_label).argmax()]
    used = np.unique(keep_faces)
    remap = np.full(n, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return vertices[used], remap[keep_faces]


@dataclass
class ViewInputs:
    images: np.ndarray  # (V, 3, S, S) network input (masked, in [-1, 1])
    calib: np.ndarray  # (V, 4, 4) NDC calibrations
    raw_calib: np.ndarray  # (V, 4, 4) before any augmentation (the same here)


def prepare_views(views: list[tuple[np.ndarray, np.ndarray, Camera]], size: int) -> ViewInputs:
    images, calibs = [], []
    for rgb, mask, camera in views:
        image, calib = prepare_view(rgb, mask, camera.ndc_calibration(), size, None, None)
        images.append(image)
        calibs.append(calib)
    calib = np.stack(calibs)
    return ViewInputs(np.stack(images), calib, calib)


class BodyGridFeatures:
    """Body SDF and normals of grid points (by flat index), each computed once per body when first asked."""

    def __init__(self, body_vertices: np.ndarray, body_faces: np.ndarray, grid: Grid, chunk: int):
        self.vertices, self.faces, self.grid = body_vertices, body_faces, grid
        self._keys = np.zeros(0, dtype=np.int64)  # sorted flat indices computed so far
        self._sdf = np.zeros(0, dtype=np.float32)
        self._normals = np.zeros((0, 3), dtype=np.float32)

    @property
    def evaluated(self) -> int:
        """Grid points whose body features have been computed."""
        return len(self._keys)

    def at(self, rows: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray]:
        """(sdf (n,), normals (n, 3)) of the grid points with these flat indices."""
        total = int(np.prod(self.grid.shape))
        idx = np.arange(*rows.indices(total)) if isinstance(rows, slice) else np.asarray(rows, dtype=np.int64)
        pos = np.minimum(np.searchsorted(self._keys, idx), max(len(self._keys) - 1, 0))
        missing = np.unique(idx[self._keys[pos] != idx] if len(self._keys) else idx)
        if len(missing):
            pts = self.grid.lo + self.grid.cell * np.stack(np.unravel_index(missing, self.grid.shape), axis=1)
            f = body_features(self.vertices, self.faces, pts)
            keys = np.concatenate([self._keys, missing])
            # A dense grid asks in increasing order: appending keeps the keys sorted without a sort.
            order = slice(None) if not len(self._keys) or missing[0] > self._keys[-1] else np.argsort(keys)
            self._keys = keys[order]
            self._sdf = np.concatenate([self._sdf, f.sdf.astype(np.float32)])[order]
            self._normals = np.concatenate([self._normals, f.normals.astype(np.float32)])[order]
            pos = np.searchsorted(self._keys, idx)
        return self._sdf[pos], self._normals[pos]


class ModelField:
    """The model's occupancy for one set of views and one body, the views encoded once: on the body grid
    (grid points by flat index, body features cached) or at any points (body features computed for them)."""

    def __init__(self, model: SeSDFNet, views: ViewInputs, body: BodyGridFeatures):
        model.eval()
        self.model, self.views, self.body = model, views, body
        body_v = torch.from_numpy(np.asarray(body.vertices, dtype=np.float32))[None]
        with torch.no_grad():
            self.enc = model.encode(torch.from_numpy(views.images)[None], body_v if model.config.use_3d else None)
        self.calib = torch.from_numpy(views.calib.astype(np.float32))[None]
        self.multi = len(views.images) > 1 and model.config.fusion in ("occlusion", "visibility")

    def gaps(self, points: np.ndarray) -> torch.Tensor | None:
        """The views' occlusion gaps at the points where the fusion reads them (multi-view), else None."""
        if not self.multi:
            return None
        return torch.from_numpy(view_gaps(self.body.vertices, self.body.faces, self.views.raw_calib,
                                          points).astype(np.float32))[None]  # fmt: skip

    def occupancy(
        self, points: torch.Tensor, body_sdf: torch.Tensor, body_normals: torch.Tensor, gaps: torch.Tensor | None
    ) -> torch.Tensor:
        """(n,) occupancy at (n, 3) points given their body features and gaps (torch: differentiable)."""
        pred = self.model.query(self.enc, points[None], self.calib, body_sdf[None], body_normals[None], gaps)
        return pred.occupancy[0]

    @torch.no_grad()
    def on_grid(self, points: np.ndarray, rows: np.ndarray | slice) -> np.ndarray:
        """A GridFn: occupancy at grid points (`rows`: their flat indices)."""
        body_sdf, body_normals = self.body.at(rows)
        pts = torch.from_numpy(points.astype(np.float32))
        gaps = self.gaps(points)
        return self.occupancy(pts, torch.from_numpy(body_sdf), torch.from_numpy(body_normals), gaps).numpy()

    @torch.no_grad()
    def at(self, points: np.ndarray) -> np.ndarray:
        """Occupancy at any (n, 3) points."""
        f = body_features(self.body.vertices, self.body.faces, points)
        pts = torch.from_numpy(points.astype(np.float32))
        sdf, normals = (torch.from_numpy(x.astype(np.float32)) for x in (f.sdf, f.normals))
        return self.occupancy(pts, sdf, normals, self.gaps(points)).numpy()


def chunked(fn: Callable[[np.ndarray], np.ndarray], points: np.ndarray, chunk: int) -> np.ndarray:
    """fn over `points` `chunk` at a time, results concatenated (bounds memory)."""
    if len(points) == 0:
        return fn(points)
    return np.concatenate([fn(points[a : a + chunk]) for a in range(0, len(points), chunk)])


class Reconstruction(NamedTuple):
    vertices: np.ndarray  # (V, 3)
    faces: np.ndarray  # (F, 3) wound outwards
    normals: np.ndarray | None  # (V, 3) unit, from the field's gradient; None: the faces' own ("faces")


def field_normals(field_at: Callable[[np.ndarray], np.ndarray], vertices: np.ndarray, grid: Grid,
                  cfg: ReconstructConfig) -> np.ndarray | None:  # fmt: skip
    """The reconstruction's vertex normals per `cfg.normals`: central differences of the inside-high field
    half a grid cell either side of each vertex, or None ("faces")."""
    if cfg.normals == "faces" or len(vertices) == 0:
        return None
    return chunked(lambda p: gradient_normals(field_at, p, grid.cell / 2), vertices, cfg.chunk)


def _finish(field_at: Callable[[np.ndarray], np.ndarray], volume: np.ndarray, grid: Grid, cfg: ReconstructConfig, level: float) -> Reconstruction:
    v, f = extract_mesh(volume, grid, level)
    if cfg.largest_component:
        v, f = largest_component(v, f)
    return Reconstruction(v, f, field_normals(field_at, v, grid, cfg))


def reconstruct(model: SeSDFNet, views: ViewInputs, body: BodyGridFeatures, cfg: ReconstructConfig) -> Reconstruction:
    """The model's mesh (marching cubes of its occupancy on the body grid) with its normals per `cfg.normals`."""
    field = ModelField(model, views, body)
    return _finish(field.at, field_volume(field.on_grid, body.grid, cfg, cfg.threshold), body.grid, cfg,
                   cfg.threshold)  # fmt: skip


def reconstruct_mesh(
    model: SeSDFNet, views: ViewInputs, body: BodyGridFeatures, cfg: ReconstructConfig
) -> tuple[np.ndarray, np.ndarray]:
    """The mesh alone (no normals computed)."""
    return reconstruct(model, views, body, replace(cfg, normals="faces"))[:2]


def body_only(body: BodyGridFeatures, cfg: ReconstructConfig) -> Reconstruction:
    """The body fit alone through the model's grid, extraction, clean-up and normals: marching cubes of its
    own SDF (inside negative, by winding number) at 0, the baseline a reconstruction must beat."""
    volume = field_volume(lambda points, rows: -body.at(rows)[0], body.grid, cfg, 0.0)
    return _finish(lambda p: -body_features(body.vertices, body.faces, p).sdf, volume, body.grid, cfg, 0.0)


def body_only_mesh(body: BodyGridFeatures, cfg: ReconstructConfig) -> tuple[np.ndarray, np.ndarray]:
    return body_only(body, replace(cfg, normals="faces"))[:2]


def load_model(ckpt: str | Path, device: str = "auto") -> tuple[SeSDFNet, SesdfConfig]:
    from sesdf.config import resolve_device

    state = load_checkpoint(ckpt)
    cfg = checkpoint_config(state)
    model = SeSDFNet(cfg.model)
    model.load_state_dict(state["model"])
    model.eval()
    return model.to(resolve_device(device)), cfg


def save_mesh(path: str | Path, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None = None) -> Path:
    """OBJ or PLY by suffix, written atomically; with vertex `normals` (OBJ vn, PLY nx ny nz) when given."""
    import trimesh

    path = Path(path)
    kind = path.suffix.lower().lstrip(".")
    if kind not in ("obj", "ply"):
        raise InputError("output mesh must end in .obj or .ply", path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = trimesh.Trimesh(vertices, faces, vertex_normals=normals, process=False).export(file_type=kind)
    atomic_write_bytes(path, data if isinstance(data, bytes) else data.encode())
    return path


_NOT_CAMERAS = "not a cameras file (a JSON list of Camera.to_dict entries)"


def _cameras_json(path: Path):
    if not path.is_file():
        raise InputError("cameras file not found", path)
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"{_NOT_CAMERAS}: {e}", path) from None


def read_cameras(path: str | Path, count: int) -> list[Camera]:
    """A JSON list of `Camera.to_dict()` entries (or {"cameras": [...]}), one per image."""
    path = Path(path)
    data = _cameras_json(path)
    try:
        if isinstance(data, dict):
            data = data["cameras"]
        cameras = [Camera.from_dict(d) for d in data]
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(f"{_NOT_CAMERAS}: {e}", path) from None
    if len(cameras) != count:
        raise InputError(f"has {len(cameras)} cameras for {count} images", path)
    return cameras


def read_cameras_frame(path: str | Path) -> np.ndarray | None:
    """The 4x4 `source_to_frame` a cameras file records (the move of the body file into the cameras' frame that
    `sesdf reconstruct` made), or None when it records none (`sesdf export`'s: the body is already there)."""
    path = Path(path)
    data = _cameras_json(path)
    matrix = data.get("source_to_frame") if isinstance(data, dict) else None
    if matrix is None:
        return None
    try:
        matrix = np.asarray(matrix, dtype=np.float64)
    except (TypeError, ValueError):
        matrix = np.full((0,), np.nan)
    if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
        given = json.dumps(data["source_to_frame"])[:60]
        raise InputError(f"source_to_frame must be a finite 4x4 matrix of numbers, not {given}", path)
    gram = matrix[:3, :3].T @ matrix[:3, :3]  # s^2 I for a similarity
    similar = np.allclose(gram, gram[0, 0] * np.eye(3), rtol=0, atol=1e-6 * gram[0, 0])
    if not (similar and np.linalg.det(matrix[:3, :3]) > 0 and np.allclose(matrix[3], [0, 0, 0, 1])):
        raise InputError("source_to_frame must be a similarity (rotation x uniform scale, then translation)", path)
    return matrix


def body_to_model_frame(
    path: str | Path, body: BodyFit, cameras: str | Path | None, units: str | None, up: str | None
) -> tuple[np.ndarray, FrameChoice | None]:
    """The 4x4 that takes the body file's coordinates to those the model and the cameras work in (see
    `reconstruct_files`), and the units and up axis it took the file to have (None: the cameras file's frame).
    InputError naming the file when the body cannot stand there."""
    from datagen.api import body_mesh_frame, plausible_height, stance_problem

    if cameras is None:
        frame, matrix = body_mesh_frame(body, path, units, up)
        return matrix, frame
    if units is not None or up is not None:
        raise InputError("--units and --up place the body for uncalibrated views; with --cameras the body is in "
                         "the cameras' frame", cameras)  # fmt: skip
    to_frame = read_cameras_frame(cameras)
    to_frame = np.eye(4) if to_frame is None else to_frame
    framed = body.transformed(to_frame)
    height = float(np.ptp(framed.vertices[:, 1]))
    stance = stance_problem(framed)
    if not plausible_height(height) or stance is not None:
        problem = f"is {stance.how}: {stance.figure}" if stance else f"is {height:.4g} units tall along y"
        raise InputError(f"{problem} in the frame of the cameras of {cameras} (metres, y up), not a standing "
                         "person: give the body those cameras were found for", path)  # fmt: skip
    return to_frame, None


def default_cameras(
    count: int,
    width: int,
    height: int,
    body_height: float,
    fill: float = 0.9,
    yaws: list[float] | None = None,
) -> list[Camera]:
    """datagen's default framing: orthographic, the body filling `fill`, at `yaws` (default: spread evenly
    over 360 degrees)."""
    half = framing_half_height(body_height, fill)
    yaws = [360.0 * i / count for i in range(count)] if yaws is None else list(yaws)
    if len(yaws) != count:
        raise InputError(f"got {len(yaws)} initial yaws for {count} images")
    return [Camera(width, height, yaw_deg=float(y), half_height=half) for y in yaws]


def read_image(path: str | Path, mask: bool) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{'mask' if mask else 'image'} not found", path)
    try:
        with Image.open(path) as im:
            if mask:
                return np.asarray(im.convert("L"), dtype=np.float32) / 255.0
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    except (UnidentifiedImageError, OSError) as e:
        raise InputError(f"cannot be read as an image ({e})", path) from None


class ReconstructedFiles(NamedTuple):
    mesh: Path
    vertices: int
    faces: int
    cameras: Path | None  # what self-calibration wrote (None: cameras given, or self-calibration off)
    body_frame: FrameChoice | None  # the units and up axis the body file was taken to have (None: --cameras')


def reconstruct_files(
    ckpt: str | Path,
    images: list[Path],
    masks: list[Path],
    body: str | Path,
    out: str | Path,
    cameras: str | Path | None = None,
    resolution: int | None = None,
    initial_yaws: list[float] | None = None,
    self_calibrate: bool = True,
    calibration: SelfCalibSettings | None = None,
    keypoints: list[Path] | None = None,
    body_params: Path | None = None,
    body_model: str | None = None,
    smplx_model: Path | None = None,
    units: str | None = None,
    up: str | None = None,
) -> ReconstructedFiles:
    """The `sesdf reconstruct` command: the mesh path, its vertex and face counts, the cameras file that
    self-calibration wrote and the body file's units and up axis (`ReconstructedFiles`).

    Without `cameras`, the views are uncalibrated (SeSDF Sec. 3.3): each starts at datagen's framing at its
    `initial_yaws` guess (default: spread evenly) and `datagen.api.selfcalibrate` recovers its camera from its
    mask and the body fit; the cameras go to OUT's name + `.cameras.json`, in the renderer's records.
    `keypoints`: one OpenPose BODY_25 JSON file per image, which pin the cameras where loose clothes leave the
    masks ambiguous; their points come from the body mesh (SMPL-X / SMPL topology: nose, eyes, ears, toes, heels)
    and from `body_params` (the same fit's `body_model` parameters, SMPL-X / SMPL evaluated with `smplx_model`:
    the skeleton joints).

    The body may come in any units and up axis (`units` / `up`, else guessed as a scan's) and anywhere: without
    `cameras` it is moved into the model's frame (metres, y up, centred; `body_mesh_frame`), the cameras are found
    there and their file records that move (`source_to_frame`), and the mesh is written back in the body's own
    frame. With `cameras`, the body is taken into the frame the cameras file records (none: the body's own, which
    must then be metres, y up)."""
    from datagen.api import (
        BodyFit,
        SelfCalibSettings,
        apply_transform,
        invert_similarity,
        joints_from_params,
        keypoint_calibration,
        read_mesh_geometry,
        read_openpose,
        rotate_normals,
        selfcalibrate,
        write_cameras,
    )

    if len(images) != len(masks) or not images:
        raise InputError(f"give one --masks per --images (got {len(images)} images, {len(masks)} masks)")
    if keypoints and (cameras is not None or not self_calibrate):
        raise InputError("--keypoints calibrate the cameras: they need self-calibration (no --cameras, no "
                         "--no-self-calibrate)")  # fmt: skip
    if keypoints and len(keypoints) != len(images):
        raise InputError(f"give one --keypoints per --images (got {len(images)} images, {len(keypoints)} files)")
    if body_params is not None and not keypoints:
        raise InputError("--body-params gives the joints that --keypoints name: without --keypoints it is unused",
                         body_params)  # fmt: skip
    model, cfg = load_model(ckpt)
    rcfg = cfg.reconstruct if resolution is None else replace(cfg.reconstruct, resolution=resolution)
    body_v, body_f = read_mesh_geometry(body, "body mesh")
    body_fit = BodyFit(body_v, body_f, np.zeros((0, 3)), "mesh")
    if body_params is not None:
        body_fit = joints_from_params(body_fit, body_params, body_model, smplx_model)
    to_frame, frame = body_to_model_frame(body, body_fit, cameras, units, up)
    body_fit = body_fit.transformed(to_frame)
    body_v = body_fit.vertices
    rgbs = [read_image(p, mask=False) for p in images]
    alphas = [read_image(p, mask=True) for p in masks]
    for rgb, alpha, p in zip(rgbs, alphas, masks, strict=True):
        if rgb.shape[:2] != alpha.shape:
            raise InputError(f"mask size {alpha.shape[::-1]} differs from its image's {rgb.shape[1::-1]}", p)
    h, w = rgbs[0].shape[:2]
    written = None
    if cameras is not None:
        cams = read_cameras(cameras, len(rgbs))
    else:
        height = float(body_v[:, 1].max() - body_v[:, 1].min())
        cams = framed_to_masks(default_cameras(len(rgbs), w, h, height, yaws=initial_yaws), alphas, body_v)
        if self_calibrate:
            settings, kps = calibration or SelfCalibSettings(), None
            if keypoints:
                detected = [read_openpose(k, (w, h)) for k in keypoints]
                body_fit, settings, kps = keypoint_calibration(body_fit, detected, settings, body_params or body)
                cams = framed_to_keypoints(cams, body_fit.joints, kps)
            found = selfcalibrate(alphas, cams, body_fit, settings, names=[str(m) for m in masks], keypoints=kps)
            cams = found.cameras
            written = Path(out).with_name(Path(out).stem + ".cameras.json")
            write_cameras(written, found, source_to_frame=to_frame)
    views = prepare_views(
        [(r, m, c) for r, m, c in zip(rgbs, alphas, cams, strict=True)], cfg.model.image_size
    )
    grid = reconstruct_grid(body_v, rcfg)
    feats = BodyGridFeatures(body_v, body_f, grid, rcfg.chunk)
    v, f, normals = reconstruct(model, views, feats, rcfg)
    if len(f) == 0:
        raise InputError(
            "the model found no surface (occupancy never crosses the threshold) for these inputs", ckpt
        )
    back = invert_similarity(to_frame)  # the mesh overlays the body file it was given
    normals = None if normals is None else rotate_normals(back, normals)
    return ReconstructedFiles(save_mesh(out, apply_transform(back, v), f, normals), len(v), len(f), written, frame)


def gradient_normals(field: Callable[[np.ndarray], np.ndarray], points: np.ndarray, eps: float) -> np.ndarray:
    """Unit outward normals at `points` from central differences of an inside-high field (occupancy, or a
    negated SDF): the field's own normals rather than the facets marching cubes cut from it."""
    offsets = np.eye(3) * eps
    grad = np.stack([field(points + o) - field(points - o) for o in offsets], axis=1)
    n = -grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-12)
    return n
