#!/usr/bin/env python
"""Baking benchmark (prints figures; not a test). Record the output in docs/benchmarks.md ("Baking").

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_bake.py            # paper settings: 360 views, 512x512
    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_bake.py --quick    # 36 views, for a quick look
    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_bake.py --queries  # part 1 only (labels + body features)

1. labels (winding numbers) + body features (signed distance, normal, closest point) on a ~300k-face scan
   and the ANNY body (27k faces): seconds for the paper's 10,000 points per subject, and points/s;
2. one whole subject baked at paper settings (recipe defaults: 360 views, 512x512, spp 4, AOVs, 5,000 + 5,000
   points), in this process, seconds per subject;
3. shard write and read (cold, page cache dropped for the file) MB/s and records/s;
4. bytes per subject against PIFu's loose-file layout (JPEG render + PNG mask + params .npy per view);
5. (--scan-bytes, alone) shard bytes per subject with and without the scan ([shards] scan, scan_texture) at
   the demo and thuman360 recipes, and the scan member of a THUman-sized (~300k-face) scan.

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_bake.py --scan-bytes
"""

from __future__ import annotations

import argparse
import io
import os
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from datagen.core import encode  # noqa: E402
from datagen.run.bake import bake  # noqa: E402
from datagen.run.executor import SerialExecutor  # noqa: E402
from datagen.run.recipe import Recipe, load_recipe  # noqa: E402
from datagen.sample.body_features import body_features  # noqa: E402
from datagen.sample.labels import inside_labels  # noqa: E402
from datagen.sample.settings import SampleSettings  # noqa: E402
from datagen.sample.subject_samples import sample_subject  # noqa: E402
from datagen.shards.reader import ShardDataset  # noqa: E402
from datagen.shards.writer import ShardView, ShardWriter  # noqa: E402
from datagen.subjects.record import ScanMesh  # noqa: E402


def make_dataset(folder: Path) -> Path:
    """One synthetic subject: the synth generator's when it is there, else an ANNY body in a 1.5 cm shell."""
    try:
        from datagen.synth.generate import synthesize_dataset
    except ImportError:
        from tests.run.fixtures import write_dataset

        print("   (datagen.synth.generate not available: subject = ANNY body in a 1.5 cm textured shell)")
        return write_dataset(folder, 1)
    synthesize_dataset(folder, 1, 0, None)
    return folder


def load_canonical(dataset: Path):
    from datagen.subjects.canonical import to_canonical
    from datagen.subjects.load import discover, load_subject

    return to_canonical(load_subject(discover(dataset)[0].path))


def dense_scan(scan: ScanMesh, target_faces: int = 300_000) -> ScanMesh:
    """Midpoint-subdivide (all faces, then a share of them) until the scan has about `target_faces` faces."""
    v, f = np.asarray(scan.vertices), np.asarray(scan.faces)
    while len(f) * 4 <= target_faces:
        v, f = trimesh.remesh.subdivide(v, f)
    extra = int((target_faces - len(f)) / 3)
    if extra > 0:  # subdividing k faces adds 3k; the T-junctions left are the kind of cracks real scans have
        v, f = trimesh.remesh.subdivide(v, f, face_index=np.arange(min(extra, len(f))))
    return ScanMesh(vertices=v, faces=f)


def timed(fn, repeat: int = 3):
    """Best wall time of `repeat` runs, and that run's CPU time (all threads of this process): on a busy
    machine the CPU time is the steadier figure, and it bounds the idle wall time from above."""
    best, cpu, out = float("inf"), float("inf"), None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        wall = time.perf_counter() - t
        if wall < best:
            best, cpu = wall, time.process_time() - c
    return best, cpu, out


def bench_queries(subject) -> None:
    print("\n1. labels + body features (best of 3)")
    scan = dense_scan(subject.scan)
    body = subject.body
    dense = replace(subject, scan=scan)
    print(f"   scan {len(scan.faces):,} faces, body {len(body.faces):,} faces")
    rng = np.random.default_rng(0)
    for n in (10_000, 100_000):
        pts = scan.vertices[rng.integers(0, len(scan.vertices), n)] + rng.normal(0, 0.05, (n, 3))
        t_lab, c_lab, _ = timed(lambda p=pts: inside_labels(scan.vertices, scan.faces, p))
        t_body, c_body, _ = timed(lambda p=pts: body_features(body.vertices, body.faces, p))
        print(
            f"   {n:>7,} points: labels {t_lab:.3f} s ({n / t_lab / 1e6:.2f} M/s), body features {t_body:.3f} s "
            f"({n / t_body / 1e6:.2f} M/s), together {t_lab + t_body:.3f} s wall, {c_lab + c_body:.3f} s CPU"
        )
    settings = SampleSettings(surface_points=5000, occupancy_points=5000, sample_sets=1)
    t_all, c_all, _ = timed(lambda: sample_subject(dense, settings, 0))
    print(
        f"   paper sampling per subject (G_s 5,000 + G_o 5,000, labels on G_o, body features on all "
        f"10,000, normals, draws): {t_all:.3f} s wall, {c_all:.3f} s CPU  [target: labels + features < 0.5 s]"
    )
    settings4 = replace(settings, sample_sets=4)
    t4, c4, _ = timed(lambda: sample_subject(dense, settings4, 0), repeat=1)
    print(f"   4 sample sets (40,000 points) in one pass: {t4:.3f} s wall, {c4:.3f} s CPU")


def bench_bake(dataset: Path, recipe: Recipe, work: Path) -> Path:
    print(
        f"\n2. whole bake (in this process; load average {os.getloadavg()[0]:.1f}) of one subject: {recipe.render.views} views {recipe.render.width}x{recipe.render.height}"
        f" spp {recipe.render.spp}, AOVs {list(recipe.render.aovs)}, backend {recipe.render.backend}, "
        f"{recipe.sample.surface_points:,} + {recipe.sample.occupancy_points:,} points x {recipe.sample.sample_sets}"
    )
    out = work / "shards"
    t, c = time.perf_counter(), time.process_time()
    statuses = []
    bake(
        dataset,
        recipe,
        out,
        executor=SerialExecutor(),
        log_path=work / "log.jsonl",
        on_status=statuses.append,
    )
    seconds, cpu = time.perf_counter() - t, time.process_time() - c
    status = statuses[0]
    if not status.ok:
        raise SystemExit(f"bake failed: {status.error}")
    print(
        f"   {seconds:.1f} s per subject ({seconds / recipe.render.views:.3f} s/view, including process start-up, "
        f"loading, sampling, rendering, encoding and writing; {cpu:.1f} s CPU); shard {status.bytes / 1e6:.1f} MB"
    )
    if recipe.render.views < 360:
        print(f"   (scaled to 360 views: ~{seconds * 360 / recipe.render.views:.0f} s)")
    return out


def drop_cache(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    finally:
        os.close(fd)


def bench_io(shards: Path, work: Path) -> list[ShardView]:
    print("\n3. shard write / read")
    ds = ShardDataset(shards)
    rec = ds.subject(ds.subject_ids[0])
    size = rec.path.stat().st_size
    drop_cache(rec.path)
    t = time.perf_counter()
    raw = sum(len(rec.read_member(m["name"])) for m in rec.index["members"])
    t_raw = time.perf_counter() - t
    print(
        f"   read raw members, cold: {size / t_raw / 1e6:.0f} MB/s ({rec.num_views / t_raw:.0f} records/s, {raw / 1e6:.1f} MB)"
    )
    drop_cache(rec.path)
    t = time.perf_counter()
    views = [rec.view(i, aovs=True) for i in range(rec.num_views)]
    t_dec = time.perf_counter() - t
    print(
        f"   read + decode every view with its AOVs, cold: {size / t_dec / 1e6:.0f} MB/s ({rec.num_views / t_dec:.0f} records/s)"
    )
    t = time.perf_counter()
    for i in range(rec.num_views):
        rec.view(i)
    t_rgb = time.perf_counter() - t
    print(
        f"   read + decode rgb + mask only (what a training step needs), warm: {rec.num_views / t_rgb:.0f} records/s"
    )
    t = time.perf_counter()
    sample = rec.samples(0)
    print(
        f"   one sample set ({sum(a.nbytes for a in sample.values()) / 1e6:.2f} MB): {1e3 * (time.perf_counter() - t):.1f} ms"
    )
    shard_views = [
        ShardView(v.yaw_deg, v.pitch_deg, v.camera, v.rgb, v.mask, v.variation, v.aovs) for v in views
    ]
    target = work / "rewrite"
    target.mkdir()
    t = time.perf_counter()
    with ShardWriter(target, "w") as w:
        w.write_subject({}, "bench", [v.yaw_deg for v in shard_views], [v.pitch_deg for v in shard_views])
        for v in shard_views:
            w.add_view(v)
        index = w.finish()
    t_w = time.perf_counter() - t
    print(
        f"   write (PNG + EXR encoding, SHA-256, fsync, rename, index): {index['bytes'] / t_w / 1e6:.0f} MB/s "
        f"({len(views) / t_w:.0f} records/s)"
    )
    return shard_views


def du(paths) -> int:
    """Bytes on disk (allocated blocks), as `du` counts them."""
    return sum(os.stat(p).st_blocks * 512 for p in paths)



def _image_only_shard(folder: Path, rec, views, **writer_options) -> list[Path]:
    """One shard of the record's body, samples and views without AOVs (what PIFu's loose files hold)."""
    folder.mkdir()
    with ShardWriter(folder, folder.name[0], **writer_options) as w:
        w.add_body(rec.body_vertices, rec.body_faces)
        for k in range(rec.num_sample_sets):
            w.add_sample_set(rec.samples(k))
        w.write_subject({}, "bench", [v.yaw_deg for v in views], [v.pitch_deg for v in views])
        for v in views:
            w.add_view(replace(v, aovs={}))
        w.finish()
    return list(folder.iterdir())


def bench_size(shards: Path, views: list[ShardView], work: Path) -> None:
    print("\n4. bytes per subject on disk (allocated blocks)")
    ds = ShardDataset(shards)
    rec = ds.subject(ds.subject_ids[0])
    n = len(views)
    ours = du([rec.path, rec.index_file])
    loose = work / "pifu"
    for d in ("RENDER", "MASK", "PARAM"):
        (loose / d).mkdir(parents=True)
    files = []
    for v in views:
        stem = f"{int(round(v.yaw_deg))}_0_00"
        files.append(loose / "RENDER" / f"{stem}.jpg")
        files[-1].write_bytes(encode.encode_jpeg(v.rgb, 95))  # PIFu writes cv2 JPEG (quality 95)
        files.append(loose / "MASK" / f"{stem}.png")
        files[-1].write_bytes(encode.encode_png((v.alpha > 0.5).astype(np.uint8) * 255))
        files.append(loose / "PARAM" / f"{stem}.npy")
        buf = io.BytesIO()  # PIFu's per-view dict: ortho_ratio, scale, center, R
        np.save(
            buf,
            np.array({"ortho_ratio": 0.4, "scale": 1.0, "center": np.zeros(3), "R": np.eye(3)}),
            allow_pickle=True,
        )
        files[-1].write_bytes(buf.getvalue())
    pifu = du(files)
    ours_jpeg = du(_image_only_shard(work / "jpeg", rec, views, image_format="jpeg", jpeg_quality=95))
    ours_png = du(_image_only_shard(work / "png", rec, views))
    print(
        f"   PIFu loose files (JPEG q95 + PNG mask + params .npy) x {n} views: {pifu / 1e6:.1f} MB in {len(files)} files"
    )
    print(
        f"   our shard, same content (JPEG q95 rgb + 8-bit anti-aliased mask + camera/variation JSON), plus body "
        f"and samples: {ours_jpeg / 1e6:.1f} MB in 2 files  [target <= PIFu]"
    )
    print(f"   our shard, PNG rgb (lossless, the default), no AOVs: {ours_png / 1e6:.1f} MB")
    print(f"   our shard as baked (PNG rgb + EXR AOVs): {ours / 1e6:.1f} MB")


def _member_bytes(rec, suffixes: tuple[str, ...]) -> int:
    """Bytes the named members take in the tar: data padded to 512-byte blocks plus one header block each."""
    block = 512
    return sum(block + -(-m["size"] // block) * block for m in rec.index["members"] if m["name"].endswith(suffixes))


def bench_scan_bytes(dataset: Path, work: Path) -> None:
    from datagen.shards import layout
    from datagen.shards.settings import ShardSettings

    print("\n5. shard bytes per subject with and without the scan ([shards] scan / scan_texture)")
    subject = load_canonical(dataset)
    print(f"   subject: scan {len(subject.scan.vertices):,} vertices, {len(subject.scan.faces):,} faces, "
          f"texture {None if subject.scan.texture is None else subject.scan.texture.shape}")
    for name in ("demo", "thuman360"):
        base = load_recipe(f"render_configs/{name}.toml")
        # demo: all three baked; thuman360 (minutes per bake): baked once with both, the members subtracted
        # (the other members are byte-identical, as the demo rows check).
        options = ((False, False), (True, False), (True, True)) if name == "demo" else ((True, True),)
        sizes, others = {}, set()
        for scan, texture in options:
            out = work / f"{name}_{scan}_{texture}"
            recipe = replace(base, shards=ShardSettings(scan=scan, scan_texture=texture))
            t = time.perf_counter()
            bake(dataset, recipe, out, executor=SerialExecutor(), log_path=work / f"{out.name}.jsonl")
            rec = ShardDataset(out).subject(ShardDataset(out).subject_ids[0])
            sizes[(scan, texture)] = rec.path.stat().st_size
            scan_part = _member_bytes(rec, (".scan.npz",))
            texture_part = _member_bytes(rec, (".texture.png",))
            kept = {(m["name"], m["sha256"]) for m in rec.index["members"]
                    if not m["name"].endswith((".scan.npz", ".texture.png", ".json"))}
            others.add(frozenset(kept))
            print(f"   {name} ({base.render.views} views {base.render.width}x{base.render.height}), scan={scan}, "
                  f"scan_texture={texture}: {sizes[(scan, texture)] / 1e6:.2f} MB "
                  f"(scan member {scan_part / 1e6:.2f} MB, texture member {texture_part / 1e6:.2f} MB; "
                  f"bake {time.perf_counter() - t:.0f} s)")
            if name != "demo":
                without = sizes[(scan, texture)] - scan_part - texture_part
                print(f"   {name} without the scan (the same shard less those two members): {without / 1e6:.2f} MB; "
                      f"the scan adds {scan_part / without:.1%}, scan + texture {(scan_part + texture_part) / without:.1%}")
        if name == "demo":
            print(f"   demo: other members byte-identical across the three: {len(others) == 1}")
    dense = dense_scan(subject.scan)
    from datagen.subjects.normals import vertex_normals

    normals, _ = vertex_normals(dense.vertices, dense.faces)
    arrays = {"vertices": dense.vertices.astype(np.float32), "faces": dense.faces.astype(np.int32),
              "normals": normals.astype(np.float32), "uv": np.zeros((len(dense.vertices), 2), np.float32)}
    print(f"   a THUman-sized scan ({len(dense.vertices):,} vertices, {len(dense.faces):,} faces, with uv): "
          f"{layout.scan_member('x')} {len(encode.encode_npz(arrays)) / 1e6:.2f} MB")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="36 views instead of 360")
    parser.add_argument("--queries", action="store_true", help="part 1 only: labels + body features")
    parser.add_argument("--recipe", type=Path, default=None, help="recipe to bake (default: paper settings)")
    parser.add_argument("--scan-bytes", action="store_true", help="part 5 only: shard bytes with/without the scan")
    args = parser.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    recipe = load_recipe(args.recipe) if args.recipe else Recipe(name="paper")
    if args.quick:
        recipe = replace(recipe, render=replace(recipe.render, views=36))
    print(
        f"bench_bake: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}, recipe {recipe.name} "
        f"({recipe.digest()[:12]})"
    )
    work = Path(tempfile.mkdtemp(prefix="bench_bake_"))
    try:
        dataset = make_dataset(work / "dataset")
        if args.scan_bytes:
            bench_scan_bytes(dataset, work)
            return
        bench_queries(load_canonical(dataset))
        if args.queries:
            return
        shards = bench_bake(dataset, recipe, work)
        views = bench_io(shards, work)
        bench_size(shards, views, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
