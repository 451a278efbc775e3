"""`sesdf eval`: reconstruct every subject of a test shard folder and score it as the paper does.

Views: the shard views nearest the yaws 0, 45, ..., 315 (the paper's protocol). Mode "single" reconstructs
from each view alone and averages a subject's scores over its views (single-view results); mode "fused"
reconstructs once from all of them (multi-view). Ground truth: the subject's G_s samples (all sample
sets) and their normals; see sesdf/metrics.py for the distance conventions. Body: the exact fit, or with
`eval.body_fit = "perturbed"` the shard's perturbed copy 0 (robustness to an imperfect test-time fit).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datagen.api import InputError
from sesdf.checkpoint import atomic_write_text
from sesdf.config import EvalConfig, ReconstructConfig
from sesdf.data import open_dataset, perturbed_fit_count
from sesdf.metrics import SurfaceTruth, mesh_metrics
from sesdf.reconstruct import (
    BodyGridFeatures,
    body_grid,
    load_model,
    prepare_views,
    reconstruct_mesh,
    save_mesh,
)

METRICS = ("chamfer_cm", "p2s_cm", "normal_consistency")


@dataclass
class SubjectScore:
    subject: str
    yaws: list[float]
    chamfer_cm: float
    p2s_cm: float
    normal_consistency: float
    empty: int = 0  # reconstructions that found no surface (left out of the means)


@dataclass
class EvalReport:
    rows: list[SubjectScore]
    settings: dict = field(default_factory=dict)

    def mean(self) -> dict[str, float]:
        return {k: _nanmean([getattr(r, k) for r in self.rows]) for k in METRICS}

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["subject", "yaws_deg", *METRICS, "empty"])
        for r in self.rows:
            w.writerow(
                [
                    r.subject,
                    " ".join(f"{y:g}" for y in r.yaws),
                    *(f"{getattr(r, k):.4f}" for k in METRICS),
                    r.empty,
                ]
            )
        m = self.mean()
        w.writerow(["mean", "", *(f"{m[k]:.4f}" for k in METRICS), sum(r.empty for r in self.rows)])
        return buf.getvalue()

    def to_markdown(self) -> str:
        s = self.settings
        lines = [
            f"Mode **{s.get('mode')}**, {s.get('body_fit', 'exact')} body fit, grid {s.get('resolution')}, "
            f"{s.get('samples')} samples per surface. "
            "Chamfer = (gt->pred + pred->gt) / 2 and P2S = gt samples -> predicted mesh, mean point-to-surface "
            "distances in cm; NC = normal consistency (mean |cos|, both directions; 1 is best).",
            "",
            "| subject | views (yaw) | Chamfer (cm) | P2S (cm) | NC |",
            "| --- | --- | ---: | ---: | ---: |",
        ]
        for r in self.rows:
            yaws = ", ".join(f"{y:g}" for y in r.yaws)
            note = f" ({r.empty} empty)" if r.empty else ""
            lines.append(
                f"| {r.subject}{note} | {yaws} | {_fmt(r.chamfer_cm)} | {_fmt(r.p2s_cm)} | {_fmt(r.normal_consistency)} |"
            )
        m = self.mean()
        lines.append(
            f"| **mean** | | **{_fmt(m['chamfer_cm'])}** | **{_fmt(m['p2s_cm'])}** | **{_fmt(m['normal_consistency'])}** |"
        )
        return "\n".join(lines) + "\n"


def _fmt(x: float) -> str:
    return "n/a" if math.isnan(x) else f"{x:.3f}"


def _nanmean(xs: list[float]) -> float:
    xs = [x for x in xs if not math.isnan(x)]
    return float(np.mean(xs)) if xs else float("nan")


def nearest_views(yaws_available: np.ndarray, wanted: tuple[float, ...]) -> list[int]:
    """Index of the view nearest each wanted yaw (circular distance), without repeats, in wanted order."""
    out: list[int] = []
    for y in wanted:
        diff = np.abs((yaws_available - y + 180.0) % 360.0 - 180.0)
        i = int(np.argmin(diff))
        if i not in out:
            out.append(i)
    return out


def subject_truth(rec) -> SurfaceTruth:
    sets = [rec.samples(k) for k in range(rec.num_sample_sets)]
    return SurfaceTruth(
        np.concatenate([s["surface_points"] for s in sets]).astype(np.float64),
        np.concatenate([s["surface_normals"] for s in sets]).astype(np.float64),
    )


def eval_body_vertices(rec, body_fit: str) -> np.ndarray:
    """The body the reconstruction conditions on: the exact fit, or perturbed copy 0."""
    if body_fit == "exact":
        return rec.body_vertices
    perturbed_fit_count(rec, "eval.body_fit", body_fit)
    return rec.body_vertices_of(0)


def evaluate(
    ckpt: str | Path,
    shards: str | Path,
    out_dir: str | Path | None = None,
    eval_cfg: EvalConfig | None = None,
    recon_cfg: ReconstructConfig | None = None,
    subjects: list[str] | None = None,
    save_meshes: bool = False,
    on_subject: Callable[[SubjectScore], None] | None = None,
) -> EvalReport:
    model, cfg = load_model(ckpt)
    ecfg, rcfg = eval_cfg or cfg.eval, recon_cfg or cfg.reconstruct
    ds = open_dataset(shards)
    ids = subjects or ds.subject_ids
    missing = sorted(set(ids) - set(ds.subject_ids))
    if missing:
        raise InputError(f"no subject {missing[0]!r} in these shards", shards)
    rows = []
    for sid in ids:
        rec = ds.subject(sid)
        picks = nearest_views(rec.yaws_deg, ecfg.yaws_deg)
        views = [rec.view(i) for i in picks]
        truth = subject_truth(rec)
        body_v = eval_body_vertices(rec, ecfg.body_fit)
        grid = body_grid(body_v, rcfg.resolution, rcfg.padding)
        feats = BodyGridFeatures(body_v.astype(np.float64), rec.body_faces, grid, rcfg.chunk)
        groups = [[v] for v in views] if ecfg.mode == "single" else [views]
        scores, empty = [], 0
        for group in groups:
            inputs = prepare_views([(v.rgb, v.mask, v.camera) for v in group], cfg.model.image_size)
            verts, faces = reconstruct_mesh(model, inputs, feats, rcfg)
            rng = np.random.default_rng([ecfg.seed, *[int(round(v.yaw_deg * 1000)) for v in group]])
            m = mesh_metrics(verts, faces, truth, ecfg.samples, rng)
            empty += int(len(faces) == 0)
            scores.append(m)
            if save_meshes and out_dir is not None and len(faces):
                tag = "_".join(f"{v.yaw_deg:g}" for v in group)
                save_mesh(Path(out_dir) / "meshes" / f"{sid}_yaw{tag}.obj", verts, faces)
        row = SubjectScore(
            sid,
            [float(v.yaw_deg) for v in views],
            *(_nanmean([s[k] for s in scores]) for k in METRICS),
            empty=empty,
        )
        rows.append(row)
        if on_subject:
            on_subject(row)
    settings = {
        "mode": ecfg.mode,
        "resolution": rcfg.resolution,
        "samples": ecfg.samples,
        "yaws": list(ecfg.yaws_deg),
        "body_fit": ecfg.body_fit,
    }
    report = EvalReport(rows, settings)
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out_dir / "eval.md", report.to_markdown())
        atomic_write_text(out_dir / "eval.csv", report.to_csv())
    return report


def eval_settings(
    ckpt: str | Path, resolution: int | None = None, **eval_overrides
) -> tuple[EvalConfig, ReconstructConfig]:
    """The checkpoint's eval and reconstruct settings with command-line overrides, validated."""
    from sesdf.checkpoint import checkpoint_config, load_checkpoint
    from sesdf.config import config_from_dict

    cfg = checkpoint_config(load_checkpoint(ckpt))
    table = cfg.to_dict()
    table["eval"].update({k: v for k, v in eval_overrides.items() if v is not None})
    if resolution is not None:
        table["reconstruct"]["resolution"] = resolution
    checked = config_from_dict(table, where="command line")
    return checked.eval, checked.reconstruct
