"""`sesdf eval`: reconstruct every subject of a test shard folder and score it as the paper does.

Views: the shard views nearest the yaws 0, 45, ..., 315 (the paper's protocol). Mode "single" reconstructs
from each view alone and averages a subject's scores over its views (single-view results); mode "fused"
reconstructs once from all of them (multi-view). Body: the exact fit, or with `eval.body_fit =
"perturbed"` the shard's perturbed copy 0 (robustness to an imperfect test-time fit). Cameras: the shard's
true ones, or with `eval.cameras = "selfcalibrated"` (fused mode) each subject's recovered from its masks,
started off the truth, their errors in a table of their own (sesdf/selfcalib_eval.py).

Two sets of columns (sesdf/metrics.py for the definitions): ICON's protocol against the scan mesh from the
shards (Chamfer, P2S, 4-view normal-image error), and, for continuity with earlier tables, the G_s columns
(Chamfer and P2S against the subject's G_s sample cloud, Occupancy Networks' normal consistency). For a
shard without the scan the ICON Chamfer / P2S fall back to the G_s values (marked *) and the normal
error is n/a. Every table carries the "body fit only" row: the conditioning body's own SDF through the
same grid and clean-up, scored the same way, and the extraction floor: that body mesh's Chamfer against
the body itself, the error the grid and marching cubes alone cost a perfect field.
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
from sesdf.metrics import (
    CM,
    ICON_SAMPLES,
    ScanTruth,
    SurfaceTruth,
    icon_metrics,
    mesh_metrics,
    point_to_mesh,
    sample_mesh,
)
from sesdf.normal_images import ICON_SIZE
from sesdf.reconstruct import (
    BodyGridFeatures,
    body_only,
    load_model,
    prepare_views,
    reconstruct,
    reconstruct_grid,
    refine_step,
    save_mesh,
)
from sesdf.selfcalib_eval import (
    GroupCalibration,
    calibrate_group,
    calibration_key,
    calibration_lines,
    calibration_summary,
)

GS_METRICS = ("chamfer_cm", "p2s_cm", "normal_consistency")  # against the G_s samples (earlier tables)
ICON_METRICS = ("icon_chamfer_cm", "icon_p2s_cm", "icon_normal_error")  # ICON's protocol against the scan
METRICS = ICON_METRICS + GS_METRICS
BODY_ROW = "body fit only"
NORMALS_NOTE = {  # reconstruct.normals, as the table's header says it
    "gradient": "the field's gradient at the vertices (the body-only row: its SDF's)",
    "faces": "the meshes' own, from their faces",
}
# The body-only row's random stream: no view has this yaw (x 1000) in the model rows' seeds.
BODY_SEED = 360_000


@dataclass
class SubjectScore:
    subject: str
    yaws: list[float]
    chamfer_cm: float
    p2s_cm: float
    normal_consistency: float
    empty: int = 0  # reconstructions that found no surface (left out of the means)
    icon_chamfer_cm: float = float("nan")
    icon_p2s_cm: float = float("nan")
    icon_normal_error: float = float("nan")
    truth: str = "scan"  # ICON columns against "scan", or "samples" (G_s fallback: shard without the scan)
    calibration: GroupCalibration | None = None  # eval.cameras = "selfcalibrated": the recovered cameras


@dataclass
class EvalReport:
    rows: list[SubjectScore]
    settings: dict = field(default_factory=dict)
    body_rows: list[SubjectScore] = field(default_factory=list)  # the body fit alone, one per subject
    floor_mm: list[float] = field(default_factory=list)  # extraction floor (Chamfer, mm), one per subject

    def mean(self) -> dict[str, float]:
        return _means(self.rows)

    def calibration_mean(self) -> dict[str, float]:
        """Self-calibrated cameras' errors (sesdf/selfcalib_eval.py), means and worst; {} with given cameras."""
        return calibration_summary([r.calibration for r in self.rows if r.calibration is not None])

    def body_mean(self) -> dict[str, float]:
        return _means(self.body_rows)

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["subject", "source", "yaws_deg", *METRICS, "icon_truth", "empty"])

        def row(name: str, source: str, yaws: str, values: dict, truth: str, empty: int) -> None:
            w.writerow([name, source, yaws, *(f"{values[k]:.4f}" for k in METRICS), truth, empty])

        for src, rows in (("model", self.rows), (BODY_ROW, self.body_rows)):
            for r in rows:
                row(r.subject, src, " ".join(f"{y:g}" for y in r.yaws), _values(r), r.truth, r.empty)
        if self.body_rows:
            row(BODY_ROW, BODY_ROW, "", self.body_mean(), _truth(self.body_rows), _empty(self.body_rows))
        row("mean", "model", "", self.mean(), _truth(self.rows), _empty(self.rows))
        return buf.getvalue()

    def to_markdown(self) -> str:
        s = self.settings
        lines = [
            f"Mode **{s.get('mode')}**, {s.get('body_fit', 'exact')} body fit, grid {s.get('resolution')}, "
            f"{s.get('samples')} G_s-column samples per surface. ICON protocol against the scan: Chamfer = "
            "(gt->pred + pred->gt) / 2 and P2S = gt -> pred, mean point-to-surface distances in cm of "
            f"{s.get('icon_samples')} samples; normal error = ICON's 4-view normal-image error "
            f"({s.get('normal_image_size')} px; 0 is best). G_s columns (earlier tables): the same distances "
            "against the G_s sample cloud, NC = normal consistency (mean |cos|, both directions; 1 is best). "
            f"Normals scored: {NORMALS_NOTE.get(s.get('normals', 'faces'), s.get('normals'))}.",
        ]
        if any(r.truth != "scan" for r in self.rows):
            lines.append("* these shards hold no scan: ICON Chamfer / P2S fall back to the G_s cloud.")
        lines += [
            "",
            "| subject | views (yaw) | Chamfer (cm) | P2S (cm) | Normal err | "
            "Chamfer G_s (cm) | P2S G_s (cm) | NC |",
            "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
        ]
        for r in self.rows:
            yaws = ", ".join(f"{y:g}" for y in r.yaws)
            note = f" ({r.empty} empty)" if r.empty else ""
            lines.append(f"| {r.subject}{note} | {yaws} | {_cells(_values(r), r.truth)} |")
        lines.append(f"| **mean** | | {_cells(self.mean(), _truth(self.rows), bold=True)} |")
        if self.body_rows:  # inside the table: the model must beat its own input to count
            label = BODY_ROW if s.get("body_fit", "exact") == "exact" else f"{BODY_ROW} ({s['body_fit']})"
            empty = _empty(self.body_rows)
            note = f" ({empty} empty)" if empty else ""
            lines.append(f"| {label}{note} | | {_cells(self.body_mean(), _truth(self.body_rows))} |")
        if self.floor_mm:
            lines += ["", floor_line(float(np.mean(self.floor_mm)), s)]
        lines += calibration_lines([(r.subject, r.calibration) for r in self.rows if r.calibration], s)
        return "\n".join(lines) + "\n"


def floor_line(floor_mm: float, settings: dict) -> str:
    c2f = settings.get("coarse_to_fine_from")
    how = f"coarse to fine from {c2f}" if c2f else "dense"
    return (f"Extraction floor: the exact body SDF through this extraction (grid {settings.get('resolution')}, "
            f"{how}) scores Chamfer {floor_mm:.2f} mm against the body itself (mean over subjects).")  # fmt: skip


def extraction_floor_mm(
    vertices: np.ndarray, faces: np.ndarray, body_v: np.ndarray, body_f: np.ndarray, samples: int,
    rng: np.random.Generator,
) -> float:  # fmt: skip
    """Chamfer (mm, (a->b + b->a) / 2 of mean point-to-surface distances) of an extracted body mesh against
    the body mesh it came from."""
    if len(faces) == 0:
        return float("nan")
    a = sample_mesh(vertices, faces, samples, rng).points
    b = sample_mesh(body_v, body_f, samples, rng).points
    there = point_to_mesh(a, body_v, body_f)[0].mean()
    back = point_to_mesh(b, vertices, faces)[0].mean()
    return float((there + back) / 2 * CM * 10)


def _values(r: SubjectScore) -> dict[str, float]:
    return {k: getattr(r, k) for k in METRICS}


def _means(rows: list[SubjectScore]) -> dict[str, float]:
    return {k: _nanmean([getattr(r, k) for r in rows]) for k in METRICS}


def _truth(rows: list[SubjectScore]) -> str:
    return "scan" if all(r.truth == "scan" for r in rows) else "samples"


def _empty(rows: list[SubjectScore]) -> int:
    return sum(r.empty for r in rows)


def _cells(values: dict[str, float], truth: str, bold: bool = False) -> str:
    mark = "" if truth == "scan" else "*"
    cells = [_fmt(values[k]) + (mark if k != "icon_normal_error" else "") for k in ICON_METRICS]
    cells += [_fmt(values[k]) for k in GS_METRICS]
    return " | ".join(f"**{c}**" if bold else c for c in cells)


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


def subject_scan(rec) -> ScanTruth | None:
    """The scan from the shard (canonical frame, its ground-truth normals), or None for a shard without it."""
    if not getattr(rec, "has_scan", False):
        return None
    scan = rec.scan()
    return ScanTruth(scan.vertices, scan.faces, scan.normals)


def eval_body_vertices(rec, body_fit: str) -> np.ndarray:
    """The body the reconstruction conditions on: the exact fit, or perturbed copy 0."""
    if body_fit == "exact":
        return rec.body_vertices
    perturbed_fit_count(rec, "eval.body_fit", body_fit)
    return rec.body_vertices_of(0)


def score_mesh(
    vertices: np.ndarray, faces: np.ndarray, truth: SurfaceTruth, scan: ScanTruth | None, samples: int,
    rng: np.random.Generator, normal_image_size: int = ICON_SIZE, normals: np.ndarray | None = None,
) -> dict[str, float]:  # fmt: skip
    """Every column of the table for one mesh (its vertex `normals` where given, else its faces'). The G_s
    columns draw from `rng` first, as they always did, so their values match earlier tables; the ICON
    columns continue the same stream."""
    m = mesh_metrics(vertices, faces, truth, samples, rng, normals)
    if scan is None:
        icon = {"chamfer_cm": m["chamfer_cm"], "p2s_cm": m["p2s_cm"], "normal_error": float("nan")}
    else:
        icon = icon_metrics(vertices, faces, scan, rng, size=normal_image_size, normals=normals)
    return {**{k: m[k] for k in GS_METRICS}, **{f"icon_{k}": v for k, v in icon.items()}}


def _subject_row(sid: str, yaws: list[float], scores: list[dict], empty: int, truth: str) -> SubjectScore:
    return SubjectScore(sid, yaws, **{k: _nanmean([s[k] for s in scores]) for k in METRICS}, empty=empty,
                        truth=truth)  # fmt: skip


def evaluate(
    ckpt: str | Path,
    shards: str | Path,
    out_dir: str | Path | None = None,
    eval_cfg: EvalConfig | None = None,
    recon_cfg: ReconstructConfig | None = None,
    subjects: list[str] | None = None,
    save_meshes: bool = False,
    on_subject: Callable[[SubjectScore], None] | None = None,
    calibrations: dict | None = None,
) -> EvalReport:
    model, cfg = load_model(ckpt)
    ecfg, rcfg = eval_cfg or cfg.eval, recon_cfg or cfg.reconstruct
    ds = open_dataset(shards)
    ids = subjects or ds.subject_ids
    missing = sorted(set(ids) - set(ds.subject_ids))
    if missing:
        raise InputError(f"no subject {missing[0]!r} in these shards", shards)
    rows, body_rows, floors = [], [], []
    for sid in ids:
        rec = ds.subject(sid)
        picks = nearest_views(rec.yaws_deg, ecfg.yaws_deg)
        views = [rec.view(i) for i in picks]
        truth, scan = subject_truth(rec), subject_scan(rec)
        kind = "scan" if scan is not None else "samples"
        body_v = eval_body_vertices(rec, ecfg.body_fit)
        grid = reconstruct_grid(body_v, rcfg)
        feats = BodyGridFeatures(body_v.astype(np.float64), rec.body_faces, grid, rcfg.chunk)
        groups = [[v] for v in views] if ecfg.mode == "single" else [views]
        scores, empty, calib = [], 0, None
        for group in groups:
            cams = [v.camera for v in group]
            if ecfg.cameras == "selfcalibrated":  # validated: fused, so one group
                calib = _calibration(calibrations, shards, sid, group, rec, body_v, ecfg, out_dir)
                cams = calib.cameras
            inputs = prepare_views([(v.rgb, v.mask, c) for v, c in zip(group, cams, strict=True)],
                                   cfg.model.image_size)  # fmt: skip
            verts, faces, normals = reconstruct(model, inputs, feats, rcfg)
            rng = np.random.default_rng([ecfg.seed, *[int(round(v.yaw_deg * 1000)) for v in group]])
            scores.append(score_mesh(verts, faces, truth, scan, ecfg.samples, rng, ecfg.normal_image_size,
                                     normals))  # fmt: skip
            empty += int(len(faces) == 0)
            if save_meshes and out_dir is not None and len(faces):
                tag = "_".join(f"{v.yaw_deg:g}" for v in group)
                save_mesh(Path(out_dir) / "meshes" / f"{sid}_yaw{tag}.obj", verts, faces, normals)
        row = _subject_row(sid, [float(v.yaw_deg) for v in views], scores, empty, kind)
        row.calibration = calib
        rows.append(row)
        bv, bf, bn = body_only(feats, rcfg)
        body = score_mesh(bv, bf, truth, scan, ecfg.samples, np.random.default_rng([ecfg.seed, BODY_SEED]),
                          ecfg.normal_image_size, bn)  # fmt: skip
        body_rows.append(_subject_row(sid, [], [body], int(len(bf) == 0), kind))
        floors.append(extraction_floor_mm(bv, bf, body_v, rec.body_faces, ecfg.samples,
                                          np.random.default_rng([ecfg.seed, BODY_SEED, 1])))  # fmt: skip
        if on_subject:
            on_subject(row)
    settings = {
        "mode": ecfg.mode,
        "resolution": rcfg.resolution,
        "coarse_to_fine_from": rcfg.resolution // refine_step(rcfg) if refine_step(rcfg) > 1 else None,
        "samples": ecfg.samples,
        "yaws": list(ecfg.yaws_deg),
        "body_fit": ecfg.body_fit,
        "cameras": ecfg.cameras,
        "initial_yaw_error_deg": list(ecfg.initial_yaw_error_deg),
        "selfcalib": ecfg.selfcalib,
        "keypoint_noise_px": ecfg.keypoint_noise_px,
        "keypoint_weight": ecfg.keypoint_weight,
        "normals": rcfg.normals,
        "icon_samples": ICON_SAMPLES,
        "normal_image_size": ecfg.normal_image_size,
    }
    report = EvalReport(rows, settings, body_rows, floors)
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out_dir / "eval.md", report.to_markdown())
        atomic_write_text(out_dir / "eval.csv", report.to_csv())
    return report


def _calibration(
    cache: dict | None, shards, sid: str, group, rec, body_v: np.ndarray, ecfg: EvalConfig, out_dir
) -> GroupCalibration:  # fmt: skip
    """The group's cameras recovered from its masks (reused from `cache` when the same subject, views, body and
    settings were calibrated before: they do not depend on the model); written to OUT/cameras/SID.cameras.json."""
    from datagen.api import write_cameras

    key = calibration_key(str(Path(shards).resolve()), sid, [float(v.yaw_deg) for v in group], ecfg)
    calib = cache.get(key) if cache is not None else None
    if calib is None:
        names = [f"{sid} view at yaw {v.yaw_deg:g}" for v in group]
        skeleton = rec.body_fit() if ecfg.keypoint_noise_px >= 0 else None  # the exact fit's joints, for keypoints
        calib = calibrate_group([v.mask for v in group], [v.camera for v in group], body_v, rec.body_faces, sid,
                                ecfg, names, skeleton)  # fmt: skip
        if cache is not None:
            cache[key] = calib
    if out_dir is not None:
        (Path(out_dir) / "cameras").mkdir(parents=True, exist_ok=True)
        write_cameras(Path(out_dir) / "cameras" / f"{sid}.cameras.json", calib.result)
    return calib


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
