"""Body-vertex visibility per view, as ICON defines it: against the body fit alone (not the scan).

ICON (lib/dataset/mesh_util.py get_visibility) rasterises the SMPL(-X) mesh alone at 4096^2 and marks the
vertices of every face that wins a pixel. We ask the same question per vertex, resolution-free: vertex v
is visible when the ray from the camera to v first meets the body no nearer than v less VISIBILITY_TOLERANCE_M
(its own faces are hit at v), and v projects inside the image. Rays are traced by Mitsuba, two per
vertex: one at v and one RAY_OFFSET_M beside it in the image plane, v being hidden if either is blocked.
A single ray that runs exactly along an edge shared by two triangles can pass between them: the midline
vertices of a symmetric body fit, seen at yaw 0 or 180, all showed through the head that way.
"""

from __future__ import annotations

import numpy as np

from datagen.core.camera import Camera

# Float32 ray hits land within ~1e-5 m of the vertex at a 10 m orbit; 2 mm is far below a body's thickness,
# so a vertex behind any part of the body is never counted, and grazing neighbours at the silhouette are.
VISIBILITY_TOLERANCE_M = 2e-3
RAY_OFFSET_M = 1e-4  # off any edge the first ray runs along; changes the hit depth by > 2 mm only beyond 87 deg
# A direction in the image plane that no mesh edge is likely to share exactly (not an axis, not a diagonal).
_OFFSET_DIRECTION = np.array([0.6, 0.8, 0.0])
VISIBILITY_METHOD = (
    "ICON's (body fit alone): a body vertex is visible when the camera ray to it (and one 0.1 mm beside it) "
    f"first hits the body no nearer than the vertex less {VISIBILITY_TOLERANCE_M} m, and it projects inside the image"
)


def camera_rays(camera: Camera, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(origins, unit directions, distance to each point along its ray) of the rays from `camera` to `points`."""
    points = np.asarray(points, dtype=np.float64)
    if camera.projection == "orthographic":
        toward_camera = camera.rotation()[:, 2]  # camera +z in world; the camera looks along -z
        depth = -camera.to_camera(points)[:, 2]
        origins = points + depth[:, None] * toward_camera  # on the eye plane
        directions = np.broadcast_to(-toward_camera, points.shape).copy()
        return origins, directions, depth
    offset = points - camera.eye()
    distance = np.linalg.norm(offset, axis=1)
    return np.broadcast_to(camera.eye(), points.shape).copy(), offset / distance[:, None], distance


def in_frame(camera: Camera, points: np.ndarray) -> np.ndarray:
    uv, depth = camera.project(points)
    return (depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height)


def mitsuba_visibility(scene, camera: Camera, vertices: np.ndarray) -> np.ndarray:
    """uint8 (Nb,): 1 where body vertex is visible from `camera` in the Mitsuba `scene` holding the body alone."""
    import mitsuba as mi

    vertices = np.asarray(vertices, dtype=np.float64)
    beside = vertices + RAY_OFFSET_M * (camera.rotation() @ _OFFSET_DIRECTION)
    origins, directions, distance = camera_rays(camera, np.concatenate([vertices, beside]))
    ray = mi.Ray3f(mi.Point3f(np.ascontiguousarray(origins.T, np.float32)),
                   mi.Vector3f(np.ascontiguousarray(directions.T, np.float32)))
    hit_t = np.array(scene.ray_intersect_preliminary(ray).t, dtype=np.float64)  # inf where nothing is hit
    clear = (hit_t >= distance - VISIBILITY_TOLERANCE_M).reshape(2, -1).all(axis=0)
    return (clear & in_frame(camera, vertices)).astype(np.uint8)
