#!/usr/bin/env python
"""Does it learn? Synthetic subjects -> bake -> train `light` variants -> evaluate held-out subjects.

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_train.py [--train 24] [--test 6] [--epochs 30]

Prints (and writes OUT/bench_train.md / .json):
- records/s of the loader alone (one epoch, no model) against steps/s (and records/s) of the model alone
  (forward + backward + Adam on one batch held in memory): the loader must not be the bottleneck;
- per variant (full SeSDF, without SeSDF, 2D only): training time, last loss, and the eval table means
  (single-view reconstructions from the views at 0, 45, ..., 315 degrees), and whether the paper's
  ordering full < without SeSDF < 2D only holds for Chamfer and P2S.
Synthesis and baking are skipped when already complete in OUT (both resume); training runs go to
OUT/runs/VARIANT and are reused when finished (delete them to retrain).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

VARIANTS = {
    "full": {},
    "without_sesdf": {"model": {"use_sesdf": False}},
    "without_encoding": {"model": {"distance_encoding": False}},
    "2d_only": {"model": {"use_3d": False}},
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


def prepare_data(
    out: Path, n_train: int, n_test: int, views: int, size: int, sets: int, workers: int, extra_recipe: str = ""
):
    """Synthesise (or reuse) the subjects and bake train/test shards; `extra_recipe` is appended to the recipe."""
    from datagen.run.bake import bake
    from datagen.subjects.prepare import SubjectOptions
    from datagen.synth.generate import SynthOptions, synthesize_dataset

    t0 = time.perf_counter()
    folders = synthesize_dataset(
        out / "subjects", n_train + n_test, seed=0, options=SynthOptions(texture_size=512)
    )
    t_synth = time.perf_counter() - t0
    splits = {"train": folders[:n_train], "test": folders[n_train:]}
    recipe = out / "recipe.toml"
    recipe.write_text(RECIPE.format(views=views, size=size, sets=sets) + extra_recipe)
    shards, t_bake = {}, 0.0
    for name, members in splits.items():
        split_dir = out / f"{name}_subjects"
        split_dir.mkdir(parents=True, exist_ok=True)
        # The split folders link to the synthesised subjects, which lie outside them: allowed explicitly.
        linked = SubjectOptions(allow_outside_inputs=True)
        for f in members:
            link = split_dir / f.name
            if not link.exists():
                link.symlink_to(f.resolve(), target_is_directory=True)
        t0 = time.perf_counter()
        result = bake(split_dir, recipe, out / f"{name}_shards", workers=workers, subject_options=linked)
        t_bake += time.perf_counter() - t0
        if result.failures:
            raise SystemExit(f"bake failures: {result.failures}")
        shards[name] = out / f"{name}_shards"
    return shards, {"synth_s": t_synth, "bake_s": t_bake}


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("out/bench_train"))
    ap.add_argument("--train", type=int, default=24)
    ap.add_argument("--test", type=int, default=6)
    ap.add_argument("--views", type=int, default=40, help="rendered views per subject (40 = 9 degrees apart)")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--sets", type=int, default=2, help="sample sets per subject")
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--steps", type=int, default=None, help="train this many steps instead of --epochs")
    ap.add_argument("--variants", default="full,without_sesdf,2d_only")
    ap.add_argument("--eval-resolution", type=int, default=48)
    ap.add_argument("--eval-samples", type=int, default=5000)
    ap.add_argument("--yaws", default="0,45,90,135,180,225,270,315")
    ap.add_argument("--bake-workers", type=int, default=2)
    ap.add_argument("--paper-step", action="store_true", help="only time the paper preset (batch 1) and exit")
    ap.add_argument("--lr-step-epochs", type=int, default=None, help="override train.lr_step_epochs")
    ap.add_argument(
        "--tag", default="", help="runs go to OUT/runs/TAG<variant> (keeps other schedules' runs)"
    )
    args = ap.parse_args()

    import torch

    from sesdf.config import load_config
    from sesdf.evaluate import eval_settings, evaluate
    from sesdf.model import SeSDFNet, count_parameters
    from sesdf.train import train

    args.out.mkdir(parents=True, exist_ok=True)
    shards, prep = prepare_data(
        args.out, args.train, args.test, args.views, args.size, args.sets, args.bake_workers
    )
    if args.paper_step:
        print(
            f"paper preset, batch 1, 5,000 + 5,000 points, 512x512 input: {json.dumps(paper_step(shards['train']))}"
        )
        return
    print(f"data: {args.train} train + {args.test} test subjects, {args.views} views at {args.size}px, "
          f"synth {prep['synth_s']:.0f} s, bake {prep['bake_s']:.0f} s (skipped when already done)")  # fmt: skip
    base = load_config("light")
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, cpu count {os.cpu_count()}")
    rec_s, startup = loader_rate(shards["train"], base)
    steps_s, model_rec_s = model_rate(shards["train"], base)
    print(f"loader alone: {rec_s:.1f} records/s ({base.data.workers} worker(s), {startup:.1f} s to the first batch); "
          f"model alone (full, light): "
          f"{steps_s:.2f} steps/s = {model_rec_s:.1f} records/s (batch {base.data.batch_size})")  # fmt: skip
    results = {"prep": prep, "loader_records_per_s": rec_s, "loader_startup_s": startup, "model_steps_per_s": steps_s,
               "model_records_per_s": model_rec_s, "variants": {}}  # fmt: skip
    yaws = tuple(float(y) for y in args.yaws.split(","))
    for name in args.variants.split(","):
        overrides = dict(VARIANTS[name])
        if args.lr_step_epochs:
            overrides["train"] = {"lr_step_epochs": args.lr_step_epochs}
        cfg = load_config("light", overrides=overrides)
        run = args.out / "runs" / f"{args.tag}{name}"
        t0 = time.perf_counter()
        done = (run / "done.json").is_file()
        if not done:
            r = train(shards["train"], run, cfg, steps=args.steps, epochs=None if args.steps else args.epochs,
                      resume=(run / "config.toml").exists(), progress=False)  # fmt: skip
            (run / "done.json").write_text(
                json.dumps({"step": r.step, "seconds": r.seconds, "losses": r.losses})
            )
        info = json.loads((run / "done.json").read_text())
        t_train = info["seconds"]
        ecfg, rcfg = eval_settings(
            run, resolution=args.eval_resolution, samples=args.eval_samples, yaws_deg=yaws
        )
        t0 = time.perf_counter()
        report = evaluate(run, shards["test"], run / "eval", ecfg, rcfg)
        t_eval = time.perf_counter() - t0
        m = report.mean()
        empty = sum(r.empty for r in report.rows)
        results["variants"][name] = {"params": count_parameters(SeSDFNet(cfg.model)), "steps": info["step"],
                                     "train_s": t_train, "eval_s": t_eval, "last_loss": info["losses"].get("total"),
                                     "empty": empty, **m}  # fmt: skip
        print(f"{name}: {info['step']} steps in {t_train:.0f} s; eval {t_eval:.0f} s; Chamfer {m['chamfer_cm']:.3f} "
              f"P2S {m['p2s_cm']:.3f} NC {m['normal_consistency']:.3f} ({empty} empty reconstructions)")  # fmt: skip
    lines = [
        f"`light` preset, {args.train} train / {args.test} held-out synthetic subjects, {args.views} views "
        f"at {args.size}px; eval: single view from each of {len(yaws)} yaws, grid {args.eval_resolution}, "
        f"{args.eval_samples} samples; Chamfer / P2S in cm.",
        "",
        "| variant | params | steps | train (s) | eval (s) | last loss | Chamfer | P2S | NC | empty |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, v in results["variants"].items():
        lines.append(f"| {name} | {v['params']:,d} | {v['steps']} | {v['train_s']:.0f} | {v['eval_s']:.0f} | "
                     f"{v['last_loss']:.4f} | {v['chamfer_cm']:.3f} | {v['p2s_cm']:.3f} | "
                     f"{v['normal_consistency']:.3f} | {v['empty']} |")  # fmt: skip
    v = results["variants"]
    if {"full", "without_sesdf", "2d_only"} <= set(v):
        for k in ("chamfer_cm", "p2s_cm"):
            holds = v["full"][k] < v["without_sesdf"][k] < v["2d_only"][k]
            lines.append("")
            lines.append(
                f"paper ordering full < without SeSDF < 2D only on {k}: {'holds' if holds else 'does NOT hold'}"
            )
    lines.append("")
    lines.append(f"loader alone {rec_s:.1f} records/s ({startup:.1f} s start-up) vs model alone "
                 f"{model_rec_s:.1f} records/s ({steps_s:.2f} steps/s); load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    text = "\n".join(lines)
    print(text)
    (args.out / f"bench_train{args.tag}.md").write_text(text + "\n")
    (args.out / f"bench_train{args.tag}.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
