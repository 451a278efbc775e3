"""`datagen inspect PATH`: load one subject or every subject of a dataset and report what a person needs to
judge them (size, topology, height, units/up, how well the body fit sits in the scan, texture).

A bad subject becomes a row with its problem; the others are still inspected, so one pass over a
dataset lists every bad subject. Each row is a plain dict (the CLI prints a table of them).
"""

from __future__ import annotations

from pathlib import Path

from rich.table import Table

from datagen.core.errors import InputError
from datagen.subjects.canonical import (
    canonical_transform,
    check_fit,
    check_upright,
    choose_frame,
    fit_agreement,
)
from datagen.subjects.load import SubjectRef, discover
from datagen.subjects.prepare import SubjectOptions, load_source
from datagen.subjects.topology import mesh_topology

COLUMNS = (
    ("id", "id"), ("vertices", "vertices"), ("faces", "faces"), ("watertight", "watertight"),
    ("holes", "holes"), ("components", "components"), ("height_m", "height (m)"), ("units", "units"),
    ("up", "up"), ("body_scan_m", "body-scan (m)"), ("texture", "texture"), ("status", "status"),
)


def inspect_path(path: str | Path, *, options: SubjectOptions | None = None) -> list[dict]:
    """One row per subject. Rows of bad subjects have status "bad" and `error` (the one-line message).
    options: how subjects are loaded and the fit tolerances, as for every command (datagen.subjects.prepare)."""
    return [inspect_subject(ref, options=options) for ref in discover(path)]


def inspect_subject(ref: SubjectRef, *, options: SubjectOptions | None = None) -> dict:
    options = options or SubjectOptions()
    fit_tolerance, height_tolerance = options.fit_tolerance, options.height_tolerance
    row: dict = {"id": ref.id, "path": str(ref.path), "layout": ref.layout, "status": "ok", "error": None}
    try:
        subject = load_source(ref, options)
        scan = subject.scan
        topology = mesh_topology(scan.vertices, scan.faces)
        row.update(
            vertices=topology.vertices,  # welded: a UV seam's split copies count once
            faces=len(scan.faces),
            zero_area_faces_dropped=int(subject.provenance.get("scan_zero_area_faces_dropped", 0)),
            watertight=topology.watertight,
            holes=topology.boundary_loops,
            components=topology.components,
            texture=_appearance(scan),
        )
        frame = choose_frame(subject)
        row.update(height_m=round(frame.height_m, 4),
                   units=f"{frame.units} ({'guessed' if frame.units_guessed else 'declared'})",
                   up=f"{frame.up} ({'guessed' if frame.up_guessed else 'declared'})")
        canonical = subject.transformed(canonical_transform(subject, frame), "canonical")
        agreement = fit_agreement(canonical.scan.vertices, canonical.scan.faces, canonical.body.vertices)
        row.update(body_scan_m=round(agreement.median_distance_m, 4),
                   height_ratio=round(agreement.height_ratio, 4))
        check_upright(canonical, frame)
        check_fit(agreement, subject.provenance.get("body", str(ref.path)), fit_tolerance, height_tolerance)
    except InputError as e:
        row.update(status=f"bad: {e.problem}", error=str(e))
    return row


def report_table(rows: list[dict], title: str | None = None) -> Table:
    table = Table(title=title)
    for key, header in COLUMNS:
        table.add_column(header, overflow="fold", justify="right" if key not in ("id", "status", "texture") else "left")
    for row in rows:
        table.add_row(*(_cell(row.get(key)) for key, _ in COLUMNS),
                      style=None if row["error"] is None else "red")
    return table


def _cell(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return str(value)


def _appearance(scan) -> str:
    if scan.texture is not None:
        return f"{scan.texture.shape[1]}x{scan.texture.shape[0]}"
    return "vertex colours" if scan.vertex_colors is not None else "none"
