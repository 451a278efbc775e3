"""`datagen synth`: N synthetic clothed subjects with exact ANNY fits, written in the generic layout.

Subject i draws everything from np.random.default_rng([seed, i, stage]), so it is the same whatever the
count, the order or the process that makes it; `synthesize_dataset` skips subjects already complete on disk (a
folder is only renamed into place once it is whole) after checking they came from the same seed.
"""

from __future__ import annotations

import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from datagen.core.errors import ConfigError, InputError
from datagen.subjects.write import BodyFiles, ScanFiles, is_complete, write_subject
from datagen.synth import garments, mesh_ops, outfits, textures, tubes, uv
from datagen.synth.bodies import PART, PARTS, Body, joint, random_body
from datagen.synth.defects import (
    KNOWN_DEFECTS,
    REALISTIC_DEFECTS,
    ScanGeometry,
    apply_defects,
    check_defects,
    faces_covered,
    faces_inside,
)
from datagen.synth.file_traits import FileFrame, file_frame
from datagen.synth.poses import limbs_pressed
from datagen.synth.surface import Surface, body_surface

GENERATOR = "datagen.synth v2"  # v2: solid skirts, the legs under them cut away (docs/synth.md)
STAGES = ("body", "garments", "textures", "defects", "self_intersecting")  # append only: indices seed the rngs


@dataclass(frozen=True)
class SynthOptions:
    defects: tuple[str, ...] = ()  # any of defects.KNOWN_DEFECTS (see there for what each writes)
    texture_size: int = 1024
    edge_length: float = 0.011  # longest body edge (m) before garments are displaced; smaller = denser scan
    overwrite: bool = False  # replace complete subjects already in the folder
    style: str = "default"  # which outfits: any of outfits.OUTFIT_STYLES ("loose": only cloth far from the body)

    def __post_init__(self) -> None:
        check_defects(self.defects)
        if not 64 <= self.texture_size <= 8192:
            raise ConfigError(f"texture_size {self.texture_size} is outside 64..8192")
        if not 0.004 <= self.edge_length <= 0.05:
            raise ConfigError(f"edge_length {self.edge_length} m is outside 0.004..0.05")
        if self.style not in outfits.OUTFIT_STYLES:
            raise ConfigError(f"unknown outfit style {self.style!r}; known: {', '.join(outfits.OUTFIT_STYLES)}")

    def recipe(self) -> dict[str, str | int | float]:
        """What, besides seed and index, decides a subject's bytes (recorded in [extra], checked on resume)."""
        recipe: dict[str, str | int | float] = {
            "generator": GENERATOR,
            "defects": ",".join(d for d in KNOWN_DEFECTS if d in self.defects) or "none",
            "texture_size": self.texture_size,
            "edge_length": self.edge_length,
        }
        if self.style != "default":  # recorded only when set, so default subjects keep their bytes
            recipe["style"] = self.style
        return recipe


@dataclass(frozen=True)
class SynthSubject:
    id: str
    scan: ScanFiles
    body: BodyFiles
    extra: dict[str, str | int | float] = field(default_factory=dict)
    frame: FileFrame = FileFrame()  # the files' units and up axis, and what subject.toml declares


def subject_id(index: int) -> str:
    return f"synth_{index:04d}"


def stage_rng(seed: int, index: int, stage: str) -> np.random.Generator:
    """One generator per (subject, stage): turning defects on or off never changes the body or the texture."""
    return np.random.default_rng([seed, index, STAGES.index(stage)])


def synthesize_subject(index: int, seed: int, options: SynthOptions) -> SynthSubject:
    forced_pose = None
    if "self_intersecting" in options.defects:  # same phenotype as without: random_body draws it first
        forced_pose = limbs_pressed(stage_rng(seed, index, "self_intersecting"))
    body = random_body(stage_rng(seed, index, "body"), forced_pose)
    surface = body_surface(body, options.edge_length)
    lm = garments.landmarks(body, surface)
    rng = stage_rng(seed, index, "garments")
    outfit = outfits.OUTFIT_STYLES[options.style](rng, body, lm)
    dressed = garments.dress(surface, body, lm, outfit, rng)
    pieces = []
    if outfit.skirt is not None:
        pieces.append(("skirt", tubes.skirt_piece(outfit.skirt, body, surface, dressed.under_outer, rng)))
    if outfit.hair is not None and outfit.hair.tail_length > 0:
        pieces.append(("hair_tail", tubes.hair_piece(outfit.hair, body, surface, lm, dressed.vertices, rng)))
    scan, head = _assemble(body, surface, lm, dressed, pieces)
    report: dict = {}
    if options.defects:
        spots = _hard_to_scan_spots(surface, dressed.vertices)
        scan, report = apply_defects(scan, options.defects, stage_rng(seed, index, "defects"), spots)
    if "self_intersecting" in options.defects:
        inside = faces_inside(body.vertices, body.faces)
        report["body_faces_inside"] = int(inside.sum())
        # ANNY's mouth and eyes lie inside its head even at rest: what the pose adds is the intersection.
        report["body_faces_intersecting"] = int((inside & ~faces_inside(body.rest_vertices, body.faces)).sum())
    scan = _drop_empty_charts(scan)
    atlas = uv.pack(scan.corner_uv, scan.face_chart, list(scan.charts), options.texture_size)
    rng = stage_rng(seed, index, "textures")
    fabrics = _fabrics(rng, outfit)
    face = _face(rng, body, head, fabrics)
    texture, regions = textures.paint(atlas, fabrics, face, rng)
    scan_files, body_files, file_report = _files(scan, atlas.corner_uv, texture, regions, body, options.defects)
    report.update(file_report)
    sid = subject_id(index)
    extra = {
        **options.recipe(),
        "seed": seed,
        "index": index,
        "pose": body.pose_name,
        "outfit": outfit.describe(),
        "stature_m": round(body.stature, 4),
        **{f"phenotype_{k}": round(float(v), 6) for k, v in zip(
            ("gender", "age", "muscle", "weight", "height", "proportions"), body.params["shape"], strict=True)},
        "regions": ",".join(f"{i}:{name}" for i, name in enumerate(garments.REGIONS)),
        **{f"defect_{k}": v for k, v in report.items()},
    }  # fmt: skip
    return SynthSubject(sid, scan_files, body_files, extra, file_frame(options.defects))


def _files(
    scan: ScanGeometry,
    corner_uv: np.ndarray,
    texture: np.ndarray,
    regions: np.ndarray,
    body: Body,
    defects: tuple[str, ...],
) -> tuple[ScanFiles, BodyFiles, dict]:
    """What goes into the files: seams split or not, normals or not, in the frame the defects ask for."""
    # ANNY's teeth and tongue leave vertices on no face (body_surface drops their faces): exporters write none.
    used, faces = mesh_ops.keep_faces(scan.vertices, scan.faces, np.ones(len(scan.faces), dtype=bool))
    scan = replace(scan, vertices=scan.vertices[used], faces=faces)
    uvs, face_uv, uv_vertex = _dedupe_uv(scan.faces, corner_uv)
    report: dict = {}
    vertices, faces = scan.vertices, scan.faces
    # Position-welded normals (before any split), so seam duplicates get the same one.
    normals = mesh_ops.vertex_normals(scan.vertices, scan.faces) if "normals" in defects else None
    if "seams" in defects:  # one vertex per (position, texture coordinate), as scanners write them
        vertices, faces = scan.vertices[uv_vertex], face_uv
        normals = None if normals is None else normals[uv_vertex]
        report["seam_split_vertices"] = len(uv_vertex) - len(scan.vertices)
    frame = file_frame(defects)
    scan_files = ScanFiles(
        frame.points(vertices), faces, uvs, face_uv, texture, regions,
        None if normals is None else frame.directions(normals),
    )  # fmt: skip
    if frame.is_canonical:
        body_files = BodyFiles("anny", body.vertices, body.faces, body.params)
    else:
        body_files = BodyFiles("mesh", frame.points(body.vertices), body.faces)
        report.update(file_units=frame.units, file_up=frame.up)
    return scan_files, body_files, report


def parse_defects(text: str) -> set[str]:
    """'all', 'none' or a comma-separated list of defect names (hyphens allowed: non-manifold)."""
    names = {t.strip().replace("-", "_") for t in text.split(",") if t.strip()}
    if names <= {"none"}:
        return set()
    if "all" in names:  # all realistic traits, plus any deliberately wrong ones named beside it
        names = (names - {"all"}) | set(REALISTIC_DEFECTS)
    check_defects(names)
    return names


def synthesize_dataset(
    out_dir: Path,
    count: int,
    seed: int,
    options: SynthOptions | None = None,
    on_subject: Callable[[Path, float, bool], None] | None = None,
) -> list[Path]:
    """Write subjects synth_0000 .. synth_{count-1} under out_dir; returns their folders.

    on_subject(folder, seconds, reused) is called after each subject (reused: it was already complete).
    """
    options = options or SynthOptions()
    if count < 1:
        raise ConfigError(f"count must be at least 1 (got {count})")
    if seed < 0:
        raise ConfigError(f"seed must be non-negative (got {seed})")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("output path exists and is not a folder", out_dir)
    paths = []
    for index in range(count):
        folder = out_dir / subject_id(index)
        if is_complete(folder) and not options.overwrite:
            _check_same_recipe(folder, seed, index, options)
            paths.append(folder)
            if on_subject is not None:
                on_subject(folder, 0.0, True)
            continue
        start = time.perf_counter()
        subject = synthesize_subject(index, seed, options)
        replace_existing = options.overwrite or folder.exists()  # no subject.toml: a crashed write
        paths.append(
            write_subject(out_dir, subject.id, subject.scan, subject.body, subject.extra, replace_existing,
                          units=subject.frame.declared_units, up=subject.frame.declared_up)
        )
        if on_subject is not None:
            on_subject(folder, time.perf_counter() - start, False)
    return paths


def _check_same_recipe(folder: Path, seed: int, index: int, options: SynthOptions) -> None:
    """A complete subject already there is reused only if the same seed and options made it."""
    path = folder / "subject.toml"
    try:
        extra = tomllib.loads(path.read_text()).get("extra", {})
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise InputError(f"existing subject is unreadable ({e}); remove it or pass --overwrite", path) from e
    wanted = {"seed": seed, "index": index, "style": "default", **options.recipe()}
    extra = {"style": "default", **extra}  # default subjects record no style (their bytes predate styles)
    for key, value in wanted.items():
        if extra.get(key) != value:
            raise InputError(
                f"existing subject was made with {key}={extra.get(key)!r}, not {value!r}; "
                "use another --out folder or pass --overwrite",
                path,
            )


# ---- assembly ------------------------------------------------------------------------------------------------


def _assemble(
    body: Body, surface: Surface, lm: garments.Landmarks, dressed: garments.Dressed, pieces: list
) -> tuple[ScanGeometry, uv.Cylinder]:
    """One mesh: the dressed body shell plus the separate surfaces, a chart per face; and the face's cylinder."""
    faces = surface.faces
    # A face belongs to its outermost corner's layer, so a hem's step faces are cloth, not skin.
    outer_corner = np.argmax(dressed.offset[faces], axis=1)
    face_region = dressed.region[faces[np.arange(len(faces)), outer_corner]]
    keys = face_region * len(PARTS) + surface.face_part
    unique_keys, face_chart = np.unique(keys, return_inverse=True)
    charts = [(int(k // len(PARTS)), PARTS[int(k % len(PARTS))]) for k in unique_keys]
    corner_uv, cylinders = uv.body_corner_uv(body, lm, surface.rest, faces, surface.face_part, face_chart)
    scan = ScanGeometry(dressed.vertices, faces, corner_uv, face_chart, tuple(charts))
    for name, piece in pieces:
        first = len(scan.charts)
        n_local = int(piece.face_chart.max()) + 1
        region = garments.REGION[piece.region]
        keep = np.ones(len(piece.faces), dtype=bool)
        if piece.cuts_covered:  # a scanner sees neither the legs inside a skirt nor its waist cap inside the torso
            keep = ~faces_covered(piece.vertices, piece.faces, (scan.vertices, scan.faces))
            scan = scan.without_faces(faces_covered(scan.vertices, scan.faces, (piece.vertices, piece.faces)))
        scan = replace(scan, charts=scan.charts + tuple((region, f"{name}_{k}") for k in range(n_local)))
        scan = scan.with_faces(piece.vertices, piece.faces[keep], piece.corner_uv[keep], piece.face_chart[keep] + first)
    return scan, cylinders[charts.index((garments.REGION["skin"], "head"))]


def _drop_empty_charts(scan: ScanGeometry) -> ScanGeometry:
    used, face_chart = np.unique(scan.face_chart, return_inverse=True)
    return replace(scan, face_chart=face_chart, charts=tuple(scan.charts[i] for i in used))


def _dedupe_uv(faces: np.ndarray, corner_uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """OBJ texture coordinates: one per distinct (vertex, uv) pair, their rows per face corner, and the vertex
    of each (seams keep shared geometry unless the `seams` defect splits it)."""
    flat = corner_uv.reshape(-1, 2)
    q = np.rint(flat * (1 << 20)).astype(np.int64)  # 1e-6 of the atlas: far below a texel
    key = (faces.reshape(-1).astype(np.int64) << 42) | (q[:, 0] << 21) | q[:, 1]
    _, first, index = np.unique(key, return_index=True, return_inverse=True)
    return flat[first], index.reshape(-1, 3), faces.reshape(-1)[first]


def _hard_to_scan_spots(surface: Surface, vertices: np.ndarray) -> np.ndarray:
    """Where scanners lose the surface: soles, armpits, the crotch, the crown."""
    spots = []
    for s in "LR":
        foot = surface.part == PART[f"foot_{s}"]
        spots.append(vertices[foot][np.argmin(vertices[foot, 1])])
        arm = surface.part == PART[f"upper_arm_{s}"]
        inner = np.argmin(np.abs(surface.rest[arm, 0]) + surface.rest[arm, 1])  # towards the torso, low
        spots.append(vertices[arm][inner])
    pelvis = surface.part == PART["pelvis"]
    spots.append(vertices[pelvis][np.argmin(vertices[pelvis, 1])])
    head = surface.part == PART["head"]
    spots.append(vertices[head][np.argmax(vertices[head, 1])])
    return np.array(spots)


def _fabrics(rng: np.random.Generator, outfit: garments.Outfit) -> dict[int, textures.Fabric]:
    out = {
        garments.REGION["skin"]: textures.skin_fabric(rng),
        garments.REGION["hair"]: textures.hair_fabric(rng),
    }
    for name in ("top", "bottom", "outer", "dress", "skirt", "shoes"):
        out[garments.REGION[name]] = textures.random_fabric(rng, name)
    return out


def _face(
    rng: np.random.Generator, body: Body, head: uv.Cylinder, fabrics: dict[int, textures.Fabric]
) -> textures.Face:
    """Lips and brows placed from ANNY's facial joints, in the head chart's metric coordinates."""
    lip_l, lip_r = joint(body, "oris03.L", rest=True), joint(body, "oris03.R", rest=True)
    mu, mv = head.project(0.5 * (lip_l + lip_r))
    half = 0.5 * float(np.linalg.norm(lip_l - lip_r)) + 0.006
    brows = []
    for s in "LR":
        bu, bv = head.project(joint(body, f"oculi01.{s}", rest=True) + np.array([0.0, 0.004, 0.0]))
        brows.append((float(bu), float(bv), 0.017, 0.0035))
    lips = (float(mu), float(mv), half, 0.0075)
    return textures.random_face(
        rng, fabrics[garments.REGION["skin"]], fabrics[garments.REGION["hair"]], lips, tuple(brows)
    )
