"""Checkpoints: one dict per file (model, optimiser, scheduler, step, epoch, loader position, RNG states,
the resolved config), written under a temporary name, fsynced and renamed; older ones removed only after
the new one is in place, keeping the last K. A crash at any moment leaves every finished checkpoint intact.
"""

from __future__ import annotations

import re
from pathlib import Path

import torch

from datagen.api import InputError, atomic_file, atomic_write_bytes
from sesdf.config import SesdfConfig, config_from_toml_text

PATTERN = re.compile(r"^step_(\d{8,})\.pt$")
FORMAT = "sesdf-checkpoint-1"


def checkpoint_path(run_dir: Path, step: int) -> Path:
    return Path(run_dir) / f"step_{step:08d}.pt"


def list_checkpoints(run_dir: str | Path) -> list[Path]:
    """Finished checkpoints of a run, oldest first."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in run_dir.iterdir() if (m := PATTERN.match(p.name))]
    return [p for _, p in sorted(found)]


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    found = list_checkpoints(run_dir)
    return found[-1] if found else None


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def save_checkpoint(run_dir: str | Path, state: dict, keep_last: int) -> Path:
    """Write `state` as the checkpoint of state['step'], then drop all but the newest `keep_last`."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = checkpoint_path(run_dir, int(state["step"]))
    with atomic_file(path) as f:
        torch.save({"format": FORMAT, **state}, f)
    for old in list_checkpoints(run_dir)[:-keep_last]:
        old.unlink(missing_ok=True)
    return path


def load_checkpoint(path: str | Path) -> dict:
    path = Path(path)
    if path.is_dir():
        found = latest_checkpoint(path)
        if found is None:
            raise InputError("no checkpoint (step_*.pt) in this folder", path)
        path = found
    if not path.is_file():
        raise InputError("checkpoint not found", path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # a truncated or foreign file: say so in one line
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise InputError(f"not a readable checkpoint ({type(e).__name__}: {first[:200]})", path) from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise InputError(f"not a sesdf checkpoint (expected format '{FORMAT}')", path)
    state["path"] = str(path)
    return state


def checkpoint_config(state: dict) -> SesdfConfig:
    return config_from_toml_text(state["config_toml"], where=state.get("path", "checkpoint"))
