"""Learning tables over seeds (issue 14 item 2), shared by the training benchmarks.

Every cell is the mean +- sample standard deviation over the seeds' evaluation means; every table carries the
"body fit only" row (the conditioning body's SDF through the same extraction, scored the same way) and the
extraction floor. Two rows differ only when their means are further apart than the larger of their spreads;
anything closer is reported as no difference.
"""

from __future__ import annotations

import math

# (report key, column title, lower is better)
COLUMNS = (
    ("icon_chamfer_cm", "Chamfer (cm)", True),
    ("icon_p2s_cm", "P2S (cm)", True),
    ("icon_normal_error", "normal err", True),
    ("normal_consistency", "NC (G_s)", False),
)
BODY_ROW = "body fit only"


def seed_stats(means: list[dict[str, float]]) -> dict[str, tuple[float, float]]:
    """Per column: (mean, sample std) over seeds; std 0 for one seed."""
    out = {}
    for key, _, _ in COLUMNS:
        xs = [m[key] for m in means if not math.isnan(m.get(key, math.nan))]
        if not xs:
            out[key] = (math.nan, math.nan)
            continue
        mu = sum(xs) / len(xs)
        sd = math.sqrt(sum((x - mu) ** 2 for x in xs) / (len(xs) - 1)) if len(xs) > 1 else 0.0
        out[key] = (mu, sd)
    return out


def compare(a: dict[str, tuple[float, float]], b: dict[str, tuple[float, float]], key: str) -> str:
    """'better', 'worse' or 'no difference': a against b on one column, the spread deciding."""
    (ma, sa), (mb, sb) = a[key], b[key]
    if any(math.isnan(x) for x in (ma, mb)) or abs(ma - mb) <= max(sa, sb):
        return "no difference"
    lower_better = next(lb for k, _, lb in COLUMNS if k == key)
    return "better" if (ma < mb) == lower_better else "worse"


def cell(stat: tuple[float, float], seeds: int) -> str:
    mu, sd = stat
    if math.isnan(mu):
        return "n/a"
    return f"{mu:.3f} ± {sd:.3f}" if seeds > 1 else f"{mu:.3f}"


def markdown_table(
    rows: list[tuple[str, dict[str, tuple[float, float]], int]],
    body: dict[str, float] | None,
    floor_mm: float | None,
) -> list[str]:
    """rows: (name, seed_stats, number of seeds); body: the body-only means (deterministic: no spread)."""
    lines = [
        "| variant | seeds | " + " | ".join(title for _, title, _ in COLUMNS) + " |",
        "| --- | ---: | " + " | ".join("---:" for _ in COLUMNS) + " |",
    ]
    for name, stats, n in rows:
        lines.append(f"| {name} | {n} | " + " | ".join(cell(stats[k], n) for k, _, _ in COLUMNS) + " |")
    if body is not None:
        lines.append(
            f"| {BODY_ROW} | - | " + " | ".join(cell((body[k], 0.0), 1) for k, _, _ in COLUMNS) + " |"
        )
    if floor_mm is not None:
        lines += ["", f"Extraction floor (the exact body SDF through the same extraction, Chamfer against the body "
                      f"itself): {floor_mm:.2f} mm."]  # fmt: skip
    return lines


def body_stats(body: dict[str, float]) -> dict[str, tuple[float, float]]:
    """The body-only row as seed_stats (one deterministic value, no spread)."""
    return {k: (body[k], 0.0) for k, _, _ in COLUMNS}


def ordering_lines(
    stats: dict[str, dict[str, tuple[float, float]]], order: list[str], keys: tuple[str, ...]
) -> list[str]:
    """Does `order` (best first) hold, pair by pair, on each column? A pair inside the spread holds neither way."""
    lines = []
    for key in keys:
        present = [n for n in order if n in stats]
        if len(present) < 2:
            continue
        verdicts = []
        for a, b in zip(present, present[1:], strict=False):
            verdict = compare(stats[a], stats[b], key)
            (ma, _), (mb, _) = stats[a][key], stats[b][key]
            rel = 100 * (mb - ma) / mb if mb else math.nan
            verdicts.append((a, b, verdict, rel))
        holds = all(v == "better" for _, _, v, _ in verdicts)
        parts = [
            f"{a} vs {b}: {v} ({abs(rel):.1f}% {'lower' if rel >= 0 else 'higher'})"
            for a, b, v, rel in verdicts
        ]
        lines.append(
            f"- {key}: {' < '.join(present)} {'holds' if holds else 'does NOT hold'} — " + "; ".join(parts)
        )
    return lines
