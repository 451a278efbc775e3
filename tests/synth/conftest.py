from __future__ import annotations

import dataclasses
import functools
import os

import pytest
import trimesh

from datagen.synth.generate import SynthOptions, parse_defects, synthesize_dataset

os.environ.setdefault("HF_HUB_OFFLINE", "1")
# A small atlas and a coarser shell: the tests look at layout and geometry, not at detail.
SMALL = SynthOptions(texture_size=256, edge_length=0.02)


@pytest.fixture(scope="session")
def clean_dataset(tmp_path_factory):
    """Two subjects (seed 0), no defects."""
    out = tmp_path_factory.mktemp("synth_clean")
    synthesize_dataset(out, 2, 0, SMALL)
    return out


@pytest.fixture(scope="session")
def defect_subject(tmp_path_factory):
    """Subject 0 of seed 0 again, with every defect: the same body, garments and texture as clean_dataset's first."""
    out = tmp_path_factory.mktemp("synth_defects")
    synthesize_dataset(out, 1, 0, dataclasses.replace(SMALL, defects=("holes", "fragments", "non_manifold")))
    return out / "synth_0000"


@pytest.fixture(scope="session")
def realistic_subject(tmp_path_factory):
    """Subject 0 of seed 0 with `--defects all`: the traits of real scans that still load and bake."""
    out = tmp_path_factory.mktemp("synth_realistic")
    synthesize_dataset(out, 1, 0, dataclasses.replace(SMALL, defects=tuple(sorted(parse_defects("all")))))
    return out / "synth_0000"


@functools.lru_cache(maxsize=8)
def load_scan(obj_path):
    """trimesh's reading of a scan (UV seams split), loaded once per session: OBJ parsing is the slow part."""
    return trimesh.load(obj_path, process=False)


def scan_topology(obj_path) -> trimesh.Trimesh:
    """The scan's geometry with UV-seam splits merged back: what its surface is connected as."""
    mesh = load_scan(obj_path)
    merged = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    merged.merge_vertices()
    return merged
