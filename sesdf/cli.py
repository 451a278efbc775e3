"""The `sesdf` command line: every command parses its options, calls one library function, prints.

User mistakes (DatagenError: bad paths, bad configs, NaN losses) become one line on stderr and exit 2.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import typer

from datagen.api import DatagenError, check_output_folder, fail, parse_numbers, run_app, version_option
from sesdf.config import (
    DEFAULT_PRESET,
    EVAL_BODY_FITS,
    EVAL_CAMERAS,
    EVAL_MODES,
    PRESETS,
    SELFCALIB_SETTINGS,
)

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="SeSDF (CVPR 2023): train on datagen shards, reconstruct meshes, evaluate them.",
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help text is plain: "[perturb]" is a TOML table, not markup
)

Ckpt = Annotated[
    Path, typer.Option("--ckpt", help="Checkpoint file, or a run folder (its latest checkpoint).")
]
Preset = Annotated[
    Literal[PRESETS], typer.Option("--preset", help="tiny (CPU tests) | light (CPU demo) | paper (GPU).")
]
ConfigFile = Annotated[Path | None, typer.Option("--config", help="TOML file overlaid on the preset.")]


@app.callback()
def _group(version: Annotated[bool, version_option("sesdf")] = False) -> None:
    pass


@app.command("params")
def params_command(preset: Preset = DEFAULT_PRESET, config: ConfigFile = None) -> None:
    """Print the model's parameter count, part by part."""
    from sesdf.config import load_config
    from sesdf.model import SeSDFNet, count_parameters

    try:
        model = SeSDFNet(load_config(preset, config).model)
    except DatagenError as e:
        fail(str(e))
    for name, part in model.named_children():
        typer.echo(f"{name:14s} {count_parameters(part):>12,d}")
    typer.echo(f"{'total':14s} {count_parameters(model):>12,d}")


@app.command("train")
def train_command(
    shards: Annotated[Path, typer.Option("--shards", help="Shard folder (with manifest.json).")],
    out: Annotated[Path, typer.Option("--out", help="Run folder: config.toml, metrics.csv, checkpoints.")],
    preset: Preset = DEFAULT_PRESET,
    config: ConfigFile = None,
    steps: Annotated[
        int | None, typer.Option("--steps", min=1, help="Train until this many steps in all.")
    ] = None,
    epochs: Annotated[
        int | None,
        typer.Option("--epochs", min=1, help="Train until this many epochs in all (default: the config's)."),
    ] = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue the run in --out from its latest checkpoint.")
    ] = False,
    progress: Annotated[bool, typer.Option("--progress/--no-progress", help="Show a progress bar.")] = True,
    holdout: Annotated[
        str | None,
        typer.Option("--holdout", help="Comma-separated subject ids never trained on (data.holdout)."),
    ] = None,
    init_from: Annotated[
        Path | None,
        typer.Option(
            "--init-from",
            help="Start a new run from this checkpoint's (or run folder's) weights, e.g. a single-view model "
            "fine-tuned with 3 views; its model config must match but for the fusion.",
        ),
    ] = None,
) -> None:
    """Train SeSDF on shards. Resumable exactly: N steps + --resume + N more = 2N steps."""
    from sesdf.config import load_config
    from sesdf.model import SeSDFNet, count_parameters
    from sesdf.train import train

    try:
        check_output_folder(out)
        # Resuming uses the run's own saved config unless the user names one explicitly.
        named = config is not None or preset != DEFAULT_PRESET or not resume or holdout is not None
        held = {"data": {"holdout": [h for h in holdout.split(",") if h]}} if holdout else None
        cfg = load_config(preset, config, overrides=held) if named else None
        if cfg is not None:
            typer.echo(f"{cfg.name}: {count_parameters(SeSDFNet(cfg.model)):,d} parameters")
        result = train(shards, out, cfg, steps=steps, epochs=epochs, resume=resume, progress=progress,
                       init_from=init_from)  # fmt: skip
    except DatagenError as e:
        fail(str(e))
    loss = result.losses.get("total", float("nan"))
    typer.echo(
        f"trained {result.parameters:,d} parameters to step {result.step} (epoch {result.epoch}) in "
        f"{result.seconds:.1f} s, {result.records / max(result.seconds, 1e-9):.1f} records/s; "
        f"last loss {loss:.4f}; checkpoint {result.checkpoint}"
    )


@app.command("reconstruct")
def reconstruct_command(
    ckpt: Ckpt,
    images: Annotated[list[Path], typer.Option("--images", help="Input image; repeat once per view.")],
    masks: Annotated[list[Path], typer.Option("--masks", help="Mask per image (white = subject); repeat.")],
    body: Annotated[
        Path,
        typer.Option(
            "--body",
            help="Body-model fit mesh (OBJ/PLY), facing +z (z-up files: -y). Without --cameras any units, up "
            "axis and place (see --units, --up); the mesh is written in its frame. With --cameras: in theirs.",
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="Output mesh (.obj or .ply).")],
    cameras: Annotated[
        Path | None,
        typer.Option(
            "--cameras",
            help="JSON list of Camera.to_dict, one per image (default: uncalibrated, see --initial-yaws).",
        ),
    ] = None,
    initial_yaws: Annotated[
        str | None,
        typer.Option(
            "--initial-yaws",
            help="Without --cameras: comma-separated yaw guesses in degrees, one per image, within ~10 degrees "
            "(default: spread evenly over 360); self-calibration recovers the cameras from the masks.",
        ),
    ] = None,
    self_calibrate: Annotated[
        bool,
        typer.Option(
            "--self-calibrate/--no-self-calibrate",
            help="Without --cameras: recover the cameras from the masks and the body (else use the guesses).",
        ),
    ] = True,
    resolution: Annotated[
        int | None, typer.Option("--resolution", help="Grid cells along the longest side.")
    ] = None,
    keypoints: Annotated[
        list[Path] | None,
        typer.Option(
            "--keypoints",
            help="OpenPose BODY_25 JSON per image (repeat, in --images' order): detector keypoints that pin "
            "the self-calibrated cameras where loose clothes leave the masks ambiguous.",
        ),
    ] = None,
    body_params: Annotated[
        Path | None,
        typer.Option(
            "--body-params",
            help="The same fit's parameter file (.npz), for its skeleton joints with --keypoints (a mesh of "
            "SMPL-X's or SMPL's topology alone gives nose, eyes, ears, toes and heels).",
        ),
    ] = None,
    body_model: Annotated[
        Literal["anny", "smplx", "smpl"] | None,
        typer.Option("--body-model", help="The model of --body-params."),
    ] = None,
    smplx_model: Annotated[
        Path | None,
        typer.Option(
            "--smplx-model",
            help="Your SMPL-X (or SMPL) model file, for --body-params of those models (default: "
            "$DATAGEN_SMPLX_MODEL).",
        ),
    ] = None,
    selfcalib: Annotated[
        Literal[SELFCALIB_SETTINGS],
        typer.Option(
            "--selfcalib",
            help="Self-calibration settings: default | loose (clothes far from the body: dresses, long coats) "
            "| quick (one 64 px level).",
        ),
    ] = "default",
    units: Annotated[
        Literal["m", "cm", "mm"] | None,
        typer.Option("--units", help="Without --cameras: --body's units (default: guessed from its height)."),
    ] = None,
    up: Annotated[
        Literal["y", "z"] | None,
        typer.Option("--up", help="Without --cameras: --body's up axis (default: the longer of y and z)."),
    ] = None,
    keypoint_weight: Annotated[
        float | None,
        typer.Option(
            "--keypoint-weight",
            min=0.0,
            help="With --keypoints: their term's weight per squared half-image-height (default 10, set for "
            "~1.5 px detector noise at 256-512 px; exact keypoints bear 100).",
        ),
    ] = None,
) -> None:
    """Reconstruct a clothed mesh from images, masks and a body fit (grid occupancy + marching cubes)."""
    from dataclasses import replace

    from sesdf.reconstruct import reconstruct_files
    from sesdf.selfcalib_eval import selfcalib_settings

    try:
        yaws = None if initial_yaws is None else list(parse_numbers(initial_yaws, "--initial-yaws"))
        calibration = selfcalib_settings(selfcalib)
        if keypoint_weight is not None:
            calibration = replace(calibration, keypoint_weight=keypoint_weight)
        done = reconstruct_files(
            ckpt, images, masks, body, out, cameras, resolution, yaws, self_calibrate, calibration,
            keypoints=keypoints, body_params=body_params, body_model=body_model, smplx_model=smplx_model,
            units=units, up=up,
        )  # fmt: skip
    except DatagenError as e:
        fail(str(e))
    if done.body_frame is not None:
        f = done.body_frame
        typer.echo(f"body {body}: {f.height_m:.3f} m tall; units {f.units} ({'guessed' if f.units_guessed else 'given'}), "
                   f"up {f.up} ({'guessed' if f.up_guessed else 'given'})")  # fmt: skip
    if done.cameras is not None:
        typer.echo(f"self-calibrated {len(images)} cameras -> {done.cameras}")
    typer.echo(f"wrote {done.mesh} ({done.vertices} vertices, {done.faces} faces)")


@app.command("eval")
def eval_command(
    ckpt: Ckpt,
    shards: Annotated[Path, typer.Option("--shards", help="Test shard folder.")],
    out: Annotated[
        Path | None, typer.Option("--out", help="Folder for eval.md, eval.csv (and meshes).")
    ] = None,
    mode: Annotated[
        Literal[EVAL_MODES] | None,
        typer.Option(
            "--mode",
            help="single: each view alone, averaged; fused: all views at once (default: the "
            "checkpoint's eval config).",
        ),
    ] = None,
    yaws: Annotated[
        str | None,
        typer.Option("--yaws", help="Comma-separated yaws (default: the checkpoint's eval config)."),
    ] = None,
    resolution: Annotated[
        int | None,
        typer.Option("--resolution", help="Grid cells along the longest side (default: the checkpoint's)."),
    ] = None,
    samples: Annotated[
        int | None,
        typer.Option(
            "--samples",
            help="Surface samples per mesh for the G_s columns; ICON's use its 1,000 (default: the "
            "checkpoint's eval config).",
        ),
    ] = None,
    meshes: Annotated[bool, typer.Option("--meshes", help="Also write the meshes to OUT/meshes.")] = False,
    subjects: Annotated[
        str | None,
        typer.Option(
            "--subjects", help="Comma-separated subject ids (default: every subject in the shards)."
        ),
    ] = None,
    body_fit: Annotated[
        Literal[EVAL_BODY_FITS] | None,
        typer.Option(
            "--body-fit",
            help="exact: condition on the exact fit; perturbed: on perturbed copy 0 (shards baked with [perturb]).",
        ),
    ] = None,
    cameras: Annotated[
        Literal[EVAL_CAMERAS] | None,
        typer.Option(
            "--cameras",
            help="given: the shards' true cameras; selfcalibrated (with --mode fused): recover them from the "
            "masks, every view started --initial-yaw-error off, and report their errors.",
        ),
    ] = None,
    initial_yaw_error: Annotated[
        str | None,
        typer.Option(
            "--initial-yaw-error",
            help="With --cameras selfcalibrated: LOW,HIGH degrees each view's starting yaw is off, random sign "
            "(default 10,12; 0,0 starts at the truth).",
        ),
    ] = None,
    selfcalib: Annotated[
        Literal[SELFCALIB_SETTINGS] | None,
        typer.Option(
            "--selfcalib",
            help="Self-calibration settings: default | loose (clothes far from the body) | quick (one 64 px "
            "level).",
        ),
    ] = None,
    keypoint_noise: Annotated[
        float | None,
        typer.Option(
            "--keypoint-noise",
            min=0.0,
            help="With --cameras selfcalibrated: also give the fit a simulated detector's BODY_25 keypoints (the "
            "exact fit's points, this Gaussian noise in pixels), as sesdf reconstruct --keypoints.",
        ),
    ] = None,
    keypoint_weight: Annotated[
        float | None,
        typer.Option("--keypoint-weight", min=0.0, help="With --keypoint-noise: their term's weight (default 10)."),
    ] = None,
) -> None:
    """Reconstruct every test subject; print ICON's Chamfer / P2S (cm) and normal error against the scan, the
    G_s columns of earlier tables, and the body fit alone as a row, per subject and mean."""
    from sesdf.evaluate import eval_settings, evaluate

    try:
        ecfg, rcfg = eval_settings(
            ckpt,
            mode=mode,
            yaws_deg=None if yaws is None else parse_numbers(yaws, "--yaws"),
            samples=samples,
            resolution=resolution,
            body_fit=body_fit,
            cameras=cameras,
            initial_yaw_error_deg=None
            if initial_yaw_error is None
            else parse_numbers(initial_yaw_error, "--initial-yaw-error"),
            selfcalib=selfcalib,
            keypoint_noise_px=keypoint_noise,
            keypoint_weight=keypoint_weight,
        )

        def progress(r) -> None:
            typer.echo(f"  {r.subject}: Chamfer {r.icon_chamfer_cm:.3f} cm, P2S {r.icon_p2s_cm:.3f} cm, "
                       f"normal error {r.icon_normal_error:.4f}", err=True)  # fmt: skip

        ids = [x for x in subjects.split(",") if x] if subjects else None
        if out is not None:
            check_output_folder(out)
        report = evaluate(
            ckpt, shards, out, ecfg, rcfg, subjects=ids, save_meshes=meshes, on_subject=progress
        )
    except DatagenError as e:
        fail(str(e))
    typer.echo(report.to_markdown(), nl=False)


@app.command("export")
def export_command(
    shards: Annotated[Path, typer.Option("--shards", help="Shard folder.")],
    subject: Annotated[str, typer.Option("--subject", help="Subject id.")],
    out: Annotated[
        Path, typer.Option("--out", help="Folder for view images, masks, cameras.json, body.obj.")
    ],
    yaws: Annotated[
        str, typer.Option("--yaws", help="Comma-separated yaws (the nearest shard views).")
    ] = "0",
) -> None:
    """Write one subject's views, masks, cameras and body mesh as files (the inputs of `sesdf reconstruct`)."""
    from sesdf.export import export_views

    try:
        check_output_folder(out)
        files = export_views(shards, subject, parse_numbers(yaws, "--yaws"), out)
    except DatagenError as e:
        fail(str(e))
    for kind, paths in files.items():
        typer.echo(f"{kind}: {' '.join(str(p) for p in paths)}")


@app.command("preview")
def preview_command(
    mesh: Annotated[Path, typer.Option("--mesh", help="A reconstructed mesh (OBJ/PLY).")],
    shards: Annotated[Path, typer.Option("--shards", help="Shard folder holding the subject.")],
    subject: Annotated[str, typer.Option("--subject", help="Subject id.")],
    out: Annotated[Path, typer.Option("--out", help="Output PNG.")],
    yaws: Annotated[str, typer.Option("--yaws", help="Comma-separated yaws, one row each.")] = "0,90",
    size: Annotated[int, typer.Option("--size", min=16, help="Panel height in pixels.")] = 256,
) -> None:
    """A picture, one row per yaw: input view | ground truth (the scan; G_s samples without it) | the mesh."""
    from sesdf.preview import preview_file

    try:
        path = preview_file(mesh, shards, subject, out, parse_numbers(yaws, "--yaws"), size)
    except DatagenError as e:
        fail(str(e))
    typer.echo(f"wrote {path}")


def main() -> None:
    run_app(app)


if __name__ == "__main__":
    main()
