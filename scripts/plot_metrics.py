#!/usr/bin/env python
"""Plot the loss curves of one or more `sesdf train` runs (RUN/metrics.csv) into a PNG, and print a summary.

    .venv/bin/python scripts/plot_metrics.py RUN [RUN ...] --out curves.png [--terms total,L_s,L_o,L_r]

Drawn with Pillow (no plotting library needed): one panel per loss term, one colour per run, log-scale y.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

from PIL import Image, ImageDraw

COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75)]


def read_metrics(run: Path) -> list[dict[str, float]]:
    path = run / "metrics.csv" if run.is_dir() else run
    if not path.is_file():
        sys.exit(f"error: {path}: no metrics.csv (is this a `sesdf train` run folder?)")
    with path.open(newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def panel(draw: ImageDraw.ImageDraw, box, runs: dict[str, list[dict]], term: str) -> None:
    x0, y0, x1, y1 = box
    draw.rectangle(box, outline=(0, 0, 0))
    draw.text((x0 + 6, y0 + 4), term, fill=(0, 0, 0))
    pts = [(r["step"], r[term]) for rows in runs.values() for r in rows if r.get(term, 0) > 0]
    if not pts:
        draw.text((x0 + 6, y0 + 20), "(no positive values)", fill=(120, 120, 120))
        return
    s_lo, s_hi = min(p[0] for p in pts), max(p[0] for p in pts)
    v_lo, v_hi = math.log10(min(p[1] for p in pts)), math.log10(max(p[1] for p in pts))
    v_hi = v_hi if v_hi > v_lo else v_lo + 1
    s_hi = s_hi if s_hi > s_lo else s_lo + 1
    draw.text(
        (x0 + 6, y1 - 14),
        f"step {s_lo:g}..{s_hi:g}   {10**v_lo:.3g}..{10**v_hi:.3g} (log)",
        fill=(90, 90, 90),
    )

    def xy(step: float, value: float) -> tuple[float, float]:
        return (x0 + 8 + (step - s_lo) / (s_hi - s_lo) * (x1 - x0 - 16),
                y1 - 20 - (math.log10(value) - v_lo) / (v_hi - v_lo) * (y1 - y0 - 40))  # fmt: skip

    for colour, rows in zip(COLOURS * 4, runs.values(), strict=False):
        line = [xy(r["step"], r[term]) for r in rows if r.get(term, 0) > 0]
        if len(line) > 1:
            draw.line(line, fill=colour, width=2)
        elif line:
            draw.ellipse([line[0][0] - 2, line[0][1] - 2, line[0][0] + 2, line[0][1] + 2], fill=colour)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, default=Path("metrics.png"))
    ap.add_argument("--terms", default="total,L_s,L_o,L_r")
    args = ap.parse_args()
    runs = {str(r): read_metrics(r) for r in args.runs}
    terms = [t for t in args.terms.split(",") if t]
    w, h = 480, 300
    img = Image.new("RGB", (w * 2, h * math.ceil(len(terms) / 2) + 20 * len(runs)), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    for i, term in enumerate(terms):
        col, row = i % 2, i // 2
        panel(draw, (col * w + 4, row * h + 4, (col + 1) * w - 4, (row + 1) * h - 4), runs, term)
    legend_y = h * math.ceil(len(terms) / 2)
    for j, (name, colour) in enumerate(zip(runs, COLOURS * 4, strict=False)):
        draw.rectangle([8, legend_y + 20 * j + 4, 20, legend_y + 20 * j + 16], fill=colour)
        draw.text((26, legend_y + 20 * j + 4), name, fill=(0, 0, 0))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    img.save(args.out)
    for name, rows in runs.items():
        if rows:
            first, last = rows[0], rows[-1]
            print(f"{name}: steps {first['step']:g}..{last['step']:g}, total {first['total']:.4f} -> {last['total']:.4f}, "
                  f"L_o {first['L_o']:.4f} -> {last['L_o']:.4f}, {last['records_per_s']:.1f} records/s at the end")  # fmt: skip
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
