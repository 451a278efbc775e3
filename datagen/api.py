"""datagen's public API: the stable surface that sesdf and outside trainers import (nothing else of datagen).

- Shards: `ShardDataset` (reads a shard folder: records, views, samples, body fits); as torch datasets of
  tensors: `TorchShardDataset` (iterable; splits shards over DDP ranks and loader workers),
  `TorchShardMapDataset`, `collate_records` (docs/loading.md).
- The camera convention: `Camera`, `framing_half_height` (docs/conventions.md).
- Body features and surface sampling: `body_features`, `sample_surface`, `face_areas_and_normals`,
  `vertex_normals`; meshes: `read_mesh_geometry`, `read_mesh_with_normals`; body fits: `BodyFit`, a lone fit's
  units, up axis and move into the canonical frame: `body_mesh_frame` (a person's height and stance: `plausible_height`, `stance_problem`);
  4x4 similarities: `apply_transform`, `invert_similarity`, `rotate_normals`.
- Self-calibration of cameras and body fit from views: `SelfCalibSettings`, `SelfCalibResult`,
  `loose_clothing_settings`, `selfcalibrate`, `relative_yaw_errors`, `write_cameras`; with detector keypoints:
  `read_openpose`, `BODY25`, `body25_points`, `keypoint_calibration`, `joints_from_params`, `simulated_detector`,
  `write_openpose`.
- Crash-safe outputs: `atomic_file`, `atomic_write_bytes`, `check_output_folder`; `progress_bar`.
- Configs: `parse_dataclass`, `read_toml`; errors: `DatagenError`, `InputError`, `ConfigError`, `OutputError`.
- Command lines: `fail`, `run_app`, `version_option`, `parse_numbers` (one error line, one --version).

The light names are imported here; the ones that load numpy-heavy stages (mesh IO, body features,
self-calibration, the shard reader) are imported on first use, so `import datagen.api` stays cheap for a
command line's --help.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from datagen.core.atomic import atomic_file, atomic_write_bytes, check_output_folder
from datagen.core.camera import Camera, framing_half_height
from datagen.core.cli_common import fail, parse_numbers, run_app, version_option
from datagen.core.config import parse_dataclass, read_toml
from datagen.core.errors import ConfigError, DatagenError, InputError, OutputError
from datagen.core.progress_bar import progress_bar

if TYPE_CHECKING:  # imported on first use (see __getattr__)
    from datagen.fit.keypoints import (
        BODY25,
        body25_points,
        joints_from_params,
        keypoint_calibration,
        read_openpose,
        simulated_detector,
        write_openpose,
    )
    from datagen.fit.selfcalib import (
        SelfCalibResult,
        SelfCalibSettings,
        loose_clothing_settings,
        relative_yaw_errors,
        selfcalibrate,
        write_cameras,
    )
    from datagen.sample.body_features import body_features
    from datagen.sample.surface import face_areas_and_normals, sample_surface
    from datagen.shards.reader import ShardDataset
    from datagen.shards.torch_dataset import TorchShardDataset, TorchShardMapDataset, collate_records
    from datagen.subjects.canonical import FrameChoice, body_mesh_frame, plausible_height, stance_problem
    from datagen.subjects.meshio import read_mesh_geometry, read_mesh_with_normals
    from datagen.subjects.normals import vertex_normals
    from datagen.subjects.record import BodyFit, apply_transform, invert_similarity, rotate_normals

_LAZY = {
    "FrameChoice": "datagen.subjects.canonical",
    "apply_transform": "datagen.subjects.record",
    "invert_similarity": "datagen.subjects.record",
    "rotate_normals": "datagen.subjects.record",
    "BODY25": "datagen.fit.keypoints",
    "BodyFit": "datagen.subjects.record",
    "SelfCalibResult": "datagen.fit.selfcalib",
    "SelfCalibSettings": "datagen.fit.selfcalib",
    "ShardDataset": "datagen.shards.reader",
    "TorchShardDataset": "datagen.shards.torch_dataset",
    "TorchShardMapDataset": "datagen.shards.torch_dataset",
    "collate_records": "datagen.shards.torch_dataset",
    "body25_points": "datagen.fit.keypoints",
    "body_mesh_frame": "datagen.subjects.canonical",
    "body_features": "datagen.sample.body_features",
    "face_areas_and_normals": "datagen.sample.surface",
    "joints_from_params": "datagen.fit.keypoints",
    "keypoint_calibration": "datagen.fit.keypoints",
    "loose_clothing_settings": "datagen.fit.selfcalib",
    "read_mesh_geometry": "datagen.subjects.meshio",
    "read_mesh_with_normals": "datagen.subjects.meshio",
    "read_openpose": "datagen.fit.keypoints",
    "relative_yaw_errors": "datagen.fit.selfcalib",
    "sample_surface": "datagen.sample.surface",
    "selfcalibrate": "datagen.fit.selfcalib",
    "plausible_height": "datagen.subjects.canonical",
    "stance_problem": "datagen.subjects.canonical",
    "simulated_detector": "datagen.fit.keypoints",
    "vertex_normals": "datagen.subjects.normals",
    "write_cameras": "datagen.fit.selfcalib",
    "write_openpose": "datagen.fit.keypoints",
}

__all__ = [
    "BODY25",
    "BodyFit",
    "Camera",
    "ConfigError",
    "DatagenError",
    "FrameChoice",
    "InputError",
    "OutputError",
    "SelfCalibResult",
    "SelfCalibSettings",
    "ShardDataset",
    "TorchShardDataset",
    "TorchShardMapDataset",
    "apply_transform",
    "atomic_file",
    "atomic_write_bytes",
    "body25_points",
    "body_features",
    "body_mesh_frame",
    "check_output_folder",
    "collate_records",
    "face_areas_and_normals",
    "fail",
    "framing_half_height",
    "invert_similarity",
    "joints_from_params",
    "keypoint_calibration",
    "loose_clothing_settings",
    "parse_dataclass",
    "parse_numbers",
    "plausible_height",
    "progress_bar",
    "read_mesh_geometry",
    "read_mesh_with_normals",
    "read_openpose",
    "read_toml",
    "relative_yaw_errors",
    "rotate_normals",
    "run_app",
    "sample_surface",
    "selfcalibrate",
    "simulated_detector",
    "stance_problem",
    "version_option",
    "vertex_normals",
    "write_cameras",
    "write_openpose",
]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'datagen.api' has no attribute {name!r}")
