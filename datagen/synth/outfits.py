"""The outfit sampler: which garments a synthetic person wears, their cut, length and looseness.

Lengths are drawn against the body's rest-pose landmarks (garments.Landmarks), so a knee-length skirt sits
at the knee of every body; combinations that cannot be built are avoided (no skirt around thighs that
leave the vertical, a jacket over a skirt ends on its waistband).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from datagen.synth.bodies import Body
from datagen.synth.garments import Bottom, Hair, Landmarks, Outfit, Shoes, Skirt, Top


def random_outfit(rng: np.random.Generator, body: Body, lm: Landmarks) -> Outfit:
    u = rng.uniform
    female = body.params["shape"][0] > 0.5
    t = lm.torso
    dress = body.legs_apart and rng.random() < (0.25 if female else 0.03)
    skirt = None
    if dress:
        sleeve = float(rng.choice([-1.0, 0.25, 0.45, 1.6]))
        top = Top("dress", "dress", u(0.005, 0.012), u(0.1, 0.5), sleeve, lm.hip + 0.1 * t,
                  str(rng.choice(["crew", "v", "scoop"])), u(0.05, 0.14))  # fmt: skip
        skirt = _random_skirt(rng, lm, "dress", "dress")
        bottom = None
    else:
        style = str(rng.choice(["tshirt", "longsleeve", "tank", "shirt"], p=[0.45, 0.25, 0.12, 0.18]))
        sleeve = {"tshirt": u(0.25, 0.55), "longsleeve": u(1.85, 1.97), "tank": -1.0, "shirt": u(1.8, 1.95)}[
            style
        ]
        neck = "collar" if style == "shirt" else str(rng.choice(["crew", "v", "scoop"], p=[0.6, 0.25, 0.15]))
        top = Top(style, "top", u(0.004, 0.014), u(0.0, 1.0), sleeve, lm.hip + u(-0.08, 0.12) * t,
                  neck, u(0.04, 0.12) if neck in ("v", "scoop") else 0.0)  # fmt: skip
        if body.legs_apart and rng.random() < (0.35 if female else 0.02):
            skirt = _random_skirt(rng, lm, "skirt", "skirt")
            bottom = None
        else:
            short = rng.random() < 0.25
            bottom = Bottom("shorts" if short else "trousers", "bottom", u(0.004, 0.014), u(0.0, 1.0),
                            lm.hip + u(0.1, 0.35) * t, u(0.3, 0.8) if short else u(1.8, 1.98))  # fmt: skip
    outer = None
    if not dress and rng.random() < 0.3:
        outer = Top(str(rng.choice(["jacket", "cardigan"])), "outer", top.offset + u(0.008, 0.02), u(0.2, 0.9),
                    u(1.8, 1.95), max(lm.hip + u(-0.12, 0.02) * t, lm.crotch + 0.04), "collar", 0.0,
                    u(0.03, 0.09) if rng.random() < 0.6 else 0.0)  # fmt: skip
    if outer is not None and skirt is not None:  # a jacket over a skirt ends just over its waistband
        outer = _with(outer, hem=skirt.waist - 0.02)
    tucked = skirt is not None or (bottom is not None and rng.random() < 0.3)
    if top is not None and (tucked or top.hem < lm.crotch + 0.04):
        top = _with(top, hem=max(top.hem, lm.crotch + 0.04))
    shoes = Shoes(str(rng.choice(["sneakers", "boots", "flats"])), "shoes", u(0.005, 0.012), u(0.008, 0.02))
    hair = _random_hair(rng, lm, female)
    return Outfit(top, bottom, outer, skirt, shoes, hair, tucked)


def random_loose_outfit(rng: np.random.Generator, body: Body, lm: Landmarks) -> Outfit:
    """Only cloth that hangs far from the body (the held-out split where a body prior should matter): long
    flared dresses and skirts, knee-length coats, wide trousers, long hair. The same garments as the default
    style, with their flare, length, drape and standoff widened; no hoods (the shells cannot leave the head)."""
    u = rng.uniform
    t = lm.torso
    kind = str(rng.choice(["dress", "skirt", "trousers"], p=[0.4, 0.3, 0.3]) if body.legs_apart else "trousers")
    skirt = bottom = None
    if kind == "dress":
        top = Top("maxi_dress", "dress", u(0.01, 0.02), u(0.6, 1.0), float(rng.choice([-1.0, 0.45, 1.6])),
                  lm.hip + 0.1 * t, str(rng.choice(["crew", "v", "scoop"])), u(0.05, 0.14), drape=u(0.03, 0.05))  # fmt: skip
        skirt = _random_skirt(rng, lm, "dress", "dress", length=(1.3, 1.9), flare=(0.15, 0.4))
    else:
        top = Top(str(rng.choice(["longsleeve", "shirt"])), "top", u(0.012, 0.022), u(0.6, 1.0), u(1.8, 1.95),
                  lm.hip + u(0.0, 0.12) * t, "crew", 0.0, drape=u(0.03, 0.05))  # fmt: skip
        if kind == "skirt":
            skirt = _random_skirt(rng, lm, "long_skirt", "skirt", length=(1.3, 1.9), flare=(0.15, 0.4))
        else:
            bottom = Bottom("wide_trousers", "bottom", u(0.012, 0.022), u(0.7, 1.0), lm.hip + u(0.1, 0.3) * t,
                            u(1.85, 1.98), flare=u(0.04, 0.07))  # fmt: skip
    outer = None
    if kind != "dress" and rng.random() < 0.6:  # a long coat: over trousers it reaches down the thighs
        hem = skirt.waist - 0.02 if skirt is not None else lm.crotch - u(0.05, 0.2)
        outer = Top("long_coat", "outer", top.offset + u(0.015, 0.03), u(0.7, 1.0), u(1.85, 1.97), hem,
                    "collar", 0.0, u(0.03, 0.09), drape=u(0.04, 0.07))  # fmt: skip
    tucked = skirt is not None
    if tucked or top.hem < lm.crotch + 0.04:
        top = _with(top, hem=max(top.hem, lm.crotch + 0.04))
    shoes = Shoes(str(rng.choice(["boots", "flats"])), "shoes", u(0.005, 0.012), u(0.008, 0.02))
    hair = Hair("long", "hair", u(0.02, 0.035), u(0.02, 0.05), u(0.11, 0.14), u(-0.08, -0.04),
                tail_length=u(0.3, 0.5), tail_width=u(0.09, 0.13))  # fmt: skip
    return Outfit(top, bottom, outer, skirt, shoes, hair, tucked)


# What `datagen synth --style` chooses between.
OUTFIT_STYLES: dict[str, Callable[[np.random.Generator, Body, Landmarks], Outfit]] = {
    "default": random_outfit,
    "loose": random_loose_outfit,
}


def _with(top: Top, **changes: float) -> Top:
    return replace(top, **changes)


def _random_skirt(
    rng: np.random.Generator,
    lm: Landmarks,
    style: str,
    region: str,
    length: tuple[float, float] = (0.45, 1.6),
    flare: tuple[float, float] = (0.03, 0.35),
) -> Skirt:
    u = rng.uniform
    return Skirt(
        style,
        region,
        waist=lm.hip + u(0.15, 0.32) * lm.torso,
        length=u(*length),
        flare=u(*flare),
        folds=int(rng.integers(7, 16)),
        fold_depth=u(0.004, 0.02),
        thickness=u(0.003, 0.006),
    )


def _random_hair(rng: np.random.Generator, lm: Landmarks, female: bool) -> Hair | None:
    styles = ["buzz", "short", "bob", "long", "ponytail", "bun", "bald"]
    p = [0.05, 0.25, 0.25, 0.25, 0.15, 0.05, 0.0] if female else [0.2, 0.55, 0.06, 0.06, 0.03, 0.0, 0.1]
    style = str(rng.choice(styles, p=p))
    u = rng.uniform
    if style == "bald":
        return None
    if style == "buzz":
        return Hair(style, "hair", u(0.002, 0.004), u(0.045, 0.06), u(0.07, 0.09), u(0.005, 0.02))
    if style == "short":
        return Hair(style, "hair", u(0.008, 0.02), u(0.035, 0.055), u(0.07, 0.1), u(0.0, 0.015))
    if style == "bob":
        return Hair(style, "hair", u(0.015, 0.03), u(0.015, 0.045), u(0.11, 0.14), u(-0.08, -0.05))
    if style == "long":
        return Hair(style, "hair", u(0.012, 0.025), u(0.02, 0.05), u(0.1, 0.13), u(-0.07, -0.03),
                    tail_length=u(0.15, 0.35), tail_width=u(0.07, 0.1))  # fmt: skip
    if style == "ponytail":
        return Hair(style, "hair", u(0.004, 0.01), u(0.04, 0.06), u(0.07, 0.09), u(0.0, 0.015),
                    tail_length=u(0.12, 0.3), tail_width=u(0.02, 0.035))  # fmt: skip
    return Hair(style, "hair", u(0.004, 0.01), u(0.04, 0.06), u(0.07, 0.09), u(0.0, 0.015),
                tail_length=u(0.04, 0.06), tail_width=u(0.035, 0.05))  # fmt: skip
