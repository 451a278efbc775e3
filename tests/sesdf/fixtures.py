"""Analytic fixtures: a "subject" whose body is a sphere of radius 0.3 m and whose clothing is a sphere
of radius 0.4 m, both at the origin, seen by orthographic datagen cameras (image = a shaded disc)."""

from __future__ import annotations

import numpy as np
import torch
import trimesh

from datagen.core.camera import Camera
from sesdf.augment import prepare_view
from sesdf.data import Batch, collate

BODY_R, CLOTH_R = 0.3, 0.4


def sphere_mesh(
    radius: float, subdivisions: int = 3, centre=(0.0, 0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.vertices) + np.asarray(centre), np.asarray(m.faces, dtype=np.int64)


def unit_rows(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def disc_view(camera: Camera, radius: float = CLOTH_R) -> tuple[np.ndarray, np.ndarray]:
    """rgb (H, W, 3) uint8 and mask (H, W) of a sphere at the origin: a disc, brighter towards its centre."""
    pix = camera.pixel_centers()
    world = camera.unproject(
        pix, np.full(len(pix), camera.distance)
    )  # points on the plane through the origin
    r = np.linalg.norm(world - np.asarray(camera.target), axis=1).reshape(camera.height, camera.width)
    mask = (r < radius).astype(np.float32)
    shade = np.clip(1.0 - r / radius, 0.0, 1.0)
    rgb = np.stack([200 * shade, 120 * shade + 40, 80 * np.ones_like(shade)], axis=-1) * mask[..., None]
    return rgb.astype(np.uint8), mask


def sphere_example(rng: np.random.Generator, views: int, n_s: int, n_o: int, size: int) -> dict:
    body_v, _ = sphere_mesh(BODY_R, 2)
    s = unit_rows(rng.normal(size=(n_s, 3)))
    surface = s * CLOTH_R
    o = unit_rows(rng.normal(size=(n_o, 3))) * (CLOTH_R + rng.normal(0, 0.05, size=(n_o, 1)))
    points = np.concatenate([surface, o])
    r = np.linalg.norm(points, axis=1)
    images, calibs = [], []
    for yaw in rng.choice(360, size=views, replace=False):
        cam = Camera(size, size, yaw_deg=float(yaw), half_height=0.6)
        rgb, mask = disc_view(cam)
        image, calib = prepare_view(rgb, mask, cam.ndc_calibration(), size, None, None)
        images.append(image)
        calibs.append(calib)
    return {
        "id": f"sphere{rng.integers(1 << 30)}",
        "views": [0] * views,
        "images": np.stack(images),
        "calib": np.stack(calibs).astype(np.float32),
        "points": points.astype(np.float32),
        "body_sdf": (r - BODY_R).astype(np.float32),
        "body_normals": unit_rows(points).astype(np.float32),
        "surface_normals": s.astype(np.float32),
        "occupancy_labels": (np.linalg.norm(o, axis=1) < CLOTH_R).astype(np.float32),
        "body_vertices": body_v.astype(np.float32),
        **({"gaps": np.zeros((views, len(points)), np.float32)} if views > 1 else {}),
    }


def sphere_batch(
    batch: int = 2, views: int = 1, n_s: int = 64, n_o: int = 64, size: int = 64, seed: int = 0
) -> Batch:
    rng = np.random.default_rng(seed)
    return Batch.from_arrays(collate([sphere_example(rng, views, n_s, n_o, size) for _ in range(batch)]))


def tiny_model_config(**model_overrides):
    from dataclasses import replace

    from sesdf.config import load_config

    cfg = load_config("tiny")
    return replace(cfg, model=replace(cfg.model, **model_overrides))


def as_tensor(x) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x, dtype=np.float32))


def write_subject_folder(folder, count: int):
    """`count` synthetic clothed subjects (datagen's generator, small textures), ids synth_0000...; returns the folder."""
    from datagen.synth.generate import SynthOptions, synthesize_dataset

    synthesize_dataset(folder, count, seed=0, options=SynthOptions(texture_size=64))
    return folder


def config_with(preset: str = "tiny", **sections):
    """A preset with some fields replaced, e.g. config_with(train={"seed": 3}, data={"workers": 1})."""
    from sesdf.config import load_config

    return load_config(preset, overrides=sections)
