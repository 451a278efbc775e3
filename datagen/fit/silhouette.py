"""Differentiable silhouettes with Mitsuba 3 (`direct_projective`) and the soft-IoU loss.

Mitsuba 3.9's projective integrators refuse an orthographic sensor in the backward pass ("Only perspective
cameras are supported"), so every orthographic `Camera` is rendered through a *stand-in*: the same camera
(same orbit, same target) made perspective, moved STANDIN_DISTANCE half-heights away, with the field of view
that spans the same half-height at the target. It sees what the orthographic camera sees up to a perspective
error of (depth offset from the target plane) / (STANDIN_DISTANCE * half_height) of the image half-height:
about 0.2 px at the edge of a 512 px image for a point 0.4 m off the target plane with a 1 m half-height
(tested against `Camera.project`).

The mesh is black (zero reflectance) in front of a constant white environment, so the rendered value is
1 - coverage; the silhouette is one minus the red channel, anti-aliased by the pixel box filter.
The gradient with respect to the vertex positions comes from Mitsuba's projective boundary sampling
(`sppi = 0`: a black mesh has no indirectly visible edges worth differentiating; `sppc = 0`: nor an interior
derivative). One boundary sample per pixel gives gradients within a few per cent of four (measured).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from datagen.core.camera import Camera
from datagen.core.errors import InputError

# Stand-in eye distance in units of the view's half-height. Far enough that perspective is negligible
# (see the module docstring), near enough that float32 ray offsets stay far below a pixel.
STANDIN_DISTANCE = 500.0
OBJECTIVES = ("iou", "l2")
_MITSUBA_FROM_OPENGL = np.diag([-1.0, 1.0, -1.0, 1.0])  # Mitsuba cameras look along +z with +x to the left


def mitsuba():
    """Import Mitsuba with the differentiable CPU variant (CUDA where a GPU is present)."""
    import mitsuba as mi

    if mi.variant() is None:
        for variant in ("cuda_ad_rgb", "llvm_ad_rgb"):
            if variant in mi.variants():
                try:
                    mi.set_variant(variant)
                    break
                except (ImportError, RuntimeError, AttributeError):
                    continue
        else:
            raise InputError(
                "Mitsuba has no usable differentiable variant (install libllvm or a CUDA driver)"
            )
    if not mi.variant().endswith("_ad_rgb"):
        raise InputError(
            f"Mitsuba variant '{mi.variant()}' is not differentiable; use llvm_ad_rgb or cuda_ad_rgb"
        )
    return mi


def standin_camera(camera: Camera) -> Camera:
    """The far, narrow perspective camera that sees what orthographic `camera` sees (see module docstring)."""
    if camera.projection != "orthographic":
        raise ValueError("silhouette fitting models orthographic cameras (the renderer's default)")
    fov = math.degrees(2.0 * math.atan(1.0 / STANDIN_DISTANCE))
    return replace(
        camera, projection="perspective", fov_deg=fov, distance=STANDIN_DISTANCE * camera.half_height
    )


@dataclass(frozen=True)
class ViewLoss:
    loss: float  # 1 - soft IoU
    soft_iou: float
    grad: np.ndarray  # (N, 3) d loss / d vertex positions (of the vertices given for this view)


class SilhouetteRenderer:
    """One triangle mesh (fixed faces, moving vertices) seen by fixed cameras, as soft silhouettes.

    Every camera becomes one Mitsuba sensor (its stand-in), so a mesh shared by all views is uploaded
    and its acceleration structure rebuilt once per step, not once per view.
    """

    def __init__(
        self,
        faces: np.ndarray,
        cameras: list[Camera],
        spp: int = 4,
        boundary_spp: int = 1,
        objective: str = "iou",
        uncovered_weight: float = 1.0,
    ):
        mi = self.mi = mitsuba()
        if objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
        self.objective = objective
        self.uncovered_weight = float(uncovered_weight)
        faces = np.asarray(faces)
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise InputError(f"a silhouette mesh needs (F, 3) triangles, got shape {faces.shape}")
        if not cameras or len({(c.width, c.height) for c in cameras}) != 1:
            raise ValueError("give at least one camera, all with the same image size")
        self.cameras = list(cameras)
        self.width, self.height, self.spp = cameras[0].width, cameras[0].height, int(spp)
        self.vertex_count = int(faces.max()) + 1
        scene = {
            "type": "scene",
            # sppc = 0: a black mesh on a constant background has no interior derivative, so the backward pass
            # skips re-rendering it; sppp boundary samples per pixel carry the whole gradient.
            "integrator": {"type": "direct_projective", "sppi": 0, "sppc": 0, "sppp": int(boundary_spp)},
            "background": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}},
            "body": mi.Mesh(
                "body", self.vertex_count, len(faces), has_vertex_normals=False, has_vertex_texcoords=False
            ),
        }
        for k, camera in enumerate(self.cameras):
            scene[f"view{k:03d}"] = self._sensor(camera)
        self.scene = mi.load_dict(scene)
        self.params = mi.traverse(self.scene)
        self.params["body.bsdf.reflectance.value"] = mi.Float(0.0)
        self.params["body.faces"] = mi.UInt32(faces.astype(np.uint32).ravel())
        self._uploaded: np.ndarray | None = None

    def _sensor(self, camera: Camera) -> dict:
        """The Mitsuba sensor of `camera`'s perspective stand-in."""
        mi = self.mi
        standin = standin_camera(camera)
        return {
            "type": "perspective",
            "fov": standin.fov_deg,
            "fov_axis": "y",
            "near_clip": standin.distance - 10.0 * camera.half_height,
            "far_clip": standin.distance + 10.0 * camera.half_height,
            "to_world": mi.ScalarTransform4f((standin.camera_to_world() @ _MITSUBA_FROM_OPENGL).tolist()),
            "film": {
                "type": "hdrfilm",
                "width": camera.width,
                "height": camera.height,
                "rfilter": {"type": "box"},
                "pixel_format": "rgb",
                "sample_border": True,  # silhouettes may cross the image border
            },
            "sampler": {"type": "independent", "sample_count": self.spp},
        }

    def _upload(self, vertices: np.ndarray, differentiable: bool) -> None:
        """Set the mesh's vertex positions, tracking their gradient when `differentiable`."""
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.shape != (self.vertex_count, 3):
            raise ValueError(f"expected ({self.vertex_count}, 3) vertices, got {vertices.shape}")
        key = "body.vertex_positions"
        self.params[key] = self.mi.Float(vertices.astype(np.float32).ravel())
        if differentiable:
            import drjit as dr

            dr.enable_grad(self.params[key])
        self.params.update()

    def render(
        self, vertices: np.ndarray, view: int = 0, seed: int = 0, spp: int | None = None
    ) -> np.ndarray:
        """Anti-aliased coverage in [0, 1], shape (H, W), of the mesh seen by camera `view` (no gradients)."""
        self._upload(vertices, differentiable=False)
        image = self.mi.render(self.scene, sensor=int(view), seed=int(seed), spp=int(spp or self.spp))
        return np.clip(1.0 - np.asarray(image)[:, :, 0], 0.0, 1.0).astype(np.float64)

    def loss_and_grad(
        self, vertices: np.ndarray | list[np.ndarray], targets: list[np.ndarray], seed: int
    ) -> list[ViewLoss]:
        """Per view: 1 - soft IoU against `targets[k]` (H, W) in [0, 1], and its vertex gradient.

        `vertices` is one (N, 3) array seen by every camera, or one array per camera (self-calibration
        moves the body in front of each fixed camera instead of moving the camera).
        """
        import drjit as dr

        if len(targets) != len(self.cameras):
            raise ValueError(f"expected {len(self.cameras)} target masks, got {len(targets)}")
        shared = not isinstance(vertices, list)
        if shared:
            self._upload(vertices, differentiable=True)
        key = "body.vertex_positions"
        out = []
        for k, target in enumerate(targets):
            target = np.asarray(target, dtype=np.float32)
            if target.shape != (self.height, self.width):
                raise ValueError(f"target mask must be ({self.height}, {self.width}), got {target.shape}")
            if not shared:
                self._upload(vertices[k], differentiable=True)
            # spp=0 lets the integrator's own sppc/sppp apply in the backward pass (a runtime spp overrides them);
            # the primal image then uses the sensor sampler's `spp`.
            image = self.mi.render(self.scene, self.params, sensor=k, seed=int(seed), spp=0)
            coverage = 1.0 - image[:, :, 0]
            t = self.mi.TensorXf(target)
            inter = dr.sum(coverage * t, axis=None)
            union = dr.sum(coverage + t - coverage * t, axis=None)
            soft_iou = inter / dr.maximum(union, 1e-6)
            if self.objective == "iou":
                loss = 1.0 - soft_iou
            else:
                # Squared coverage difference per target pixel: minimal exactly at the target's coverage.
                # Target pixels the body leaves uncovered weigh `uncovered_weight`: clothes may cover them.
                r = coverage - t
                weight = dr.select(r > 0, 1.0, self.uncovered_weight)
                loss = dr.sum(weight * dr.square(r), axis=None) / max(float(target.sum()), 1.0)
            dr.backward(loss)
            grad = np.asarray(dr.grad(self.params[key]), dtype=np.float64).reshape(-1, 3)
            dr.set_grad(self.params[key], 0.0)  # the next view's gradient starts from zero
            out.append(
                ViewLoss(loss=float(np.asarray(loss)), soft_iou=float(np.asarray(soft_iou)), grad=grad)
            )
        return out


def step_seed(base: int, step: int) -> int:
    """The render seed of an optimisation step: a new sample pattern every step (averages Monte Carlo noise
    out), fixed by the base seed."""
    return (int(base) * 1_000_003 + step) % (2**31)


def hard_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two coverage images binarised at 0.5."""
    a, b = np.asarray(a) > 0.5, np.asarray(b) > 0.5
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else 0.0


def resize_mask(mask: np.ndarray, width: int, height: int) -> np.ndarray:
    """Area-average a coverage mask (H, W) with values in [0, 1] to (height, width)."""
    from PIL import Image

    mask = np.asarray(mask, dtype=np.float32)
    if mask.shape == (height, width):
        return mask.astype(np.float64)
    image = Image.fromarray(mask).resize((width, height), Image.Resampling.BOX)
    return np.clip(np.asarray(image, dtype=np.float64), 0.0, 1.0)
