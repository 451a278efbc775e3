"""Shard content settings: the `[shards]` section of a recipe (which optional subject members a shard holds)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ShardSettings:
    # subject.scan.npz: the scan as rendered (canonical frame), for trainers that resample points every
    # step and for evaluation against the real surface (docs/benchmarks.md has its size).
    scan: bool = True
    # subject.texture.png: the scan's texture (8-bit sRGB) beside the scan's UVs, for colour networks that
    # sample it themselves. Off by default: a THUman texture is a few MB per subject. Needs `scan`.
    scan_texture: bool = False

    def validate(self) -> tuple[str, str] | None:
        if self.scan_texture and not self.scan:
            return "scan_texture", "needs scan = true (the texture is addressed by the scan's UVs)"
        return None
