#!/usr/bin/env python
"""Rendering benchmark (prints figures; not a test). Record the output in docs/benchmarks.md ("Rendering").

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_render.py            # 36 views per case, a full 360-view subject
    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_render.py --quick    # ~1 minute idle: 6 views per case, 18 of 360

1. views/s and peak memory (RSS of a fresh process per case) at 512x512 for a ~300k-face and a ~30k-face
   clothed scan, AOVs only (mask + albedo + normal + depth) and shaded RGB at the recipe's spp on top,
   Mitsuba and pyrender (OSMesa) in the same run; the first view (JIT) is reported apart;
2. a full subject at render_configs/thuman360.toml (360 views, 512x512, spp 4, AOVs), rendered, encoded and
   written as `datagen render` does; --quick renders 18 of the 360 views and projects the rest at the steady rate;
3. memory across many subjects in one process (RSS after each), the known Mitsuba growth question.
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
    from datagen.recipe import load_recipe
    from datagen.render.pipeline import make_renderer
    from datagen.render.views import plan_views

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
    from datagen.recipe import load_recipe
    from datagen.render.batch import render_one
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
    from datagen.recipe import load_recipe
    from datagen.render.pipeline import render_subject
    from datagen.subjects.load import discover

    recipe = load_recipe(ROOT / "render_configs" / "preview.toml")
    subjects = [load(ref.path) for ref in discover(dataset)]
    rss = [rss_mb()]
    for k in range(rounds):
        for _ in render_subject(subjects[k % len(subjects)], recipe, views=list(range(views))):
            pass
        rss.append(rss_mb())
    return rss


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="about a minute: fewer views and subjects")
    parser.add_argument("--case", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.case:
        print(json.dumps(case(*json.loads(args.case))))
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
    print(f"\nload average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
