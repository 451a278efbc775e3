"""The sky's light on a scan, ray traced once per subject: noise-free ambient shading for every view.

Why: Mitsuba's `direct` integrator reaches the sky light (lighting.py) by one cosine-weighted BSDF ray per
pixel sample. Where the sky is partly hidden (cast shadows, under lapels and collars, armpits) those rays
are hit-or-miss, and at spp 4 the image shows salt-and-pepper noise there. But the sky is fixed in the
canonical frame and only its colour changes per view: L(d) = ambient_rgb * (1 + SKY_GRADIENT * d_y). So its
shadowed irradiance factors into a per-view colour and one per-surface-point number, the sky exposure

    e(x) = 1/pi * integral over the hemisphere of n(x) of V(x, d) (1 + SKY_GRADIENT * d_y) max(n.d, 0) dd

(V: 1 where the ray from x toward d escapes the scan). A diffuse surface of albedo a then sends
a * ambient_rgb * e(x) toward the camera. `bake_sky_exposure` estimates e at each vertex with many rays
(stratified cosine-weighted directions, Mitsuba's own ray tracer), once per subject; `BakedSkyIntegrator`
renders a view as the exact delta lights (key, point lights: one shadow ray each) plus the interpolated
exposure, so nothing in a view's sky term is random. Per-vertex interpolation smooths the exposure within a
triangle: the bias this leaves is measured in scripts/bench_render.py against a 1,024-spp `direct` render.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from datagen.render.lighting import SKY_GRADIENT

_GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))
_RAYS_PER_LAUNCH = 1 << 21  # bounds the ray buffers (~60 MB) whatever the mesh and sample count
_BAKE_SEED = 0x5EED  # fixed: the exposure, hence every image, depends only on the mesh


def tangent_frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents (N, 3) and bitangents (N, 3) orthogonal to unit normals (Duff et al. 2017, branchless)."""
    x, y, z = normals[:, 0], normals[:, 1], normals[:, 2]
    sign = np.where(z >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + z)
    b = x * y * a
    t = np.stack([1.0 + sign * x * x * a, sign * b, -sign * x], axis=1)
    s = np.stack([b, sign + y * y * a, -y], axis=1)
    return t, s


def unique_points(vertices: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first index of each distinct (position, normal), inverse map): UV-seam and atlas copies bake once,
    so the copies of one point get one value (no seam in the exposure's noise)."""
    rows = np.ascontiguousarray(np.concatenate([vertices, normals], axis=1), dtype=np.float32)
    keys = rows.view(np.dtype((np.void, rows.shape[1] * 4))).reshape(-1)
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    return first, inverse.reshape(-1)


def bake_sky_exposure(scene, vertices: np.ndarray, normals: np.ndarray, samples: int) -> np.ndarray:
    """Sky exposure e (V,) float32 at each vertex (module docstring): `samples` rays per distinct point.

    `scene` is a loaded Mitsuba scene holding the scan (anything else in it that blocks rays blocks the sky).
    Directions: a Fibonacci lattice on the unit disk lifted to the hemisphere (Malley: cosine-weighted),
    shifted at random per point (Cranley-Patterson), so neighbouring points do not share one pattern.
    The rays are built and summed inside Dr.Jit kernels, in launches of at most _RAYS_PER_LAUNCH rays.
    """
    import drjit as dr
    import mitsuba as mi

    first, inverse = unique_points(vertices, normals)
    n = np.asarray(normals, np.float64)[first]
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    p = np.asarray(vertices, np.float64)[first]
    size = float(np.ptp(p, axis=0).max()) if len(p) else 1.0
    p = p + n * (1e-5 * max(size, 1e-3))  # off the surface, well under any scan detail
    t, b = tangent_frames(n)
    rng = np.random.default_rng(_BAKE_SEED)
    shifts = rng.random((len(p), 2))
    per_launch = max(1, _RAYS_PER_LAUNCH // samples)
    sums = []
    for start in range(0, len(p), per_launch):
        sl = slice(start, min(start + per_launch, len(p)))
        point, normal, tangent, bitangent = (mi.Vector3f(np.ascontiguousarray(a[sl].T, np.float32))
                                             for a in (p, n, t, b))
        shift = mi.Vector2f(np.ascontiguousarray(shifts[sl].T, np.float32))
        idx = dr.arange(mi.UInt32, (sl.stop - sl.start) * samples)
        v, k = idx // samples, mi.Float(idx % samples)
        u = _frac((k + 0.5) / samples + dr.gather(mi.Float, shift.x, v))
        phi = _frac(k * (_GOLDEN_ANGLE / (2.0 * math.pi)) + dr.gather(mi.Float, shift.y, v)) * (2.0 * math.pi)
        r = dr.sqrt(u)
        d = (dr.gather(mi.Vector3f, tangent, v) * (r * dr.cos(phi))
             + dr.gather(mi.Vector3f, bitangent, v) * (r * dr.sin(phi))
             + dr.gather(mi.Vector3f, normal, v) * dr.sqrt(dr.maximum(1.0 - u, 0.0)))
        blocked = scene.ray_test(mi.Ray3f(mi.Point3f(dr.gather(mi.Vector3f, point, v)), d))
        weight = dr.select(blocked, 0.0, 1.0 + SKY_GRADIENT * d.y)  # the sky's radiance toward d, over ambient_rgb
        sums.append(np.array(dr.block_sum(weight, samples)))
    # Cosine-weighted sampling: pdf = cos / pi, so (1/pi) * integral = mean of V * (1 + g d_y).
    total = np.concatenate(sums) if sums else np.zeros(0)
    return (total / samples).astype(np.float32)[inverse]


def _frac(x):
    import drjit as dr

    return x - dr.floor(x)


def open_sky_exposure(normals: np.ndarray) -> np.ndarray:
    """e for an unoccluded point (closed form, the SH irradiance's band 0 and 1 terms): 1 + 2/3 g n_y."""
    return (1.0 + 2.0 / 3.0 * SKY_GRADIENT * np.asarray(normals, np.float64)[:, 1]).astype(np.float32)


def baked_sky_integrator(exposure: np.ndarray):
    """A Mitsuba integrator for one subject: its scene's scan has per-vertex sky exposure `exposure`."""
    import mitsuba as mi

    integrator = _integrator_class()(mi.Properties())
    integrator.set_exposure(exposure)
    return integrator


@functools.cache
def _integrator_class():
    import drjit as dr
    import mitsuba as mi

    class BakedSkyIntegrator(mi.SamplingIntegrator):
        """Delta lights (directional key, point lights) with one shadow ray each, plus albedo * ambient * e.

        The scene must hold one shape, the scan; `set_exposure` gives its per-vertex e, `set_ambient` the
        view's sky colour (opaque, so every view runs the first view's kernel). Emitters are never seen
        directly (background black), like `direct` with hide_emitters.
        """

        def __init__(self, props):
            super().__init__(props)
            self.exposure = mi.Float(0.0)
            self.ambient = mi.Color3f(0.0)

        def set_exposure(self, exposure: np.ndarray) -> None:
            self.exposure = mi.Float(np.ascontiguousarray(exposure, np.float32))

        def set_ambient(self, ambient_rgb) -> None:
            self.ambient = dr.opaque(mi.Color3f, ambient_rgb)

        def sample(self, scene, sampler, ray, medium=None, active=True):
            pi = scene.ray_intersect_preliminary(ray, coherent=True, active=active)
            valid = active & pi.is_valid()
            flags = mi.RayFlags.Minimal | mi.RayFlags.UV | mi.RayFlags.ShadingFrame  # all a diffuse BSDF reads
            si = pi.compute_surface_interaction(ray, flags, valid)
            # The scan's BSDF is a two-sided diffuse (mitsuba_backend): one reflectance lookup serves every
            # light; a light counts where it is on the side of the surface the camera sees.
            albedo = si.bsdf(ray).eval_diffuse_reflectance(si, valid)
            side = dr.sign(mi.Frame3f.cos_theta(si.wi))
            light = mi.Color3f(0.0)
            for emitter in scene.emitters():
                if emitter.is_environment():
                    continue  # the sky: baked below
                ds, spec = emitter.sample_direction(si, mi.Point2f(0.5), valid)
                cos = side * mi.Frame3f.cos_theta(si.to_local(ds.d))
                lit = valid & (ds.pdf > 0.0) & (cos > 0.0)
                lit &= ~scene.ray_test(si.spawn_ray_to(ds.p), lit)
                light += dr.select(lit, spec * (cos / dr.pi), 0.0)
            # Barycentrics from the ray-triangle test itself (robust on slivers, unlike a re-solve from si.p).
            face = scene.shapes()[0].face_indices(pi.prim_index, valid)
            b1, b2 = pi.prim_uv.x, pi.prim_uv.y
            e = (dr.gather(mi.Float, self.exposure, face.x, valid) * (1.0 - b1 - b2)
                 + dr.gather(mi.Float, self.exposure, face.y, valid) * b1
                 + dr.gather(mi.Float, self.exposure, face.z, valid) * b2)
            front = side > 0.0  # e was baked on the normal's side; the inside, seen through a hole, gets none
            light += dr.select(front, self.ambient * e, 0.0)
            result = albedo * light
            return dr.select(valid, result, 0.0), valid, []

        def aov_names(self):
            return []

        def to_string(self):
            return "BakedSkyIntegrator[]"

    return BakedSkyIntegrator
