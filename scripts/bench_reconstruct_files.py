#!/usr/bin/env python
"""Benchmark `sesdf reconstruct`'s self-calibration from files, as a user runs it on uncalibrated photos.

Per subject of a shard folder: `sesdf export` writes its views nearest --yaws (images, masks, body.obj, the true
cameras); a simulated detector writes one OpenPose BODY_25 JSON per view (the exact fit's points projected by the
true cameras plus --keypoint-noise px, OpenPose's integer pixel centres; `--keypoint-bias M`: each 3D point first
moved M metres in a random direction of its own, as a real detector's joints differ from the model's) and the fit's
parameters go to an .npz; then `sesdf reconstruct` runs as a command, its cameras started from datagen's framing at
yaw guesses every 10-12 deg off the truth (random sign; `--initial-yaw-error 0,0`: at the true yaws), with `--selfcalib`, masks alone
or `--keypoints` + `--body-params`; `--pad F` frames the photos wider than datagen does (a border of F of the
height on every side). Reported per subject: the worst relative-yaw and |pitch| error of the cameras
file it writes, against the shard's. The mesh itself is not scored (any checkpoint serves: the cameras do not
depend on the model; a grid of 32 keeps it quick).

    .venv/bin/python scripts/bench_reconstruct_files.py --ckpt RUN --shards TEST_SHARDS [--keypoint-noise 1.5]

The last line holds the figures.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from datagen.api import relative_yaw_errors, simulated_detector, write_openpose  # noqa: E402
from sesdf.config import SELFCALIB_SETTINGS  # noqa: E402
from sesdf.data import open_dataset  # noqa: E402
from sesdf.export import export_views  # noqa: E402
from sesdf.reconstruct import read_cameras  # noqa: E402


def run_subject(args, ds, sid: str, folder: Path) -> dict:
    """Export, simulate the detector, run `sesdf reconstruct`, score the cameras it wrote."""
    rec = ds.subject(sid)
    files = export_views(args.shards, sid, tuple(args.yaws), folder)
    truth = read_cameras(files["cameras"][0], len(files["images"]))
    border = round(args.pad * truth[0].height)
    for path in files["images"] + files["masks"] if border else []:  # a photo framed wider than datagen's
        image = np.asarray(Image.open(path))
        Image.fromarray(np.pad(image, ((border, border), (border, border)) + ((0, 0),) * (image.ndim - 2))).save(path)
    rng = np.random.default_rng([args.seed, zlib.crc32(sid.encode())])
    low, high = args.initial_yaw_error
    guesses = [c.yaw_deg + rng.uniform(low, high) * rng.choice([-1.0, 1.0]) for c in truth]
    out = folder / "mesh.ply"
    cmd = [sys.executable, "-m", "sesdf.cli", "reconstruct", "--ckpt", str(args.ckpt), "--body", str(files["body"][0]),
           "--out", str(out), "--resolution", "32", "--selfcalib", args.selfcalib,
           "--initial-yaws", ",".join(f"{g:.4f}" for g in guesses)]  # fmt: skip
    for img, msk in zip(files["images"], files["masks"], strict=True):
        cmd += ["--images", str(img), "--masks", str(msk)]
    if args.keypoint_noise is not None:
        fit = rec.body_fit()
        detected = simulated_detector(fit, truth, args.keypoint_noise, rng, bias=args.keypoint_bias)
        for k, kp in enumerate(detected):
            kp[kp[:, 2] > 0, :2] += border  # the padded image's pixels
            cmd += ["--keypoints", str(write_openpose(folder / f"view{k}_keypoints.json", kp))]
        params = folder / "fit.npz"
        np.savez(params, **fit.params)
        cmd += ["--body-params", str(params), "--body-model", fit.model]
    started = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    seconds = time.perf_counter() - started
    cameras = folder / "mesh.cameras.json"
    if not cameras.is_file():  # no cameras: self-calibration itself failed
        raise SystemExit(f"{sid}: sesdf reconstruct wrote no cameras: {r.stderr.strip()}")
    found = read_cameras(cameras, len(truth))
    start = [replace(c, yaw_deg=g) for c, g in zip(truth, guesses, strict=True)]
    row = {
        "id": sid,
        "start_deg": float(relative_yaw_errors(start, truth).max()),
        "yaw_deg": float(relative_yaw_errors(found, truth).max()),
        "pitch_deg": float(max(abs(c.pitch_deg - t.pitch_deg) for c, t in zip(found, truth, strict=True))),
        "seconds": seconds,
        "mesh": r.returncode == 0,
    }
    print(f"  {sid}: relative yaw error {row['start_deg']:.2f} -> {row['yaw_deg']:.2f} deg (max), |pitch| "
          f"{row['pitch_deg']:.2f} deg, {seconds:.1f} s{'' if row['mesh'] else ' (no mesh: ' + r.stderr.strip() + ')'}",
          flush=True)  # fmt: skip
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", type=Path, required=True, help="any sesdf checkpoint or run folder")
    ap.add_argument("--shards", type=Path, required=True, help="test shards (the exact fits' joints and params)")
    ap.add_argument("--subjects", default=None, help="comma-separated ids (default: all)")
    ap.add_argument("--yaws", default="0,90,225", help="the views (the issue's real suit scan: 0,90,225)")
    ap.add_argument("--initial-yaw-error", default="10,12", help="LOW,HIGH degrees each guess is off")
    ap.add_argument("--selfcalib", default="loose", choices=SELFCALIB_SETTINGS)
    ap.add_argument("--keypoint-noise", type=float, default=None, metavar="PX",
                    help="give simulated BODY_25 files with this pixel noise (default: masks only)")  # fmt: skip
    ap.add_argument("--keypoint-bias", type=float, default=0.0, metavar="M",
                    help="with --keypoint-noise: move each 3D point M metres in a random direction of its own, the "
                    "same in every view (a detector's joints are not the body model's)")  # fmt: skip
    ap.add_argument("--pad", type=float, default=0.0, metavar="F",
                    help="pad every image and mask by F of its height on each side (the person fills less)")  # fmt: skip
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.keypoint_bias and args.keypoint_noise is None:
        ap.error("--keypoint-bias moves the simulated keypoints: give --keypoint-noise too")
    args.yaws = [float(y) for y in args.yaws.split(",")]
    args.initial_yaw_error = tuple(float(x) for x in args.initial_yaw_error.split(","))
    ds = open_dataset(args.shards)
    ids = args.subjects.split(",") if args.subjects else ds.subject_ids
    evidence = "masks" if args.keypoint_noise is None else f"masks + BODY_25 files ({args.keypoint_noise:g} px" + (
        f", {100 * args.keypoint_bias:g} cm bias)" if args.keypoint_bias else ")")
    print(f"bench_reconstruct_files: {len(ids)} subjects, views {args.yaws}, {evidence}, --selfcalib {args.selfcalib}, "
          f"guesses {args.initial_yaw_error[0]:g}-{args.initial_yaw_error[1]:g} deg off, padding {args.pad:g}",
          flush=True)  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        rows = [run_subject(args, ds, sid, Path(tmp) / sid) for sid in ids]
    yaw, pitch = max(r["yaw_deg"] for r in rows), max(r["pitch_deg"] for r in rows)
    print(f"bench_reconstruct_files: {len(rows)} subjects, {evidence}; worst relative yaw {yaw:.2f} deg (mean "
          f"{np.mean([r['yaw_deg'] for r in rows]):.2f}), worst |pitch| {pitch:.2f} deg")  # fmt: skip


if __name__ == "__main__":
    main()
