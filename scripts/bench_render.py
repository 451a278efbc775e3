#!/usr/bin/env python
"""Rendering benchmark (prints figures; not a test). Record the output in docs/benchmarks.md ("Rendering").

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_render.py            # 36 views per case, a full 360-view subject
    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_render.py --quick    # ~1 minute idle: 6 views per case, 18 of 360

1. views/s and peak memory (RSS of a fresh process per case) at 512x512 for a ~300k-face and a ~30k-face
   clothed scan, AOVs only (mask + albedo + normal + depth) and shaded RGB at the recipe's spp on top,
   Mitsuba and pyrender (OSMesa) in the same run; the first view (JIT) is reported apart;
2. a full subject at render_configs/thuman360.toml (360 views, 512x512, its spp, AOVs), rendered, encoded and
   written as `datagen render` does; --quick renders 18 of the 360 views and projects the rest at the steady rate;
3. memory across many subjects in one process (RSS after each), the known Mitsuba growth question;
4. shaded-RGB noise (thuman360's default recipe, 512x512, 2 views): in-mask relative RMS error of the 8-bit sRGB
   against a 1,024-spp `direct` reference, old method (`direct`, spp 4; and 16) and new (the recipe's `baked_sky`),
   with per-view times old/new measured in the same process, on the jacketed ~300k-face synthetic subject
   without and with `--defects`; writes docs/images/shading_noise_before_after.png (`--noise-only` runs just
   this section; `--ref-spp` sets the reference's spp: 1024, or 256 with --quick).
Subjects come from the synthetic generator (datagen.synth) when it is there, else from the test fixtures.
The machine may be shared: the load average is printed before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("HF_HUB_OFFLINE", "1")


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


# --- subjects -----------------------------------------------------------------------------------------
def make_subjects(folder: Path, quick: bool) -> dict[str, Path]:
    """{"~300k": subject folder, "~30k": ..., "many": dataset folder of several subjects}."""
    try:
        from datagen.synth.generate import SynthOptions, synthesize_dataset
    except ImportError:
        return fixture_subjects(folder)
    out = {}
    for name, options in (("~300k", SynthOptions(edge_length=0.006, texture_size=2048)),
                          ("~30k", SynthOptions(edge_length=0.03, texture_size=1024))):
        (path,) = synthesize_dataset(folder / name, 1, 0, options)
        out[name] = path
    if quick:  # the memory check cycles through the two subjects above
        (folder / "many").mkdir()
        for name in ("~300k", "~30k"):
            (folder / "many" / out[name].name.replace("synth", name.strip("~"))).symlink_to(out[name])
    else:
        synthesize_dataset(folder / "many", 4, 1, SynthOptions(edge_length=0.015, texture_size=1024))
    out["many"] = folder / "many"
    return out


def fixture_subjects(folder: Path) -> dict[str, Path]:
    import trimesh

    from tests.render.fixtures import anny_subject, write_generic_subject

    print("   (datagen.synth not available: subjects are the test fixture's textured ANNY shell)")
    base = anny_subject("anny_30k", texture_size=1024)
    dense_v, dense_f, attrs = trimesh.remesh.subdivide(base.scan.vertices, base.scan.faces,
                                                       vertex_attributes={"uv": base.scan.uv})
    dense_v, dense_f, attrs = trimesh.remesh.subdivide(dense_v, dense_f, vertex_attributes=attrs)
    dense = replace(base, id="anny_300k", scan=replace(base.scan, vertices=dense_v, faces=dense_f, uv=attrs["uv"]))
    out = {"~300k": write_generic_subject(dense, folder / "anny_300k"),
           "~30k": write_generic_subject(base, folder / "anny_30k")}
    for k in range(4):
        write_generic_subject(anny_subject(f"anny_{k}", offset=0.01 + 0.005 * k), folder / "many" / f"anny_{k}")
    out["many"] = folder / "many"
    return out


def load(path: Path):
    from datagen.subjects.canonical import to_canonical
    from datagen.subjects.load import load_subject
    from datagen.subjects.validate import validate_subject

    return validate_subject(to_canonical(load_subject(path)), path)


# --- one measured case, run in its own process --------------------------------------------------------
def case(subject_path: str, backend: str, shaded: bool, views: int, size: int) -> dict:
    from datagen.render.pipeline import make_renderer
    from datagen.render.views import plan_views
    from datagen.run.recipe import load_recipe

    recipe = load_recipe(ROOT / "render_configs" / "thuman360.toml")
    recipe = replace(recipe, render=replace(recipe.render, width=size, height=size))
    subject = load(Path(subject_path))
    specs = plan_views(subject, recipe)[:: max(1, 360 // (views + 1))][: views + 1]
    start = time.perf_counter()
    renderer = make_renderer(subject, recipe, backend)
    build = time.perf_counter() - start
    times = []
    for k, spec in enumerate(specs):
        if k == 1:
            cpu = time.process_time()
        t = time.perf_counter()
        renderer.render(spec, shaded=shaded)
        times.append(time.perf_counter() - t)
    cpu = time.process_time() - cpu  # all threads of this process: steadier than wall time on a shared machine
    renderer.close()
    rest = sorted(times[1:])
    return {"faces": len(subject.scan.faces), "build_s": build, "first_view_s": times[0],
            "s_per_view": sum(rest) / len(rest), "median_s": rest[len(rest) // 2], "peak_rss_mb": peak_rss_mb(),
            "cpu_per_view": cpu / len(rest), "spp": recipe.render.spp}


def run_case(*args) -> dict:
    cmd = [sys.executable, __file__, "--case", json.dumps(args)]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if done.returncode != 0:
        raise SystemExit(f"case {args} failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


# --- a whole subject, encoded and written --------------------------------------------------------------
def full_subject(subject_path: Path, views: int | None) -> dict:
    """`datagen render` on one subject at thuman360 (load, render, encode and write on its background thread)."""
    from datagen.run.recipe import load_recipe
    from datagen.run.render_batch import render_one
    from datagen.subjects.load import discover

    recipe = load_recipe(ROOT / "render_configs" / "thuman360.toml")
    (ref,) = discover(subject_path)
    picked = None if views is None else list(range(0, 360, 360 // views))[:views]
    stamps = []
    cpu = time.process_time()
    with tempfile.TemporaryDirectory() as out:
        s = render_one(ref, recipe, Path(out) / ref.id, views=picked,
                       on_view=lambda *_: stamps.append(time.perf_counter()))
    cpu = time.process_time() - cpu
    if not s.ok:
        raise SystemExit(f"full subject failed: {s.error}")
    work = s.seconds - s.load_seconds
    steady = (stamps[-1] - stamps[0]) / (len(stamps) - 1)  # per view after the first (which pays the JIT)
    return {"views": s.views, "total_s": s.seconds, "load_s": s.load_seconds, "work_s": work, "bytes": s.bytes,
            "cpu_s": cpu, "steady_s": steady, "projected_360_s": s.seconds + (360 - s.views) * steady,
            "projected_360_mb": s.bytes * 360 / s.views / 1e6}


# --- many subjects in one process ----------------------------------------------------------------------
def memory_growth(dataset: Path, rounds: int, views: int) -> list[float]:
    from datagen.render.pipeline import render_subject
    from datagen.run.recipe import load_recipe
    from datagen.subjects.load import discover

    recipe = load_recipe(ROOT / "render_configs" / "preview.toml")
    subjects = [load(ref.path) for ref in discover(dataset)]
    rss = [rss_mb()]
    for k in range(rounds):
        for _ in render_subject(subjects[k % len(subjects)], recipe, views=list(range(views))):
            pass
        rss.append(rss_mb())
    return rss


# --- shaded-RGB noise: old vs new shading against a high-spp reference ------------------------------------
NOISE_VIEWS = (0, 60)  # front (the jacket's lapels and collar) and a three-quarter view
CROP = 96  # px of the 512x512 view shown in the before/after figure, enlarged 3x


def rel_rms(image, reference, mask) -> float:
    """||image - reference|| / ||reference|| over the 8-bit sRGB values of the pixels inside the mask."""
    x, ref = image[mask].astype(np.float64), reference[mask].astype(np.float64)
    return float(np.sqrt(((x - ref) ** 2).sum() / (ref**2).sum()))


def noise_case(subject_path: str, ref_spp: int, crops: str) -> dict:
    """One subject: reference, old and new renders of NOISE_VIEWS; errors; per-view times in one process."""
    from datagen.render.pipeline import make_renderer
    from datagen.render.views import plan_views
    from datagen.run.recipe import load_recipe

    recipe = load_recipe(ROOT / "render_configs" / "thuman360.toml")
    subject = load(Path(subject_path))
    specs = [plan_views(subject, recipe)[k] for k in NOISE_VIEWS]
    # Before: `direct` at spp 4 (the recipe until this change); after: the recipe as it is now. baked_sky at
    # spp 4 shows what the baked sky alone removes, `direct` at 16 what 4x the samples alone do.
    methods = {"old": ("direct", 4), "old16": ("direct", 16), "new4": ("baked_sky", 4),
               "new": (recipe.render.integrator, recipe.render.spp)}

    def renderer(integrator: str, spp: int):
        return make_renderer(subject, replace(recipe, render=replace(recipe.render, integrator=integrator, spp=spp)))

    t = time.perf_counter()
    ref_renderer = renderer("direct", ref_spp)
    reference = [ref_renderer.render(spec) for spec in specs]
    ref_renderer.close()
    ref_s = (time.perf_counter() - t) / len(specs)
    out = {"faces": len(subject.scan.faces), "ref_spp": ref_spp, "ref_s_per_view": ref_s,
           "methods": {k: f"{v[0]} spp {v[1]}" for k, v in methods.items()}}
    renderers = {}
    for name, (integrator, spp) in methods.items():
        t = time.perf_counter()
        renderers[name] = renderer(integrator, spp)
        out[f"{name}_build_s"] = time.perf_counter() - t
        out[f"{name}_bake_s"] = getattr(renderers[name], "sky_bake_seconds", 0.0)
        renderers[name].render(specs[0])  # the JIT-paying first view, not timed
    times = {name: [] for name in methods}
    cpu = {name: 0.0 for name in methods}
    images = {name: [] for name in methods}
    for rounds in range(3):  # alternate the methods, so a change in the machine's load hits both alike
        for name in methods:
            c = time.process_time()
            for spec in specs:
                t = time.perf_counter()
                view = renderers[name].render(spec)
                times[name].append(time.perf_counter() - t)
                if rounds == 0:
                    images[name].append(view.rgb)
            cpu[name] += time.process_time() - c
    for name in methods:
        renderers[name].close()
        out[f"{name}_s_per_view"] = float(np.median(times[name]))
        out[f"{name}_cpu_per_view"] = cpu[name] / len(times[name])
        out[f"{name}_rel_rms"] = [rel_rms(img, ref.rgb, ref.mask) for img, ref in zip(images[name], reference,
                                                                                        strict=True)]
    np.savez_compressed(crops, reference=np.stack([r.rgb for r in reference]), ref_spp=ref_spp,
                        new_method=out["methods"]["new"],
                        mask=np.stack([r.mask for r in reference]), old=np.stack(images["old"]),
                        new=np.stack(images["new"]))
    return out


def worst_window(error: np.ndarray, mask: np.ndarray, size: int) -> tuple[int, int]:
    """Top-left corner of the size x size window (inside the subject) where `error` is largest on average."""
    from scipy import ndimage

    mean_err = ndimage.uniform_filter(np.where(mask, error, 0.0), size, mode="constant")
    inside = ndimage.uniform_filter(mask.astype(np.float64), size, mode="constant") > 0.9
    cy, cx = np.unravel_index(np.argmax(np.where(inside, mean_err, -1.0)), error.shape)
    h, w = error.shape
    return int(np.clip(cy - size // 2, 0, h - size)), int(np.clip(cx - size // 2, 0, w - size))


def before_after_figure(crops: str, out: Path) -> tuple[int, int]:
    """old | new | reference crops of the first noise view where the old method's error is largest."""
    from PIL import Image, ImageDraw

    data = np.load(crops)
    ref, mask, old, new = data["reference"][0], data["mask"][0], data["old"][0], data["new"][0]
    error = np.abs(old.astype(np.float64) - ref).mean(axis=-1)
    y, x = worst_window(error, mask, CROP)
    panels = [img[y : y + CROP, x : x + CROP] for img in (old, new, ref)]
    gap = np.full((CROP, 2, 3), 255, np.uint8)
    strip = np.concatenate([panels[0], gap, panels[1], gap, panels[2]], axis=1)
    big = Image.fromarray(np.kron(strip, np.ones((3, 3, 1), np.uint8)))
    canvas = Image.new("RGB", (big.width, big.height + 16), "white")
    canvas.paste(big, (0, 16))
    draw = ImageDraw.Draw(canvas)
    labels = ("before: direct, spp 4", f"after: {data['new_method']}", f"reference: direct, spp {int(data['ref_spp'])}")
    for k, label in enumerate(labels):
        draw.text((k * (CROP + 2) * 3 + 4, 2), label, fill="black")
    out.parent.mkdir(parents=True, exist_ok=True)
    canvas.save(out)
    return y, x


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="about a minute: fewer views and subjects")
    parser.add_argument("--noise-only", action="store_true", help="only section 4 (shaded-RGB noise)")
    parser.add_argument("--ref-spp", type=int, help="spp of the noise section's reference (1024; --quick: 256)")
    parser.add_argument("--case", help=argparse.SUPPRESS)
    parser.add_argument("--noise-case", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.case:
        print(json.dumps(case(*json.loads(args.case))))
        return
    if args.noise_case:
        print(json.dumps(noise_case(*json.loads(args.noise_case))))
        return
    ref_spp = args.ref_spp or (256 if args.quick else 1024)
    if args.noise_only:
        print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs (shared machine: other jobs may run)")
        noise_section(ref_spp)
        print(f"\nload average {os.getloadavg()[0]:.2f}")
        return
    views = 6 if args.quick else 36
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs (shared machine: other jobs may run)")
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        subjects = make_subjects(Path(tmp), args.quick)
        print(f"subjects ready in {time.perf_counter() - t:.1f} s\n")
        print(f"1. per view at 512x512 ({views} views after a first, JIT-paying one; fresh process per case)")
        print(f"   {'scan':>16} {'backend':>9} {'output':>12} {'s/view':>7} {'views/s':>8} {'CPU s/view':>10} "
              f"{'first':>6} {'build':>6} {'peak RSS':>9}")
        for name in ("~30k", "~300k"):
            for backend in ("mitsuba", "pyrender"):
                for shaded in (False, True):
                    r = run_case(str(subjects[name]), backend, shaded, views, 512)
                    label = f"rgb spp {r['spp']}" if shaded and backend == "mitsuba" else (
                        "rgb (SH)" if shaded else "AOVs only")
                    print(f"   {r['faces']:>10,} faces {backend:>9} {label:>12} {r['s_per_view']:7.3f} "
                          f"{1 / r['s_per_view']:8.1f} {r['cpu_per_view']:10.3f} {r['first_view_s']:6.2f} {r['build_s']:6.2f} "
                          f"{r['peak_rss_mb']:7.0f} MB", flush=True)
        n = 18 if args.quick else None
        r = full_subject(subjects["~300k"], n)
        print(f"\n2. `datagen render` of the ~300k-face subject at thuman360, {r['views']} views: {r['total_s']:.1f} s "
              f"(load + checks {r['load_s']:.1f} s, render + encode + write {r['work_s']:.1f} s = "
              f"{r['steady_s']:.3f} s/view after the first; CPU {r['cpu_s']:.1f} s), {r['bytes'] / 1e6:.0f} MB")
        print(f"   -> 360 views: {r['projected_360_s']:.0f} s, {r['projected_360_mb']:.0f} MB "
              f"({'measured' if n is None else 'projected from ' + str(n) + ' at the steady rate'}; target <= 75 s)")
        rounds = 4 if args.quick else 24
        rss = memory_growth(subjects["many"], rounds, 4)
        per = (rss[-1] - rss[2]) / (len(rss) - 3)
        print(f"\n3. RSS in one process over {rounds} subjects (preview recipe, 4 views each), MB: "
              + " ".join(f"{x:.0f}" for x in rss))
        print(f"   growth after the second subject: {per:+.1f} MB per subject")
    noise_section(ref_spp)
    print(f"\nload average {os.getloadavg()[0]:.2f}")


def noise_section(ref_spp: int) -> None:
    from datagen.synth.defects import DEFECTS
    from datagen.synth.generate import SynthOptions, synthesize_dataset

    print(f"\n4. shaded-RGB noise, thuman360 recipe at 512x512, views {NOISE_VIEWS}: in-mask relative RMS of the 8-bit "
          f"sRGB against `direct` at spp {ref_spp}; s/view = median wall time of a whole view (AOVs + RGB), "
          "methods alternated in one process")
    print(f"   {'subject':>28} {'method':>18} {'rel. RMS (2 views)':>19} {'s/view':>7} {'CPU s/view':>10} "
          f"{'sky bake':>8}")
    with tempfile.TemporaryDirectory() as tmp:
        for label, defects in (("~300k, jacket", ()), ("~300k, jacket, --defects", DEFECTS)):
            options = SynthOptions(edge_length=0.006, texture_size=2048, defects=defects)
            (path,) = synthesize_dataset(Path(tmp) / f"noise{len(defects)}", 1, 0, options)
            crops = str(Path(tmp) / f"crops{len(defects)}.npz")
            cmd = [sys.executable, __file__, "--noise-case", json.dumps([str(path), ref_spp, crops])]
            done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
            if done.returncode != 0:
                raise SystemExit(f"noise case {label} failed:\n{done.stderr}")
            r = json.loads(done.stdout.strip().splitlines()[-1])
            subject = f"{label} ({r['faces']:,} f)"
            for name, method in r["methods"].items():
                errs = " ".join(f"{e:.2%}" for e in r[name + "_rel_rms"])
                bake = f"{r[name + '_bake_s']:.2f} s" if r[name + "_bake_s"] else ""
                print(f"   {subject:>28} {method:>18} {errs:>19} {r[name + '_s_per_view']:7.3f} "
                      f"{r[name + '_cpu_per_view']:10.3f} {bake:>8}", flush=True)
            wall = r["new_s_per_view"] / r["old_s_per_view"]
            cpu = r["new_cpu_per_view"] / r["old_cpu_per_view"]
            amortised = (r["new_s_per_view"] + r["new_bake_s"] / 360) / r["old_s_per_view"]
            print(f"   {'':>28} new/old per view: wall {wall:.2f}x, CPU {cpu:.2f}x (wall with the sky bake spread over "
                  f"360 views {amortised:.2f}x); reference {r['ref_s_per_view']:.1f} s/view")
            if not defects:
                y, x = before_after_figure(crops, ROOT / "docs" / "images" / "shading_noise_before_after.png")
                print(f"   wrote docs/images/shading_noise_before_after.png (view {NOISE_VIEWS[0]}, {CROP}x{CROP} px "
                      f"at row {y}, column {x}: the old method's largest error)")


if __name__ == "__main__":
    main()
