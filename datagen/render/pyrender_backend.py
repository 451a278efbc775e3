"""The pyrender back end (OpenGL rasterisation; OSMesa on CPU): the fast preview path and the cross-check.

Same cameras and conventions as Mitsuba (camera.py): the camera node's pose is `camera_to_world()` (both are
OpenGL-style, looking along -z), and a rasteriser samples each pixel at its centre, as our AOV pass does.
Passes per view, all flat/unlit (RenderFlags.FLAT) with back faces kept (Mitsuba does not cull either):
  albedo: the texture (or vertex colours) as sRGB bytes, plus the depth buffer;
  normal: world-space vertex normals encoded as vertex colours (n + 1) / 2, 8 bits per channel
          (at most ~0.45 degrees of quantisation), decoded and rotated into camera space;
  regions (only when garments are re-coloured): the label map through a nearest-texel sampler;
  body (only with body_aovs): the body fit's normal pass;
  back normals (back_normals / body_back): the normal passes again from views.opposite_camera.
body_visibility is Mitsuba's (ray queries): asking pyrender for it is a ConfigError.
The shaded RGB is computed from those passes with the view's lighting (lighting.irradiance: sky SH + key +
point lights, no shadows) times the varied albedo; alpha equals the mask (no multisampling is read back).

Why pyrender-maintained 1.0.1 (pyproject pins it): upstream pyrender 0.1.45 pins PyOpenGL==3.1.0, whose OSMesa
binding lacks OSMesaCreateContextAttribs, while PyOpenGL>=3.1.7 (which has it) cannot be installed beside
that pin (pip: ResolutionImpossible), so a plain `pip install` of our project would fail; 0.1.45 also calls
numpy's removed `np.infty`. The maintained fork imports as `pyrender`, resolves with PyOpenGL 3.1.10 and
numpy 2, and renders on OSMesa. It keeps one bug we correct here: depth from an OrthographicCamera is
"linearised" with the perspective formula (see `orthographic_depth`).
"""

from __future__ import annotations

import os

# Must be set before OpenGL is first imported; a user's own choice (e.g. egl on a GPU box) wins.
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import time  # noqa: E402

import numpy as np  # noqa: E402

from datagen.core.camera import Camera  # noqa: E402
from datagen.core.errors import ConfigError, DatagenError  # noqa: E402
from datagen.render.appearance import smooth_normals  # noqa: E402
from datagen.render.colour import DEFAULT_GREY_SRGB, srgb_to_linear, to_uint8  # noqa: E402
from datagen.render.lighting import irradiance  # noqa: E402
from datagen.render.result import ViewRender, encode_rgb  # noqa: E402
from datagen.render.settings import VISIBILITY_NEEDS_MITSUBA  # noqa: E402
from datagen.render.views import ViewSpec, opposite_camera, subject_radius  # noqa: E402
from datagen.subjects.record import Subject  # noqa: E402


def load_pyrender():
    try:
        import pyrender
    except ImportError as e:  # missing libOSMesa shows up here, as a failed OpenGL import
        raise DatagenError(
            f"pyrender cannot start ({e}); install Debian's libosmesa6 (apt-get install libosmesa6) "
            "and PyOpenGL>=3.1.7, or render with --backend mitsuba"
        ) from None
    return pyrender


def orthographic_depth(pyrender_depth: np.ndarray, znear: float, zfar: float) -> np.ndarray:
    """Undo pyrender's perspective linearisation of an orthographic depth buffer -> -z_cam.

    pyrender returns 2nf / (f + n - z_ndc (f - n)); an orthographic z_ndc is (2 depth - f - n) / (f - n),
    so depth = f + n - n f / returned. Background (returned 0) stays 0.
    """
    d = np.asarray(pyrender_depth, dtype=np.float64)
    out = np.zeros_like(d)
    hit = d > 0.0
    out[hit] = zfar + znear - znear * zfar / d[hit]
    return out


class PyrenderRenderer:
    name = "pyrender"

    def __init__(self, subject: Subject, recipe):
        if recipe.render.body_visibility:
            raise ConfigError(f"[render] body_visibility {VISIBILITY_NEEDS_MITSUBA}")
        pr = load_pyrender()
        self.pr = pr
        self.settings = recipe.render
        self.radius = subject_radius(subject)
        scan = subject.scan
        self.normals = smooth_normals(scan.vertices, scan.faces, scan.vertex_normals)
        self.scene = pr.Scene(bg_color=[0.0, 0.0, 0.0, 0.0], ambient_light=[1.0, 1.0, 1.0])
        v = np.asarray(scan.vertices, np.float32)
        f = np.asarray(scan.faces, np.int64)
        self.albedo_mesh = self._add(self._albedo_primitive(scan, v, f))
        self.normal_mesh = self._add(pr.Primitive(positions=v, indices=f, color_0=_encode_normals(self.normals),
                                                  material=_flat_material(pr)))
        self.region_mesh = None
        regions = getattr(scan, "regions", None)
        if recipe.variation.recolor_garments and regions is not None and scan.uv is not None and np.any(regions):
            labels = np.repeat(np.asarray(regions, np.uint8)[..., None], 3, axis=2)
            self.region_mesh = self._add(pr.Primitive(positions=v, indices=f, texcoord_0=np.asarray(scan.uv, np.float32),
                                                      material=_flat_material(pr, labels, nearest=True)))
        self.body_mesh = None
        if self.settings.body_aovs and len(subject.body.vertices):
            bn = smooth_normals(subject.body.vertices, subject.body.faces)
            self.body_mesh = self._add(pr.Primitive(positions=np.asarray(subject.body.vertices, np.float32),
                                                    indices=np.asarray(subject.body.faces, np.int64),
                                                    color_0=_encode_normals(bn), material=_flat_material(pr)))
        self.camera_node = None
        self.renderer = None
        self._camera_key = None

    def _add(self, primitive):
        mesh = self.pr.Mesh([primitive])
        self.scene.add(mesh)
        return mesh

    def _albedo_primitive(self, scan, v, f):
        pr = self.pr
        if scan.uv is not None and scan.texture is not None:
            return pr.Primitive(positions=v, indices=f, texcoord_0=np.asarray(scan.uv, np.float32),
                                material=_flat_material(pr, np.asarray(scan.texture[..., :3], np.uint8)))
        if scan.vertex_colors is not None:
            return pr.Primitive(positions=v, indices=f, color_0=np.asarray(scan.vertex_colors[:, :3], np.uint8),
                                material=_flat_material(pr))
        grey = to_uint8(np.full((1, 1, 3), DEFAULT_GREY_SRGB))
        return pr.Primitive(positions=v, indices=f, material=_flat_material(pr, grey))

    def _clip(self, camera: Camera) -> tuple[float, float]:
        # Tight planes around the subject keep the 24-bit depth buffer's steps ~1e-7 m.
        margin = 1.1 * self.radius + 0.01
        return max(1e-3, camera.distance - margin), camera.distance + margin

    def _set_camera(self, camera: Camera) -> None:
        pr = self.pr
        znear, zfar = self._clip(camera)
        key = (camera.projection, camera.width, camera.height, camera.half_height, camera.fov_deg, znear, zfar)
        if key != self._camera_key:
            if self.camera_node is not None:
                self.scene.remove_node(self.camera_node)
            if camera.projection == "orthographic":
                cam = pr.OrthographicCamera(xmag=camera.half_width, ymag=camera.half_height, znear=znear, zfar=zfar)
            else:
                cam = pr.PerspectiveCamera(yfov=np.radians(camera.fov_deg), aspectRatio=camera.width / camera.height,
                                           znear=znear, zfar=zfar)
            self.camera_node = self.scene.add(cam, pose=camera.camera_to_world())
            if self.renderer is None or (self.renderer.viewport_width, self.renderer.viewport_height) != (
                camera.width,
                camera.height,
            ):
                if self.renderer is not None:
                    self.renderer.delete()
                self.renderer = pr.OffscreenRenderer(camera.width, camera.height)
            self._camera_key = key
        self.scene.set_pose(self.camera_node, camera.camera_to_world())

    def _pass(self, mesh, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        """(colour uint8 (H, W, 3), depth -z_cam (H, W), 0 on background) with only `mesh` visible."""
        for m in (self.albedo_mesh, self.normal_mesh, self.region_mesh, self.body_mesh):
            if m is not None:
                m.is_visible = m is mesh
        flags = self.pr.RenderFlags.FLAT | self.pr.RenderFlags.SKIP_CULL_FACES
        colour, depth = self.renderer.render(self.scene, flags=flags)
        if camera.projection == "orthographic":
            depth = orthographic_depth(depth, *self._clip(camera))
        return colour[..., :3], np.asarray(depth, np.float64)

    def _normal_pass(self, mesh, camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mask, depth, camera-space unit normals (H, W, 3)) of a normal-encoded mesh from `camera`."""
        colour, depth = self._pass(mesh, camera)
        mask = depth > 0.0
        n = _unit(camera.normals_to_camera(_decode_normals(colour.reshape(-1, 3)[mask.reshape(-1)])))
        return mask, depth, _scatter(n, mask.reshape(-1), (camera.height, camera.width, 3))

    def render(self, spec: ViewSpec, shaded: bool = True) -> ViewRender:
        """One view. `shaded=False` skips the lighting (AOVs only): rgb is then the unlit albedo."""
        start = time.perf_counter()
        camera = spec.camera
        self._set_camera(camera)
        albedo_srgb, depth = self._pass(self.albedo_mesh, camera)
        normal_bytes, _ = self._pass(self.normal_mesh, camera)
        mask = depth > 0.0
        flat = mask.reshape(-1)
        world_n = _decode_normals(normal_bytes.reshape(-1, 3)[flat])
        positions = camera.unproject(camera.pixel_centers()[flat], depth.reshape(-1)[flat])
        # Albedo: sRGB bytes -> linear -> this view's colour matrix (per garment region when re-coloured).
        base = srgb_to_linear(albedo_srgb.reshape(-1, 3)[flat]).astype(np.float64)
        change = spec.variation.albedo
        if self.region_mesh is not None:
            labels = self._pass(self.region_mesh, camera)[0][..., 0].reshape(-1)[flat]
            varied = np.einsum("nij,nj->ni", change.region_matrices()[labels], base)
        else:
            varied = base @ change.matrix().T
        varied = np.clip(varied, 0.0, 1.0)
        lit = varied * irradiance(spec.variation.lighting, world_n, positions) / np.pi if shaded else varied
        h, w = camera.height, camera.width
        stats: dict = {}
        aovs_all = {
            "albedo": _scatter(varied, flat, (h, w, 3)),
            "normal": _scatter(_unit(camera.normals_to_camera(world_n)), flat, (h, w, 3)),
            "depth": _scatter(depth.reshape(-1)[flat], flat, (h, w)),
            "position": _scatter(positions, flat, (h, w, 3)),
        }
        body = None
        if self.body_mesh is not None:
            b_mask, b_depth, b_normal = self._normal_pass(self.body_mesh, camera)
            body = {"mask": b_mask, "depth": b_depth.astype(np.float32) * b_mask, "normal": b_normal}
        aovs = {k: aovs_all[k] for k in self.settings.aovs}
        if self.settings.back_normals or (body is not None and self.settings.body_back):
            # ICON's back normals: the opposite camera's normal pass, as that camera renders it.
            back = opposite_camera(camera)
            self._set_camera(back)
            if self.settings.back_normals:
                aovs["normal_back"] = self._normal_pass(self.normal_mesh, back)[2]
            if body is not None and self.settings.body_back:
                body["normal_back"] = self._normal_pass(self.body_mesh, back)[2]
        return ViewRender(
            index=spec.index,
            variant=spec.variant,
            yaw_deg=spec.yaw_deg,
            pitch_deg=spec.pitch_deg,
            camera=camera,
            rgb=encode_rgb(_scatter(lit, flat, (h, w, 3))),
            alpha=mask.astype(np.float32),
            mask=mask,
            aovs=aovs,
            variation=spec.variation.to_dict(),
            body=body,
            backend="pyrender:" + os.environ.get("PYOPENGL_PLATFORM", ""),
            stats=stats,
            seconds=time.perf_counter() - start,
        )

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.delete()
            self.renderer = None
        self.scene = None


def _flat_material(pr, texture: np.ndarray | None = None, nearest: bool = False):
    from OpenGL.GL import GL_LINEAR, GL_NEAREST

    if texture is None:
        return pr.MetallicRoughnessMaterial(baseColorFactor=[1.0, 1.0, 1.0, 1.0], doubleSided=True)
    # No mipmaps: Mitsuba's bitmap lookup is plain bilinear too (and labels must never be blended).
    mode = GL_NEAREST if nearest else GL_LINEAR
    sampler = pr.Sampler(magFilter=mode, minFilter=mode)
    tex = pr.Texture(source=np.ascontiguousarray(texture), source_channels="RGB", sampler=sampler)
    return pr.MetallicRoughnessMaterial(baseColorFactor=[1.0, 1.0, 1.0, 1.0], baseColorTexture=tex, doubleSided=True)


def _encode_normals(normals: np.ndarray) -> np.ndarray:
    return to_uint8((np.asarray(normals, np.float64) + 1.0) * 0.5)


def _decode_normals(colour: np.ndarray) -> np.ndarray:
    return _unit(np.asarray(colour, np.float64) / 255.0 * 2.0 - 1.0)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)


def _scatter(values: np.ndarray, flat_mask: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    out = np.zeros((flat_mask.size,) + tuple(shape[2:]), np.float32)
    out[flat_mask] = values
    return out.reshape(shape)
