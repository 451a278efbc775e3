"""The training loop: shards -> SeSDF model -> checkpoints, in one linear loop.

Run folder: config.toml (the resolved config), metrics.csv (one row per `log_every` steps; plot it with
scripts/plot_metrics.py), step_XXXXXXXX.pt (the last `keep_last` checkpoints). `--steps N` and
`--epochs N` are totals for the run folder, so resuming with a larger N continues the same run, and
training 2N steps equals training N, resuming, and training N more (exactly: same batches, same RNG,
same optimiser and scheduler state).

`init_from` starts a new run from another run's weights (fine-tuning: a single-view model trained on further
with 3 views and a fusion): the model config must be the same but for the fusion, which has no weights; the
optimiser, scheduler and step start afresh, and the run folder's init_from.json names the source.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import torch

from datagen.api import ConfigError, DatagenError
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
    "L_off",
    "d_abs",
    "n_err",
    "records_per_s",
    "seconds",
)

LOSS_FIELDS = LOG_FIELDS[3:-2]  # the loss terms' columns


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
        terms = sesdf_losses(surface, occupancy, batch.surface_normals, batch.occupancy_labels, cfg.loss,
                             batch.occupancy_sdf)  # fmt: skip
        for k, v in terms.items():
            total[k] = total.get(k, 0.0) + v / len(stacks)
    return total


def build_optimiser(model: SeSDFNet, cfg: SesdfConfig):
    """Adam at the config's rate, with its step-decay schedule (stepped once per epoch)."""
    opt = torch.optim.Adam(model.parameters(), lr=cfg.train.lr)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=cfg.train.lr_step_epochs, gamma=cfg.train.lr_gamma)
    return opt, sched


def _resolve_config(run_dir: Path, cfg: SesdfConfig | None, resume: bool) -> tuple[SesdfConfig, dict | None]:
    """The config to train with and the checkpoint to resume, refusing a resume that does not match."""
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


@dataclass(frozen=True)
class _Goal:
    """Where the run stops: a total step count, or a total epoch count."""

    steps: int | None
    epochs: int | None

    @staticmethod
    def of(cfg: SesdfConfig, steps: int | None, epochs: int | None) -> _Goal:
        """The goal from --steps or --epochs (at most one), else the config's epochs."""
        if steps is not None and epochs is not None:
            raise ConfigError("give --steps or --epochs, not both")
        return _Goal(
            steps, epochs if epochs is not None else (None if steps is not None else cfg.train.epochs)
        )

    def reached(self, step: int, epoch: int) -> bool:
        """Whether a run at this step and (loader) epoch is done."""
        return step >= self.steps if self.steps is not None else epoch >= self.epochs

    def total_steps(self, loader: ShardLoader, cfg: SesdfConfig) -> int:
        """The step count the goal amounts to (for the progress bar)."""
        if self.steps is not None:
            return self.steps
        return self.epochs * math.ceil(loader.num_records / cfg.data.batch_size)


def train(
    shards: str | Path,
    run_dir: str | Path,
    cfg: SesdfConfig | None = None,
    steps: int | None = None,
    epochs: int | None = None,
    resume: bool = False,
    progress: bool = True,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
    init_from: str | Path | None = None,
) -> TrainResult:
    """Train on `shards` into `run_dir` until `steps` total steps, or `epochs` total epochs (default: the config's);
    a new run starts from the weights of the checkpoint (or run folder) `init_from` when given."""
    run_dir = Path(run_dir)
    cfg, state, goal = _resolve_run(run_dir, cfg, steps, epochs, resume)
    device, model, opt, sched = _build(cfg)
    step, position = _resume(state, model, opt, sched, device)
    _initialise(run_dir, model, cfg, init_from, resumed=state is not None)
    _rewrite_log(run_dir / "metrics.csv", step)
    result = TrainResult(run_dir, step, position.epoch if position else 0, count_parameters(model))
    loader = ShardLoader(shards, cfg, position)
    log = _MetricsLog(run_dir / "metrics.csv", cfg, progress, goal.total_steps(loader, cfg), step)
    saved_at = step if state is not None else -1

    def save() -> Path:  # a checkpoint of the step reached
        snapshot = _checkpoint_state(step, loader.position, model, opt, sched, cfg, device)
        return save_checkpoint(run_dir, snapshot, cfg.train.keep_last)

    try:
        model.train()
        while not goal.reached(step, loader.position.epoch):
            for arrays in loader.epoch_batches():
                batch = Batch.from_arrays(arrays).to(device)
                opt.zero_grad(set_to_none=True)
                terms = loss_terms(model, batch, cfg)
                _check_finite(terms, step + 1, arrays["epoch"], run_dir)
                terms["total"].backward()
                if cfg.train.grad_clip:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.train.grad_clip)
                opt.step()
                step += 1
                result.records += batch.size
                result.losses = values = {k: float(v.detach()) for k, v in terms.items()}
                if on_step:
                    on_step(step, values)
                log.step(step, arrays["epoch"], opt.param_groups[0]["lr"], values, batch.size)
                if step % cfg.train.checkpoint_every == 0:
                    result.checkpoint, saved_at = save(), step
                if goal.steps is not None and step >= goal.steps:
                    break
            else:
                sched.step()  # the epoch ran to its end (loader.position has moved to the next epoch)
        # The last step's checkpoint, unless the loop just wrote it (or this call trained no step).
        result.checkpoint = save() if saved_at != step else result.checkpoint or latest_checkpoint(run_dir)
    finally:
        loader.close()
        log.close()
    result.step, result.epoch, result.seconds = step, loader.position.epoch, log.elapsed()
    return result


def _resolve_run(run_dir: Path, cfg: SesdfConfig | None, steps, epochs, resume: bool):
    """The run's config (the given one, or the saved one when resuming), its checkpoint (None for a new run)
    and its goal; applies the config's thread count and writes the resolved config into the run folder."""
    cfg, state = _resolve_config(run_dir, cfg, resume)
    goal = _Goal.of(cfg, steps, epochs)
    if cfg.train.threads:
        torch.set_num_threads(cfg.train.threads)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.toml", cfg.to_toml())
    return cfg, state, goal


def _build(cfg: SesdfConfig):
    """The device, then the seeded model, its optimiser and its scheduler."""
    device = resolve_device(cfg.train.device)
    torch.manual_seed(cfg.train.seed)
    model = SeSDFNet(cfg.model).to(device)
    opt, sched = build_optimiser(model, cfg)
    return device, model, opt, sched


def _resume(state: dict | None, model, opt, sched, device) -> tuple[int, LoaderPosition | None]:
    """Restore model, optimiser, scheduler and RNG from a checkpoint; the step and loader position to go on from."""
    if state is None:
        return 0, None
    model.load_state_dict(state["model"])
    opt.load_state_dict(state["optimiser"])
    sched.load_state_dict(state["scheduler"])
    torch.set_rng_state(state["torch_rng"])
    if device.type == "cuda" and state.get("cuda_rng") is not None:
        torch.cuda.set_rng_state_all(state["cuda_rng"])
    return int(state["step"]), LoaderPosition.from_dict(state["loader"])


# The model fields that carry no weights: a fine-tuned run may change them.
WEIGHTLESS_MODEL_FIELDS = ("fusion", "fusion_eps")


def _initialise(run_dir: Path, model: SeSDFNet, cfg: SesdfConfig, init_from, resumed: bool) -> None:
    """Load `init_from`'s weights into a new run's model and record the source in init_from.json; a resumed
    run must name the source it began from (or none)."""
    record = run_dir / "init_from.json"
    if resumed:
        began = json.loads(record.read_text())["checkpoint"] if record.is_file() else None
        named = Path(init_from) if init_from is not None else None
        if named is not None and named.is_dir():  # a run folder names its latest checkpoint, as load_checkpoint reads it
            named = latest_checkpoint(named) or named
        if named is not None and (began is None or Path(began) != named.resolve()):
            raise ConfigError(f"this run did not start from {init_from} (it started from {began or 'scratch'}); "
                              "resume it without --init-from", run_dir)  # fmt: skip
        return
    if init_from is None:
        return
    source = load_checkpoint(init_from)
    theirs = checkpoint_config(source).model
    same = replace(theirs, **{k: getattr(cfg.model, k) for k in WEIGHTLESS_MODEL_FIELDS})
    if same != cfg.model:
        differ = [f.name for f in fields(cfg.model) if getattr(same, f.name) != getattr(cfg.model, f.name)]
        raise ConfigError(f"--init-from's model differs from this config's in {', '.join(differ)}; only "
                          f"{', '.join(WEIGHTLESS_MODEL_FIELDS)} may change", source["path"])  # fmt: skip
    model.load_state_dict(source["model"])
    atomic_write_text(record, json.dumps({"checkpoint": str(Path(source["path"]).resolve()),
                                          "step": int(source["step"])}, indent=1))  # fmt: skip


def _check_finite(terms: dict[str, torch.Tensor], step: int, epoch: int, run_dir: Path) -> None:
    """Stop at the step whose loss is NaN or infinite, with its terms and what to change."""
    total = terms["total"]
    if not torch.isfinite(total):
        parts = ", ".join(f"{k}={float(terms[k].detach()):.4g}" for k in ("L_s", "L_o", "L_r"))
        raise NonFiniteLoss(
            f"loss is {float(total.detach())} at step {step} (epoch {epoch}; {parts}); "
            "lower train.lr or the loss weights, or check the shards",
            run_dir,
        )


def _checkpoint_state(
    step: int, position: LoaderPosition, model, opt, sched, cfg: SesdfConfig, device
) -> dict:
    """Everything a resume needs, and what a reader needs to rebuild the model (sesdf/checkpoint.py)."""
    return {
        "step": step,
        "epoch": position.epoch,
        "loader": position.to_dict(),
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


def _header(path: Path) -> list[str]:
    """The column names on a CSV file's first line (read alone, not the whole log)."""
    with path.open(newline="") as f:
        return next(csv.reader(f))


class _MetricsLog:
    """metrics.csv, a row every `every` steps with the records per second since the last row, and the bar."""

    def __init__(self, path: Path, cfg: SesdfConfig, progress: bool, total_steps: int, step: int):
        self.every = cfg.train.log_every
        self.bar = bar = _progress(progress)
        self.task = bar.add_task("train", total=total_steps, completed=step, info="") if bar else None
        new = not path.exists() or path.stat().st_size == 0
        # A resumed run keeps its file's columns (a run begun before a column was added gets no new column).
        fields = LOG_FIELDS if new else _header(path)
        self.file = path.open("a", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=fields, extrasaction="ignore")
        if new:
            self.writer.writeheader()
        self.started = self.window_t = time.perf_counter()
        self.window_records = 0
        if bar:
            bar.start()

    def step(self, step: int, epoch: int, lr: float, values: dict[str, float], records: int) -> None:
        """Count a trained batch; on a logging step write its row and refresh the bar's figures."""
        self.window_records += records
        if step % self.every:
            if self.bar:
                self.bar.update(self.task, completed=step)
            return
        now = time.perf_counter()
        rate = self.window_records / max(now - self.window_t, 1e-9)
        self.writer.writerow({"step": step, "epoch": epoch, "lr": lr, **{k: f"{values[k]:.6g}" for k in LOSS_FIELDS},
                              "records_per_s": f"{rate:.3f}", "seconds": f"{now - self.started:.2f}"})  # fmt: skip
        self.file.flush()
        self.window_t, self.window_records = now, 0
        if self.bar:
            info = (f"loss {values['total']:.4f}  L_s {values['L_s']:.4f}  L_o {values['L_o']:.4f}  "
                    f"L_r {values['L_r']:.4f}  {rate:.1f} rec/s")  # fmt: skip
            self.bar.update(self.task, completed=step, info=info)

    def elapsed(self) -> float:
        """Seconds since the log opened (the training time of this call)."""
        return time.perf_counter() - self.started

    def close(self) -> None:
        """Close the file and stop the bar."""
        self.file.close()
        if self.bar:
            self.bar.stop()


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


def _package_version() -> str:
    """The installed datagen version, recorded in each checkpoint."""
    from importlib import metadata

    try:
        return metadata.version("datagen")  # sesdf ships inside the datagen distribution
    except metadata.PackageNotFoundError:
        return "unknown"


def _progress(enabled: bool):
    """The rich progress bar, or None."""
    if not enabled:
        return None
    from datagen.api import progress_bar

    return progress_bar("{task.fields[info]}", bold=True)
