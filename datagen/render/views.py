"""Which views a recipe asks for: cameras (docs/conventions.md) and the per-view variation values.

Each view's generator is np.random.default_rng([recipe.seed, subject_seed(subject.id), view index]), so a
view's values do not depend on which other views are rendered (`--views` picks a subset, same values).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from datagen.core.camera import Camera, framing_half_height, orbit_yaws
from datagen.core.errors import InputError
from datagen.core.seeding import subject_seed
from datagen.render.variation import ViewVariation, draw_view_variations
from datagen.subjects.record import Subject


@dataclass(frozen=True)
class ViewSpec:
    index: int  # view number in the recipe's orbit (0 .. views-1)
    variant: int  # albedo variant (0 .. albedo_variants-1); variants of a view share camera and lighting
    yaw_deg: float
    pitch_deg: float
    camera: Camera
    variation: ViewVariation


def subject_height(subject: Subject) -> float:
    y = subject.scan.vertices[:, 1]
    return float(y.max() - y.min())


def subject_radius(subject: Subject) -> float:
    """Largest distance of any scan or body vertex from the origin (the orbit's centre)."""
    radii = [np.linalg.norm(subject.scan.vertices, axis=1).max()]
    if len(subject.body.vertices):
        radii.append(np.linalg.norm(subject.body.vertices, axis=1).max())
    return float(max(radii))


def region_labels(subject: Subject) -> tuple[int, ...]:
    regions = getattr(subject.scan, "regions", None)
    if regions is None:
        return ()
    return tuple(int(v) for v in np.unique(regions))


def check_renderable(subject: Subject) -> None:
    if subject.frame != "canonical":
        raise InputError(
            f"subject '{subject.id}' is in the '{subject.frame}' frame; render needs the canonical frame "
            "(datagen.subjects.canonical.to_canonical)"
        )
    if len(subject.scan.vertices) == 0 or len(subject.scan.faces) == 0:
        raise InputError(f"subject '{subject.id}' has an empty scan mesh")
    if not np.all(np.isfinite(subject.scan.vertices)):
        raise InputError(f"subject '{subject.id}' has NaN or infinite scan vertices")
    if subject_height(subject) <= 0.0:
        raise InputError(f"subject '{subject.id}' has zero height")


def make_camera(subject: Subject, settings, yaw_deg: float, pitch_deg: float) -> Camera:
    """The camera of one view: framing fixed per subject (fill of the scan's height), orbit around the origin."""
    height = subject_height(subject)
    half_height = framing_half_height(height, settings.fill)
    distance = Camera.__dataclass_fields__["distance"].default
    if settings.projection == "perspective":
        # Far enough that the subject's height fills `fill` of the image at the orbit centre, and outside it.
        distance = max(half_height / math.tan(math.radians(settings.fov_deg) / 2.0), 2.0 * subject_radius(subject))
    return Camera(
        width=settings.width,
        height=settings.height,
        yaw_deg=yaw_deg,
        pitch_deg=pitch_deg,
        projection=settings.projection,
        half_height=half_height,
        fov_deg=settings.fov_deg,
        distance=distance,
    )


def plan_views(subject: Subject, recipe) -> list[ViewSpec]:
    """Every (view, variant) of the recipe for this subject, in order."""
    check_renderable(subject)
    settings = recipe.render
    height = subject_height(subject)
    labels = region_labels(subject)
    base = subject_seed(subject.id)
    specs = []
    for index, yaw in enumerate(orbit_yaws(settings.views, settings.yaw_start_deg)):
        rng = np.random.default_rng([recipe.seed, base, index])
        lo, hi = settings.pitch_range_deg
        pitch = float(rng.uniform(lo, hi)) if hi > lo else float(lo)
        camera = make_camera(subject, settings, yaw, pitch)
        for variation in draw_view_variations(rng, recipe.variation, yaw, height, labels):
            specs.append(ViewSpec(index, variation.variant, yaw, pitch, camera, variation))
    return specs


def select_views(specs: list[ViewSpec], indices) -> list[ViewSpec]:
    """The specs of the given view indices (all their variants), refusing indices outside the orbit."""
    wanted = sorted(set(int(i) for i in indices))
    count = max((s.index for s in specs), default=-1) + 1
    bad = [i for i in wanted if not 0 <= i < count]
    if bad:
        raise InputError(f"view index {bad[0]} is outside this recipe's {count} views (0..{count - 1})")
    keep = set(wanted)
    return [s for s in specs if s.index in keep]


def opposite_camera(camera: Camera) -> Camera:
    """The camera looking back along the same line of sight: yaw + 180 and the pitch negated (its eye is the
    view's eye mirrored through the target), as ICON's normal_B is rendered."""
    return replace(camera, yaw_deg=float((camera.yaw_deg + 180.0) % 360.0), pitch_deg=-camera.pitch_deg)
