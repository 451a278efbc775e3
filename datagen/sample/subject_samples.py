"""All sample sets of one subject: G_s and G_o with labels and body features (and colour at G_s where the scan
has appearance), as shard-ready arrays.

Every query runs once per subject over the points of all sample sets together, because building the
winding-number tree of a ~300k-face scan costs more than the queries themselves. With `[perturb]` on, each
perturbed copy of the body fit gets its own body features at the same points (the exact ones are unchanged).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from datagen.sample.body_features import BODY_NORMAL_METHOD, BODY_SDF_METHOD, body_features
from datagen.sample.colour import SURFACE_COLOR_METHOD, surface_colors
from datagen.sample.labels import LABEL_METHOD, inside_labels
from datagen.sample.perturb import perturb_fit
from datagen.sample.perturb_settings import PerturbSettings
from datagen.sample.seeding import perturb_rng, sample_rng
from datagen.sample.settings import SampleSettings
from datagen.sample.surface import SurfaceSampler, vertex_normals
from datagen.subjects.record import Subject

# Keys of one sample set as stored in shards (the trainer's contract) plus the closest body points.
SAMPLE_KEYS = (
    "surface_points",
    "surface_normals",
    "surface_body_sdf",
    "surface_body_normals",
    "surface_body_closest_points",
    "occupancy_points",
    "occupancy_labels",
    "occupancy_body_sdf",
    "occupancy_body_normals",
    "occupancy_body_closest_points",
)
# Stored beside SAMPLE_KEYS only where the scan has appearance (texture or vertex colours): uint8 sRGB at G_s.
SURFACE_COLORS_KEY = "surface_colors"
# The keys that depend on the body fit: what a perturbed copy replaces.
BODY_FEATURE_KEYS = tuple(key for key in SAMPLE_KEYS if "_body_" in key)


@dataclass(frozen=True)
class PerturbedSamples:
    """One perturbed copy of the body fit and its body features at every sample set's points."""

    vertices: np.ndarray  # (Nb, 3) float64, the exact body's faces
    values: dict  # what datagen.sample.perturb.perturb_fit drew (JSON-able)
    sets: list[dict[str, np.ndarray]]  # per sample set: BODY_FEATURE_KEYS only, float32


@dataclass(frozen=True)
class SubjectSamples:
    sets: list[dict[str, np.ndarray]]  # one dict per sample set, float32 / uint8 arrays
    info: dict  # methods, sigma and box in metres, body height: saved in the shard's metadata
    perturbed: list[PerturbedSamples] = field(default_factory=list)  # empty unless [perturb] is enabled
    # Settings, drawn values and seeding of the perturbed copies: the shard's metadata (empty without copies).
    perturbed_info: dict = field(default_factory=dict)


def body_height(subject: Subject) -> float:
    """The body fit's extent along y (canonical frame: y up, metres)."""
    ys = np.asarray(subject.body.vertices)[:, 1]
    return float(ys.max() - ys.min())


def occupancy_box(scan_vertices: np.ndarray, padding: float) -> tuple[np.ndarray, np.ndarray]:
    return scan_vertices.min(axis=0) - padding, scan_vertices.max(axis=0) + padding


def sample_subject(
    subject: Subject, settings: SampleSettings, seed: int, perturb: PerturbSettings | None = None
) -> SubjectSamples:
    """`settings.sample_sets` independent sets, set k drawn from default_rng([seed, subject hash, k]); with
    `perturb.enabled`, body features for each perturbed copy c (default_rng([seed, subject hash, 1000 + c]))."""
    scan_v = np.asarray(subject.scan.vertices, dtype=np.float64)
    scan_f = np.asarray(subject.scan.faces, dtype=np.int64)
    height = body_height(subject)
    sigma = settings.sigma_rel * height
    lo, hi = occupancy_box(scan_v, settings.bbox_padding_rel * height)
    normals_at_vertices, normal_source = vertex_normals(scan_v, scan_f, subject.scan.vertex_normals)
    sampler = SurfaceSampler(scan_v, scan_f, normals_at_vertices)
    n_uniform = int(round(settings.occupancy_points * settings.uniform_fraction))
    n_near = settings.occupancy_points - n_uniform

    surface, occupancy = [], []
    for k in range(settings.sample_sets):
        rng = sample_rng(seed, subject.id, k)
        g_s = sampler.sample(settings.surface_points, rng)
        near = sampler.sample(n_near, rng)
        offsets = rng.normal(0.0, sigma, n_near)
        uniform = rng.uniform(lo, hi, size=(n_uniform, 3))
        g_o = np.concatenate([near.points + offsets[:, None] * near.normals, uniform])
        surface.append(g_s)
        occupancy.append(g_o[rng.permutation(len(g_o))])  # mixed, so any prefix is a fair subset

    all_occ = np.concatenate(occupancy)
    labels = inside_labels(scan_v, scan_f, all_occ)
    queries = np.concatenate([np.concatenate([g.points for g in surface]), all_occ])
    exact = _split_features(subject.body.vertices, subject.body.faces, queries, settings)

    sets = []
    n_o = settings.occupancy_points
    for k in range(settings.sample_sets):
        arrays = {
            "surface_points": surface[k].points.astype(np.float32),
            "surface_normals": surface[k].normals.astype(np.float32),
            "occupancy_points": occupancy[k].astype(np.float32),
            "occupancy_labels": labels[k * n_o : (k + 1) * n_o].astype(np.uint8),
            **exact[k],
        }
        ordered = {key: arrays[key] for key in SAMPLE_KEYS}
        colors = surface_colors(subject.scan, surface[k].face_index, surface[k].barycentric)
        if colors is not None:
            ordered[SURFACE_COLORS_KEY] = colors
        sets.append(ordered)
    info = {
        "frame": "canonical (y up, metres, faces +z)",
        "body_height_m": height,
        "sigma_m": sigma,
        "occupancy_box_m": [lo.tolist(), hi.tolist()],
        "occupancy_near_surface": n_near,
        "occupancy_uniform": n_uniform,
        "surface_normals": normal_source,
        "occupancy_labels": LABEL_METHOD,
        "body_sdf": BODY_SDF_METHOD,
        "body_normals": BODY_NORMAL_METHOD,
        **({SURFACE_COLORS_KEY: SURFACE_COLOR_METHOD} if SURFACE_COLORS_KEY in sets[0] else {}),
        "rng": "numpy default_rng([recipe seed, datagen.core.seeding.subject_seed(id), sample set k])",
    }
    if perturb is None or not perturb.enabled:
        return SubjectSamples(sets=sets, info=info)
    perturbed = perturbed_samples(subject, perturb, seed, queries, settings)
    return SubjectSamples(
        sets=sets, info=info, perturbed=perturbed, perturbed_info=_perturbed_info(perturb, perturbed)
    )


def perturbed_samples(
    subject: Subject, perturb: PerturbSettings, seed: int, queries: np.ndarray, settings: SampleSettings
) -> list[PerturbedSamples]:
    """Each perturbed copy of the body fit with its body features at the sample sets' `queries`."""
    out = []
    for c in range(perturb.copies):
        fit = perturb_fit(subject.body, perturb, perturb_rng(seed, subject.id, c))
        features = _split_features(fit.body.vertices, fit.body.faces, queries, settings)
        out.append(PerturbedSamples(np.asarray(fit.body.vertices, dtype=np.float64), fit.values, features))
    return out


def _split_features(
    vertices: np.ndarray, faces: np.ndarray, queries: np.ndarray, settings: SampleSettings
) -> list[dict[str, np.ndarray]]:
    """Body features of one fit at all sets' points (G_s of every set, then G_o of every set), split per set."""
    feats = body_features(vertices, faces, queries)
    n_s, n_o, n_sets = settings.surface_points, settings.occupancy_points, settings.sample_sets
    out = []
    for k in range(n_sets):
        rows = {
            "surface": slice(k * n_s, (k + 1) * n_s),
            "occupancy": slice(n_sets * n_s + k * n_o, n_sets * n_s + (k + 1) * n_o),
        }
        arrays = {}
        for part, r in rows.items():
            arrays[f"{part}_body_sdf"] = feats.sdf[r].astype(np.float32)
            arrays[f"{part}_body_normals"] = feats.normals[r].astype(np.float32)
            arrays[f"{part}_body_closest_points"] = feats.closest_points[r].astype(np.float32)
        out.append(arrays)
    return out


def _perturbed_info(perturb: PerturbSettings, perturbed: list[PerturbedSamples]) -> dict:
    return {
        "count": len(perturbed),
        "settings": dataclasses.asdict(perturb),
        "copies": [p.values for p in perturbed],
        "rng": "numpy default_rng([recipe seed, datagen.core.seeding.subject_seed(id), 1000 + copy c])",
        "body_features": "as the exact fit's, at the same points (computed before the vertices are stored as float32)",
    }
