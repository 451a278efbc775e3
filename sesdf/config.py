"""The trainer's typed, frozen config: a preset TOML (sesdf/configs/) overlaid by an optional user TOML.

Every section is a frozen dataclass; unknown keys, wrong types and out-of-range values are ConfigError
naming the file and the key (the same parser as datagen's recipes). The resolved config is written next to
every run's checkpoints and stored inside each checkpoint, so a checkpoint rebuilds its own model.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import tomli_w

from datagen.api import ConfigError, parse_dataclass, read_toml

PRESET_DIR = Path(__file__).parent / "configs"
PRESETS = ("tiny", "light", "paper")
DEFAULT_PRESET = "tiny"
EVAL_MODES = ("single", "fused")  # each view alone, averaged | all views at once
RECONSTRUCT_NORMALS = ("gradient", "faces")  # the field's gradient | the marching-cubes faces'
FUSIONS = ("occlusion", "mean", "visibility", "normal")
# Which body fit an example conditions on: the exact fit, a random perturbed copy ([perturb] bakes), or either.
BODY_FITS = ("exact", "perturbed", "mixed")
EVAL_BODY_FITS = ("exact", "perturbed")  # perturbed = copy 0: robustness to an imperfect test-time fit
# The shard's true cameras, or each fused group's cameras recovered from its masks (sesdf/selfcalib_eval.py).
EVAL_CAMERAS = ("given", "selfcalibrated")
# datagen's defaults | its loose-clothing settings | the defaults' first 64 px level (tests, quick looks)
SELFCALIB_SETTINGS = ("default", "loose", "quick")


@dataclass(frozen=True)
class ModelConfig:
    image_size: int = 512  # network input (square); views are resized to it, the NDC calibration is unchanged
    # Stacked hourglass (PIFu's HGFilter): output features at image_size / 4.
    hg_stacks: int = 4
    hg_depth: int = 2  # down/up levels inside each hourglass
    hg_channels: int = 256
    feature_2d: int = 256  # channels of the pixel-aligned feature map
    intermediate_supervision: bool = (
        False  # loss on every stack's features (PIFu, SeSDF code), else last only
    )
    # Space-aligned branch: local-pool PointNet over body vertices -> average-pooled volume -> 3D U-Net.
    use_3d: bool = True  # false: the "2D only" ablation (no body volume, no body SDF/normal: PIFu)
    pointnet_hidden: int = 32
    pointnet_blocks: int = 5
    volume_channels: int = 32  # PointNet output channels pooled into the volume
    volume_res: int = 64
    volume_padding: float = 0.2  # the volume cube is the body's largest extent times (1 + padding)
    unet_base: int = 32
    unet_levels: int = 4
    feature_3d: int = 128  # channels of the U-Net output volume (paper: 128 x 64^3)
    # Implicit heads.
    use_sesdf: bool = True  # false: the "without SeSDF" ablation (f_o uses the body's d', n' directly)
    sdf_residual: bool = True  # f_sd predicts d = d' + delta, n = n' + delta ("evolves" the body SDF)
    # Where the SeSDF's normal n comes from: head (f_sd outputs it beside d, the form before this option) |
    # gradient (n = the gradient of d by tetrahedral differences `gradient_step_m` apart, as Neuralangelo's
    # numerical gradient): L_r is then the eikonal term on d itself and the normal loss shapes d, so d is an
    # SDF off the surface; with the head form nothing but |d| on G_s constrains d (docs/sesdf.md).
    sdf_normals: str = "head"
    gradient_step_m: float = 0.005
    # Occupancy logits = f_o(...) - sdf / this (metres; 0 = off, f_o alone): f_o starts at zero, so an untrained
    # model already reconstructs the prior SDF's zero level and training refines it. Off by default so a
    # checkpoint written before the option keeps its meaning; the presets turn it on.
    occupancy_prior_m: float = 0.0
    # Which SDF the prior reads: body (the fit's d', default: measured better on the loose split, the SeSDF
    # module's d still feeds f_o through D(d) as in the paper) | evolved (the SeSDF's d; d' without SeSDF).
    occupancy_prior_from: str = "body"
    distance_encoding: bool = True  # false: D(d) = d (the "without distance encoding" ablation)
    encoding_levels: int = 5  # L: D(d) has 1 + 2 (L + 1) dims (13 for L = 5)
    mlp_sdf: tuple[int, ...] = (1024, 512, 256, 128)
    mlp_occ: tuple[int, ...] = (1024, 512, 256, 128)
    fusion: str = "occlusion"  # multi-view: occlusion | mean | visibility | normal
    fusion_eps: float = 0.005  # metres: occlusion gaps below this count as this (guards 1/0; a miss = 0 gap)

    def validate(self) -> tuple[str, str] | None:
        down = 4 * 2**self.hg_depth
        if self.image_size < down or self.image_size % down:
            return "image_size", f"must be a positive multiple of 4 * 2^hg_depth = {down}"
        for key in ("hg_stacks", "hg_depth", "pointnet_blocks", "unet_levels"):
            if getattr(self, key) < 1:
                return key, "must be at least 1"
        if self.hg_channels % 4:
            return "hg_channels", "must be a multiple of 4"
        for key in ("feature_2d", "pointnet_hidden", "volume_channels", "unet_base", "feature_3d"):
            if getattr(self, key) < 1:
                return key, "must be at least 1"
        if self.volume_res % 2 ** (self.unet_levels - 1):
            return "volume_res", f"must be a multiple of 2^(unet_levels - 1) = {2 ** (self.unet_levels - 1)}"
        if self.volume_padding < 0:
            return "volume_padding", "must be >= 0"
        if self.encoding_levels < 0:
            return "encoding_levels", "must be >= 0"
        for key in ("mlp_sdf", "mlp_occ"):
            dims = getattr(self, key)
            if len(dims) < 2 or min(dims) < 1:
                return key, "must list at least two positive layer widths"
        if self.fusion not in FUSIONS:
            return "fusion", f"must be one of {', '.join(FUSIONS)}"
        if self.fusion_eps <= 0:
            return "fusion_eps", "must be > 0"
        if self.occupancy_prior_m < 0:
            return "occupancy_prior_m", "must be >= 0 (0 = off)"
        if self.sdf_normals not in ("head", "gradient"):
            return "sdf_normals", f"must be head or gradient, got {self.sdf_normals!r}"
        if self.gradient_step_m <= 0:
            return "gradient_step_m", "must be > 0 (metres)"
        if self.occupancy_prior_from not in ("evolved", "body"):
            return "occupancy_prior_from", f"must be evolved or body, got {self.occupancy_prior_from!r}"
        return None


@dataclass(frozen=True)
class LossConfig:
    # total = lambda_s L_s + lambda_o L_o + lambda_r L_r; L_s = mean_Gs(lambda_d |d| + lambda_n ||n - n_gt||).
    lambda_s: float = 1.0
    lambda_o: float = 1.0
    lambda_r: float = 0.1
    lambda_d: float = 10.0  # per metre of |d| (d is metric here; the paper's units are normalised)
    lambda_n: float = 0.1
    # L_off (off by default): per metre of truncated |d - s| at G_o, s the scan distance estimated from the
    # record's surface samples (sesdf/off_surface.py); both clamped to +-off_surface_clamp_m.
    lambda_off: float = 0.0
    off_surface_clamp_m: float = 0.05

    def validate(self) -> tuple[str, str] | None:
        for f in dataclasses.fields(self):
            if getattr(self, f.name) < 0:
                return f.name, "must be >= 0"
        if self.off_surface_clamp_m <= 0:
            return "off_surface_clamp_m", "must be > 0 (metres)"
        return None


@dataclass(frozen=True)
class DataConfig:
    batch_size: int = 4  # subjects per step
    views: int = 1  # views of one subject per record (multi-view training fuses them)
    surface_points: int = 5000  # G_s points drawn per record from one sample set
    occupancy_points: int = 5000  # G_o points drawn per record
    workers: int = 2  # loader processes; 0 = in the training process (same records, same order)
    shuffle_buffer: int = 32  # records held per worker for shuffling
    prefetch: int = 4  # batches queued per worker
    holdout: tuple[str, ...] = ()  # subject ids never trained on (held out for evaluation)
    # exact | perturbed (a random stored copy per draw) | mixed (the exact fit or any copy, uniformly)
    body_fit: str = "exact"

    def validate(self) -> tuple[str, str] | None:
        for key in (
            "batch_size",
            "views",
            "surface_points",
            "occupancy_points",
            "shuffle_buffer",
            "prefetch",
        ):
            if getattr(self, key) < 1:
                return key, "must be at least 1"
        if self.workers < 0:
            return "workers", "must be >= 0"
        if self.body_fit not in BODY_FITS:
            return "body_fit", f"must be one of {', '.join(BODY_FITS)}, got {self.body_fit!r}"
        return None


@dataclass(frozen=True)
class AugmentConfig:
    enabled: bool = True
    brightness: float = 0.2  # factor drawn in [1 - b, 1 + b]
    contrast: float = 0.2
    saturation: float = 0.05
    hue_deg: float = 0.0  # hue rotation drawn in [-h, h] degrees
    scale: float = 0.05  # image zoom drawn in [1 - s, 1 + s] about the image centre
    translate: float = 0.05  # shift drawn in [-t, t] of the image size, per axis

    def validate(self) -> tuple[str, str] | None:
        for key in ("brightness", "contrast", "saturation", "scale"):
            if not 0.0 <= getattr(self, key) < 1.0:
                return key, "must be in [0, 1)"
        if not 0.0 <= self.hue_deg <= 180.0:
            return "hue_deg", "must be in [0, 180]"
        if not 0.0 <= self.translate < 0.5:
            return "translate", "must be in [0, 0.5)"
        return None


@dataclass(frozen=True)
class TrainConfig:
    seed: int = 0
    epochs: int = 12
    lr: float = 1e-4
    lr_step_epochs: int = 4  # multiply the learning rate by lr_gamma every this many epochs
    lr_gamma: float = 0.1
    grad_clip: float = 0.0  # 0 = off
    checkpoint_every: int = 500  # steps; a checkpoint is also written at the end of every run
    keep_last: int = 3
    log_every: int = 10  # steps between CSV rows
    threads: int = 0  # torch intra-op threads in the training process; 0 = torch's default
    device: str = "auto"  # auto (CUDA when available, else CPU) | cpu | cuda | cuda:N

    def validate(self) -> tuple[str, str] | None:
        if self.epochs < 1:
            return "epochs", "must be at least 1"
        if self.lr <= 0:
            return "lr", "must be > 0"
        if self.lr_step_epochs < 1:
            return "lr_step_epochs", "must be at least 1"
        if not 0 < self.lr_gamma <= 1:
            return "lr_gamma", "must be in (0, 1]"
        if self.grad_clip < 0:
            return "grad_clip", "must be >= 0"
        for key in ("checkpoint_every", "keep_last", "log_every"):
            if getattr(self, key) < 1:
                return key, "must be at least 1"
        if self.threads < 0:
            return "threads", "must be >= 0"
        if not (self.device in ("auto", "cpu", "cuda") or self.device.startswith("cuda:")):
            return "device", "must be auto, cpu, cuda or cuda:N"
        return None


@dataclass(frozen=True)
class ReconstructConfig:
    resolution: int = 256  # grid cells along the box's longest side
    # Coarse-to-fine: exact on a grid of >= this many cells, refined only near the surface (0: dense grid).
    coarse_resolution: int = 32
    padding: float = 0.1  # grid box = body bounding box padded by this fraction of the body height
    chunk: int = 65536  # grid points evaluated at once (bounds memory)
    threshold: float = 0.5  # occupancy iso-level
    largest_component: bool = True  # keep only the largest connected piece (ICON's cleaning; drops floaters)
    # Vertex normals of the reconstruction: "gradient" (the field's, central differences half a cell either
    # side; saved as the OBJ's vn and scored) or "faces" (none: the mesh's own, from its faces).
    normals: str = "gradient"

    def validate(self) -> tuple[str, str] | None:
        if not 8 <= self.resolution <= 1024:
            return "resolution", "must be between 8 and 1024"
        if self.coarse_resolution < 0:
            return "coarse_resolution", "must be 0 (dense grid) or a number of cells"
        if not 0 <= self.padding < 1:
            return "padding", "must be in [0, 1)"
        if self.chunk < 1:
            return "chunk", "must be at least 1"
        if not 0 < self.threshold < 1:
            return "threshold", "must be in (0, 1)"
        if self.normals not in RECONSTRUCT_NORMALS:
            return "normals", f"must be one of {', '.join(RECONSTRUCT_NORMALS)}, got {self.normals!r}"
        return None


@dataclass(frozen=True)
class EvalConfig:
    yaws_deg: tuple[float, ...] = (0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0)
    mode: str = "single"  # single: one reconstruction per view, averaged; fused: one from all views
    samples: int = 10000  # surface samples per mesh for the G_s columns (ICON's columns use its 1,000)
    seed: int = 0
    body_fit: str = "exact"  # exact | perturbed (the shard's perturbed copy 0 replaces the exact fit)
    normal_image_size: int = 512  # ICON's normal-error renders (ICON: 512 px)
    cameras: str = "given"  # given | selfcalibrated (fused mode: recovered from the masks, started off)
    # selfcalibrated: every view's starting yaw is this many degrees off (uniform in [low, high], random sign,
    # drawn from eval.seed and the subject); [0, 0] starts at the true cameras.
    initial_yaw_error_deg: tuple[float, float] = (10.0, 12.0)
    selfcalib: str = "default"  # default | loose | quick (SELFCALIB_SETTINGS)
    # selfcalibrated: also a simulated detector's BODY_25 keypoints (the exact fit's points projected by the true
    # cameras plus this much Gaussian noise, pixels at the masks' size); negative: masks only.
    keypoint_noise_px: float = -1.0
    keypoint_weight: float = 10.0  # their term's weight (SelfCalibSettings.keypoint_weight; exact ones bear 100)

    def validate(self) -> tuple[str, str] | None:
        if self.keypoint_noise_px >= 0 and (self.cameras != "selfcalibrated" or self.body_fit != "exact"):
            return "keypoint_noise_px", "needs cameras = selfcalibrated and body_fit = exact (the exact fit's joints)"
        if self.keypoint_weight < 0:
            return "keypoint_weight", "must be >= 0"
        if self.normal_image_size < 16:
            return "normal_image_size", "must be at least 16 pixels"
        if self.cameras not in EVAL_CAMERAS:
            return "cameras", f"must be one of {', '.join(EVAL_CAMERAS)}, got {self.cameras!r}"
        if self.cameras == "selfcalibrated" and (self.mode != "fused" or len(self.yaws_deg) < 2):
            return "cameras", "selfcalibrated needs mode = fused and at least 2 yaws (its errors are relative yaws)"
        low, high = self.initial_yaw_error_deg
        if not 0 <= low <= high <= 45:
            return "initial_yaw_error_deg", "must be [low, high] with 0 <= low <= high <= 45 degrees"
        if self.selfcalib not in SELFCALIB_SETTINGS:
            return "selfcalib", f"must be one of {', '.join(SELFCALIB_SETTINGS)}, got {self.selfcalib!r}"
        if not self.yaws_deg:
            return "yaws_deg", "must list at least one yaw"
        if self.mode not in EVAL_MODES:
            return "mode", f"must be one of {', '.join(EVAL_MODES)}, got {self.mode!r}"
        if self.samples < 1:
            return "samples", "must be at least 1"
        if self.body_fit not in EVAL_BODY_FITS:
            return "body_fit", f"must be one of {', '.join(EVAL_BODY_FITS)}, got {self.body_fit!r}"
        return None


@dataclass(frozen=True)
class SesdfConfig:
    name: str = "unnamed"
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    data: DataConfig = field(default_factory=DataConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    reconstruct: ReconstructConfig = field(default_factory=ReconstructConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_dict())


def merge_tables(base: dict, override: dict) -> dict:
    """`override` on top of `base`, section by section (a key in override replaces the one in base)."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge_tables(out[key], value)
        else:
            out[key] = value
    return out


def config_from_dict(table: dict, where: str = "config") -> SesdfConfig:
    return parse_dataclass(SesdfConfig, table, where, prefix="")


def load_config(
    preset: str = DEFAULT_PRESET, path: str | Path | None = None, overrides: dict | None = None
) -> SesdfConfig:
    """The preset, then the user file on top of it, then `overrides` (e.g. from command-line flags)."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset '{preset}' (known: {', '.join(PRESETS)})")
    preset_path = PRESET_DIR / f"{preset}.toml"
    table = read_toml(preset_path)
    table.setdefault("name", preset)
    where = str(preset_path)
    if path is not None:
        path = Path(path)
        table = merge_tables(table, read_toml(path))
        where = str(path)
    if overrides:
        table = merge_tables(table, overrides)
    return config_from_dict(table, where=where)


def config_from_toml_text(text: str, where: str) -> SesdfConfig:
    """A resolved config as saved beside a run (every field present)."""
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"not valid TOML ({e})", where) from None
    return config_from_dict(table, where=where)


def resolve_device(name: str):
    """'auto' -> CUDA when torch sees a GPU, else the CPU."""
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(
            f"train.device is '{name}' but torch sees no CUDA device (this torch: {torch.__version__})"
        )
    return torch.device(name)
