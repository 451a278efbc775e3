"""`datagen render` and `datagen preview` end to end, through the real loaders and a subprocess."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from tests.render.fixtures import anny_subject, write_generic_subject

ROOT = Path(__file__).resolve().parents[2]


def run(*args):
    return subprocess.run([sys.executable, "-m", "datagen.cli", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, env={"HF_HUB_OFFLINE": "1", "PATH": "/usr/bin:/bin"})


def test_render_then_preview(tmp_path):
    data = tmp_path / "data"
    write_generic_subject(anny_subject("person_a"), data / "person_a")
    (data / "broken").mkdir()
    (data / "broken" / "subject.toml").write_text('[scan]\nmesh = "missing.obj"\n[body]\nmodel = "mesh"\nmesh = "b.ply"\n')
    (data / "no_body").mkdir()
    (data / "no_body" / "subject.toml").write_text('[scan]\nmesh = "scan.obj"\n')
    out = tmp_path / "out"
    done = run("render", data, "--recipe", "render_configs/tiny.toml", "--out", out, "--views", "0,2")
    assert done.returncode == 1, done.stderr  # one subject failed: reported, the other rendered
    assert "person_a: 2 views" in done.stdout and "broken" in done.stdout and "missing.obj" in done.stdout
    assert "missing[body]table" in "".join(done.stdout.split())  # printed as text, not as rich markup (wrapped)
    files = sorted(p.name for p in (out / "person_a").iterdir())
    assert "view_0000.rgb.png" in files and "view_0002.depth.exr" in files and "view_0001.rgb.png" not in files
    assert (out / "recipe.toml").is_file() and json.loads((out / "person_a" / "render.json").read_text())["ok"]
    assert "view_0000.aov_mask.png" in files and "view_0000.alpha.png" not in files
    saved = json.loads((out / "person_a" / "subject.json").read_text())  # the views' cameras are canonical
    assert np.asarray(saved["source_to_canonical"]).shape == (4, 4) and saved["id"] == "person_a"
    # rerun: the finished subject is skipped, not rendered again
    again = run("render", data / "person_a", "--recipe", "render_configs/tiny.toml", "--out", out, "--views", "0,2")
    assert again.returncode == 0 and "skipped" in again.stdout, again.stdout + again.stderr
    sheet = tmp_path / "sheet.png"
    shown = run("preview", out, "--out", sheet, "--size", "64")
    assert shown.returncode == 0, shown.stderr
    image = np.asarray(Image.open(sheet))
    assert image.shape[1] == 8 * 64 and (image == [60, 255, 90]).all(axis=-1).sum() > 20  # outlines drawn


def test_bad_recipe_and_bad_views_are_one_line(tmp_path):
    data = write_generic_subject(anny_subject("person_b"), tmp_path / "person_b")
    bad = tmp_path / "bad.toml"
    bad.write_text("[render]\nviews = 0\n")
    done = run("render", data, "--recipe", bad, "--out", tmp_path / "out")
    assert done.returncode == 2 and "'render.views'" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    done = run("render", data, "--recipe", "render_configs/tiny.toml", "--out", tmp_path / "out", "--views", "9")
    assert done.returncode == 2 and "--views" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    done = run("render", data, "--recipe", "render_configs/tiny.toml", "--out", tmp_path / "out", "--views", "0,one")
    assert done.returncode == 2 and done.stderr == "error: --views must be comma-separated integers, got '0,one'\n"
    done = run("preview", tmp_path / "nothing_here", "--out", tmp_path / "s.png")
    assert done.returncode == 2 and "not a render output folder" in done.stderr


def test_missing_llvm_is_one_actionable_line(tmp_path):
    data = write_generic_subject(anny_subject("person_c"), tmp_path / "person_c")
    recipe = tmp_path / "llvm.toml"
    recipe.write_text('[render]\nviews = 1\nwidth = 16\nheight = 16\nvariant = "llvm_ad_rgb"\n')
    done = subprocess.run([sys.executable, "-m", "datagen.cli", "render", str(data), "--recipe", str(recipe), "--out",
                           str(tmp_path / "out")], cwd=ROOT, capture_output=True, text=True,
                          env={"HF_HUB_OFFLINE": "1", "PATH": "/usr/bin:/bin", "DRJIT_LIBLLVM_PATH": "/nonexistent.so"})
    assert done.returncode == 2 and "libllvm19" in done.stderr and "--backend pyrender" in done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith("error: ")
