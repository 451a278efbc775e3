"""Scan defects, as real scanners leave them: holes, small floating fragments, non-manifold edges.

Each takes and returns a ScanGeometry (faces carry their chart and metric corner UVs along, so a defect never
breaks the texture) and reports what it did, for subject.toml [extra]. The other traits of real data (seams,
normals, self-intersecting fits, units, up axis) are applied where the files are made: see `KNOWN_DEFECTS`
and datagen/synth/file_traits.py.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import igl
import numpy as np

from datagen.core.errors import ConfigError
from datagen.synth import mesh_ops

DEFECTS = ("holes", "fragments", "non_manifold")  # the scan-geometry defects, applied here
# Every trait `datagen synth --defects` knows, in the order they are recorded (the first three keep their old
# order so existing subjects' recipes read the same):
# seams             vertices split where texture coordinates differ (one `v` per `vt`), as scanners export
# normals           `vn` lines (area-weighted, position-welded: equal across seam duplicates), faces `f v/vt/vn`
# self_intersecting a pose whose limbs pass into the torso and each other (the ANNY fit intersects itself)
# units_cm/units_mm scan and body written in cm / mm, declared in subject.toml (the body as a mesh: see below)
# units_undeclared  no `units` in subject.toml: the loader must guess them
# wrong_units       scan and body in mm, declared `units = "m"` (deliberately wrong: must be refused)
# wrong_up          scan and body written z up, declared `up = "y"` (deliberately wrong: must be refused)
KNOWN_DEFECTS = DEFECTS + (
    "seams", "normals", "self_intersecting", "units_cm", "units_mm", "units_undeclared", "wrong_units", "wrong_up",
)  # fmt: skip
# `--defects all`: every realistic trait whose subject still loads and bakes (not the wrong declarations).
REALISTIC_DEFECTS = DEFECTS + ("seams", "normals", "self_intersecting", "units_cm")
_EXCLUSIVE = (
    ("units_cm", "units_mm", "wrong_units"),  # each chooses the file's units
    ("units_undeclared", "wrong_units"),  # one declares none, the other a wrong one
)


def check_defects(names: tuple[str, ...] | set[str]) -> None:
    """ConfigError for unknown names or traits that cannot be combined."""
    unknown = sorted(set(names) - set(KNOWN_DEFECTS))
    if unknown:
        known = ", ".join(KNOWN_DEFECTS)
        raise ConfigError(f"unknown scan defect(s) {', '.join(unknown)} (known: {known}, all, none)")
    for group in _EXCLUSIVE:
        chosen = [n for n in group if n in names]
        if len(chosen) > 1:
            raise ConfigError(f"scan defects {' and '.join(chosen)} cannot be combined (pick one)")


@dataclass(frozen=True)
class ScanGeometry:
    vertices: np.ndarray  # (V, 3)
    faces: np.ndarray  # (F, 3)
    corner_uv: np.ndarray  # (F, 3, 2) metric chart coordinates
    face_chart: np.ndarray  # (F,) index into charts
    charts: tuple[tuple[int, str], ...]  # (region id, part or surface name) per chart

    def without_faces(self, drop: np.ndarray) -> ScanGeometry:
        keep = ~drop
        used, faces = mesh_ops.keep_faces(self.vertices, self.faces, keep)
        return replace(
            self,
            vertices=self.vertices[used],
            faces=faces,
            corner_uv=self.corner_uv[keep],
            face_chart=self.face_chart[keep],
        )

    def with_faces(
        self, vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray, face_chart: np.ndarray
    ) -> ScanGeometry:
        """Append new vertices and faces (face indices relative to the new vertices)."""
        n = len(self.vertices)
        return replace(
            self,
            vertices=np.concatenate([self.vertices, vertices]),
            faces=np.concatenate([self.faces, faces + n]),
            corner_uv=np.concatenate([self.corner_uv, corner_uv]),
            face_chart=np.concatenate([self.face_chart, face_chart]),
        )


def _centroids(scan: ScanGeometry) -> np.ndarray:
    return scan.vertices[scan.faces].mean(axis=1)


def _area_weighted_faces(scan: ScanGeometry, rng: np.random.Generator, count: int) -> np.ndarray:
    area = np.linalg.norm(mesh_ops.face_normals(scan.vertices, scan.faces, unit=False), axis=1)
    return rng.choice(len(scan.faces), size=count, p=area / area.sum())


def add_holes(
    scan: ScanGeometry, rng: np.random.Generator, hard_spots: np.ndarray
) -> tuple[ScanGeometry, dict]:
    """Delete round patches of faces (radius 1.5-5 cm): half where scanners miss (soles, armpits, crotch,
    crown: `hard_spots`), half anywhere."""
    count = int(rng.integers(2, 7))
    centroids = _centroids(scan)
    spots = hard_spots[rng.choice(len(hard_spots), size=count // 2 + count % 2, replace=False)]
    anywhere = centroids[_area_weighted_faces(scan, rng, count // 2)]
    centres = np.concatenate([spots, anywhere])
    radii = rng.uniform(0.015, 0.05, size=len(centres))
    drop = np.zeros(len(scan.faces), dtype=bool)
    for c, r in zip(centres, radii, strict=True):
        # Snap each centre to the nearest face so that a hole always opens in the surface.
        c = centroids[np.argmin(np.linalg.norm(centroids - c, axis=1))]
        drop |= np.linalg.norm(centroids - c, axis=1) < r
    return scan.without_faces(drop), {"holes": len(centres), "hole_faces_removed": int(drop.sum())}


def add_fragments(scan: ScanGeometry, rng: np.random.Generator) -> tuple[ScanGeometry, dict]:
    """Copies of small surface patches (0.5-2 cm), floating 1-5 cm off the surface: scanner outliers."""
    count = int(rng.integers(3, 11))
    centroids = _centroids(scan)
    normals = mesh_ops.face_normals(scan.vertices, scan.faces)
    out, faces_added = scan, 0
    for f in _area_weighted_faces(scan, rng, count):
        patch = np.flatnonzero(np.linalg.norm(centroids - centroids[f], axis=1) < rng.uniform(0.005, 0.02))
        used, faces = mesh_ops.keep_faces(scan.vertices, scan.faces, patch)
        shift = normals[f] * rng.uniform(0.01, 0.05) + rng.normal(0.0, 0.005, size=3)
        out = out.with_faces(
            scan.vertices[used] + shift, faces, scan.corner_uv[patch], scan.face_chart[patch]
        )
        faces_added += len(patch)
    return out, {"fragments": count, "fragment_faces": faces_added}


def add_non_manifold(scan: ScanGeometry, rng: np.random.Generator) -> tuple[ScanGeometry, dict]:
    """Thin fins on existing edges: each edge then has three faces (a classic fused-scan artefact)."""
    count = int(rng.integers(3, 11))
    faces = _area_weighted_faces(scan, rng, count)
    normals = mesh_ops.face_normals(scan.vertices, scan.faces)
    new_vertices, new_faces, new_uv = [], [], []
    for k, f in enumerate(faces):
        a, b = scan.faces[f, 0], scan.faces[f, 1]
        tip = 0.5 * (scan.vertices[a] + scan.vertices[b]) + normals[f] * rng.uniform(0.004, 0.012)
        new_vertices.append(tip)
        new_faces.append((a - len(scan.vertices), b - len(scan.vertices), k))  # made relative below
        uv = scan.corner_uv[f]
        new_uv.append(np.stack([uv[0], uv[1], 0.5 * (uv[0] + uv[1])]))
    rel = np.array(new_faces, dtype=np.int64)
    # with_faces offsets every index by the old vertex count; the shared edge ends already live there.
    return (
        scan.with_faces(np.array(new_vertices), rel, np.array(new_uv), scan.face_chart[faces]),
        {"non_manifold_edges": count},
    )


def apply_defects(
    scan: ScanGeometry, names: tuple[str, ...], rng: np.random.Generator, hard_spots: np.ndarray
) -> tuple[ScanGeometry, dict]:
    """Apply the named defects in a fixed order; report what each did."""
    report: dict = {}
    for name in DEFECTS:
        if name not in names:
            continue
        if name == "holes":
            scan, info = add_holes(scan, rng, hard_spots)
        elif name == "fragments":
            scan, info = add_fragments(scan, rng)
        else:
            scan, info = add_non_manifold(scan, rng)
        report.update(info)
    return scan, report


def faces_inside(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Which faces lie inside the mesh's own volume (a self-intersecting body's limbs in its torso).

    Each centroid is moved 1 mm out along its face normal, so a face's own sheet does not count (a point
    on a closed surface has winding number 1/2); it is inside where the fast winding number exceeds 1/2.
    """
    normals = mesh_ops.face_normals(vertices, faces)
    return _winding(vertices, faces, vertices[faces].mean(axis=1) + 0.001 * normals) > 0.5


def faces_covered(vertices: np.ndarray, faces: np.ndarray, cover: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Which faces lie inside another closed surface `cover` (vertices, faces): the legs inside a skirt."""
    return _winding(*cover, vertices[faces].mean(axis=1)) > 0.5


def _winding(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    v, f = np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(faces, dtype=np.int64)
    return igl.fast_winding_number(v, f, np.ascontiguousarray(points, dtype=np.float64))
