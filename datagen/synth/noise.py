"""Smooth random fields for folds, offsets and fabric: sums of random plane waves (cheap, seamless, seeded).

A lattice noise would need a hash or a wrapped table; a dozen random waves at one wavelength give a smooth,
non-repeating field that costs a few milliseconds on 100k points and is fully defined by the generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WaveNoise:
    wave_vectors: np.ndarray  # (K, D) radians per metre
    phases: np.ndarray  # (K,)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Values at (..., D) points with mean 0 and standard deviation about 1."""
        # float32: numpy's vectorised float32 sin is ~20x faster, and a noise field needs no more precision.
        # Phases as a sum of per-axis products and the wave sum as a mat-vec: both beat the generic paths
        # (a 3-deep matmul, a reduction over a short last axis) several times over.
        p = np.asarray(points, dtype=np.float32)
        w = self.wave_vectors.astype(np.float32)
        phase = np.broadcast_to(self.phases.astype(np.float32), p.shape[:-1] + (len(self.phases),)).copy()
        for d in range(p.shape[-1]):
            phase += p[..., d : d + 1] * w[:, d]
        np.sin(phase, out=phase)
        return (phase @ np.ones(len(self.phases), dtype=np.float32)).astype(np.float64) / np.sqrt(
            0.5 * len(self.phases)
        )


def wave_noise(rng: np.random.Generator, wavelength: float, dims: int = 3, waves: int = 12) -> WaveNoise:
    directions = rng.normal(size=(waves, dims))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    frequency = 2.0 * np.pi / wavelength * rng.uniform(0.7, 1.3, size=(waves, 1))
    return WaveNoise(directions * frequency, rng.uniform(0.0, 2.0 * np.pi, size=waves))


def smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((np.asarray(x, dtype=np.float64) - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)
