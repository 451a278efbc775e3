"""The Mitsuba 3 back end: one scene per subject, built from in-memory arrays; views change only parameters.

Per subject: the scan becomes an `mi.Mesh` filled through `mi.traverse` (no OBJ round trip), with a two-sided
diffuse BSDF over a bitmap albedo (appearance.py), a sky `envmap`, a `directional` key light and optional
point lights (lighting.py). The sky has zero emitter-sampling weight: the smooth sky is reached by the
cosine-weighted BSDF samples, which is nearly noiseless, and every emitter sample goes to the key light.
Per view: the sensors' `to_world`, the sky's texels, the lights and the albedo texture are
written through `mi.traverse` as opaque Dr.Jit values. A Python float would be baked into the kernel as a
literal and force a re-JIT every view; opaque values keep every view on the first view's cached kernels.

Two passes per view, each one `mi.render` call:
- AOVs: the `aov` integrator (hit, position, shading normal, albedo), one sample at each pixel centre
  (stratified sampler without jitter, box filter), so the AOVs never blend surfaces at silhouettes; depth
  is computed from the position, since Mitsuba's depth AOV is the ray length from the near-clip plane;
- RGB: at the recipe's spp with emitters hidden, so the background is black and the alpha channel is the
  anti-aliased coverage. `baked_sky` (the default, sky_exposure.py): the key and point lights with one
  shadow ray each plus the sky's light from a per-vertex exposure ray traced when the subject's scene is
  built, so the sky adds no noise; `direct` / `path`: Mitsuba's own Monte Carlo integrators.
ICON's inputs add: the body's AOV pass (body_aovs), the scan's and/or body's AOV pass again from the opposite
camera (back_normals / body_back), and one ray query per body vertex (body_visibility, visibility.py).
"""

from __future__ import annotations

import time

import numpy as np

from datagen.core.camera import Camera
from datagen.core.errors import DatagenError
from datagen.render.appearance import prepare_appearance, smooth_normals
from datagen.render.lighting import ENV_HEIGHT, environment_map, key_to_world
from datagen.render.result import ViewRender, encode_rgb, geometry_aovs, repair_nonfinite
from datagen.render.sky_exposure import bake_sky_exposure, baked_sky_integrator
from datagen.render.variation import AlbedoChange, Lighting
from datagen.render.views import ViewSpec, opposite_camera, subject_radius
from datagen.render.visibility import mitsuba_visibility
from datagen.subjects.record import Subject

# Mitsuba's camera looks along +z with +x to the image's left; ours (OpenGL) looks along -z with x right.
_GL_TO_MITSUBA = np.diag([-1.0, 1.0, -1.0, 1.0])
_AOV_CHANNELS = "hit:depth,position:position,normal:sh_normal,albedo:albedo"

INSTALL_HINT = (
    "Mitsuba can use neither CUDA nor LLVM here: install Debian's libllvm19 (apt-get install libllvm19; "
    "LLVM 14-16 do not work with Dr.Jit 1.5) or set DRJIT_LIBLLVM_PATH to a libLLVM.so, "
    "or render with --backend pyrender"
)


def mitsuba_variant(requested: str = "auto") -> str:
    """Set Mitsuba's variant once per process (it is global state) and return it.

    "auto" prefers cuda_ad_rgb where a CUDA device works, else llvm_ad_rgb. A later call asking for a
    different variant keeps the first one: switching would invalidate every scene already built.
    """
    import drjit as dr
    import mitsuba as mi

    current = mi.variant()
    if current is not None:
        return current
    if requested == "auto":
        if dr.has_backend(dr.JitBackend.CUDA):
            requested = "cuda_ad_rgb"
        elif dr.has_backend(dr.JitBackend.LLVM):
            requested = "llvm_ad_rgb"
        else:
            raise DatagenError(INSTALL_HINT)
    backend = dr.JitBackend.CUDA if requested.startswith("cuda") else dr.JitBackend.LLVM
    if not dr.has_backend(backend):
        raise DatagenError(f"Mitsuba variant '{requested}' is not usable here. {INSTALL_HINT}")
    mi.set_variant(requested)
    return requested


def _mesh(name: str, vertices, faces, normals, uv=None, bsdf=None):
    import drjit as dr
    import mitsuba as mi

    props = mi.Properties()
    if bsdf is not None:
        props["bsdf"] = bsdf
    mesh = mi.Mesh(name, len(vertices), len(faces), props=props, has_vertex_normals=True, has_vertex_texcoords=uv is not None)
    p = mi.traverse(mesh)
    p["vertex_positions"] = dr.ravel(mi.Point3f(np.ascontiguousarray(vertices, np.float32).T))
    p["faces"] = dr.ravel(mi.Vector3u(np.ascontiguousarray(faces, np.uint32).T))
    p["vertex_normals"] = dr.ravel(mi.Normal3f(np.ascontiguousarray(normals, np.float32).T))
    if uv is not None:
        flipped = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1)  # Mitsuba's texture v runs down from the top row
        p["vertex_texcoords"] = dr.ravel(mi.Point2f(np.ascontiguousarray(flipped, np.float32).T))
    p.update()
    return mesh


def _opaque_matrix(m: np.ndarray):
    import drjit as dr
    import mitsuba as mi

    return mi.AffineTransform4f(dr.opaque(mi.Matrix4f(np.asarray(m, dtype=np.float64))))


def sensor_to_world(camera: Camera) -> np.ndarray:
    """Mitsuba `to_world` of a sensor showing exactly what `camera` shows."""
    m = camera.camera_to_world() @ _GL_TO_MITSUBA
    if camera.projection == "orthographic":
        # Mitsuba's orthographic film spans x in [-1, 1] and y in [-1/aspect, 1/aspect] before to_world.
        m = m @ np.diag([camera.half_width, camera.half_width, 1.0, 1.0])
    return m


class MitsubaRenderer:
    """Renders the views of one subject. Build one per subject; `close()` (or recycling) frees it."""

    name = "mitsuba"

    def __init__(self, subject: Subject, recipe):
        import drjit as dr
        import mitsuba as mi

        self.mi, self.dr = mi, dr
        self.settings = recipe.render
        self.variant = mitsuba_variant(self.settings.variant)
        self.radius = subject_radius(subject)
        app = prepare_appearance(subject.scan)
        self.texture_shape = app.texture.shape
        albedo = {"type": "bitmap", "bitmap": mi.Bitmap(app.texture), "raw": True, "filter_type": "bilinear", "wrap_mode": "clamp"}
        bsdf = mi.load_dict({"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": albedo}})
        scene = {
            "type": "scene",
            "scan": _mesh("scan", app.vertices, app.faces, app.normals, app.uv, bsdf),
            "env": {
                "type": "envmap",
                "bitmap": mi.Bitmap(np.zeros((ENV_HEIGHT, 2 * ENV_HEIGHT, 3), np.float32)),
                "sampling_weight": 0.0,
            },
            "key": {"type": "directional", "direction": [0.0, 0.0, -1.0], "irradiance": {"type": "rgb", "value": 0.0}},
        }
        self.point_lights = recipe.variation.point_lights
        for k in range(self.point_lights):
            scene[f"point{k}"] = {"type": "point", "position": [0.0, 0.0, 0.0], "intensity": {"type": "rgb", "value": 0.0}}
        self.scene = mi.load_dict(scene)
        self.params = mi.traverse(self.scene)
        self.texture_key = next(k for k in self.params.keys() if k.startswith("scan.") and k.endswith("reflectance.data"))
        self._prepare_albedo_kernel(app, recipe.variation.recolor_garments)
        self.body_scene = None
        self.body_vertices = np.asarray(subject.body.vertices, dtype=np.float64)
        if (self.settings.body_aovs or self.settings.body_visibility) and len(subject.body.vertices):
            body_normals = smooth_normals(subject.body.vertices, subject.body.faces)
            self.body_scene = mi.load_dict(
                {"type": "scene", "body": _mesh("body", subject.body.vertices, subject.body.faces, body_normals)}
            )
        self.aov_integrator = mi.load_dict({"type": "aov", "aovs": _AOV_CHANNELS})
        self.sky_bake_seconds = 0.0
        if self.settings.integrator == "baked_sky":
            start = time.perf_counter()
            exposure = bake_sky_exposure(self.scene, app.vertices, app.normals, self.settings.sky_samples)
            self.rgb_integrator = baked_sky_integrator(exposure)
            self.sky_bake_seconds = time.perf_counter() - start
        elif self.settings.integrator == "path":
            self.rgb_integrator = mi.load_dict({"type": "path", "max_depth": self.settings.max_depth, "hide_emitters": True})
        else:
            self.rgb_integrator = mi.load_dict({"type": "direct", "hide_emitters": True})
        self._sensor_key = None

    # --- per-subject set-up -----------------------------------------------------------------------
    def _prepare_albedo_kernel(self, app, recolor_garments: bool) -> None:
        mi, dr = self.mi, self.dr
        flat = np.ascontiguousarray(app.texture.reshape(-1, 3).T)
        self.base = mi.Color3f(flat)
        self.labels = None  # per-texel region labels, only when garments are re-coloured
        if recolor_garments and app.regions is not None and np.any(app.regions):
            self.labels = mi.UInt32(np.ascontiguousarray(app.regions.reshape(-1), dtype=np.uint32))
        self.cells = None
        if app.atlas_cells is not None:
            self.cells = [mi.UInt32(np.ascontiguousarray(app.atlas_cells[:, k])) for k in range(4)]
        dr.eval(self.base)

    def _sensors(self, camera: Camera):
        """(AOV sensor, RGB sensor), rebuilt only when the intrinsics change (never within a subject)."""
        key = (camera.projection, camera.width, camera.height, camera.fov_deg, camera.distance)
        if key == self._sensor_key:
            return self.aov_sensor, self.rgb_sensor
        mi = self.mi
        near = max(1e-3, 0.5 * (camera.distance - self.radius))
        far = camera.distance + 2.0 * self.radius + 1.0
        common = {"near_clip": near, "far_clip": far, "to_world": mi.ScalarTransform4f(sensor_to_world(camera))}
        if camera.projection == "perspective":
            common.update({"type": "perspective", "fov": camera.fov_deg, "fov_axis": "y"})
        else:
            common["type"] = "orthographic"

        def film(filter_type: str) -> dict:
            return {"type": "hdrfilm", "width": camera.width, "height": camera.height, "pixel_format": "rgba",
                    "rfilter": {"type": filter_type}}

        self.aov_sensor = mi.load_dict(
            {**common, "film": film("box"), "sampler": {"type": "stratified", "sample_count": 1, "jitter": False}}
        )
        # multijitter: stratified samples, 27% less noise than independent at 4 spp (measured), same cost.
        self.rgb_sensor = mi.load_dict(
            {**common, "film": film(self.settings.pixel_filter),
             "sampler": {"type": "multijitter", "sample_count": self.settings.spp}}
        )
        self.sensor_params = [mi.traverse(self.aov_sensor), mi.traverse(self.rgb_sensor)]
        self._sensor_key = key
        return self.aov_sensor, self.rgb_sensor

    # --- per-view parameters ----------------------------------------------------------------------
    def _set_camera(self, camera: Camera) -> None:
        self._sensors(camera)
        to_world = sensor_to_world(camera)
        for p in self.sensor_params:
            p["to_world"] = _opaque_matrix(to_world)
            p.update()

    def _set_lighting(self, lighting: Lighting) -> None:
        mi, dr = self.mi, self.dr
        env = environment_map(lighting)
        padded = np.concatenate([env[:, -1:], env, env[:, :1]], axis=1)  # Mitsuba's wrap-around columns
        self.params["env.data"] = mi.TensorXf(padded)
        self.params["key.to_world"] = _opaque_matrix(key_to_world(lighting))
        self.params["key.irradiance.value"] = dr.opaque(mi.Color3f, lighting.key_rgb)
        if hasattr(self.rgb_integrator, "set_ambient"):
            self.rgb_integrator.set_ambient(lighting.ambient_rgb)
        for k, light in enumerate(lighting.point_lights[: self.point_lights]):
            self.params[f"point{k}.position"] = dr.opaque(mi.Point3f, light.position)
            self.params[f"point{k}.intensity.value"] = dr.opaque(mi.Color3f, light.intensity)

    def _set_albedo(self, change: AlbedoChange) -> None:
        """Texels <- clip(M_region @ base); one fused kernel, the same for every view."""
        mi, dr = self.mi, self.dr
        if self.labels is None:
            m = change.matrix()
            entries = [dr.opaque(mi.Float, float(m[i, j])) for i in range(3) for j in range(3)]
        else:
            table = mi.Float(np.ascontiguousarray(change.region_matrices().reshape(-1), dtype=np.float32))
            entries = [dr.gather(mi.Float, table, self.labels * 9 + k) for k in range(9)]
        b = self.base
        out = mi.Color3f(
            [dr.clip(entries[3 * i] * b.x + entries[3 * i + 1] * b.y + entries[3 * i + 2] * b.z, 0.0, 1.0) for i in range(3)]
        )
        if self.cells is not None:
            # Atlas cells: the derived corner must stay c1 + c2 - c0 of the changed colours (linear interpolation).
            c0, c1, c2 = (dr.gather(mi.Color3f, out, idx) for idx in self.cells[:3])
            dr.scatter(out, c1 + c2 - c0, self.cells[3])
        self.params[self.texture_key] = mi.TensorXf(dr.ravel(out), self.texture_shape)

    # --- rendering ----------------------------------------------------------------------------------
    def render(self, spec: ViewSpec, shaded: bool = True) -> ViewRender:
        """One view. `shaded=False` skips the RGB pass (AOVs only): rgb is then the unlit albedo, alpha the mask."""
        mi = self.mi
        start = time.perf_counter()
        camera = spec.camera
        self._set_camera(camera)
        self._set_lighting(spec.variation.lighting)
        self._set_albedo(spec.variation.albedo)
        self.params.update()
        aov = np.array(mi.render(self.scene, sensor=self.aov_sensor, integrator=self.aov_integrator, spp=1, seed=0))
        stats: dict = {}
        mask, depth, normal, position = geometry_aovs(camera, aov[..., 0] > 0.0, aov[..., 1:4], aov[..., 4:7], stats)
        albedo = np.where(mask[..., None], np.clip(repair_nonfinite(aov[..., 7:10], stats, "albedo"), 0.0, 1.0), 0.0)
        available = {"albedo": albedo.astype(np.float32), "normal": normal, "depth": depth, "position": position}
        if shaded:
            rgba = np.array(
                mi.render(self.scene, sensor=self.rgb_sensor, integrator=self.rgb_integrator,
                          spp=self.settings.spp, seed=spec.variation.seed)
            )
            rgb_linear = repair_nonfinite(rgba[..., :3], stats, "rgb")
            alpha = np.clip(repair_nonfinite(rgba[..., 3], stats, "alpha"), 0.0, 1.0).astype(np.float32)
        else:
            rgb_linear, alpha = available["albedo"], mask.astype(np.float32)
        body = self._render_body(camera, stats) if self.body_scene is not None and self.settings.body_aovs else None
        arrays = {}
        if self.body_scene is not None and self.settings.body_visibility:
            arrays["body_visibility"] = mitsuba_visibility(self.body_scene, camera, self.body_vertices)
        aovs = {k: available[k] for k in self.settings.aovs}
        if self.settings.back_normals or (body is not None and self.settings.body_back):
            self._render_back(camera, aovs, body, stats)
        return ViewRender(
            index=spec.index,
            variant=spec.variant,
            yaw_deg=spec.yaw_deg,
            pitch_deg=spec.pitch_deg,
            camera=camera,
            rgb=encode_rgb(rgb_linear),
            alpha=alpha,
            mask=mask,
            aovs=aovs,
            variation=spec.variation.to_dict(),
            body=body,
            arrays=arrays,
            backend=f"mitsuba:{self.variant}",
            stats=stats,
            seconds=time.perf_counter() - start,
        )

    def _render_body(self, camera: Camera, stats: dict) -> dict[str, np.ndarray]:
        mask, depth, normal = self._geometry(self.body_scene, camera, stats, "body_")
        return {"mask": mask, "depth": depth, "normal": normal}

    def _geometry(self, scene, camera: Camera, stats: dict, prefix: str):
        """(mask, depth, camera-space normal) of `scene` from `camera` (the AOV sensor must show `camera`)."""
        aov = np.array(self.mi.render(scene, sensor=self.aov_sensor, integrator=self.aov_integrator, spp=1, seed=0))
        own: dict = {}
        mask, depth, normal, _ = geometry_aovs(camera, aov[..., 0] > 0.0, aov[..., 1:4], aov[..., 4:7], own)
        stats.update({f"{prefix}{k}": v for k, v in own.items()})
        return mask, depth, normal

    def _render_back(self, camera: Camera, aovs: dict, body: dict | None, stats: dict) -> None:
        """ICON's back normals: the opposite camera's normal AOV of the scan and/or the body, as it renders them."""
        back = opposite_camera(camera)
        self._set_camera(back)
        if self.settings.back_normals:
            aovs["normal_back"] = self._geometry(self.scene, back, stats, "back_")[2]
        if body is not None and self.settings.body_back:
            body["normal_back"] = self._geometry(self.body_scene, back, stats, "body_back_")[2]

    def close(self) -> None:
        """Drop this subject's scene so Dr.Jit can reuse its memory for the next one."""
        for name in ("scene", "body_scene", "params", "base", "labels", "cells", "aov_sensor", "rgb_sensor", "sensor_params",
                     "rgb_integrator"):
            if hasattr(self, name):
                setattr(self, name, None)
