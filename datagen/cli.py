"""The `datagen` command line: every command parses its options, calls one library function, prints.

User mistakes (DatagenError) become one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Annotated, Literal

import typer

from datagen.core.cli_common import fail, parse_numbers, print_error, run_app, version_option
from datagen.fit.align import AlignSettings
from datagen.render.pipeline import BACKENDS
from datagen.render.preview import SHEET_COLUMNS, THUMB_SIZE
from datagen.run.settings import BakeSettings
from datagen.subjects.canonical import DEFAULT_FIT_TOLERANCE_M
from datagen.synth.generate import SynthOptions

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Training-data engine for clothed-human 3D reconstruction.",
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help text is plain: "[seed, i]" and "[render]" are text, not markup
)


@app.callback()
def _group(version: Annotated[bool, version_option("datagen")] = False) -> None:
    pass


# How every command that reads subjects is told where the body model and THUman2.0's fits are (one way in:
# datagen.subjects.prepare.SubjectOptions; the environment variables are read where subjects are prepared).
SmplxModelOption = Annotated[Path | None, typer.Option(
    "--smplx-model", help="Your SMPL-X (or SMPL) model file or its folder, to evaluate fits given as parameters "
    "(default: $DATAGEN_SMPLX_MODEL).")]
SmplxDirOption = Annotated[Path | None, typer.Option(
    "--smplx-dir", help="THUman2.0's SMPL-X fit folder (holding {id}/), if not inside or beside the dataset "
    "(default: $DATAGEN_SMPLX_DIR).")]
AllowOutsideOption = Annotated[bool, typer.Option(
    "--allow-outside-inputs", help="Read subject files that resolve outside the dataset folder ('..', absolute "
    "paths, symlinks), refused by default (docs/layouts.md).")]


# How every batch command (bake, render, align) runs its subjects (one way in: datagen.run.engine.EngineOptions,
# which checks them; the same Executor behind all three).
EngineOption = Annotated[Literal["local", "dask"], typer.Option(
    "--engine", help="local (a process pool on this machine) | dask (Dask distributed, see docs/scale-out.md).")]
WorkersOption = Annotated[int | None, typer.Option("--workers", min=1, help=(
    "Worker processes, one subject each (default 1). With --engine dask: the processes of a local "
    "cluster this command starts and stops."))]
SchedulerOption = Annotated[str | None, typer.Option(
    "--scheduler", help=("--engine dask: an existing cluster's scheduler, tcp://HOST:PORT or its --scheduler-file "
                         "(else a local cluster)."))]
GpuOption = Annotated[bool, typer.Option(
    "--gpu", help="--engine dask: every subject asks for one GPU resource (workers: --resources GPU=1).")]
RetriesOption = Annotated[int | None, typer.Option("--retries", min=0, help=(
    "--engine dask: reruns of a subject whose worker died (default: the recipe's bake.retries; "
    f"{BakeSettings.retries} for align)."))]


def engine_options(engine: str, workers: int | None, scheduler: str | None, gpu: bool, retries: int | None,
                   max_tasks_per_child: int | None = None):
    """The batch commands' engine options, checked (a ConfigError: one line, exit 2) before any work."""
    from datagen.run.engine import EngineOptions

    return EngineOptions(engine, workers, scheduler, gpu, retries, max_tasks_per_child)


def engine_events(echo):
    """Print the Dask cluster a command runs on and every retry of a subject whose worker died."""
    from datagen.run.engine import EngineEvents
    from datagen.run.progress import cluster_lines, retry_line

    return EngineEvents(on_cluster=lambda info: [echo(line) for line in cluster_lines(info)],
                        on_retry=lambda task, error, attempt: echo(retry_line(task, error, attempt)))


def subject_options(smplx_model: Path | None, smplx_dir: Path | None, **settings):
    from datagen.subjects.prepare import SubjectOptions

    return SubjectOptions.create(smplx_model, smplx_dir, **settings)


def warn_mesh_fallbacks(statuses) -> None:
    """One line per run, however many subjects fell back from parameters to their stored body mesh."""
    fallen = sorted(s.subject_id for s in statuses if s.warnings)
    if fallen:
        shown = ", ".join(fallen[:3]) + (f" and {len(fallen) - 3} more" if len(fallen) > 3 else "")
        typer.echo(f"warning: {len(fallen)} subjects ({shown}) have parameter fits but no model file was given: "
                   "their body is the stored mesh, without joints (origin at the median body vertex, not the "
                   "pelvis); pass --smplx-model PATH or set DATAGEN_SMPLX_MODEL", err=True)


@app.command("inspect")
def inspect_command(
    path: Annotated[Path, typer.Argument(help="One subject (folder, subject.toml, scan file) or a dataset folder.")],
    smplx_model: SmplxModelOption = None,
    smplx_dir: SmplxDirOption = None,
    allow_outside_inputs: AllowOutsideOption = False,
    fit_tolerance: Annotated[float, typer.Option(
        "--fit-tolerance", help="Largest median body-to-scan distance (m) before a subject is bad.")] = (
        DEFAULT_FIT_TOLERANCE_M),
) -> None:
    """Check subjects: size, topology, height, units, up axis, body-fit distance, texture. Exit 2 if any is bad."""
    from rich.console import Console

    from datagen.subjects.inspect import inspect_path, report_table

    options = subject_options(smplx_model, smplx_dir, fit_tolerance=fit_tolerance,
                              allow_outside_inputs=allow_outside_inputs)
    options.check_paths()
    rows = inspect_path(path, options=options)
    Console(width=None if sys.stdout.isatty() else 200).print(report_table(rows))  # no wrapping into logs
    bad = [row["error"] for row in rows if row["error"]]
    for message in bad:
        print_error(message)
    if bad:
        raise typer.Exit(2)


@app.command("bake")
def bake_command(
    dataset: Annotated[Path, typer.Argument(help="Dataset folder (generic or THUman2.0 layout), or one subject.")],
    recipe: Annotated[Path, typer.Option("--recipe", help="Recipe TOML, e.g. render_configs/tiny.toml.")],
    out: Annotated[Path, typer.Option("--out", help="Shard folder to write (or to resume).")],
    workers: WorkersOption = None,
    allow_failures: Annotated[bool, typer.Option(
        "--allow-failures", help="Exit 0 even when some subjects failed (they are listed in the manifest).")] = False,
    max_tasks_per_child: Annotated[int | None, typer.Option("--max-tasks-per-child", min=1, help=(
        "Replace a worker process after this many subjects (default: the recipe's bake.recycle_after)."))] = None,
    log: Annotated[Path | None, typer.Option(
        "--log", help="Run log (times, hosts); default: OUT.bake-log.jsonl beside the folder.")] = None,
    engine: EngineOption = "local",
    scheduler: SchedulerOption = None,
    gpu: GpuOption = False,
    retries: RetriesOption = None,
    smplx_model: SmplxModelOption = None,
    smplx_dir: SmplxDirOption = None,
    allow_outside_inputs: AllowOutsideOption = False,
) -> None:
    """Render and sample every subject into one checksummed shard each, then write manifest.json."""
    from rich.markup import escape

    from datagen.run.bake import bake

    run_on = engine_options(engine, workers, scheduler, gpu, retries, max_tasks_per_child)
    options = subject_options(smplx_model, smplx_dir, allow_outside_inputs=allow_outside_inputs)
    statuses = []
    if engine == "dask":
        from datagen.run.engine import EngineEvents
        from datagen.run.progress import LiveProgress

        with LiveProgress() as live:
            result = bake(dataset, recipe, out, engine=run_on, log_path=log,
                          events=EngineEvents(live.cluster, live.submitted, live.retry), on_plan=live.plan,
                          on_status=lambda s: (statuses.append(s), live.finished(s)), subject_options=options)
        typer.echo(live.tally.summary())
        warn_mesh_fallbacks(statuses)
        _bake_outcome(result, allow_failures)
        return
    from datagen.core.progress_bar import progress_bar

    with progress_bar("{task.fields[last]}") as progress:
        bar = progress.add_task("baking", total=None, last="")

        def on_plan(plan) -> None:
            progress.update(bar, total=plan.total - plan.done, last=f"({plan.done} already done)")
            if plan.damaged:
                progress.console.print(plan.damaged_note(), markup=False, highlight=False)

        def on_status(status) -> None:
            statuses.append(status)
            note = f"{status.subject_id} {status.seconds:.1f}s" if status.ok else f"{status.subject_id} FAILED"
            progress.update(bar, advance=1, last=note)
            if status.state == "failed":  # escaped: an error may quote a TOML table, e.g. "[body]"
                progress.console.print(f"[red]failed[/red] {escape(f'{status.subject_id}: {status.error}')}",
                                       markup=True, highlight=False)

        result = bake(dataset, recipe, out, engine=run_on, log_path=log, on_plan=on_plan, on_status=on_status,
                      subject_options=options)
    warn_mesh_fallbacks(statuses)
    _bake_outcome(result, allow_failures)


def _bake_outcome(result, allow_failures: bool) -> None:
    typer.echo(f"{result.baked} baked, {result.skipped} already done, {len(result.failures)} failed "
               f"of {result.subjects} subjects -> {result.manifest} (log: {result.log})")
    if result.failures and not allow_failures:
        fail(f"{len(result.failures)} of {result.subjects} subjects failed (see 'failures' in {result.manifest}); "
             "pass --allow-failures to accept", code=1)


@app.command("verify")
def verify_command(
    shards: Annotated[Path, typer.Argument(help="Shard folder (with manifest.json).")],
) -> None:
    """Check every shard's size, SHA-256, members and record counts against the manifest and indexes."""
    from datagen.shards.verify import verify_shards

    report = verify_shards(shards)
    for problem in report.problems:
        print_error(problem)
    typer.echo(f"{report.shards} shards, {report.members} members, {report.records} records, "
               f"{report.bytes / 1e6:.1f} MB: {'OK' if report.ok else f'{len(report.problems)} problems'}")
    if not report.ok:
        raise typer.Exit(1)


@app.command("export")
def export_command(
    shards: Annotated[Path, typer.Argument(help="Shard folder (with manifest.json).")],
    out: Annotated[Path, typer.Argument(help="Folder to write the layout into.")],
    format: Annotated[str, typer.Option("--format", help="pifu | icon (docs/export.md).")],
    val: Annotated[str, typer.Option("--val", help="Comma-separated held-out subject ids (val.txt).")] = "",
    load_size: Annotated[int, typer.Option("--load-size", help="PIFu's --loadSize: the side of RENDER/MASK.")] = 512,
) -> None:
    """Write the shards in PIFu's or ICON's own folder layout, ready for their dataloaders."""
    from datagen.export import export

    def report(sid, result) -> None:
        line = f"failed: {result.failures[sid]}" if sid in result.failures else "ok"
        typer.echo(f"{sid}: {line} ({result.seconds[sid]:.2f} s)")

    ids = tuple(s.strip() for s in val.split(",") if s.strip())
    result = export(shards, out, format, val=ids, load_size=load_size, progress=report)
    for note in dict.fromkeys(result.notes):
        typer.echo(f"note: {note}")
    per = sum(result.seconds.values()) / max(len(result.seconds), 1)
    typer.echo(f"{len(result.subjects)} subjects exported ({per:.2f} s per subject), {len(result.failures)} failed; "
               f"summary in {result.out / 'export.json'}")
    if result.failures:
        raise typer.Exit(1)


@app.command("render")
def render_command(
    path: Annotated[Path, typer.Argument(help="One subject (folder, subject.toml, scan file) or a dataset folder.")],
    recipe: Annotated[Path, typer.Option("--recipe", help="Recipe TOML, e.g. render_configs/preview.toml.")],
    out: Annotated[Path, typer.Option("--out", help="Folder to write OUT/{subject id}/view_NNNN.* into.")],
    backend: Annotated[Literal[BACKENDS] | None, typer.Option(
        "--backend", help="mitsuba | pyrender (default: the recipe's [render] backend).")] = None,
    views: Annotated[str | None, typer.Option(
        "--views", help="Comma-separated view indices, e.g. 0,90,180 (with 360 views index k is yaw k degrees).")] = None,
    smplx_model: SmplxModelOption = None,
    smplx_dir: SmplxDirOption = None,
    allow_outside_inputs: AllowOutsideOption = False,
    workers: WorkersOption = None,
    engine: EngineOption = "local",
    scheduler: SchedulerOption = None,
    gpu: GpuOption = False,
    retries: RetriesOption = None,
) -> None:
    """Render every view of every subject to loose files (PNG, OpenEXR, JSON); exit 1 if any subject failed."""
    from rich.markup import escape

    from datagen.core.atomic import check_output_folder
    from datagen.core.progress_bar import progress_bar
    from datagen.run.recipe import load_recipe
    from datagen.run.render_batch import count_views, render_path
    from datagen.subjects.load import discover

    run_on = engine_options(engine, workers, scheduler, gpu, retries)
    check_output_folder(out)
    parsed = load_recipe(recipe)
    picked = None if views is None else list(parse_numbers(views, "--views", int))
    per_subject = count_views(parsed, picked)
    total = len(discover(path)) * per_subject
    failed = []
    with progress_bar("{task.fields[rate]} views/s") as progress:
        bar = progress.add_task("rendering", total=total, rate="-")

        def on_subject(s) -> None:
            task = progress.tasks[bar]
            progress.update(bar, advance=per_subject, description=s.subject_id,
                            rate=f"{task.speed:.1f}" if task.speed else "-")
            if s.state == "skipped":
                progress.console.print(f"{s.subject_id}: already rendered ({s.views} views), skipped", highlight=False)
            elif s.ok:
                repaired = s.details.get("repaired_pixels", 0)
                rate = s.views / s.seconds if s.seconds > 0 else 0.0
                progress.console.print(
                    f"{s.subject_id}: {s.views} views in {s.seconds:.1f} s ({rate:.2f} views/s), "
                    f"{s.bytes / 1e6:.1f} MB, {s.details.get('backend', '')}"
                    + (f", {repaired} NaN pixels zeroed" if repaired else ""), highlight=False)
            else:
                failed.append(s)
                progress.console.print(f"[red]failed[/red] {escape(f'{s.subject_id}: {s.error}')}", markup=True,
                                       highlight=False)  # escaped: an error may quote a TOML table, e.g. "[body]"

        options = subject_options(smplx_model, smplx_dir, allow_outside_inputs=allow_outside_inputs)
        echo = functools.partial(progress.console.print, markup=False, highlight=False)
        summaries = render_path(path, parsed, out, backend=backend, views=picked, on_subject=on_subject,
                                subject_options=options, engine=run_on, events=engine_events(echo))
    warn_mesh_fallbacks(summaries)
    typer.echo(f"{sum(s.ok for s in summaries)} of {len(summaries)} subjects rendered -> {out}")
    if failed:
        fail(f"{len(failed)} of {len(summaries)} subjects failed", code=1)


@app.command("preview")
def preview_command(
    path: Annotated[Path, typer.Argument(help="A `datagen render` output folder (or one subject's folder in it).")],
    out: Annotated[Path, typer.Option("--out", help="Contact sheet PNG to write.")],
    columns: Annotated[int, typer.Option("--columns", min=1, help="Views per subject (evenly spaced).")] = (
        SHEET_COLUMNS),
    size: Annotated[int, typer.Option("--size", min=16, help="Thumbnail size in pixels.")] = THUMB_SIZE,
) -> None:
    """Write a contact sheet: a grid of rendered views with the masks outlined."""
    from datagen.render.preview import contact_sheet

    info = contact_sheet(path, out, columns=columns, size=size)
    typer.echo(f"{info['views']} views of {info['subjects']} subjects -> {info['path']}")


@app.command("synth")
def synth_command(
    out: Annotated[Path, typer.Option("--out", help="Dataset folder to write OUT/synth_NNNN/ into (or to resume).")],
    count: Annotated[int, typer.Option("--count", min=1, help="Number of subjects.")] = 4,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Base seed; subject i uses the generator [seed, i].")] = 0,
    defects: Annotated[str, typer.Option(
        "--defects", help="Traits of real scans to add, comma-separated: holes, fragments, non_manifold, seams "
        "(vertices split at texture seams), normals (vn in the OBJ), self_intersecting (limbs pass into the torso), "
        "units_cm / units_mm (files in cm / mm, declared), units_undeclared; deliberately wrong, for negative tests: "
        "wrong_units (mm declared as m), wrong_up (z-up declared as y). 'all' = every realistic one "
        "(holes..self_intersecting + units_cm: loads and bakes); 'none'.")] = "none",
    holes: Annotated[bool, typer.Option("--holes", help="Delete patches of faces (same as --defects holes).")] = False,
    fragments: Annotated[bool, typer.Option("--fragments", help="Add small floating fragments.")] = False,
    non_manifold: Annotated[bool, typer.Option("--non-manifold", help="Add edges shared by three faces.")] = False,
    texture_size: Annotated[int, typer.Option("--texture-size", help="Texture atlas side in texels.")] = (
        SynthOptions.texture_size),
    edge_length: Annotated[float, typer.Option(
        "--edge-length", help="Longest body-shell edge in metres (smaller: denser scan).")] = SynthOptions.edge_length,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Regenerate subjects already in OUT.")] = False,
    style: Annotated[str, typer.Option("--style", help="Outfits: default | loose (only long dresses and skirts, "
                                       "coats, wide trousers, long hair: cloth far from the body).")] = "default",
) -> None:
    """Synthesise clothed ANNY people with exact body fits, in the generic subject layout."""
    from datagen.synth.generate import parse_defects, synthesize_dataset

    chosen = parse_defects(defects) | {n for n, on in
                                       (("holes", holes), ("fragments", fragments), ("non_manifold", non_manifold)) if on}
    options = SynthOptions(defects=tuple(sorted(chosen)), texture_size=texture_size, edge_length=edge_length,
                           overwrite=overwrite, style=style)

    def on_subject(path: Path, seconds: float, reused: bool) -> None:
        typer.echo(f"{path.name}: {'already there, kept' if reused else f'{seconds:.1f} s'}")

    paths = synthesize_dataset(out, count, seed, options, on_subject=on_subject)
    typer.echo(f"{len(paths)} subjects -> {out}")


@app.command("align")
def align_command(
    dataset: Annotated[Path, typer.Argument(help="Dataset folder (generic or THUman2.0 layout), or one subject.")],
    out: Annotated[Path, typer.Option("--out", help="Folder for the aligned fits (OUT/{id}/body_aligned.*).")],
    pose: Annotated[bool, typer.Option("--pose/--no-pose", help=(
        "Also fit pose and shape (ANNY parameter fits only; other fits are aligned rigidly, and say so)."))] = False,
    quick: Annotated[bool, typer.Option("--quick", help="Fewer views, lower resolution: a quick look.")] = False,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the renderer's sample patterns.")] = AlignSettings.seed,
    smplx_model: SmplxModelOption = None,
    smplx_dir: SmplxDirOption = None,
    allow_outside_inputs: AllowOutsideOption = False,
    workers: WorkersOption = None,
    engine: EngineOption = "local",
    scheduler: SchedulerOption = None,
    gpu: GpuOption = False,
    retries: RetriesOption = None,
) -> None:
    """Align each body fit to its scan (Mitsuba silhouettes + 3D term); refuse fits that get worse.

    Exit codes: 0 every fit aligned, 1 a subject failed, 3 none failed but a fit was refused, 2 bad arguments.
    """
    from dataclasses import replace

    from datagen.core.atomic import check_output_folder
    from datagen.fit.align import quick_settings
    from datagen.run.align_batch import RESULTS, align_dataset, exit_code, outcome, summary_entry

    run_on = engine_options(engine, workers, scheduler, gpu, retries)
    check_output_folder(out)
    settings = replace(quick_settings() if quick else AlignSettings(), pose=pose, seed=seed)

    def report(status) -> None:
        s = summary_entry(status)
        figures = (f"IoU {s['before_iou']:.3f} -> {s['after_iou']:.3f}, body-to-scan {s['before_distance_cm']:.2f} "
                   f"-> {s['after_distance_cm']:.2f} cm, {s['seconds']:.1f} s" if s["before_iou"] is not None else "")
        typer.echo(f"{s['id']}: {s['status']}" + (f" ({figures})" if figures else "")
                   + (f": {s['message']}" if s["message"] else ""))

    statuses = align_dataset(dataset, out, settings, progress=report, engine=run_on, events=engine_events(typer.echo),
                             subject_options=subject_options(smplx_model, smplx_dir,
                                                             allow_outside_inputs=allow_outside_inputs))
    warn_mesh_fallbacks(statuses)
    counts = {k: sum(outcome(s) == k for s in statuses) for k in RESULTS}
    typer.echo(", ".join(f"{v} {k}" for k, v in counts.items()) + f"; summary in {out / 'alignment.json'}")
    if exit_code(statuses):
        raise typer.Exit(exit_code(statuses))


def main() -> None:
    run_app(app)


if __name__ == "__main__":
    main()
