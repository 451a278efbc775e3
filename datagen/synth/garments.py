"""Procedural garments as shells displaced from the body surface (the outfit itself is drawn in outfits.py).

Each garment covers a set of surface vertices (chosen by body part and rest-pose limb/height coordinates, so
a sleeve length means the same in every pose) and pushes them out along the smoothed normal: a base standoff
that varies smoothly over the body, more where cloth hangs free (hems, cuffs), less where it rests on the
body (shoulders, waistbands), plus folds: rings around bent limbs, vertical drapes on loose tops, and fine
ridged wrinkles. Layers are applied inside out, each at least a few millimetres over the one below, and
coverage changes from one vertex to the next, so every hem and cuff is a step, as on a real scan.
Skirts and long hair are separate surfaces (see tubes.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.synth.bodies import PART, Body, joint
from datagen.synth.noise import smoothstep, wave_noise
from datagen.synth.surface import Surface

# Label per texel in regions.png (0 = skin); also the layer order, inside out, of the body-surface garments.
REGIONS = ("skin", "hair", "top", "bottom", "outer", "dress", "skirt", "shoes", "eyes")
REGION = {name: i for i, name in enumerate(REGIONS)}
MIN_GAP = 0.003  # metres a garment surface keeps over the body or the layer below


@dataclass(frozen=True)
class Landmarks:
    """Rest-pose heights (y, metres) that garment lengths are measured from."""

    hip: float  # hip joints
    crotch: float
    neck: float  # base of the neck
    neck_z: float  # depth of the neck's axis
    eye: float
    head_top: float
    torso_z: float  # depth of the torso's mid-plane
    head_center: np.ndarray  # (3,) centre of the skull, rest pose

    @property
    def torso(self) -> float:
        return self.neck - self.hip


def landmarks(body: Body, surface: Surface) -> Landmarks:
    rest = surface.rest
    pelvis = (surface.part == PART["pelvis"]) & (np.abs(rest[:, 0]) < 0.02)
    head = surface.part == PART["head"]
    eye = 0.5 * (joint(body, "eye.L", rest=True) + joint(body, "eye.R", rest=True))
    top = float(rest[head, 1].max())
    torso = surface.part == PART["torso"]
    hz = rest[head, 2]
    return Landmarks(
        hip=float(joint(body, "upperleg01.L", rest=True)[1]),
        crotch=float(rest[pelvis, 1].min())
        if pelvis.any()
        else float(joint(body, "upperleg01.L", rest=True)[1]) - 0.05,
        neck=float(joint(body, "neck01", rest=True)[1]),
        neck_z=float(joint(body, "neck01", rest=True)[2]),
        eye=float(eye[1]),
        head_top=top,
        torso_z=float(np.median(rest[torso, 2])),
        head_center=np.array([0.0, 0.5 * (eye[1] + top), 0.5 * (hz.min() + hz.max())]),
    )


@dataclass(frozen=True)
class Top:
    """Shirt, t-shirt, tank top, jacket, or the bodice of a dress."""

    style: str
    region: str  # "top" | "outer" | "dress"
    offset: float  # base standoff, metres
    looseness: float  # 0 = fitted, 1 = baggy: drape and fold amplitude
    sleeve: float  # arm coordinate where the sleeve ends (< 0: sleeveless)
    hem: float  # rest-pose height of the hem
    neckline: str = "crew"  # "crew" | "v" | "scoop" | "collar"
    neck_depth: float = 0.0  # how far the neckline dips in front, metres
    open_front: float = 0.0  # half-width of an open front (jackets), metres
    drape: float = 0.02  # metres the cloth hangs out towards the hem at looseness 1 (coats: more)


@dataclass(frozen=True)
class Bottom:
    style: str  # "trousers" | "shorts"
    region: str
    offset: float
    looseness: float
    waist: float  # rest-pose height of the waistband
    length: float  # leg coordinate where the legs end
    flare: float = 0.02  # metres the legs widen towards the hem at looseness 1 (wide trousers: more)


@dataclass(frozen=True)
class Skirt:
    """A flared solid from the waist to the hem (a skirt, or the skirt of a dress); built in tubes.py."""

    style: str
    region: str  # "skirt" | "dress"
    waist: float  # rest-pose height of the waistband
    length: float  # leg coordinate of the hem
    flare: float  # extra radius at the hem per metre of length
    folds: int  # number of drape folds around
    fold_depth: float  # metres at the hem
    thickness: float  # of the cloth: how far the waistband stands off the body


@dataclass(frozen=True)
class Shoes:
    style: str
    region: str
    offset: float
    sole: float  # extra thickness under the foot


@dataclass(frozen=True)
class Hair:
    style: str  # "buzz" | "short" | "bob" | "long" | "ponytail" | "bun"
    region: str
    offset: float  # volume over the scalp, metres
    fringe: float  # hairline height above the eyes in front, metres
    back: float  # how far below the eyes the hair reaches at the back of the head, metres
    side: float  # ... and above the ears (negative: below)
    tail_length: float = 0.0  # long hair / ponytail hanging from the back of the head, metres
    tail_width: float = 0.0


@dataclass(frozen=True)
class Outfit:
    top: Top | None
    bottom: Bottom | None
    outer: Top | None
    skirt: Skirt | None
    shoes: Shoes | None
    hair: Hair | None
    tucked: bool  # the top goes inside the bottom/skirt

    def describe(self) -> str:
        parts = [g.style for g in (self.hair, self.top, self.outer, self.bottom, self.skirt, self.shoes) if g]
        return ",".join(parts)


# ---- coverage ------------------------------------------------------------------------------------------------


def _parts(surface: Surface, *names: str) -> np.ndarray:
    return np.isin(surface.part, [PART[n] for n in names])


def _side_parts(prefixes: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(f"{p}_{s}" for p in prefixes for s in "LR")


def top_coverage(surface: Surface, lm: Landmarks, top: Top) -> np.ndarray:
    rest = surface.rest
    y = rest[:, 1]
    trunk = _parts(surface, "torso", "pelvis", *_side_parts(("upper_leg",))) & (y >= top.hem)
    arms = _parts(surface, *_side_parts(("upper_arm", "lower_arm"))) & (surface.arm < top.sleeve)
    if top.sleeve < 0:  # sleeveless: the armhole stops short of the shoulder joint
        arms[:] = False
    cover = trunk | arms
    front = rest[:, 2] > lm.torso_z
    x = np.abs(rest[:, 0])
    if top.neckline == "collar":  # stands higher at the back of the neck than at the front
        back = 1.0 - np.clip((rest[:, 2] - lm.neck_z) / 0.05, 0.0, 1.0)
        cover |= _parts(surface, "neck") & (y < lm.neck + (0.08 + 0.22 * back) * (lm.eye - lm.neck))
    elif top.neckline == "v":
        cover &= ~(front & (y > lm.neck - top.neck_depth + x * top.neck_depth / 0.07))
    elif top.neckline == "scoop":
        cover &= ~(front & (((y - lm.neck) / top.neck_depth) ** 2 + (x / 0.085) ** 2 < 1.0))
    if top.open_front > 0:
        cover &= ~(front & (x < top.open_front) & (y < lm.neck))
    return cover


def bottom_coverage(surface: Surface, bottom: Bottom) -> np.ndarray:
    y = surface.rest[:, 1]
    trunk = _parts(surface, "torso", "pelvis") & (y < bottom.waist)
    legs = _parts(surface, *_side_parts(("upper_leg", "lower_leg"))) & (surface.leg < bottom.length)
    return trunk | legs


def shoe_coverage(surface: Surface, shoes: Shoes) -> np.ndarray:
    ankle = 1.9 if shoes.style == "sneakers" else 1.55 if shoes.style == "boots" else 1.98
    feet = _parts(surface, "foot_L", "foot_R")
    return feet | (_parts(surface, *_side_parts(("lower_leg",))) & (surface.leg > ankle))


def hair_coverage(surface: Surface, lm: Landmarks, hair: Hair) -> np.ndarray:
    rest = surface.rest
    rel = rest - lm.head_center
    angle = np.abs(np.arctan2(rel[:, 0], rel[:, 2]))  # 0 = straight ahead, pi = the back of the head
    # Hairline height above the eyes as a function of the angle: fringe in front, temples, above the ears, back.
    knots = np.radians([0.0, 40.0, 75.0, 100.0, 130.0, 180.0])
    heights = np.array(
        [hair.fringe, hair.fringe * 0.8, hair.side + 0.015, hair.side, -0.6 * hair.back, -hair.back]
    )
    line = lm.eye + np.interp(angle, knots, heights)
    return _parts(surface, "head", "neck") & (rest[:, 1] > line)


# ---- displacement --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Dressed:
    vertices: np.ndarray  # (V, 3) displaced surface
    region: np.ndarray  # (V,) outermost layer's region id (0 = skin)
    offset: np.ndarray  # (V,) distance pushed out from the body
    under_outer: np.ndarray  # (V, 3) the surface without the jacket: a skirt goes on under it


def dress(surface: Surface, body: Body, lm: Landmarks, outfit: Outfit, rng: np.random.Generator) -> Dressed:
    n = len(surface.vertices)
    offset = np.zeros(n)
    region = np.zeros(n, dtype=np.int64)
    region[_parts(surface, "eye_L", "eye_R")] = REGION["eyes"]
    layers: list[tuple[np.ndarray, np.ndarray, str]] = []
    inner, outer = (outfit.top, outfit.bottom) if outfit.tucked else (outfit.bottom, outfit.top)
    for garment in (inner, outer, outfit.outer, outfit.shoes, outfit.hair):
        if garment is None:
            continue
        if isinstance(garment, Top):
            cover = top_coverage(surface, lm, garment)
            d = _top_offsets(
                surface, body, lm, garment, rng, _tuck_line(outfit) if garment is outfit.top else None
            )
        elif isinstance(garment, Bottom):
            cover = bottom_coverage(surface, garment)
            d = _bottom_offsets(surface, body, garment, rng)
        elif isinstance(garment, Shoes):
            cover = shoe_coverage(surface, garment)
            d = garment.offset + garment.sole * smoothstep(-0.2, -0.8, surface.normals[:, 1])
        else:
            cover = hair_coverage(surface, lm, garment)
            d = _hair_offsets(surface, lm, garment, rng)
        layers.append((cover, d, garment.region))
    under_outer = offset.copy()
    for cover, d, name in layers:
        if name == "outer":
            under_outer = offset.copy()
        d = np.maximum(d, MIN_GAP)
        offset[cover] = np.maximum(d[cover], offset[cover] + np.where(region[cover] > 0, MIN_GAP, 0.0))
        region[cover] = REGION[name]
    if outfit.outer is None:
        under_outer = offset
    vertices = surface.vertices + surface.normals * offset[:, None]
    return Dressed(vertices, region, offset, surface.vertices + surface.normals * under_outer[:, None])


def _tuck_line(outfit: Outfit) -> float | None:
    """Rest height of the waistband a top is tucked under (the dress bodice counts as tucked into its skirt)."""
    if outfit.skirt is not None:
        return outfit.skirt.waist
    if outfit.tucked and outfit.bottom is not None:
        return outfit.bottom.waist
    return None


def _gravity(surface: Surface) -> np.ndarray:
    """1 where cloth hangs free, down to 0.3 where it rests on an upward-facing surface (shoulders, thighs)."""
    return 1.0 - 0.7 * smoothstep(0.2, 0.8, surface.normals[:, 1])


def _wrinkles(surface: Surface, rng: np.random.Generator, amplitude: float) -> np.ndarray:
    """Fine ridged wrinkles: sharp crests where a smooth noise crosses zero."""
    ridges = 1.0 - np.abs(np.tanh(wave_noise(rng, rng.uniform(0.025, 0.05))(surface.rest)))
    return amplitude * (ridges**3 - 0.25)


def _bend(body: Body, upper: str, lower: str, end: str) -> float:
    """How bent a joint is, 0 (straight) .. 1 (folded 90 degrees or more)."""
    a = joint(body, lower) - joint(body, upper)
    b = joint(body, end) - joint(body, lower)
    cos = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.clip(np.degrees(np.arccos(np.clip(cos, -1, 1))) / 90.0, 0.0, 1.0))


def _limb_folds(
    surface: Surface,
    rng: np.random.Generator,
    coord_m: np.ndarray,
    joint_m: dict[str, float],
    bends: dict[str, float],
    amplitude: float,
) -> np.ndarray:
    """Compression rings around a sleeve or trouser leg, strongest around a bent elbow or knee."""
    wavelength = rng.uniform(0.03, 0.06)
    wobble = wave_noise(rng, 0.12)(surface.rest)
    rings = np.sin(2.0 * np.pi * coord_m / wavelength + 1.5 * wobble)
    side = np.where(surface.rest[:, 0] > 0, "L", "R")
    near = np.zeros(len(coord_m))
    for s in "LR":
        on = side == s
        near[on] = (0.3 + 1.2 * bends[s]) * np.exp(-(((coord_m[on] - joint_m[s]) / 0.07) ** 2))
    patches = np.clip(0.6 + 0.5 * wave_noise(rng, 0.2)(surface.rest), 0.0, 1.2)  # folds come and go
    out = amplitude * (0.12 + near) * patches * rings
    return np.where(np.isnan(coord_m), 0.0, out)


def _top_offsets(
    surface: Surface, body: Body, lm: Landmarks, top: Top, rng: np.random.Generator, tuck: float | None
) -> np.ndarray:
    rest = surface.rest
    y = rest[:, 1]
    hem = top.hem if tuck is None else tuck
    base = top.offset * (1.0 + 0.35 * wave_noise(rng, 0.25)(rest))
    drape = top.looseness * top.drape * smoothstep(lm.hip + 0.55 * lm.torso, hem, y)  # hangs loose towards the hem
    if tuck is not None:  # a waistband presses a tucked top flat (and what is below it is hidden anyway)
        pressed = 1.0 - 0.85 * smoothstep(tuck + 0.05, tuck, y)
        base, drape = base * pressed, drape * pressed
    arm_m = np.nan_to_num(surface.arm_m, nan=0.0)
    cuff = top.looseness * 0.012 * smoothstep(0.1, 0.5, arm_m) * (surface.arm < top.sleeve + 1e-9)
    d = (base + drape) * _gravity(surface) + cuff
    elbows = {s: _bend(body, f"upperarm01.{s}", f"lowerarm01.{s}", f"wrist.{s}") for s in "LR"}
    elbow_m = {
        s: float(np.linalg.norm(joint(body, f"lowerarm01.{s}", True) - joint(body, f"upperarm01.{s}", True)))
        for s in "LR"
    }
    sleeve_folds = _limb_folds(surface, rng, surface.arm_m, elbow_m, elbows, 0.002 + 0.004 * top.looseness)
    angle = np.arctan2(rest[:, 0], rest[:, 2] - lm.torso_z)
    drapes = np.sin(angle * rng.integers(6, 12) + 2.0 * wave_noise(rng, 0.2)(rest))
    drapes *= (0.001 + 0.006 * top.looseness) * smoothstep(lm.hip + 0.7 * lm.torso, hem, y)
    trunk = np.isnan(surface.arm_m)
    return d + np.where(trunk, drapes, sleeve_folds) + _wrinkles(surface, rng, 0.002 + 0.002 * top.looseness)


def _bottom_offsets(surface: Surface, body: Body, bottom: Bottom, rng: np.random.Generator) -> np.ndarray:
    rest = surface.rest
    base = bottom.offset * (1.0 + 0.3 * wave_noise(rng, 0.3)(rest))
    leg_m = np.nan_to_num(surface.leg_m, nan=0.0)
    knee_m = {
        s: float(np.linalg.norm(joint(body, f"lowerleg01.{s}", True) - joint(body, f"upperleg01.{s}", True)))
        for s in "LR"
    }
    flare = bottom.looseness * bottom.flare * smoothstep(0.2, 0.9, leg_m / (2.0 * max(knee_m.values())))
    waistband = 1.0 - 0.6 * smoothstep(bottom.waist - 0.06, bottom.waist - 0.005, rest[:, 1])
    d = (base + flare) * waistband * _gravity(surface)
    knees = {s: _bend(body, f"upperleg01.{s}", f"lowerleg01.{s}", f"foot.{s}") for s in "LR"}
    folds = _limb_folds(surface, rng, surface.leg_m, knee_m, knees, 0.002 + 0.004 * bottom.looseness)
    # Long trousers bunch up over the shoes.
    ankle = 2.0 * max(knee_m.values())
    stack = (
        (bottom.length > 1.8)
        * 0.004
        * np.exp(-(((leg_m - ankle) / 0.06) ** 2))
        * np.sin(leg_m * 2 * np.pi / 0.035)
    )
    return d + folds + stack + _wrinkles(surface, rng, 0.0015 + 0.002 * bottom.looseness)


def _hair_offsets(surface: Surface, lm: Landmarks, hair: Hair, rng: np.random.Generator) -> np.ndarray:
    rel = surface.rest - lm.head_center
    up = smoothstep(lm.eye - 0.05, lm.head_top, surface.rest[:, 1])
    volume = hair.offset * (0.6 + 0.6 * up) * (1.0 + 0.25 * wave_noise(rng, 0.08)(surface.rest))
    # Strands: fine grooves running down from the crown (waves across the azimuth).
    azimuth = np.arctan2(rel[:, 0], rel[:, 2])
    grooves = np.sin(azimuth * rng.integers(40, 70) + 3.0 * wave_noise(rng, 0.06)(surface.rest))
    return volume + min(0.003, 0.3 * hair.offset) * grooves
