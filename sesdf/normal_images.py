"""Normal images of a mesh: ICON's evaluation renders and the preview's panels.

A pixel's normal is the barycentric blend of the hit triangle's vertex normals (smooth shading, as
PyTorch3D interpolates ICON's per-vertex normal texture; not renormalised, as there). Visibility is the
orthographic ray cast of sesdf/occlusion.py (nearest hit per pixel centre), so no GL context is needed
and the images are deterministic.
"""

from __future__ import annotations

import numpy as np

from datagen.api import Camera, framing_half_height
from sesdf.occlusion import nearest_hits

# ICON renders at 512 px with PIFu's framing: a subject 180 units tall in an ortho_ratio 0.4 view of 512 px
# (204.8 units), i.e. filling 180 / 204.8 of the image height.
ICON_SIZE = 512
ICON_FILL = 180.0 / 204.8
ICON_YAWS = (0.0, 90.0, 180.0, 270.0)


def icon_cameras(vertices: np.ndarray, size: int = ICON_SIZE) -> list[Camera]:
    """ICON's four orthographic evaluation cameras around a (ground-truth) mesh, centred on its box."""
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    half = framing_half_height(float(hi[1] - lo[1]), ICON_FILL)
    target = tuple(float(x) for x in (lo + hi) / 2)
    distance = 2.0 * float(np.linalg.norm(hi - lo)) + 1.0  # the eye stays outside the mesh
    return [
        Camera(size, size, yaw_deg=y, half_height=half, distance=distance, target=target) for y in ICON_YAWS
    ]


def render_normals(
    vertices: np.ndarray, faces: np.ndarray, vertex_normals: np.ndarray, camera: Camera
) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) world-frame normals (0 on the background) and the (H, W) coverage mask of an orthographic
    camera's view of the mesh."""
    if camera.projection != "orthographic":
        raise ValueError("normal images are ray-cast orthographically")
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    pix = camera.pixel_centers()
    far = camera.unproject(pix, np.full(len(pix), 2 * camera.distance))
    calib = camera.calibration()
    _, face = nearest_hits(v, f, calib, far)
    hit = face >= 0
    out = np.zeros((len(pix), 3))
    if hit.any():
        xy = (v @ calib[:3, :3].T + calib[:3, 3])[:, :2]
        q = (far[hit] @ calib[:3, :3].T + calib[:3, 3])[:, :2]
        tri = f[face[hit]]
        a, b, c = xy[tri[:, 0]], xy[tri[:, 1]], xy[tri[:, 2]]
        e1, e2, r = b - a, c - a, q - a
        det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        det = np.where(np.abs(det) > 1e-20, det, 1.0)
        w1 = np.clip((r[:, 0] * e2[:, 1] - r[:, 1] * e2[:, 0]) / det, 0.0, 1.0)
        w2 = np.clip((e1[:, 0] * r[:, 1] - e1[:, 1] * r[:, 0]) / det, 0.0, 1.0 - w1)
        n = np.asarray(vertex_normals, dtype=np.float64)
        out[hit] = (
            (1 - w1 - w2)[:, None] * n[tri[:, 0]] + w1[:, None] * n[tri[:, 1]] + w2[:, None] * n[tri[:, 2]]
        )
    shape = (camera.height, camera.width)
    return out.reshape(*shape, 3), hit.reshape(shape)
