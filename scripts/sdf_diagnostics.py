#!/usr/bin/env python
"""Where does a trained model's error sit? The body SDF d', the evolved SDF d and the occupancy on held-out data.

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/sdf_diagnostics.py --shards TEST_SHARDS RUN [RUN ...] [--fit perturbed]

For every held-out record (one view and one sample set drawn with seed 0, all its 5,000 + 5,000 points; with
`--fit perturbed` the body fit is the stored perturbed copy):
- on the scan's surface (G_s), mean |d'| (how far the body's zero level is from the clothes) and mean |d| (how
  far the evolved one is: 0 would be the clothes exactly), and the share of that distance the module closed,
  1 - |d| / |d'|;
- at G_o, the share of labels each field gets right: the body's sign (d' < 0 inside), the evolved sign (d < 0)
  and the occupancy (logit > 0), separately near the body (|d'| <= 5 cm) and far from it (|d'| > 5 cm, where
  only loose clothes put a point inside);
- the cloth far from the body: G_o labelled inside although more than 5 cm outside the body (d' > 5 cm), their
  share of G_o and the share of them the occupancy puts inside (the body alone: none). Deep inside the body is
  "far" too, so the far columns mix it with this.
Prints one table row per run (means over subjects; `--per-subject`: a row per subject as well); a run without
the SeSDF module has no d columns.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

FAR_M = 0.05  # "far from the body": |d'| beyond this


def record_figures(model, cfg, rec) -> dict[str, float]:
    """One held-out record's figures (see the module docstring)."""
    import torch

    from sesdf.data import Batch, collate, make_example

    example = make_example(rec, cfg, np.random.default_rng(0), train=False)
    batch = Batch.from_arrays(collate([example]))
    with torch.no_grad():
        enc = model.encode(batch.images, batch.body_vertices if cfg.model.use_3d else None)
        pred = model.query(enc, batch.points, batch.calib, batch.body_sdf, batch.body_normals, batch.gaps, -1)
    ns = batch.num_surface
    body = batch.body_sdf[0].numpy()
    labels = batch.occupancy_labels[0].numpy() > 0.5
    logits = pred.occupancy_logits[0, ns:].numpy()
    far = np.abs(body[ns:]) > FAR_M
    fields = {"body": body[ns:] < 0, "occupancy": logits > 0}
    out = {"body_abs_cm": 100 * float(np.abs(body[:ns]).mean()), "far_share": float(far.mean())}
    if pred.sdf is not None:
        d = pred.sdf[0].numpy()
        fields["evolved"] = d[ns:] < 0
        out["evolved_abs_cm"] = 100 * float(np.abs(d[:ns]).mean())
    for name, inside in fields.items():
        right = inside == labels
        out[f"{name}_near"], out[f"{name}_far"] = float(right[~far].mean()), float(right[far].mean())
    cloth = labels & (body[ns:] > FAR_M)
    out["cloth_share"] = float(cloth.mean())
    out["cloth_occupancy"] = float((logits[cloth] > 0).mean()) if cloth.any() else float("nan")
    return out


def run_figures(run: Path, shards: Path, fit: str) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
    """Means over the held-out records of one run's figures, and each record's figures by subject id."""
    from dataclasses import replace

    from datagen.api import ShardDataset
    from sesdf.reconstruct import load_model

    model, cfg = load_model(run, device="cpu")  # in eval mode
    # Every stored point of one sample set (5,000 + 5,000 in the benchmark recipes); the body fit asked for.
    data = replace(cfg.data, surface_points=5000, occupancy_points=5000, views=1, body_fit=fit)
    cfg = replace(cfg, data=data)
    rows = {rec.id: record_figures(model, cfg, rec) for rec in ShardDataset(shards)}
    keys = next(iter(rows.values()))
    return {k: float(np.nanmean([r[k] for r in rows.values()])) for k in keys}, rows


def cell(figures: dict[str, float], key: str, fmt: str = ".3f") -> str:
    """One table cell: the figure, or '-' where the run has none (no SeSDF module: no d)."""
    return format(figures[key], fmt) if key in figures else "-"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--shards", type=Path, required=True, help="the held-out shard folder")
    ap.add_argument("--fit", choices=("exact", "perturbed"), default="exact", help="the body fit the model reads")
    ap.add_argument("--per-subject", action="store_true", help="a row per held-out subject under each run's")
    args = ap.parse_args()
    print(f"held-out {args.shards}, {args.fit} fits; G_s: mean |SDF| on the scan (cm); G_o: share of labels right, "
          f"near (|d'| <= {100 * FAR_M:.0f} cm) and far from the body; cloth: G_o inside but d' > "
          f"{100 * FAR_M:.0f} cm (share of G_o, share the occupancy puts inside)")  # fmt: skip
    print("| run | G_s abs(d') | G_s abs(d) | closed | near: body | near: evolved | near: occupancy | far: body | "
          "far: evolved | far: occupancy | far share | cloth share | cloth: occupancy |")  # fmt: skip
    print("| --- |" + " ---: |" * 12)
    for run in args.runs:
        means, per_subject = run_figures(run, args.shards, args.fit)
        rows = [(run.name, means)] + ([(f"  {sid}", f) for sid, f in per_subject.items()] if args.per_subject else [])
        for name, f in rows:
            closed = f"{1 - f['evolved_abs_cm'] / f['body_abs_cm']:.1%}" if "evolved_abs_cm" in f else "-"
            cells = [cell(f, "body_abs_cm", ".2f"), cell(f, "evolved_abs_cm", ".2f"), closed]
            cells += [cell(f, k) for k in ("body_near", "evolved_near", "occupancy_near", "body_far", "evolved_far",
                                           "occupancy_far", "far_share", "cloth_share", "cloth_occupancy")]  # fmt: skip
            print(f"| {name} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    from datagen.api import DatagenError

    try:
        main()
    except DatagenError as e:  # a run without checkpoints, a missing shard folder: one line, no traceback
        sys.exit(f"sdf_diagnostics: {e}")
