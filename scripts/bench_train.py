#!/usr/bin/env python
"""Does it learn, and does SeSDF matter? Synthetic subjects -> bake -> train `light` variants over seeds ->
evaluate held-out subjects with their exact and (optionally) perturbed fits.

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_train.py [--train 24] [--test 6] [--epochs 50]
    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_train.py --style loose --fits exact,perturbed \
        --variants full,without_sesdf,without_encoding,2d_only --seeds 0,1,2      # the ablation (issue 14)

Prints (and writes OUT/bench_train{TAG}.md / .json):
- records/s of the loader alone against steps/s of the model alone (`--rates`): the loader must not be the
  bottleneck;
- per body fit used at test time, one table: each variant's ICON Chamfer / P2S / normal error and G_s normal
  consistency as mean +- std over the seeds (scripts/learning_table.py), the body fit alone scored through
  the same extraction, and the extraction floor; then whether the paper's ordering full < without SeSDF <
  2D only holds, a difference inside the spread counting as none.
`--style loose` makes every subject with `datagen synth --style loose` (cloth far from the body). Synthesis
and baking resume; runs go to OUT/runs/TAG{variant}_s{seed} and are reused when finished (delete to retrain);
each evaluation's means are kept beside its run (eval_{fit}_r{grid}_yaws{...}/means.json) and reused too.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))  # learning_table

# The SeSDF forms, spelled out so that a variant means the same model whatever the preset's default: HEAD is the
# `light` preset before session 10 (n from a head of f_sd, the occupancy prior from the body's d'), GRADIENT since
# (n the gradient of the evolved d, the prior from that d; docs/sesdf.md "Normals of the SeSDF").
HEAD = {"sdf_normals": "head", "occupancy_prior_from": "body"}
GRADIENT = {"sdf_normals": "gradient", "occupancy_prior_from": "evolved"}

VARIANTS = {
    "full": {},  # the preset as committed (GRADIENT since session 10)
    "without_sesdf": {"model": {"use_sesdf": False}},
    "without_encoding": {"model": {"distance_encoding": False}},
    "2d_only": {"model": {"use_3d": False}},
    # The preset before session 10, and the variants tried on it (their tables in docs/benchmarks.md).
    "full_head_normals": {"model": HEAD},
    # The occupancy prior off (docs/sesdf.md "Occupancy prior"): the form before issue 14.
    "full_without_prior": {"model": {**HEAD, "occupancy_prior_m": 0.0}},
    # The prior read from the SeSDF's evolved d instead of the body's d' (the default before the loose split).
    "full_evolved_prior": {"model": {**HEAD, "occupancy_prior_from": "evolved"}},
    "without_sesdf_without_prior": {"model": {"use_sesdf": False, "occupancy_prior_m": 0.0}},
    # d supervised off the surface too (L_off, docs/sesdf.md "Off-surface SDF"); with the prior from d' or d.
    "full_off_surface": {"loss": {"lambda_off": 10.0}, "model": HEAD},
    "full_off_surface_evolved_prior": {"loss": {"lambda_off": 10.0}, "model": {**HEAD, "occupancy_prior_from": "evolved"}},
    # A softer prior (logits = f_o - d'/5 cm): far from the body f_o can overturn it with smaller logits.
    "full_soft_prior": {"model": {**HEAD, "occupancy_prior_m": 0.05}},
    "without_sesdf_soft_prior": {"model": {"use_sesdf": False, "occupancy_prior_m": 0.05}},
    # n = the gradient of d: L_r is the eikonal term on d, so d is an SDF off the surface as well; with the prior
    # from d' or from that d (GRADIENT, the preset since session 10).
    "full_gradient_normals": {"model": {**GRADIENT, "occupancy_prior_from": "body"}},
    "full_gradient_normals_evolved_prior": {"model": GRADIENT},
    # The direct form (f_sd predicts d itself, not a change of d'), n from its gradient: the residual form tested.
    "full_direct_gradient_normals": {"model": {**GRADIENT, "sdf_residual": False, "occupancy_prior_from": "body"}},
    # The eikonal weight 10x (lambda_r 1): L_r stayed at 0.22-0.28 with the default 0.1 (loss weights tested).
    "full_gradient_normals_evolved_prior_eikonal": {"model": GRADIENT, "loss": {"lambda_r": 1.0}},
    # Trained on the exact fit or a perturbed copy, uniformly (ICON's augmentation; scripts/bench_perturb.py).
    "full_mixed_fits": {"data": {"body_fit": "mixed"}},  # on the preset, as "full" is
}

RECIPE = """name = "bench-train-light"
seed = 0
[render]
views = {views}
width = {size}
height = {size}
spp = 2
aovs = []
[sample]
surface_points = 5000
occupancy_points = 5000
sample_sets = {sets}
"""
# ICON-style perturbed copies of every fit (the [perturb] section's defaults, render_configs/loose_heldout.toml's
# noise): the perturbed rows test with copy 0; `data.body_fit = "mixed"` trains on the exact fit or any copy.
PERTURBED_COPIES = """
[perturb]
enabled = true
copies = {copies}
"""


def prepare_data(
    out: Path, n_train: int, n_test: int, views: int, size: int, sets: int, workers: int, extra_recipe: str = "",
    style: str = "default", test_from: int | None = None,
):  # fmt: skip
    """Synthesise (or reuse) the subjects and bake train/test shards; `extra_recipe` is appended to the recipe.
    The held-out subjects are synth indices test_from .. test_from + n_test - 1 (default: right after the training
    ones); the training split is the other n_train of the first n_train + n_test, so a larger training split can
    keep the held-out subjects of a smaller one."""
    start = n_train if test_from is None else test_from  # 0..n_train: check_data_arguments
    t0 = time.perf_counter()
    folders = synthesize(out, n_train + n_test, style)
    t_synth = time.perf_counter() - t0
    splits = {"train": folders[:start] + folders[start + n_test:], "test": folders[start:start + n_test]}
    (out / "recipe.toml").write_text(RECIPE.format(views=views, size=size, sets=sets) + extra_recipe)
    t0 = time.perf_counter()
    shards = {name: bake_split(out, name, members, workers) for name, members in splits.items()}
    return shards, {"synth_s": t_synth, "bake_s": time.perf_counter() - t0}


def synthesize(out: Path, count: int, style: str) -> list[Path]:
    """Synthetic subjects 0..count-1 in OUT/subjects (the ones already there reused): the benchmarks' settings."""
    from datagen.synth.generate import SynthOptions, synthesize_dataset

    return synthesize_dataset(out / "subjects", count, seed=0, options=SynthOptions(texture_size=512, style=style))


def bake_split(out: Path, name: str, members: list[Path], workers: int) -> Path:
    """Link `members` into OUT/{name}_subjects and bake them with OUT/recipe.toml into OUT/{name}_shards (resumed
    when done); a failed subject stops the benchmark."""
    from datagen.run.bake import bake
    from datagen.subjects.prepare import SubjectOptions

    split_dir = out / f"{name}_subjects"
    split_dir.mkdir(parents=True, exist_ok=True)
    for f in members:
        link = split_dir / f.name
        if not link.exists():
            link.symlink_to(f.resolve(), target_is_directory=True)
    # The split folder links to the synthesised subjects, which lie outside it: allowed explicitly.
    linked = SubjectOptions(allow_outside_inputs=True)
    result = bake(split_dir, out / "recipe.toml", out / f"{name}_shards", workers=workers, subject_options=linked)
    if result.failures:
        raise SystemExit(f"bake failures: {result.failures}")
    return out / f"{name}_shards"


def loader_rate(shards: Path, cfg, epochs: int = 3) -> tuple[float, float]:
    """Steady-state records/s (from the first batch on, over `epochs` epochs) and the start-up seconds."""
    from sesdf.data import ShardLoader

    t0 = time.perf_counter()
    first, n = None, 0
    with ShardLoader(shards, cfg) as loader:
        for _ in range(epochs):
            for b in loader.epoch_batches():
                if first is None:
                    first = time.perf_counter()
                else:
                    n += len(b["ids"])
        return n / (time.perf_counter() - first), first - t0


def model_rate(shards: Path, cfg, steps: int = 5) -> tuple[float, float]:
    import torch

    from sesdf.data import Batch, ShardLoader
    from sesdf.model import SeSDFNet
    from sesdf.train import build_optimiser, loss_terms

    with ShardLoader(shards, cfg) as loader:
        batch = Batch.from_arrays(next(iter(loader.epoch_batches())))
    torch.manual_seed(0)
    model = SeSDFNet(cfg.model)
    opt, _ = build_optimiser(model, cfg)
    times = []
    for _ in range(steps + 1):
        t0 = time.perf_counter()
        opt.zero_grad()
        loss_terms(model, batch, cfg)["total"].backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    per_step = sorted(times[1:])[len(times[1:]) // 2]  # median, first (warm-up) step dropped
    return 1.0 / per_step, batch.size / per_step


def paper_step(shards: Path, steps: int = 2) -> dict:
    """The `paper` preset unchanged but for batch size 1 and an in-process loader: seconds per
    training step and peak resident memory on this machine (CPU here; the same code runs on CUDA)."""
    import resource

    import torch

    from sesdf.config import load_config, resolve_device
    from sesdf.data import Batch, ShardLoader
    from sesdf.model import SeSDFNet
    from sesdf.train import build_optimiser, loss_terms

    cfg = load_config("paper", overrides={"data": {"batch_size": 1, "workers": 0}})
    device = resolve_device(cfg.train.device)
    with ShardLoader(shards, cfg) as loader:
        batch = Batch.from_arrays(next(iter(loader.epoch_batches()))).to(device)
    model = SeSDFNet(cfg.model).to(device)
    opt, _ = build_optimiser(model, cfg)
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        opt.zero_grad()
        loss = loss_terms(model, batch, cfg)["total"]
        loss.backward()
        opt.step()
        if device.type == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out = {
        "device": str(device),
        "seconds_per_step": min(times),
        "peak_rss_mb": peak,
        "loss": float(loss.detach()),
    }
    if device.type == "cuda":
        out["peak_cuda_mb"] = torch.cuda.max_memory_allocated() / 2**20
    return out


def train_run(shards: Path, run: Path, name: str, seed: int, args) -> dict:
    """Train one variant at one seed into `run` (reused when its done.json exists); its done record."""
    from sesdf.config import load_config
    from sesdf.train import train

    overrides = {**VARIANTS[name], "train": {"seed": seed}}
    if args.lr_step_epochs:
        overrides["train"]["lr_step_epochs"] = args.lr_step_epochs
    cfg = load_config("light", overrides=overrides)
    if not (run / "done.json").is_file():
        r = train(shards, run, cfg, steps=args.steps, epochs=None if args.steps else args.epochs,
                  resume=(run / "config.toml").exists(), progress=False)  # fmt: skip
        (run / "done.json").write_text(json.dumps({"step": r.step, "seconds": r.seconds, "losses": r.losses}))
    return json.loads((run / "done.json").read_text())


def eval_run(run: Path, test: Path, fit: str, args, yaws: tuple[float, ...], split: str = "") -> dict:
    """One run's evaluation means (model, body-only row, floor) on the `test` shards, reused from its means.json
    when present; `split` names a held-out set other than the benchmark's own in the evaluation folder."""
    from sesdf.evaluate import eval_settings, evaluate

    ecfg, rcfg = eval_settings(run, resolution=args.eval_resolution, samples=args.eval_samples, yaws_deg=yaws,
                               body_fit=fit, normal_image_size=args.normal_image_size)  # fmt: skip
    out = run / f"eval_{split}{fit}_r{rcfg.resolution}_yaws{'-'.join(f'{y:g}' for y in yaws)}"
    cached = out / "means.json"
    if cached.is_file():
        return json.loads(cached.read_text())
    t0 = time.perf_counter()
    report = evaluate(run, test, out, ecfg, rcfg)
    means = {"model": report.mean(), "body": report.body_mean(), "floor_mm": float(np.mean(report.floor_mm)),
             "empty": sum(r.empty for r in report.rows), "eval_s": time.perf_counter() - t0,
             "resolution": rcfg.resolution}  # fmt: skip
    cached.write_text(json.dumps(means, indent=1))
    return means


def add_data_arguments(ap: argparse.ArgumentParser) -> None:
    """The options `prepare_data` reads (subjects, outfits, recipe size, bake workers): every benchmark on this
    data takes the same ones."""
    ap.add_argument("--style", default="default", choices=("default", "loose"), help="the synthetic outfits")
    ap.add_argument("--train", type=int, default=24)
    ap.add_argument("--test", type=int, default=6)
    ap.add_argument("--views", type=int, default=40, help="rendered views per subject (40 = 9 degrees apart)")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--sets", type=int, default=2, help="sample sets per subject")
    ap.add_argument("--bake-workers", type=int, default=2)
    ap.add_argument(
        "--test-from", type=int, default=None, metavar="K",
        help="held-out subjects are synth indices K..K+test-1 (default: --train): a larger --train keeps the "
        "held-out subjects of a smaller split with --test-from set to that split's --train",
    )  # fmt: skip


def check_data_arguments(ap: argparse.ArgumentParser, args: argparse.Namespace) -> argparse.Namespace:
    """add_data_arguments' cross-checks, as one-line parser errors before anything is written."""
    if args.test_from is not None and not 0 <= args.test_from <= args.train:
        ap.error(f"--test-from must lie in 0..{args.train} (the held-out subjects must be among the synthesised)")
    return args


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=None, help="default out/bench_train (out/bench_train_loose)")
    add_data_arguments(ap)
    ap.add_argument("--epochs", type=int, default=50)
    ap.add_argument("--steps", type=int, default=None, help="train this many steps instead of --epochs")
    ap.add_argument("--variants", default="full,without_sesdf,2d_only")
    ap.add_argument("--seeds", default="0,1,2", help="train.seed values: every cell is mean +- std over them")
    ap.add_argument(
        "--fits", default="exact", help="test-time body fits: exact and/or perturbed (ICON's noise)"
    )
    ap.add_argument("--eval-resolution", type=int, default=None, help="default: the preset's (light: 128)")
    ap.add_argument("--eval-samples", type=int, default=5000)
    ap.add_argument("--yaws", default="0,45,90,135,180,225,270,315")
    ap.add_argument("--normal-image-size", type=int, default=None, help="ICON normal images (default: 512)")
    ap.add_argument(
        "--report-only", action="store_true", help="tabulate the finished runs only (train nothing)"
    )
    ap.add_argument("--rates", action="store_true", help="also time the loader alone against the model alone")
    ap.add_argument("--paper-step", action="store_true", help="only time the paper preset (batch 1) and exit")
    ap.add_argument("--lr-step-epochs", type=int, default=None, help="override train.lr_step_epochs")
    ap.add_argument(
        "--tag", default="", help="runs go to OUT/runs/TAG<variant>_s<seed> (keeps other schedules' runs)"
    )
    ap.add_argument(
        "--perturbed-copies", type=int, default=1,
        help="[perturb] copies baked per subject (with perturbed fits or a mixed-fit variant; set before the bake)",
    )  # fmt: skip
    args = check_data_arguments(ap, ap.parse_args(argv))
    out = args.out or Path("out/bench_train" if args.style == "default" else "out/bench_train_loose")

    import torch

    from sesdf.config import load_config
    from sesdf.model import SeSDFNet, count_parameters

    out.mkdir(parents=True, exist_ok=True)
    fits = tuple(args.fits.split(","))
    mixed = any(VARIANTS[v].get("data", {}).get("body_fit") == "mixed" for v in args.variants.split(","))
    extra = PERTURBED_COPIES.format(copies=args.perturbed_copies) if "perturbed" in fits or mixed else ""
    shards, prep = prepare_data(out, args.train, args.test, args.views, args.size, args.sets, args.bake_workers,
                                extra, style=args.style, test_from=args.test_from)  # fmt: skip
    if args.paper_step:
        print(
            f"paper preset, batch 1, 5,000 + 5,000 points, 512x512 input: {json.dumps(paper_step(shards['train']))}"
        )
        return
    print(f"data: {args.train} train + {args.test} test {args.style} subjects, {args.views} views at {args.size}px, "
          f"synth {prep['synth_s']:.0f} s, bake {prep['bake_s']:.0f} s (skipped when already done); "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads", flush=True)  # fmt: skip
    results: dict = {"prep": prep, "args": {k: str(v) for k, v in vars(args).items()}, "runs": {}}
    if args.rates:
        base = load_config("light")
        rec_s, startup = loader_rate(shards["train"], base)
        steps_s, model_rec_s = model_rate(shards["train"], base)
        results |= {"loader_records_per_s": rec_s, "loader_startup_s": startup, "model_steps_per_s": steps_s,
                    "model_records_per_s": model_rec_s}  # fmt: skip
        print(f"loader alone: {rec_s:.1f} records/s ({startup:.1f} s to the first batch); model alone (full, "
              f"light): {steps_s:.2f} steps/s = {model_rec_s:.1f} records/s", flush=True)  # fmt: skip
    yaws = tuple(float(y) for y in args.yaws.split(","))
    seeds = [int(s) for s in args.seeds.split(",")]
    variants = args.variants.split(",")
    for name in variants:  # in the order given: put the comparison that matters first
        for seed in seeds:
            run = out / "runs" / f"{args.tag}{name}_s{seed}"
            if args.report_only and not (run / "done.json").is_file():
                continue
            info = train_run(shards["train"], run, name, seed, args)
            params = count_parameters(SeSDFNet(load_config("light", overrides=VARIANTS[name]).model))
            entry = {"steps": info["step"], "train_s": info["seconds"], "last_loss": info["losses"].get("total"),
                     "params": params}  # fmt: skip
            for fit in fits:
                if fit != "exact" and name == "2d_only" and "exact" in entry:
                    entry[fit] = entry["exact"]  # 2D only reads no body: the fit changes only the grid's box
                    continue
                entry[fit] = eval_run(run, shards["test"], fit, args, yaws)
                m = entry[fit]["model"]
                print(f"{name} seed {seed} ({info['step']} steps, {info['seconds']:.0f} s), {fit} fits: Chamfer "
                      f"{m['icon_chamfer_cm']:.3f} P2S {m['icon_p2s_cm']:.3f} normal err "
                      f"{m['icon_normal_error']:.4f} (eval {entry[fit]['eval_s']:.0f} s)", flush=True)  # fmt: skip
            results["runs"][f"{name}_s{seed}"] = entry
    text = "\n".join(report_lines(results["runs"], variants, seeds, fits, args, yaws))
    print(text)
    (out / f"bench_train{args.tag}.md").write_text(text + "\n")
    (out / f"bench_train{args.tag}.json").write_text(json.dumps(results, indent=1))


def report_lines(
    runs: dict, variants: list[str], seeds: list[int], fits: tuple[str, ...], args, yaws
) -> list[str]:
    """One table per test-time fit, each with the body-only row, the floor and the ordering verdicts."""
    from learning_table import body_stats, markdown_table, ordering_lines, seed_stats

    done = {v: [s for s in seeds if f"{v}_s{s}" in runs] for v in variants}
    variants = [v for v in variants if done[v]]
    first = runs[f"{variants[0]}_s{done[variants[0]][0]}"]
    lines = [
        f"`light` preset, {args.train} train / {args.test} held-out {args.style} synthetic subjects, "
        f"{first['steps']} steps; eval: single views from {len(yaws)} yaws ({args.yaws}), grid "
        f"{first[fits[0]]['resolution']} (coarse to fine), ICON columns against the scan; mean ± std over "
        f"seeds {args.seeds}; normal images at {args.normal_image_size or 512} px."
    ]
    if "2d_only" in variants and len(fits) > 1:
        lines.append("2D only reads no body: its rows for other fits repeat its exact-fit evaluation.")
    for fit in fits:
        stats = {v: seed_stats([runs[f"{v}_s{s}"][fit]["model"] for s in done[v]]) for v in variants}
        body = first[fit]["body"]
        lines += ["", f"Test-time body fit: **{fit}**", ""]
        lines += markdown_table([(v, stats[v], len(done[v])) for v in variants], body, first[fit]["floor_mm"])
        stats["body fit only"] = body_stats(body)
        lines += [""]
        lines += ordering_lines(
            stats, ["full", "without_sesdf", "2d_only"], ("icon_chamfer_cm", "icon_p2s_cm")
        )
        for v in variants:  # every other form of the full model against the ablation too
            if v.startswith("full_") and "without_sesdf" in variants:
                lines += ordering_lines({v: stats[v], "without_sesdf": stats["without_sesdf"]}, [v, "without_sesdf"],
                                        ("icon_chamfer_cm", "icon_p2s_cm"))  # fmt: skip
        for v in variants:  # does each variant beat its own input?
            lines += ordering_lines({v: stats[v], "body fit only": stats["body fit only"]}, [v, "body fit only"],
                                    ("icon_chamfer_cm", "icon_p2s_cm", "icon_normal_error"))  # fmt: skip
    return lines


if __name__ == "__main__":
    from datagen.api import DatagenError

    try:
        main()
    except DatagenError as e:  # a shard folder baked with another recipe, a bad subject: one line, no traceback
        sys.exit(f"bench_train: {e}")
