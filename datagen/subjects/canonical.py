"""The canonical frame (docs/conventions.md): y up, metres, origin x/z at the body's pelvis, y at the scan's
bounding-box middle. A subject moves there by one similarity transform, stored as `source_to_frame`.

Units and up axis come from the manifest when it declares them, else they are guessed from the scan:
up is whichever of y and z the scan is longer along (x is up in no convention we meet), and the unit is
the one that makes the scan's height closest to a person's. Declared and guessed values pass the same
checks: the height must be a person's, and the body fit must stand upright along the chosen up axis (a wrong
up axis lays it down). Before a subject is used, its body fit must also agree with its scan (median
body-to-scan distance and height ratio); a misaligned fit, a known THUman2.0 failure, is an InputError with
the figures rather than a silently wrong sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import igl
import numpy as np

from datagen.core.errors import InputError
from datagen.subjects.anny_body import ANNY_TO_YUP
from datagen.subjects.record import BodyFit, Subject, invert_similarity

UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001}
# The common z-up convention (z up, facing -y; ANNY's too) -> y up, facing +z: (x, y, z) -> (x, z, -y).
Z_UP_TO_Y_UP = ANNY_TO_YUP
TYPICAL_HEIGHT_M = 1.5  # the unit guess picks the unit that puts the scan's height nearest this (in log scale)
PLAUSIBLE_HEIGHT_M = (0.2, 3.0)
DEFAULT_FIT_TOLERANCE_M = 0.05  # median body-vertex-to-scan distance
DEFAULT_HEIGHT_TOLERANCE = 0.15  # body height / scan height must lie within 1 -+ this
_FIT_SAMPLES = 3000  # body vertices measured (evenly strided); the median is stable long before all 10k
# Joints that say which way a model's body stands: (head, left foot, right foot) rows of BodyFit.joints.
UP_JOINTS = {"smplx": (15, 7, 8), "smpl": (15, 7, 8), "anny": (103, 6, 26)}
# The feet-to-head line of an upright body is within ~75 deg of up (sitting with the legs stretched out is
# about 45 deg; a wrong up axis puts it near 90 deg, an upside-down file near 180).
MIN_UPRIGHT_COSINE = 0.25
# Without joints: a body this many times longer along a horizontal axis than along up lies down
# (arm span is about a person's height; a standing person on a wrong up axis is 2-6 times longer across).
MAX_LYING_RATIO = 1.5


@dataclass(frozen=True)
class FrameChoice:
    units: str
    units_guessed: bool
    up: str
    up_guessed: bool
    height_m: float  # the scan's extent along the up axis


@dataclass(frozen=True)
class FitAgreement:
    median_distance_m: float  # median distance from body vertices to the scan surface
    body_height_m: float
    scan_height_m: float

    @property
    def height_ratio(self) -> float:
        return self.body_height_m / max(self.scan_height_m, 1e-12)


def guess_up(vertices: np.ndarray) -> str:
    extent = np.ptp(vertices, axis=0)
    return "z" if extent[2] > extent[1] else "y"


def guess_units(height: float) -> str:
    """The unit whose height in metres is nearest a typical person's, on a log scale."""
    if not height > 0:
        return "m"
    return min(UNIT_SCALE, key=lambda u: abs(math.log(height * UNIT_SCALE[u] / TYPICAL_HEIGHT_M)))


def up_rotation(up: str) -> np.ndarray:
    return np.eye(3) if up == "y" else Z_UP_TO_Y_UP


def frame_guess(vertices: np.ndarray, up: str | None, units: str | None) -> tuple[str, str, float]:
    """The up axis and unit, each as given or else guessed from `vertices` (see the module doc), and the height
    along that up axis in the file's units. Names are checked by the callers."""
    up = up or guess_up(vertices)
    height = float(np.ptp(np.asarray(vertices) @ up_rotation(up)[1]))
    return up, units or guess_units(height), height


def choose_frame(subject: Subject, units: str | None = None, up: str | None = None) -> FrameChoice:
    """Units and up axis: the arguments, else the manifest's (provenance), else guessed from the scan."""
    scan_path = subject.provenance.get("scan", subject.id)
    manifest = subject.provenance.get("manifest", scan_path)
    up = up or subject.provenance.get("up") or None
    units = units or subject.provenance.get("units") or None
    if up not in (None, "y", "z"):
        raise InputError(f"up axis '{up}' is not 'y' or 'z'", manifest)
    if units not in (None, *UNIT_SCALE):
        raise InputError(f"units '{units}' are not one of {', '.join(UNIT_SCALE)}", manifest)
    up_guessed, units_guessed = up is None, units is None
    up, units, height = frame_guess(subject.scan.vertices, up, units)
    height_m = height * UNIT_SCALE[units]
    if not plausible_height(height_m):
        if units_guessed:
            raise InputError(f"scan is {height:.4g} units tall along {up}, not a person's height in m, cm or mm; "
                             "declare units (and up) in subject.toml", scan_path)
        likely = guess_units(height)
        advice = (f"the scan looks like {likely}; fix `units`" if plausible_height(height * UNIT_SCALE[likely])
                  else "no unit gives a person's height; check `units` and `up`")
        raise InputError(f"declared units '{units}' give a {height_m:.4g} m tall scan (along {up}); {advice} "
                         "in subject.toml", manifest)
    return FrameChoice(units, units_guessed, up, up_guessed, height_m)


def plausible_height(height_m: float) -> bool:
    """Whether a height in metres is a person's (PLAUSIBLE_HEIGHT_M)."""
    low, high = PLAUSIBLE_HEIGHT_M
    return low <= height_m <= high


def body_up_direction(body: BodyFit) -> np.ndarray | None:
    """The unit vector from the feet to the head, where the body's model names those joints (else None)."""
    rows = UP_JOINTS.get(body.model)
    if rows is None or len(body.joints) <= max(rows):
        return None
    head, left, right = body.joints[list(rows)]
    direction = head - 0.5 * (left + right)
    length = float(np.linalg.norm(direction))
    return direction / length if length > 0 else None


@dataclass(frozen=True)
class Stance:
    """Why a body does not stand upright along +y."""

    how: str  # "upside down" or "lying down"
    figure: str  # the measurement that says so
    lies_along: int  # the y-up axis it lies along: 0 (x) or 2 (z, where the other candidate up axis lands)


def stance_problem(body: BodyFit, up: str = "y") -> Stance | None:
    """None when the body fit (y up) stands along +y; else how it fails (`up`: the source's axis named in the
    figure). A model fit's feet-to-head line must point up; a mesh fit (no joints) must not be much longer
    along a horizontal axis than along up."""
    direction = body_up_direction(body)
    if direction is not None:
        if direction[1] >= MIN_UPRIGHT_COSINE:
            return None
        angle = math.degrees(math.acos(float(np.clip(direction[1], -1.0, 1.0))))
        how = "upside down" if direction[1] <= -MIN_UPRIGHT_COSINE else "lying down"
        return Stance(how, f"its feet-to-head line is {angle:.0f} deg from {up}",
                      int(np.argmax(np.abs(direction[[0, 2]]))) * 2)  # fmt: skip
    extent = np.ptp(body.vertices, axis=0)
    lies_along = 0 if extent[0] >= extent[2] else 2
    if extent[lies_along] <= MAX_LYING_RATIO * extent[1]:
        return None
    return Stance("lying down", f"it is {extent[1]:.2f} m along {up} but {extent[lies_along]:.2f} m across",
                  lies_along)  # fmt: skip


def other_up(up: str) -> str:
    return "z" if up == "y" else "y"


def check_upright(canonical: Subject, frame: FrameChoice) -> None:
    """InputError unless the body fit stands along +y, i.e. the up axis (declared or guessed) is right."""
    stance = stance_problem(canonical.body, frame.up)
    if stance is None:
        return
    advice = f"the scan looks {other_up(frame.up)}-up" if stance.lies_along == 2 and stance.how == "lying down" \
        else "neither y nor z stands it upright"
    body_path = canonical.provenance.get("body", canonical.id)
    if frame.up_guessed:
        raise InputError(f"body fit is {stance.how} with up '{frame.up}' (guessed: {stance.figure}); {advice}; "
                         "declare `up` in subject.toml", body_path)
    raise InputError(f"declared up '{frame.up}' puts the body fit {stance.how} ({stance.figure}); {advice}; "
                     "fix `up` in subject.toml", canonical.provenance.get("manifest", body_path))


def canonical_transform(subject: Subject, frame: FrameChoice) -> np.ndarray:
    """The 4x4 from source coordinates: rotate up to +y, scale to metres, move the origin (see module doc)."""
    if subject.frame != "source":
        raise ValueError(f"subject {subject.id} is already in frame '{subject.frame}'")
    linear = up_rotation(frame.up) * UNIT_SCALE[frame.units]
    scan = subject.scan.vertices @ linear.T
    body = subject.body.vertices @ linear.T
    pelvis = subject.body.pelvis
    centre = np.median(body, axis=0) if pelvis is None else linear @ pelvis
    matrix = np.eye(4)
    matrix[:3, :3] = linear
    matrix[:3, 3] = [-centre[0], -0.5 * (scan[:, 1].min() + scan[:, 1].max()), -centre[2]]
    return matrix


def body_mesh_frame(
    body: BodyFit, path: str | Path, units: str | None = None, up: str | None = None
) -> tuple[FrameChoice, np.ndarray]:
    """A body fit given alone (`sesdf reconstruct --body`, no scan): its units and up axis (given, else guessed
    from the body as a scan's are) and the 4x4 into the canonical frame's axes and units, y at the body's
    bounding-box middle and x/z at its pelvis where known. Without one, the file's own vertical axis stays where
    it passes through the body's box (an export's, PIFu's and ICON's frames put the image centre there), else the
    box's centre is taken. InputError naming `path` when the body is not a person's height, lies down or (a fit
    with joints) stands upside down."""
    if up not in (None, "y", "z") or units not in (None, *UNIT_SCALE):
        raise InputError(f"up '{up}' / units '{units}': up is y or z, units one of {', '.join(UNIT_SCALE)}", path)
    up_given, units_given = up is not None, units is not None
    up, units, height = frame_guess(body.vertices, up, units)
    height_m = height * UNIT_SCALE[units]
    if not plausible_height(height_m):
        looks = guess_units(height)
        if units_given and plausible_height(height * UNIT_SCALE[looks]):
            problem = f"--units {units} make it {height_m:.4g} m; it looks like {looks}"
        else:
            problem = "no unit (m, cm, mm) makes that a person's 0.2-3 m; check --up and --units"
        raise InputError(f"body is {height:.4g} units tall along {up}: {problem}", path)
    linear = np.eye(4)
    linear[:3, :3] = up_rotation(up) * UNIT_SCALE[units]
    moved = body.transformed(linear)
    stance = stance_problem(moved, up)
    if stance is not None:
        if stance.how == "upside down":
            advice = "turn the file 180 deg about a horizontal axis"
        else:
            advice = f"give --up {other_up(up)}" if stance.lies_along == 2 else "neither y nor z stands it upright"
        raise InputError(f"body is {stance.how} with up '{up}' ({'given' if up_given else 'guessed'}: "
                         f"{stance.figure}); {advice}", path)  # fmt: skip
    lo, hi = moved.vertices.min(axis=0), moved.vertices.max(axis=0)
    if moved.pelvis is not None:
        origin = moved.pelvis
    elif np.all((lo[[0, 2]] <= 0) & (hi[[0, 2]] >= 0)):
        origin = np.zeros(3)
    else:
        origin = 0.5 * (lo + hi)
    matrix = linear.copy()
    matrix[:3, 3] = [-origin[0], -0.5 * (lo[1] + hi[1]), -origin[2]]
    return FrameChoice(units, not units_given, up, not up_given, height_m), matrix


def fit_agreement(scan_vertices: np.ndarray, scan_faces: np.ndarray, body_vertices: np.ndarray) -> FitAgreement:
    """How well a body fit sits in its scan, both given y up in metres."""
    stride = max(1, len(body_vertices) // _FIT_SAMPLES)
    points = np.ascontiguousarray(body_vertices[::stride], dtype=np.float64)
    squared, _, _ = igl.point_mesh_squared_distance(
        points, np.ascontiguousarray(scan_vertices, dtype=np.float64), np.ascontiguousarray(scan_faces, dtype=np.int64)
    )
    return FitAgreement(
        median_distance_m=float(np.sqrt(np.median(squared))),
        body_height_m=float(np.ptp(body_vertices[:, 1])),
        scan_height_m=float(np.ptp(scan_vertices[:, 1])),
    )


def check_fit(agreement: FitAgreement, path: str | Path, fit_tolerance: float = DEFAULT_FIT_TOLERANCE_M,
              height_tolerance: float = DEFAULT_HEIGHT_TOLERANCE) -> None:
    if not agreement.median_distance_m <= fit_tolerance:
        raise InputError(f"body fit is {agreement.median_distance_m:.3f} m from the scan (median); "
                         f"max allowed {fit_tolerance:g} (loosen with --fit-tolerance)", path)
    if not abs(agreement.height_ratio - 1.0) <= height_tolerance:
        raise InputError(f"body fit is {agreement.body_height_m:.3f} m tall but the scan is "
                         f"{agreement.scan_height_m:.3f} m (ratio {agreement.height_ratio:.2f}); "
                         f"max allowed difference {height_tolerance:.0%}", path)


def to_canonical(
    subject: Subject,
    *,
    fit_tolerance: float = DEFAULT_FIT_TOLERANCE_M,
    height_tolerance: float = DEFAULT_HEIGHT_TOLERANCE,
    units: str | None = None,
    up: str | None = None,
) -> Subject:
    """The subject in the canonical frame, its fit checked; provenance records the units, up axis and figures."""
    frame = choose_frame(subject, units, up)
    out = subject.transformed(canonical_transform(subject, frame), "canonical")
    check_upright(out, frame)
    agreement = fit_agreement(out.scan.vertices, out.scan.faces, out.body.vertices)
    check_fit(agreement, subject.provenance.get("body", subject.id), fit_tolerance, height_tolerance)
    provenance = dict(subject.provenance)
    provenance.update(
        units=frame.units,
        units_from="guessed" if frame.units_guessed else "declared",
        up=frame.up,
        up_from="guessed" if frame.up_guessed else "declared",
        height_m=f"{frame.height_m:.4f}",
        body_scan_median_m=f"{agreement.median_distance_m:.4f}",
        body_scan_height_ratio=f"{agreement.height_ratio:.4f}",
    )
    return replace(out, provenance=provenance)


def canonical_to_source(subject: Subject) -> np.ndarray:
    """The 4x4 that maps this subject's (canonical) coordinates back to its source file's."""
    return invert_similarity(subject.source_to_frame)


def from_canonical(subject: Subject) -> Subject:
    """The subject back in its source file's coordinates (frame "source", identity transform)."""
    back = subject.transformed(canonical_to_source(subject), "source")
    return replace(back, source_to_frame=np.eye(4))

