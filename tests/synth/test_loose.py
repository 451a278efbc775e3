"""`datagen synth --style loose`: only cloth far from the body, loadable, deterministic, and the default unchanged."""

from __future__ import annotations

import dataclasses
import hashlib
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image
from scipy.spatial import cKDTree
from typer.testing import CliRunner

from datagen.cli import app
from datagen.core.errors import ConfigError, InputError
from datagen.run.bake import bake
from datagen.sample.labels import winding_numbers
from datagen.shards.reader import ShardDataset
from datagen.shards.verify import verify_shards
from datagen.subjects.prepare import prepare_subject
from datagen.synth import garments, outfits, tubes
from datagen.synth.bodies import random_body
from datagen.synth.generate import SynthOptions, parse_defects, stage_rng, synthesize_dataset
from datagen.synth.looseness import looseness
from datagen.synth.surface import body_surface
from tests.synth.conftest import SMALL
from tests.synth.test_generate import FILES

LOOSE = dataclasses.replace(SMALL, style="loose")
ROOT = Path(__file__).resolve().parents[2]
LOOSE_GARMENTS = {"maxi_dress", "dress", "long_skirt", "wide_trousers", "long_coat"}
# synth_0000 (seed 0, SMALL options) of the default style, pinned by what survives a change of CPU: the bytes of
# subject.toml and scan.mtl (outfit, pose, phenotypes, colours) as recorded before outfit styles existed, and the
# other files' counts and statistics (measured 2026-12-22 on an AVX2 machine). Their bytes are not pinned: numpy's
# SIMD kernels (AVX2 against AVX-512) and BLAS threading move float results in the last bits, and garment faces
# can come out in another order (NPY_DISABLE_CPU_FEATURES=X86_V3 changed scan.obj's bytes and face order, not its
# statistics).
DEFAULT_SUBJECT_0_BYTES = {
    "scan.mtl": "8d1da7ef39d52b0c67cf8bc1d5b511911a93c33cb1aac52eee0dc383eb6533d9",
    "subject.toml": "f661bc8018d5b391535e8b9633dbebdd96411fa54ade0c254248b5d813e89764",
}
DEFAULT_SUBJECT_0_PARAM_SUMS = {
    "body_pose": 3.5049945416229598, "global_rotation": 0.1735590090630265, "global_translation": 0.0,
    "hand_pose": 4.3494053886400685, "head_pose": -0.0992723501715047, "shape": 2.7507938246348624,
}  # fmt: skip
# name: (vertices, faces, vertex coordinate sums (m), sum of squared coordinates (m^2))
DEFAULT_SUBJECT_0_MESHES = {
    # The OBJ's own position rows (trimesh's loader splits them along UV seams, differently by version).
    "scan.obj": (20346, 40680, (555.573099, 1604.523638, 2793.26953), 6090.698857),
    "body.ply": (13718, 27420, (435.853231, 2263.623122, 2225.401886), 4769.392984),
}
# name: per-channel mean of the image, number of distinct values (colours / region labels)
DEFAULT_SUBJECT_0_IMAGES = {
    "texture.png": ((165.990631, 143.097977, 121.730789), 3576),
    "regions.png": ((2.456451,), 7),
}


def file_vertices_and_faces(path):
    """The positions and faces as the file stores them: an OBJ's `v` and `f` rows read directly."""
    if path.suffix != ".obj":
        mesh = trimesh.load(path, process=False, force="mesh")
        return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces)
    rows = path.read_text().splitlines()
    vertices = np.array([[float(x) for x in r.split()[1:4]] for r in rows if r.startswith("v ")])
    return vertices, [r for r in rows if r.startswith("f ")]


@pytest.fixture(scope="module")
def loose_dataset(tmp_path_factory):
    """Subjects 0 and 1 of seed 0 in the loose style: the same bodies as clean_dataset's."""
    out = tmp_path_factory.mktemp("synth_loose")
    synthesize_dataset(out, 2, 0, LOOSE)
    return out


def test_the_default_style_is_what_it_was_before_styles(clean_dataset):
    folder = clean_dataset / "synth_0000"
    # Generator v2 changed skirts only (this subject wears none): its subject.toml differs in that line alone.
    v1 = {n: (folder / n).read_bytes().replace(b'"datagen.synth v2"', b'"datagen.synth v1"') for n in DEFAULT_SUBJECT_0_BYTES}
    got = {n: hashlib.sha256(data).hexdigest() for n, data in v1.items()}
    assert got == DEFAULT_SUBJECT_0_BYTES
    params = np.load(folder / "body.npz")
    assert sorted(params.files) == sorted(DEFAULT_SUBJECT_0_PARAM_SUMS)
    for key, total in DEFAULT_SUBJECT_0_PARAM_SUMS.items():
        assert float(params[key].sum()) == pytest.approx(total, abs=1e-9), key
    for name, (n_vertices, n_faces, sums, squares) in DEFAULT_SUBJECT_0_MESHES.items():
        vertices, faces = file_vertices_and_faces(folder / name)
        assert (len(vertices), len(faces)) == (n_vertices, n_faces), name
        # 1e-4 m over ~20k vertices: last-digit rounding passes, any moved garment or body does not.
        np.testing.assert_allclose(vertices.sum(0), sums, atol=1e-4, err_msg=name)
        assert float((vertices**2).sum()) == pytest.approx(squares, abs=1e-4), name
    for name, (means, distinct) in DEFAULT_SUBJECT_0_IMAGES.items():
        pixels = np.asarray(Image.open(folder / name))
        pixels = pixels.reshape(-1, pixels.shape[-1] if pixels.ndim == 3 else 1)
        # Not to the last texel: numpy's transcendental functions differ by CPU (its AVX-512 paths), which flips
        # pattern texels at their thresholds: the texture's means move 0.37 with those paths on against off
        # (NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL"), regions 0.003. A changed palette or garment moves more.
        np.testing.assert_allclose(pixels.mean(0), means, atol=1.0, err_msg=name)
        assert abs(len(np.unique(pixels, axis=0)) - distinct) <= distinct // 100, name


def test_loose_subjects_record_their_style_and_wear_only_loose_garments(loose_dataset, clean_dataset):
    for name in ("synth_0000", "synth_0001"):
        extra = tomllib.loads((loose_dataset / name / "subject.toml").read_text())["extra"]
        default = tomllib.loads((clean_dataset / name / "subject.toml").read_text())["extra"]
        assert extra["style"] == "loose" and "style" not in default
        assert extra["pose"] == default["pose"] and extra["phenotype_height"] == default["phenotype_height"]
        garments = extra["outfit"].split(",")
        assert garments[0] == "long" and set(garments) & LOOSE_GARMENTS, garments  # long hair, a loose garment


def test_loose_subjects_pass_inspect(loose_dataset):
    result = CliRunner().invoke(app, ["inspect", str(loose_dataset)])
    assert result.exit_code == 0, result.output
    assert result.output.count(" ok ") == 2


def test_loose_cloth_stands_far_further_off_the_body(loose_dataset, clean_dataset):
    for name in ("synth_0000", "synth_0001"):
        loose, default = looseness(loose_dataset / name), looseness(clean_dataset / name)
        assert default.far_fraction < 0.02 and default.p95_m < 0.04  # measured 0.000 / 0.005, 2.6 / 2.4 cm
        assert loose.far_fraction > default.far_fraction + 0.15  # measured 0.34 / 0.25
        assert loose.p95_m > default.p95_m + 0.03  # measured 18 / 8 cm


def test_same_seed_gives_identical_loose_bytes(loose_dataset, tmp_path):
    synthesize_dataset(tmp_path, 1, 0, LOOSE)
    for name in FILES:
        assert (tmp_path / "synth_0000" / name).read_bytes() == (loose_dataset / "synth_0000" / name).read_bytes()


def test_resume_refuses_a_folder_of_the_other_style(clean_dataset, loose_dataset):
    with pytest.raises(InputError, match="style='default', not 'loose'"):
        synthesize_dataset(clean_dataset, 1, 0, LOOSE)
    with pytest.raises(InputError, match="style='loose', not 'default'"):
        synthesize_dataset(loose_dataset, 1, 0, SMALL)
    assert len(synthesize_dataset(loose_dataset, 2, 0, LOOSE)) == 2  # same style: kept


def test_an_unknown_style_is_a_config_error():
    with pytest.raises(ConfigError, match="unknown outfit style 'baggy'; known: default, loose"):
        SynthOptions(style="baggy")


def test_a_loose_subject_bakes_with_the_loose_recipes_perturbation(tmp_path):
    """tiny.toml's views with render_configs/loose_heldout.toml's [perturb] section as shipped."""
    shipped = (ROOT / "render_configs" / "loose_heldout.toml").read_text()
    perturb = shipped[shipped.index("[perturb]") :]
    recipe = tmp_path / "loose_tiny.toml"
    recipe.write_text((ROOT / "render_configs" / "tiny.toml").read_text() + "\n" + perturb)
    synthesize_dataset(tmp_path / "one", 1, 0, LOOSE)
    result = bake(tmp_path / "one", recipe, tmp_path / "shards", workers=1)
    assert not result.failures
    assert verify_shards(tmp_path / "shards").ok
    ds = ShardDataset(tmp_path / "shards")
    assert ds.manifest["recipe"]["perturb"]["enabled"] and ds.manifest["recipe"]["perturb"]["pose_sigma_rad"] == 0.05
    rec = ds.subject("synth_0000")
    assert rec.num_perturbed_fits == 1
    exact, noisy = rec.body_vertices_of(), rec.body_vertices_of(0)
    moved = np.linalg.norm(noisy - exact, axis=1)
    assert 0.002 < np.median(moved) < 0.1  # ICON-sized noise: millimetres to centimetres, not metres


def test_the_synth_command_takes_the_style(loose_dataset, tmp_path):
    args = ["synth", "--count", "1", "--out", str(tmp_path), "--texture-size", "256", "--edge-length", "0.02"]
    result = CliRunner().invoke(app, [*args, "--style", "loose"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "synth_0000" / "scan.obj").read_bytes() == (loose_dataset / "synth_0000" / "scan.obj").read_bytes()
    bad = subprocess.run([sys.executable, "-m", "datagen.cli", *args, "--style", "baggy"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.strip() == "error: unknown outfit style 'baggy'; known: default, loose"


def test_the_skirt_piece_is_one_closed_outward_surface():
    """What tubes.skirt_piece hands the assembly, for loose synth_0000's skirt: watertight, wound one way, with a
    positive volume, and its three charts (wall, waist cap, hem cap) all present."""
    body = random_body(stage_rng(0, 0, "body"))  # the generator's own streams, as synthesize_subject draws them
    surface = body_surface(body, LOOSE.edge_length)
    lm = garments.landmarks(body, surface)
    garment_rng = stage_rng(0, 0, "garments")
    outfit = outfits.OUTFIT_STYLES["loose"](garment_rng, body, lm)
    dressed = garments.dress(surface, body, lm, outfit, garment_rng)
    piece = tubes.skirt_piece(outfit.skirt, body, surface, dressed.under_outer, garment_rng)
    mesh = trimesh.Trimesh(piece.vertices, piece.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert sorted(np.unique(piece.face_chart)) == [0, 1, 2]


def _under_the_skirt(body_vertices: np.ndarray, body_faces: np.ndarray, scan: trimesh.Trimesh) -> tuple:
    """At 30% of the body's height (under a long skirt): the winding numbers of the body and of the scan midway
    between the legs, and the median distance from the body's legs there to the scan's nearest vertex."""
    y0, y1 = body_vertices[:, 1].min(), body_vertices[:, 1].max()
    y = y0 + 0.3 * (y1 - y0)
    legs = body_vertices[np.abs(body_vertices[:, 1] - y) < 0.01]
    mid = np.array([[np.median(legs[:, 0]), y, np.median(legs[:, 2])]])
    gap = cKDTree(scan.vertices).query(legs)[0]
    return (
        float(winding_numbers(body_vertices, body_faces, mid)[0]),
        float(winding_numbers(scan.vertices, scan.faces, mid)[0]),
        float(np.median(gap)),
    )


@pytest.mark.parametrize("defects", [False, True])
def test_a_skirt_is_solid_and_hides_the_legs_as_a_fused_scan_does(loose_dataset, tmp_path, defects):
    """synth_0000 (loose) wears a long skirt: between its legs under the skirt is inside the scan, and the legs
    it covers are cut away (a scanner never sees them), clean and with the real-scan traits, once loaded."""
    folder = loose_dataset / "synth_0000"
    if defects:  # all but self_intersecting, whose pressed thighs leave no room for a skirt (outfits.py)
        traits = sorted(parse_defects("all") - {"self_intersecting"})
        folder = synthesize_dataset(tmp_path, 1, 0, dataclasses.replace(LOOSE, defects=tuple(traits)))[0]
    assert "long_skirt" in tomllib.loads((folder / "subject.toml").read_text())["extra"]["outfit"]
    subject = prepare_subject(folder)  # the canonical frame, whatever units and up axis the files carry
    scan = trimesh.Trimesh(subject.scan.vertices, subject.scan.faces, process=False)
    body, inside, gap = _under_the_skirt(subject.body.vertices, subject.body.faces, scan)
    assert body < 0.1 and inside > 0.9  # measured 0.00 / 1.00 (the hollow skirt before: -0.03)
    assert gap > 0.03  # measured 11 cm (the legs kept before: 0.0)


def test_the_solid_skirt_bakes_into_labels_inside_it(loose_dataset, tmp_path):
    """The bake's G_o labels agree: points between the legs under the skirt are labelled inside."""
    shards = tmp_path / "shards"
    result = bake(loose_dataset / "synth_0000", ROOT / "render_configs" / "tiny.toml", shards, workers=1)
    assert not result.failures
    rec = ShardDataset(shards).subject("synth_0000")
    body_v = rec.body_vertices_of()
    sample = rec.samples(0)
    points, labels = sample["occupancy_points"].astype(np.float64), sample["occupancy_labels"]
    outside_body = sample["occupancy_body_sdf"] > 0.02  # 2 cm off the skin: only cloth can be inside there
    skirt_band = (points[:, 1] < np.percentile(body_v[:, 1], 40)) & (points[:, 1] > np.percentile(body_v[:, 1], 15))
    # Under the skirt and off the legs much is cloth's inside (the band also holds points outside the skirt).
    share = labels[outside_body & skirt_band].mean()
    assert share > 0.3, share  # measured 0.41 of 231 points (the hollow skirt before: 0.11)
