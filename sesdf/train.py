"""The training loop: shards -> SeSDF model -> checkpoints, in one linear loop.

Run folder: config.toml (the resolved config), metrics.csv (one row per `log_every` steps; plot it with
scripts/plot_metrics.py), step_XXXXXXXX.pt (the last `keep_last` checkpoints). `--steps N` and
`--epochs N` are totals for the run folder, so resuming with a larger N continues the same run, and
training 2N steps equals training N, resuming, and training N more (exactly: same batches, same RNG,
same optimiser and scheduler state).
"""

from __future__ import annotations

import csv
import io
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch

from datagen.errors import ConfigError, DatagenError
from sesdf.checkpoint import (
    atomic_write_text,
    checkpoint_config,
    latest_checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from sesdf.config import SesdfConfig, resolve_device
from sesdf.data import Batch, LoaderPosition, ShardLoader
from sesdf.losses import sesdf_losses, split_prediction
from sesdf.model import SeSDFNet, count_parameters

LOG_FIELDS = (
    "step",
    "epoch",
    "lr",
    "total",
    "L_s",
    "L_o",
    "L_r",
    "d_abs",
    "n_err",
    "records_per_s",
    "seconds",
)


class NonFiniteLoss(DatagenError):
    """The loss became NaN or infinite; training stops at the step that produced it."""


@dataclass
class TrainResult:
    run_dir: Path
    step: int
    epoch: int
    parameters: int
    losses: dict[str, float] = field(default_factory=dict)  # of the last step
    checkpoint: Path | None = None
    seconds: float = 0.0
    records: int = 0


def loss_terms(model: SeSDFNet, batch: Batch, cfg: SesdfConfig) -> dict[str, torch.Tensor]:
    """Forward one batch and return the loss terms (averaged over the supervised hourglass stacks)."""
    body = batch.body_vertices if cfg.model.use_3d else None
    enc = model.encode(batch.images, body)
    stacks = model.supervised_stacks()
    total: dict[str, torch.Tensor] = {}
    for stack in stacks:
        pred = model.query(
            enc, batch.points, batch.calib, batch.body_sdf, batch.body_normals, batch.gaps, stack
        )
        surface, occupancy = split_prediction(pred, batch.num_surface)
        terms = sesdf_losses(surface, occupancy, batch.surface_normals, batch.occupancy_labels, cfg.loss)
        for k, v in terms.items():
            total[k] = total.get(k, 0.0) + v / len(stacks)
    return total


def build_optimiser(model: SeSDFNet, cfg: SesdfConfig):
    opt = torch.optim.Adam(model.parameters(), lr=cfg.train.lr)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=cfg.train.lr_step_epochs, gamma=cfg.train.lr_gamma)
    return opt, sched


def _rewrite_log(path: Path, upto_step: int) -> None:
    """Keep the rows up to the resumed step (a crash after logging but before checkpointing leaves more)."""
    if not path.exists():
        return
    with path.open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if int(r["step"]) <= upto_step]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=LOG_FIELDS)
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def _open_log(path: Path):
    new = not path.exists()
    f = path.open("a", newline="")
    w = csv.DictWriter(f, fieldnames=LOG_FIELDS)
    if new:
        w.writeheader()
    return f, w


def _resolve_config(run_dir: Path, cfg: SesdfConfig | None, resume: bool) -> tuple[SesdfConfig, dict | None]:
    existing = latest_checkpoint(run_dir)
    if existing is not None and not resume:
        raise ConfigError("this run folder has checkpoints already; pass --resume to continue it, or pick a new --out",
                          run_dir)  # fmt: skip
    if existing is None:
        if cfg is None:
            raise ConfigError("nothing to resume (no step_*.pt here) and no config given", run_dir)
        return cfg, None
    state = load_checkpoint(existing)
    saved = checkpoint_config(state)
    if cfg is not None and cfg != saved:
        raise ConfigError("the given config differs from the run's saved config; resume without --preset/--config "
                          "or start a new --out", run_dir / "config.toml")  # fmt: skip
    return saved, state


def train(
    shards: str | Path,
    run_dir: str | Path,
    cfg: SesdfConfig | None = None,
    steps: int | None = None,
    epochs: int | None = None,
    resume: bool = False,
    progress: bool = True,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
) -> TrainResult:
    """Train on `shards` into `run_dir` until `steps` total steps, or `epochs` total epochs (default: the config's)."""
    run_dir = Path(run_dir)
    cfg, state = _resolve_config(run_dir, cfg, resume)
    if steps is not None and epochs is not None:
        raise ConfigError("give --steps or --epochs, not both")
    if cfg.train.threads:
        torch.set_num_threads(cfg.train.threads)
    target_epochs = epochs if epochs is not None else (None if steps is not None else cfg.train.epochs)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.toml", cfg.to_toml())

    device = resolve_device(cfg.train.device)
    torch.manual_seed(cfg.train.seed)
    model = SeSDFNet(cfg.model).to(device)
    opt, sched = build_optimiser(model, cfg)
    step, position = 0, None
    if state is not None:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimiser"])
        sched.load_state_dict(state["scheduler"])
        torch.set_rng_state(state["torch_rng"])
        if device.type == "cuda" and state.get("cuda_rng") is not None:
            torch.cuda.set_rng_state_all(state["cuda_rng"])
        step, position = int(state["step"]), LoaderPosition.from_dict(state["loader"])
    log_path = run_dir / "metrics.csv"
    _rewrite_log(log_path, step)
    result = TrainResult(run_dir, step, position.epoch if position else 0, count_parameters(model))

    def checkpoint() -> Path:
        state = {
            "step": step,
            "epoch": loader.position.epoch,
            "loader": loader.position.to_dict(),
            "model": model.state_dict(),
            "optimiser": opt.state_dict(),
            "scheduler": sched.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "cuda_rng": torch.cuda.get_rng_state_all() if device.type == "cuda" else None,
            "config_toml": cfg.to_toml(),
            "model_args": model.constructor_args(),
            "package_version": _package_version(),
            "torch_version": str(torch.__version__),
        }
        return save_checkpoint(run_dir, state, cfg.train.keep_last)

    def finished() -> bool:
        if steps is not None:
            return step >= steps
        return loader.position.epoch >= target_epochs

    loader = ShardLoader(shards, cfg, position)
    per_epoch = math.ceil(loader.num_records / cfg.data.batch_size)
    total_steps = steps if steps is not None else target_epochs * per_epoch
    bar = _progress(progress)
    task = bar.add_task("train", total=total_steps, completed=step, info="") if bar else None
    log_file, log = _open_log(log_path)
    started = time.perf_counter()
    window_t, window_records = started, 0
    saved_at = step if state is not None else -1
    try:
        if bar:
            bar.start()
        model.train()
        while not finished():
            for arrays in loader.epoch_batches():
                batch = Batch.from_arrays(arrays).to(device)
                opt.zero_grad(set_to_none=True)
                terms = loss_terms(model, batch, cfg)
                total = terms["total"]
                if not torch.isfinite(total):
                    parts = ", ".join(f"{k}={float(terms[k].detach()):.4g}" for k in ("L_s", "L_o", "L_r"))
                    raise NonFiniteLoss(
                        f"loss is {float(total.detach())} at step {step + 1} (epoch {arrays['epoch']}; {parts}); "
                        "lower train.lr or the loss weights, or check the shards",
                        run_dir,
                    )
                total.backward()
                if cfg.train.grad_clip:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.train.grad_clip)
                opt.step()
                step += 1
                result.records += batch.size
                window_records += batch.size
                values = {k: float(v.detach()) for k, v in terms.items()}
                result.losses = values
                if on_step:
                    on_step(step, values)
                if step % cfg.train.log_every == 0:
                    now = time.perf_counter()
                    rate = window_records / max(now - window_t, 1e-9)
                    log.writerow({"step": step, "epoch": arrays["epoch"], "lr": opt.param_groups[0]["lr"],
                                  **{k: f"{values[k]:.6g}" for k in LOG_FIELDS[3:9]},
                                  "records_per_s": f"{rate:.3f}", "seconds": f"{now - started:.2f}"})  # fmt: skip
                    log_file.flush()
                    window_t, window_records = now, 0
                    if bar:
                        info = (f"loss {values['total']:.4f}  L_s {values['L_s']:.4f}  L_o {values['L_o']:.4f}  "
                                f"L_r {values['L_r']:.4f}  {rate:.1f} rec/s")  # fmt: skip
                        bar.update(task, completed=step, info=info)
                if bar and step % cfg.train.log_every:
                    bar.update(task, completed=step)
                if step % cfg.train.checkpoint_every == 0:
                    result.checkpoint, saved_at = checkpoint(), step
                if steps is not None and step >= steps:
                    break
            else:
                sched.step()  # the epoch ran to its end (loader.position has moved to the next epoch)
        if saved_at != step:
            result.checkpoint = checkpoint()
        elif result.checkpoint is None:
            result.checkpoint = latest_checkpoint(run_dir)
    finally:
        loader.close()
        log_file.close()
        if bar:
            bar.stop()
    result.step, result.epoch = step, loader.position.epoch
    result.seconds = time.perf_counter() - started
    return result


def _package_version() -> str:
    from importlib import metadata

    try:
        return metadata.version("datagen")  # sesdf ships inside the datagen distribution
    except metadata.PackageNotFoundError:
        return "unknown"


def _progress(enabled: bool):
    if not enabled:
        return None
    from datagen.progress_bar import progress_bar

    return progress_bar("{task.fields[info]}", bold=True)
