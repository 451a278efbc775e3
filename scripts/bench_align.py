#!/usr/bin/env python
"""Benchmark body-fit alignment and self-calibration on synthetic subjects whose exact fit is known.

Alignment: perturb each subject's exact ANNY fit (rotation up to 10 deg, translation up to 5 cm, scale up to
5%, pose noise 0.05 rad on 12 joints), align it to the clothed scan, report the recovered error (rotation
deg, translation cm, scale %, vertex error cm against the exact fit) and the seconds per subject.
Self-calibration: 3- and 4-view sets at unknown yaws (initial yaws up to 10 deg off, one scale 3% off),
report the recovered relative yaw error in degrees (the largest over the views), with the default settings
(the clothing layer on), for masks of every subject's clothed scan, without and with 2D keypoints (1.5 px
noise); and on the first subject, masks of the body itself and (full run) clothed masks with the layer off.

    .venv/bin/python scripts/bench_align.py            # full: 4 subjects, default settings
    .venv/bin/python scripts/bench_align.py --quick    # about a minute: 1 subject, quick settings
    .venv/bin/python scripts/bench_align.py --style loose [--settings loose] [--keypoint-noise 1.5]   # issue 14 item 4

`--style loose`: `datagen synth --style loose` subjects and only the self-calibration protocol of the real suit
scan (3 views at yaws 0/90/225, started 10-12 deg off in yaw and at the exact cameras; per subject the largest
relative-yaw error, the largest |pitch| error and the IoU). `--settings loose`: `loose_clothing_settings()`.

Timings on a shared machine are noisy: the load average is printed with them. The last line holds the figures.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from datagen.core.camera import Camera, framing_half_height  # noqa: E402
from datagen.fit.align import AlignSettings, FitLevel, align_body, quick_settings  # noqa: E402
from datagen.fit.keypoints import (  # noqa: E402
    BODY25,
    body25_points,
    keypoint_calibration,
    read_openpose,
    simulated_detector,
    write_openpose,
)
from datagen.fit.selfcalib import (  # noqa: E402
    SelfCalibSettings,
    loose_clothing_settings,
    relative_yaw_errors,
    selfcalibrate,
)
from datagen.fit.silhouette import SilhouetteRenderer  # noqa: E402
from datagen.sample.perturb import PerturbSettings, perturb_fit  # noqa: E402
from datagen.subjects.anny_body import joint_index  # noqa: E402
from datagen.subjects.canonical import to_canonical  # noqa: E402
from datagen.subjects.load import load_subject  # noqa: E402
from datagen.subjects.record import ScanMesh  # noqa: E402
from datagen.synth.generate import SynthOptions, synthesize_dataset  # noqa: E402

START = PerturbSettings(enabled=True, rotation_deg=10.0, translation_m=0.05, scale=0.05, pose_sigma_rad=0.05,
                        shape_sigma=0.0)  # fmt: skip


def rigid_errors(
    similarity: np.ndarray, perturbation: np.ndarray, pivot: np.ndarray
) -> tuple[float, float, float]:
    """Rotation (deg), translation at the pivot (cm) and scale (%) left over after undoing the perturbation."""
    composed = similarity @ perturbation
    scale = np.cbrt(np.linalg.det(composed[:3, :3]))
    angle = np.degrees(np.linalg.norm(Rotation.from_matrix(composed[:3, :3] / scale).as_rotvec()))
    moved = composed[:3, :3] @ pivot + composed[:3, 3]
    return float(angle), float(100 * np.linalg.norm(moved - pivot)), float(100 * abs(scale - 1.0))


def bench_alignment(subjects, settings: AlignSettings, pose_noise: bool, seed: int) -> list[dict]:
    rows = []
    start = START if pose_noise else replace(START, pose_sigma_rad=0.0)
    for k, subject in enumerate(subjects):
        exact = subject.body
        perturbed = perturb_fit(exact, start, np.random.default_rng([seed, k]))
        t0, c0 = time.perf_counter(), time.process_time()
        result = align_body(subject.scan.vertices, subject.scan.faces, perturbed.body, settings, subject.id)
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
        before = np.linalg.norm(perturbed.body.vertices - exact.vertices, axis=1)
        after = np.linalg.norm(result.vertices - exact.vertices, axis=1)
        rot, trans, scale = rigid_errors(
            result.similarity, np.asarray(perturbed.values["rigid"]), exact.pelvis
        )
        rows.append(
            {
                "id": subject.id,
                "start_cm": 100 * float(np.median(before)),
                "vertex_cm": 100 * float(np.median(after)),
                "vertex_p90_cm": 100 * float(np.percentile(after, 90)),
                "rot_deg": rot,
                "trans_cm": trans,
                "scale_pct": scale,
                "iou": (result.before.mean_iou, result.after.mean_iou),
                "accepted": result.accepted,
                "seconds": seconds,
                "cpu_seconds": cpu,
            }
        )
        r = rows[-1]
        print(
            f"  {r['id']}: vertex error {r['start_cm']:.2f} -> {r['vertex_cm']:.2f} cm (median; p90 "
            f"{r['vertex_p90_cm']:.2f}), rotation {rot:.2f} deg, translation {trans:.2f} cm, scale {scale:.2f}%, "
            f"IoU {r['iou'][0]:.3f} -> {r['iou'][1]:.3f}, {'accepted' if r['accepted'] else 'REFUSED'}, "
            f"{seconds:.1f} s wall, {cpu:.1f} s CPU (all threads)",
            flush=True,
        )
    return rows


KEYPOINT_JOINTS = ("root", "neck01", "head", "shoulder01.L", "shoulder01.R", "lowerarm01.L", "lowerarm01.R",
                   "wrist.L", "wrist.R", "upperleg01.L", "upperleg01.R", "lowerleg01.L", "lowerleg01.R", "foot.L",
                   "foot.R")  # fmt: skip
# What a detector gives, as ANNY joints: "main", the 15 body joints; "body25", those plus the eyes and the big and
# small toes, the BODY_25 points that lie off the skeleton's plane (ANNY has no nose, ear or heel joint);
# "body25_hands", as a whole-body detector (OpenPose's hands, COCO-WholeBody) adds each finger's base and tip.
BODY25_JOINTS = KEYPOINT_JOINTS + ("eye.L", "eye.R", "toe1-1.L", "toe1-1.R", "toe5-1.L", "toe5-1.R")
FINGER_JOINTS = tuple(f"finger{k}-{s}.{side}" for side in "LR" for k in range(1, 6) for s in (1, 3))
KEYPOINT_SETS = {"main": KEYPOINT_JOINTS, "body25": BODY25_JOINTS, "body25_hands": BODY25_JOINTS + FINGER_JOINTS,
                 "openpose": BODY25}  # fmt: skip
# "openpose": what `sesdf reconstruct --keypoints` does with a detector's files: BODY_25 JSON written per view (the
# fit's BODY_25 points projected, noise added, OpenPose's pixel centres), read back with read_openpose and matched
# to the fit by keypoint_calibration: all 25 (ANNY's joints, and its nose, ear and heel vertices; not its head
# joint, which BODY_25 has no point for).


def keypoint_points(body, joints) -> np.ndarray:
    """The 3D points of a KEYPOINT_SETS entry on `body`: ANNY joints by name, or for "openpose" the BODY_25 points."""
    if joints == BODY25:
        points = body25_points(body)
        return points[np.isfinite(points[:, 0])]
    return body.joints[[joint_index(j) for j in joints]]


def simulated_keypoints(
    body, truth: list[Camera], settings: SelfCalibSettings, rng, noise_px: float, joints=KEYPOINT_JOINTS
):  # fmt: skip
    """A keypoint detector's output, simulated: the body's `joints` (a KEYPOINT_SETS entry) projected by the true
    cameras plus Gaussian noise of `noise_px` pixels, confidence 1 (a detector also guesses hidden joints).
    Returns the settings naming those joints and the per-view (J, 3) keypoints."""
    rows = [joint_index(j) for j in joints]
    kps = [np.c_[c.project(body.joints[rows])[0] + rng.normal(0, noise_px, (len(rows), 2)), np.ones(len(rows))]
           for c in truth]  # fmt: skip
    return replace(settings, keypoint_joints=tuple(rows)), kps


def openpose_keypoints(body, truth: list[Camera], settings: SelfCalibSettings, rng, noise_px: float, folder: Path):
    """The "openpose" set: detector files for the true cameras (`noise_px` Gaussian pixel noise, confidence 1)
    taken through sesdf reconstruct's path. Returns the body, settings and keypoints for selfcalibrate."""
    detected = [read_openpose(write_openpose(folder / f"view{k}_keypoints.json", found))
                for k, found in enumerate(simulated_detector(body, truth, noise_px, rng))]  # fmt: skip
    return keypoint_calibration(body, detected, settings, folder)


def keypoint_yaw_bound_deg(body, camera: Camera, noise_px: float, joints=KEYPOINT_JOINTS) -> float:
    """The Cramer-Rao bound on one view's yaw from the keypoints `joints` alone: the standard deviation (deg) that
    `noise_px` Gaussian keypoint noise leaves, with the view's target and scale free (their directions projected
    out of d(pixels)/d(yaw)). A front view of a skeleton is nearly flat in depth, so its yaw moves the joints only
    by their depth offsets and the bound is wide (docs/alignment.md "Keypoints on loose clothing")."""
    points = keypoint_points(body, joints)

    def pixels(cam: Camera) -> np.ndarray:
        return cam.project(points)[0].ravel()

    base, step = pixels(camera), 1e-3
    d_yaw = (pixels(replace(camera, yaw_deg=camera.yaw_deg + step)) - base) / step
    free = [(pixels(replace(camera, target=tuple(np.asarray(camera.target) + step * np.eye(3)[k]))) - base) / step
            for k in range(3)]  # fmt: skip
    free.append((pixels(replace(camera, half_height=camera.half_height * (1 + step))) - base) / step)
    free = np.array([f for f in free if np.linalg.norm(f) > 1e-9]).T
    q, _ = np.linalg.qr(free)
    informative = d_yaw - q @ (q.T @ d_yaw)
    return noise_px / float(np.linalg.norm(informative))


def scan_masks(subject, yaws, resolution: int, seed: int) -> tuple[list[Camera], list[np.ndarray]]:
    """The true cameras (orthographic, pitch 0, framing the clothed scan) at `yaws` and the scan's masks."""
    lo, hi = subject.scan.vertices.min(0), subject.scan.vertices.max(0)
    half = framing_half_height(float(np.max(hi - lo)), 0.8)
    truth = [Camera(resolution, resolution, yaw_deg=float(y), half_height=half, target=tuple((lo + hi) / 2))
             for y in yaws]  # fmt: skip
    renderer = SilhouetteRenderer(subject.scan.faces, truth, spp=16)
    return truth, [renderer.render(subject.scan.vertices, k, seed=seed) for k in range(len(truth))]


def bench_selfcalib(
    subject, views: int, settings: SelfCalibSettings, resolution: int, seed: int, keypoints: bool
) -> dict:
    """Masks of the clothed scan at unknown yaws; the exact body; initial cameras up to 10 deg off.
    With `keypoints`: the body's 15 main joints projected by the true cameras, 1.5 px noise."""
    rng = np.random.default_rng([seed, views])
    yaws = (rng.uniform(0, 360) + np.arange(views) * 360.0 / views + rng.uniform(-15, 15, views)) % 360
    truth, masks = scan_masks(subject, yaws, resolution, seed)
    zoom = rng.uniform(0.97, 1.03)  # one camera model, its scale 3% off; every view's pose off
    start = [
        replace(c, yaw_deg=c.yaw_deg + rng.uniform(-10, 10), half_height=c.half_height * zoom,
                target=tuple(np.asarray(c.target) + rng.uniform(-0.02, 0.02, 3)))
        for c in truth
    ]  # fmt: skip
    kps = None
    if keypoints:
        settings, kps = simulated_keypoints(subject.body, truth, settings, rng, 1.5)
    t0 = time.perf_counter()
    result = selfcalibrate(masks, start, subject.body, settings, keypoints=kps)
    seconds = time.perf_counter() - t0

    err_before = relative_yaw_errors(start, truth)
    err_after = relative_yaw_errors(result.cameras, truth)
    print(f"  {views} views{' + keypoints' if keypoints else ''} (yaws {np.round(yaws, 1).tolist()}): relative yaw error {err_before.max():.2f} -> "
          f"{err_after.max():.2f} deg (max), IoU {np.mean(result.iou_before):.3f} -> {np.mean(result.iou_after):.3f}, "
          f"{seconds:.1f} s", flush=True)  # fmt: skip
    return {"views": views, "keypoints": keypoints, "max_deg": float(err_after.max()), "seconds": seconds}


LOOSE_YAWS = (0.0, 90.0, 225.0)  # issue 14 item 4's real suit scan: 3 views at these yaws


def bench_selfcalib_loose(
    subject, settings: SelfCalibSettings, resolution: int, seed: int, offset: bool, keypoint_noise_px: float | None,
    keypoint_joints=KEYPOINT_JOINTS,
) -> dict:
    """The issue's protocol: masks of the clothed scan from 3 views at yaws 0/90/225 (pitch 0, exact framing),
    the exact body; every initial yaw 10-12 deg off (random sign) with `offset`, else the exact cameras; with
    `keypoint_noise_px`, simulated detector keypoints of `keypoint_joints` (`simulated_keypoints`) too.
    Returns the largest relative-yaw error, the largest |pitch| error and the mean IoU before/after."""
    rng = np.random.default_rng([seed, 225])
    truth, masks = scan_masks(subject, LOOSE_YAWS, resolution, seed)
    turns = rng.uniform(10, 12, len(truth)) * rng.choice([-1.0, 1.0], len(truth))
    start = [replace(c, yaw_deg=c.yaw_deg + float(d)) for c, d in zip(truth, turns, strict=True)] if offset else truth
    kps, bound, body = None, None, subject.body
    if keypoint_noise_px is not None:
        bound = [keypoint_yaw_bound_deg(subject.body, c, keypoint_noise_px, keypoint_joints) for c in truth]
        kp_rng = np.random.default_rng([seed, 226])
        if keypoint_joints == KEYPOINT_SETS["openpose"]:
            with tempfile.TemporaryDirectory() as tmp:
                body, settings, kps = openpose_keypoints(body, truth, settings, kp_rng, keypoint_noise_px, Path(tmp))
        else:
            settings, kps = simulated_keypoints(body, truth, settings, kp_rng, keypoint_noise_px, keypoint_joints)
    t0 = time.perf_counter()
    result = selfcalibrate(masks, start, body, settings, keypoints=kps)
    row = {
        "id": subject.id,
        "start": "10-12 deg off" if offset else "exact",
        "yaw_before": float(relative_yaw_errors(start, truth).max()),
        "yaw_deg": float(relative_yaw_errors(result.cameras, truth).max()),
        "pitch_deg": float(max(abs(c.pitch_deg - t.pitch_deg) for c, t in zip(result.cameras, truth, strict=True))),
        "iou": (float(np.mean(result.iou_before)), float(np.mean(result.iou_after))),
        "seconds": time.perf_counter() - t0,
        "keypoint_yaw_sd_deg": bound,
    }
    print(f"  {row['id']}, start {row['start']}: relative yaw error {row['yaw_before']:.2f} -> {row['yaw_deg']:.2f} deg "
          f"(max), |pitch| {row['pitch_deg']:.2f} deg (max; yaws {[round(c.yaw_deg, 2) for c in result.cameras]}, "
          f"pitches {[round(c.pitch_deg, 2) for c in result.cameras]}), IoU {row['iou'][0]:.3f} -> {row['iou'][1]:.3f}, "
          f"{row['seconds']:.1f} s", flush=True)  # fmt: skip
    if bound is not None:
        print(f"    keypoints alone bound each view's yaw to a standard deviation of {[round(b, 2) for b in bound]} deg "
              "(Cramer-Rao, target and scale free)", flush=True)  # fmt: skip
    return row


def loose_summary(rows: list[dict]) -> str:
    """The loose protocol's last line: worst subject per start, against the issue's targets."""
    parts, met = [], True
    for start, yaw_limit in (("10-12 deg off", 2.0), ("exact", 1.0)):
        group = [r for r in rows if r["start"] == start]
        yaw, pitch = max(r["yaw_deg"] for r in group), max(r["pitch_deg"] for r in group)
        met &= yaw < yaw_limit and pitch < 1.0
        parts.append(f"start {start}: worst relative yaw {yaw:.2f} deg, worst |pitch| {pitch:.2f} deg")
    return "; ".join(parts) + f"; targets (<2 deg / <1 deg from the truth, |pitch| <1 deg): {'met' if met else 'NOT met'}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one subject, quick settings (about a minute)")
    parser.add_argument(
        "--subjects", type=int, default=None, help="synthetic subjects to align (default 4; quick 1)"
    )
    parser.add_argument("--no-pose", action="store_true", help="rigid perturbation only, no pose fitting")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--style", choices=("default", "loose"), default="default",
        help="loose: `datagen synth --style loose` subjects and only the issue's self-calibration protocol "
        "(3 views at yaws 0/90/225, started 10-12 deg off and at the exact cameras)",
    )  # fmt: skip
    parser.add_argument(
        "--settings", choices=("default", "loose"), default="default",
        help="self-calibration settings: SelfCalibSettings() or loose_clothing_settings()",
    )  # fmt: skip
    parser.add_argument(
        "--keypoint-noise", type=float, default=None, metavar="PX",
        help="--style loose: also give simulated detector keypoints (this Gaussian noise in pixels)",
    )  # fmt: skip
    parser.add_argument(
        "--keypoint-set", choices=tuple(KEYPOINT_SETS), default="main",
        help="with --keypoint-noise: main (15 body joints), body25 (+ eyes, big and small toes), body25_hands "
        "(+ the base and tip of every finger) or openpose (BODY_25 files through sesdf reconstruct's reader)",
    )  # fmt: skip
    parser.add_argument(
        "--keypoint-weight", type=float, default=None,
        help="the keypoint term's weight (SelfCalibSettings.keypoint_weight; default: the settings' own)",
    )  # fmt: skip
    parser.add_argument(
        "--resolution", type=int, default=None, metavar="PX",
        help="self-calibration masks and keypoints at this size (default 256; quick 128); above the last fit "
        "level's size a final level at it is added (512: the paper's image size)",
    )  # fmt: skip
    parser.add_argument(
        "--selfcalib-only", action="store_true",
        help="default style: no alignment and only the clothed-mask self-calibration rows",
    )  # fmt: skip
    args = parser.parse_args()
    if args.keypoint_noise is not None and args.keypoint_noise < 0:
        parser.error("--keypoint-noise must be >= 0 (pixels)")
    if args.keypoint_weight is not None and args.keypoint_weight < 0:
        parser.error("--keypoint-weight must be >= 0")
    if args.resolution is not None and not 32 <= args.resolution <= 2048:
        parser.error("--resolution must be 32-2048 pixels")
    count = args.subjects or (1 if args.quick else 4)
    pose = not args.no_pose
    settings = replace(quick_settings() if args.quick else AlignSettings(), pose=pose)
    calib = replace(
        loose_clothing_settings() if args.settings == "loose" else SelfCalibSettings(),
        levels=(FitLevel(64, 2, 20, 1.0), FitLevel(128, 2, 10, 0.3))
        if args.quick
        else SelfCalibSettings().levels,
        eval_spp=8,
    )
    if args.keypoint_weight is not None:
        calib = replace(calib, keypoint_weight=args.keypoint_weight)
    res = args.resolution or (128 if args.quick else 256)
    if res > calib.levels[-1].resolution:  # finish at the masks' own size: 10 steps at a small step size
        calib = replace(calib, levels=(*calib.levels, FitLevel(res, 4, 10, 0.1)))
    print(f"bench_align: {'quick' if args.quick else 'full'}, {count} subject(s), pose fit {'on' if pose else 'off'}, "
          f"style {args.style}, self-calibration settings {args.settings} (keypoint weight {calib.keypoint_weight:g}), "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at start", flush=True)  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        folders = synthesize_dataset(Path(tmp), count, args.seed, SynthOptions(texture_size=64, style=args.style))
        subjects = [to_canonical(load_subject(f)) for f in folders]
        if args.style == "loose":
            main_loose(subjects, calib, res, args.seed, args.keypoint_noise,
                       KEYPOINT_SETS[args.keypoint_set])  # fmt: skip
            return
        print(
            "alignment (perturbed: rotation <= 10 deg, translation <= 5 cm, scale <= 5%"
            + (", pose 0.05 rad on 12 joints)" if pose else ")"),
            flush=True,
        )
        rows = [] if args.selfcalib_only else bench_alignment(subjects, settings, pose, args.seed)
        print(
            "self-calibration (the exact body, default settings with the clothing layer; initial yaws up to 10 deg off)",
            flush=True,
        )
        body_only = replace(subjects[0], scan=ScanMesh(subjects[0].body.vertices, subjects[0].body.faces))
        naked = replace(calib, clothing=False)
        # Clothed masks on every subject; the two reference cases (body masks, no clothing layer) on the first.
        variants = [("clothed masks", subjects, False, calib), ("clothed masks + keypoints", subjects, True, calib),
                    ("body masks", [body_only], False, calib)]  # fmt: skip
        if not args.quick:  # what the clothing layer is for: the naked body alone on clothed masks
            variants.append(("clothed masks, no clothing layer", subjects[:1], False, naked))
        if args.selfcalib_only:
            variants = variants[:1]
        yaw = {}
        for name, group, kp, how in variants:
            print(f" {name}:", flush=True)
            errors = [[bench_selfcalib(s, n, how, res, args.seed, kp)["max_deg"] for n in (3, 4)] for s in group]
            yaw[name] = np.max(errors, axis=0)  # the worst subject, for 3 and 4 views
            if len(group) > 1:
                print(f"  worst of {len(group)} subjects: {yaw[name][0]:.2f} / {yaw[name][1]:.2f} deg (3 / 4 views); "
                      f"median {np.median(np.asarray(errors)[:, 0]):.2f} / {np.median(np.asarray(errors)[:, 1]):.2f}",
                      flush=True)  # fmt: skip
    if not rows:
        print("bench_align selfcalib-only: relative yaw error "
              + ", ".join(f"{name} {a:.2f}/{b:.2f} deg (3/4 views, worst subject)" for name, (a, b) in yaw.items())
              + f"; load {os.getloadavg()[0]:.1f}")  # fmt: skip
        return
    med = float(np.median([r["vertex_cm"] for r in rows]))
    secs = float(np.mean([r["seconds"] for r in rows]))
    cpu = float(np.mean([r["cpu_seconds"] for r in rows]))
    load = os.getloadavg()[0]
    print(
        f"bench_align {'quick' if args.quick else 'full'}: median vertex error {med:.2f} cm (start "
        f"{np.median([r['start_cm'] for r in rows]):.2f} cm), rotation {np.median([r['rot_deg'] for r in rows]):.2f} deg, "
        f"translation {np.median([r['trans_cm'] for r in rows]):.2f} cm, {secs:.1f} s/subject wall ({cpu:.1f} s CPU); relative yaw error "
        + ", ".join(f"{name} {a:.2f}/{b:.2f} deg (3/4 views, worst subject)" for name, (a, b) in yaw.items())
        + f"; load {load:.1f} on "
        f"{os.cpu_count()} CPUs; targets: <1 cm, <2 deg, <60 s: "
        + ("met" if med < 1 and max(yaw["clothed masks"]) < 2 and secs < 60 else "NOT all met")
        + " (yaw judged on clothed masks without keypoints)"
    )


def main_loose(
    subjects, calib: SelfCalibSettings, resolution: int, seed: int, keypoint_noise_px: float | None, joints
) -> None:  # fmt: skip
    """`--style loose`: the issue's protocol on every subject, both starts, and its summary line."""
    kp = "no keypoints" if keypoint_noise_px is None else f"{len(joints)} keypoints with {keypoint_noise_px} px noise"
    print(f"self-calibration on loose clothing (the exact body, 3 views at yaws {LOOSE_YAWS}, {resolution} px, {kp})",
          flush=True)  # fmt: skip
    rows = [bench_selfcalib_loose(s, calib, resolution, seed, offset, keypoint_noise_px, joints)
            for s in subjects for offset in (True, False)]  # fmt: skip
    print(f"bench_align loose: {len(subjects)} subjects, {kp}; {loose_summary(rows)}; load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
