"""How far a subject's scan stands off its body fit: the figure that tells a loose split from a tight one.

`python -m datagen.synth.looseness DATASET [DATASET ...]` prints, per subject, the fraction of scan vertices
more than 5 cm from the body fit's surface and the 95th-percentile scan-to-body distance, and their means.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import igl
import numpy as np

from datagen.subjects.load import discover, load_subject

FAR_M = 0.05


@dataclass(frozen=True)
class Looseness:
    far_fraction: float  # share of scan vertices more than FAR_M from the body
    p95_m: float  # 95th-percentile scan-vertex-to-body distance, metres


def scan_to_body_distance(scan_vertices: np.ndarray, body_vertices: np.ndarray, body_faces: np.ndarray) -> np.ndarray:
    """Exact distance (m) from each scan vertex to the body fit's surface (libigl point-to-mesh, as fit_agreement)."""
    squared, _, _ = igl.point_mesh_squared_distance(
        np.ascontiguousarray(scan_vertices, dtype=np.float64),
        np.ascontiguousarray(body_vertices, dtype=np.float64),
        np.ascontiguousarray(body_faces, dtype=np.int64),
    )
    return np.sqrt(squared)


def looseness(folder: Path) -> Looseness:
    """The subject's looseness, read through the shared loader (synthetic subjects are in metres, y up)."""
    subject = load_subject(folder)
    d = scan_to_body_distance(subject.scan.vertices, subject.body.vertices, subject.body.faces)
    return Looseness(float(np.mean(d > FAR_M)), float(np.percentile(d, 95)))


def main(datasets: list[str]) -> None:
    for dataset in datasets:
        rows = [(ref.id, looseness(ref.path)) for ref in discover(dataset)]
        for sid, row in rows:
            print(f"{dataset} {sid}: far>{FAR_M * 100:.0f}cm {row.far_fraction:.3f}  p95 {row.p95_m * 100:.1f} cm")
        far = np.mean([r.far_fraction for _, r in rows])
        p95 = np.mean([r.p95_m for _, r in rows])
        print(f"{dataset} mean of {len(rows)}: far>{FAR_M * 100:.0f}cm {far:.3f}  p95 {p95 * 100:.1f} cm")


if __name__ == "__main__":
    main(sys.argv[1:])
