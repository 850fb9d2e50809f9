"""Frames and depth images of a 3D scene, drawn headless by a small z-buffer rasteriser.

No OpenGL, no display, no GPU: the triangles are rasterised by ``@njit(cache=True)``
kernels over arrays (one thread), Pillow only draws the caption. The scene is a body
(a closed triangle surface) on a table, a rigid manipulator (a vertical cylinder
standing on the table, or a sphere), a goal disc on the table and, optionally, a
target shape drawn as a translucent (flat tinted) hint with its outline.

Conventions:

- **World:** right-handed, z up; the table is the plane ``z = 0`` over the arena square
  ``[-arena_half, arena_half]^2`` (a checker of 8 x 8 squares, so motion is visible).
- **Arrays:** ``positions (V, 3) float`` world coordinates; ``triangles (T, 3) int``
  vertex indices, counter-clockwise seen from outside (outward), as
  ``gradelastic_env.sim.contact.surface_triangles`` gives; faces seen from behind are
  culled. ``vertex_strain (V,)`` is clipped to ``[0, 1]``.
- **Camera:** :class:`Camera` ``(eye, target, up, fov_deg)``, a pinhole with a
  *vertical* field of view ``fov_deg``. Camera axes: ``forward`` from eye to target,
  ``right = forward x up``, ``up`` re-orthogonalised. Pixel ``(row, col)`` has its
  centre at ``(col + 0.5, row + 0.5)``; rows go down the image, columns to the right.
- **Depth:** the distance of the surface seen by a pixel *along the view direction*
  (``dot(p - eye, forward)``, world units, not the ray length), ``float32``. Pixels
  that see nothing get :data:`BACKGROUND_DEPTH` (``inf``). Geometry nearer than
  ``NEAR`` is not drawn (a triangle with a vertex that near or behind the eye is
  skipped; the table is exact, it is intersected per pixel).
- **Colour:** Lambert with ambient, ``colour x (ambient + (1 - ambient) max(0, n . l))``
  with ``l`` the unit direction *towards* the light and per-vertex normals (smooth,
  Gouraud). The body's colour runs linearly from the 2D renderer's relaxed colour
  (strain 0) to its strained colour (strain 1). The table gets a soft shadow of the
  body and the manipulator, cast along the light (on the table only: no shadow falls
  on the body or the manipulator).

``camera`` accepts ``None`` (the default view, from the front at 45 degrees down),
one of :data:`CAMERA_PRESETS` (``"default"``, ``"front"``, ``"top"``, ``"iso"``), a
:class:`Camera`, or a dict ``{"eye": [x, y, z], "target": [x, y, z], "fov": deg,
"up": [x, y, z]}`` (``fov`` and ``up`` optional).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np
from numba import njit
from PIL import Image, ImageDraw

from ..sim.mesh import Mesh
from .occupancy import voxel_surface
from .render import ARENA, BACKGROUND, GOAL, MANIPULATOR, RELAXED, STRAINED

__all__ = [
    "BACKGROUND_DEPTH",
    "CAMERA_PRESETS",
    "NEAR",
    "Camera",
    "FrameRenderer3D",
    "camera_from",
    "unit_cylinder",
    "unit_sphere",
    "vertex_strain_3d",
]

BACKGROUND_DEPTH = np.inf
NEAR = 1e-3
CAMERA_PRESETS = ("default", "front", "top", "iso")
# The checker's darker squares; the lighter ones are the 2D arena's colour.
TABLE_DARK = (222, 219, 208)
TEXT = (20, 20, 20)
TARGET_ALPHA = 0.35
SHADOW_STRENGTH = 0.45  # a fully shadowed table pixel keeps 55% of its light
SHADOW_BLUR = 2  # half-width in pixels of the box blur that softens the shadow's edge


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: ``eye`` looks at ``target``; ``fov_deg`` is the vertical field
    of view; ``up`` is any vector not parallel to the view direction."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov_deg: float = 40.0

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit ``(right, up, forward)`` of the image, in world coordinates."""
        forward = np.subtract(self.target, self.eye).astype(np.float64)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, self.up)
        right /= np.linalg.norm(right)
        return right, np.cross(right, forward), forward


def _camera_error(detail: str) -> ValueError:
    return ValueError(
        f"camera {detail}; allowed: None, one of {', '.join(repr(p) for p in CAMERA_PRESETS)}, "
        "a Camera, or a dict with 'eye' and 'target' (3 numbers each) and optional 'fov' "
        "(degrees, 1 to 150) and 'up' (3 numbers)"
    )


def _vector3(value, name: str) -> tuple[float, float, float]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _camera_error(f"{name} must be 3 finite numbers, got {value!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise _camera_error(f"{name} must be 3 finite numbers, got {value!r}")
    return tuple(float(v) for v in arr)


def _preset(name: str, arena_half: float, aspect: float) -> Camera:
    """Named views of the arena, each as close as lets the whole table square (and
    anything up to ``0.3 * arena_half`` above it) fill 95% of a frame of ``aspect``
    (width / height)."""
    fov = 40.0
    if name == "top":
        direction, up = np.array([0.0, 0.0, 1.0]), (0.0, 1.0, 0.0)
    else:
        elevation, azimuth = {"default": (45.0, -90.0), "front": (20.0, -90.0), "iso": (35.264, -45.0)}[name]
        e, a = math.radians(elevation), math.radians(azimuth)
        direction = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        up = (0.0, 0.0, 1.0)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (0.0, 0.3)]) * arena_half
    half_height = math.tan(math.radians(fov / 2))
    limits = np.array([0.95 * half_height * aspect, 0.95 * half_height])

    def extent(target, distance):
        """The corners' screen extent (lowest, highest of x/depth and y/depth), or None."""
        right, cam_up, forward = Camera(tuple(target + distance * direction), tuple(target), up, fov).axes()
        rel = corners - (target + distance * direction)
        depth = rel @ forward
        if np.any(depth <= 0):
            return None
        screen = np.stack([rel @ right, rel @ cam_up], axis=1) / depth[:, None]
        return screen.min(axis=0), screen.max(axis=0), right, cam_up

    target = np.zeros(3)
    for _ in range(4):  # fit the distance, then centre the square on screen, and again
        near, far = 0.1 * arena_half, 100.0 * arena_half
        for _ in range(50):  # bisection: the extent on screen shrinks with the distance
            distance = 0.5 * (near + far)
            ext = extent(target, distance)
            fits = ext is not None and np.all(np.maximum(-ext[0], ext[1]) <= limits)
            near, far = (near, distance) if fits else (distance, far)
        low, high, right, cam_up = extent(target, far)
        middle = 0.5 * (low + high) * far
        target = target + middle[0] * right + middle[1] * cam_up
    return Camera(tuple(float(v) for v in target + far * direction), tuple(float(v) for v in target), up, fov)


def camera_from(camera, arena_half: float = 1.0, aspect: float = 1.0) -> Camera:
    """A :class:`Camera` from any accepted ``camera`` value (see the module docstring);
    presets frame the arena ``[-arena_half, arena_half]^2`` in a frame of ``aspect``
    (width / height). Bad values raise
    ``ValueError`` naming ``camera`` and what is allowed."""
    if camera is None:
        camera = "default"
    if isinstance(camera, str):
        if camera not in CAMERA_PRESETS:
            raise _camera_error(f"preset {camera!r} is unknown")
        return _preset(camera, arena_half, aspect)
    if isinstance(camera, dict):
        unknown = set(camera) - {"eye", "target", "fov", "up"}
        if unknown:
            raise _camera_error(f"dict has unknown keys {sorted(unknown)}")
        missing = {"eye", "target"} - set(camera)
        if missing:
            raise _camera_error(f"dict lacks {sorted(missing)}")
        camera = Camera(camera["eye"], camera["target"], camera.get("up", (0.0, 0.0, 1.0)),
                        camera.get("fov", 40.0))
    if not isinstance(camera, Camera):
        raise _camera_error(f"must not be of type {type(camera).__name__} ({camera!r})")
    eye, target, up = (_vector3(camera.eye, "eye"), _vector3(camera.target, "target"),
                       _vector3(camera.up, "up"))
    fov = camera.fov_deg
    if isinstance(fov, bool) or not isinstance(fov, (int, float, np.number)) or not 1.0 <= fov <= 150.0:
        raise _camera_error(f"fov must be a number of degrees in [1, 150], got {fov!r}")
    view = np.subtract(target, eye)
    if np.linalg.norm(view) < 1e-9:
        raise _camera_error(f"eye and target must differ, both are {eye}")
    if np.linalg.norm(np.cross(view / np.linalg.norm(view), up)) < 1e-6 * np.linalg.norm(up) or not any(up):
        raise _camera_error(f"up {up} must not be parallel to the view direction {tuple(view)}")
    return Camera(eye, target, up, float(fov))


def vertex_strain_3d(mesh: Mesh, x, rotations, rest_offsets=None) -> np.ndarray:
    """Per-vertex strain ``(V,)`` of a 3D mesh at positions ``x (V, 3)``: each element's
    ``sqrt(sum |p_i - R q_i|^2 / sum |q_i|^2)`` (``p_i`` offsets from the element's mean,
    ``R`` its rotation), averaged over the elements that share the vertex.

    ``rotations (E, 4)`` are the model's own unit quaternions ``(w, x, y, z)`` (a world's
    ``rotations``), so a rigid motion has zero strain and no rotation is re-extracted
    here; ``rest_offsets`` default to the mesh's (pass the world's when plasticity moves
    them). Vectorised NumPy: a few bincounts per frame. Divide by a strain scale (the 2D
    renderer uses 0.25) before :meth:`FrameRenderer3D.draw`, which clips to [0, 1].
    """
    if mesh.dim != 3:
        raise ValueError(f"vertex_strain_3d needs a 3D mesh, got dim={mesh.dim}")
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (mesh.n_vertices, 3):
        raise ValueError(f"x must have shape ({mesh.n_vertices}, 3), got {x.shape}")
    q_rot = np.asarray(rotations, dtype=np.float64)
    if q_rot.shape != (mesh.n_elements, 4):
        raise ValueError(f"rotations must have shape ({mesh.n_elements}, 4) (w, x, y, z), got {q_rot.shape}")
    q = mesh.element_rest_offsets if rest_offsets is None else np.asarray(rest_offsets, dtype=np.float64)
    entry, n = mesh.entry_element, mesh.n_elements
    counts = np.diff(mesh.element_offsets)
    xe = x[mesh.element_vertices]
    centre = np.stack([np.bincount(entry, weights=xe[:, k], minlength=n) for k in range(3)], axis=1)
    p = xe - (centre / counts[:, None])[entry]
    w, qx, qy, qz = q_rot.T
    # The rotation matrix of each element's quaternion (sim.elastic.quat_to_matrix).
    rotation = np.stack([
        1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - w * qz), 2 * (qx * qz + w * qy),
        2 * (qx * qy + w * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - w * qx),
        2 * (qx * qz - w * qy), 2 * (qy * qz + w * qx), 1 - 2 * (qx * qx + qy * qy),
    ], axis=1).reshape(n, 3, 3)
    rq = np.einsum("nij,nj->ni", rotation[entry], q)
    residual = np.bincount(entry, weights=((p - rq) ** 2).sum(axis=1), minlength=n)
    rest = np.bincount(entry, weights=(q**2).sum(axis=1), minlength=n)
    element = np.sqrt(residual / rest)
    total = np.bincount(mesh.element_vertices, weights=element[entry], minlength=mesh.n_vertices)
    shared = np.bincount(mesh.element_vertices, minlength=mesh.n_vertices)
    return total / np.maximum(shared, 1)


# --------------------------------------------------------------------------- meshes


def _orient_outward(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Flip the triangles of a convex mesh whose normal points to its centroid."""
    centre = vertices.mean(axis=0)
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    inward = np.einsum("ij,ij->i", np.cross(b - a, c - a), (a + b + c) / 3 - centre) < 0
    triangles = triangles.copy()
    triangles[inward] = triangles[inward][:, [0, 2, 1]]
    return triangles


@cache
def unit_sphere(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """An icosphere of radius 1: ``(vertices (V, 3), triangles (T, 3))``, outward;
    the vertices are also the normals. 2 subdivisions: 162 vertices, 320 triangles.
    Cached: build once, scale and move per frame (do not modify the arrays; they are
    left writeable because numba compiles a read-only array as another type)."""
    t = (1.0 + math.sqrt(5.0)) / 2.0
    verts = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
             (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    verts = [tuple(np.array(v) / np.linalg.norm(v)) for v in verts]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
             (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
             (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    for _ in range(subdivisions):
        midpoint: dict[tuple[int, int], int] = {}

        def middle(i, j, midpoint=midpoint):
            key = (min(i, j), max(i, j))
            if key not in midpoint:
                m = np.add(verts[i], verts[j])
                verts.append(tuple(m / np.linalg.norm(m)))
                midpoint[key] = len(verts) - 1
            return midpoint[key]

        new_faces = []
        for a, b, c in faces:
            ab, bc, ca = middle(a, b), middle(b, c), middle(c, a)
            new_faces += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new_faces
    vertices = np.array(verts, dtype=np.float64)
    triangles = _orient_outward(vertices, np.array(faces, dtype=np.int64))
    return vertices, triangles


@cache
def unit_cylinder(segments: int = 32) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A vertical cylinder of radius 1 from ``z = 0`` to ``z = 1`` with a top cap and no
    bottom (it stands on the table): ``(vertices, triangles, normals)``, outward. The
    side and the cap have their own vertices so the rim stays sharp. Cached, as
    :func:`unit_sphere`."""
    angle = 2.0 * np.pi * np.arange(segments) / segments
    ring = np.stack([np.cos(angle), np.sin(angle), np.zeros(segments)], axis=1)
    top = ring + [0.0, 0.0, 1.0]
    vertices = np.concatenate([ring, top, top, [[0.0, 0.0, 1.0]]])
    normals = np.concatenate([ring, ring, np.tile([0.0, 0.0, 1.0], (segments + 1, 1))])
    k = np.arange(segments)
    n = (k + 1) % segments
    bottom_i, top_i, cap_i, centre_i = k, segments + k, 2 * segments + k, 3 * segments
    side = np.concatenate([np.stack([bottom_i, n, segments + n], axis=1),
                           np.stack([bottom_i, segments + n, top_i], axis=1)])
    cap = np.stack([np.full(segments, centre_i), cap_i, 2 * segments + n], axis=1)
    triangles = _orient_outward(vertices, np.concatenate([side, cap]).astype(np.int64))
    return vertices, triangles, normals


# --------------------------------------------------------------------------- kernels


@njit(cache=True)
def _project(points, eye, right, up, forward, focal, cx, cy, out):
    """World points to ``out[:, 0:2]`` pixel coordinates and ``out[:, 2]`` depth.
    A non-finite point gets depth -1, so every triangle using it is skipped."""
    for i in range(points.shape[0]):
        dx = points[i, 0] - eye[0]
        dy = points[i, 1] - eye[1]
        dz = points[i, 2] - eye[2]
        z = dx * forward[0] + dy * forward[1] + dz * forward[2]
        if not np.isfinite(z) or z < NEAR:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
            out[i, 2] = -1.0
            continue
        x = dx * right[0] + dy * right[1] + dz * right[2]
        y = dx * up[0] + dy * up[1] + dz * up[2]
        out[i, 0] = cx + focal * x / z
        out[i, 1] = cy - focal * y / z
        out[i, 2] = z


@njit(cache=True)
def _vertex_normals(positions, triangles, out):
    """Area-weighted unit vertex normals of a triangle surface."""
    out[:] = 0.0
    for t in range(triangles.shape[0]):
        a, b, c = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        ux = positions[b, 0] - positions[a, 0]
        uy = positions[b, 1] - positions[a, 1]
        uz = positions[b, 2] - positions[a, 2]
        vx = positions[c, 0] - positions[a, 0]
        vy = positions[c, 1] - positions[a, 1]
        vz = positions[c, 2] - positions[a, 2]
        nx = uy * vz - uz * vy
        ny = uz * vx - ux * vz
        nz = ux * vy - uy * vx
        for v in (a, b, c):
            out[v, 0] += nx
            out[v, 1] += ny
            out[v, 2] += nz
    for v in range(out.shape[0]):
        norm = np.sqrt(out[v, 0] ** 2 + out[v, 1] ** 2 + out[v, 2] ** 2)
        if norm > 0.0:
            out[v, 0] /= norm
            out[v, 1] /= norm
            out[v, 2] /= norm


@njit(cache=True)
def _smooth_normals(triangles, normals, passes, scratch):
    """Average each vertex normal with its neighbours' over the triangles, ``passes``
    times: a voxel surface's staircase of six face directions reads as the smooth
    body it stands for (the geometry, and so the silhouette, is untouched)."""
    for _ in range(passes):
        scratch[:] = 0.0
        for t in range(triangles.shape[0]):
            for v in (triangles[t, 0], triangles[t, 1], triangles[t, 2]):
                for w in (triangles[t, 0], triangles[t, 1], triangles[t, 2]):
                    for k in range(3):
                        scratch[v, k] += normals[w, k]
        for v in range(normals.shape[0]):
            norm = np.sqrt(scratch[v, 0] ** 2 + scratch[v, 1] ** 2 + scratch[v, 2] ** 2)
            if norm > 0.0:
                for k in range(3):
                    normals[v, k] = scratch[v, k] / norm


@njit(cache=True)
def _lit_colours(normals, base, light, ambient, out):
    """Lambert + ambient per vertex: ``base x (ambient + (1 - ambient) max(0, n . l))``."""
    for v in range(normals.shape[0]):
        lambert = normals[v, 0] * light[0] + normals[v, 1] * light[1] + normals[v, 2] * light[2]
        shade = ambient + (1.0 - ambient) * max(lambert, 0.0)
        for k in range(3):
            out[v, k] = base[v, k] * shade


@njit(cache=True)
def _rasterise(screen, triangles, colours, cull, zbuf, image, write_colour):
    """Z-buffered triangles with perspective-correct depth and colour.

    ``screen (V, 3)`` from ``_project``; ``colours (V, 3)`` float 0..255; a pixel is
    written where the triangle covers its centre and is nearer than ``zbuf``. With
    ``cull``, triangles seen from behind (clockwise on screen) are skipped.
    """
    height, width = zbuf.shape
    for t in range(triangles.shape[0]):
        a, b, c = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        za, zb, zc = screen[a, 2], screen[b, 2], screen[c, 2]
        if za < NEAR or zb < NEAR or zc < NEAR:
            continue
        ax, ay = screen[a, 0], screen[a, 1]
        bx, by = screen[b, 0], screen[b, 1]
        cx, cy = screen[c, 0], screen[c, 1]
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        # Rows go down, so a triangle counter-clockwise seen by the eye has area < 0.
        if area == 0.0 or (cull and area > 0.0):
            continue
        x0 = max(int(np.ceil(min(ax, bx, cx) - 0.5)), 0)
        x1 = min(int(np.floor(max(ax, bx, cx) - 0.5)), width - 1)
        y0 = max(int(np.ceil(min(ay, by, cy) - 0.5)), 0)
        y1 = min(int(np.floor(max(ay, by, cy) - 0.5)), height - 1)
        if x0 > x1 or y0 > y1:
            continue
        inv_area = 1.0 / area
        iza, izb, izc = 1.0 / za, 1.0 / zb, 1.0 / zc
        for py in range(y0, y1 + 1):
            sy = py + 0.5
            for px in range(x0, x1 + 1):
                sx = px + 0.5
                wa = ((cx - bx) * (sy - by) - (cy - by) * (sx - bx)) * inv_area
                wb = ((ax - cx) * (sy - cy) - (ay - cy) * (sx - cx)) * inv_area
                wc = 1.0 - wa - wb
                if wa < 0.0 or wb < 0.0 or wc < 0.0:
                    continue
                inv_z = wa * iza + wb * izb + wc * izc
                depth = 1.0 / inv_z
                if depth >= zbuf[py, px]:
                    continue
                zbuf[py, px] = depth
                if write_colour:
                    ka, kb, kc = wa * iza * depth, wb * izb * depth, wc * izc * depth
                    for k in range(3):
                        value = ka * colours[a, k] + kb * colours[b, k] + kc * colours[c, k]
                        image[py, px, k] = min(max(int(value + 0.5), 0), 255)


@njit(cache=True)
def _cover(screen, triangles, mask):
    """Mark the pixels whose centre some triangle covers (either side facing)."""
    height, width = mask.shape
    for t in range(triangles.shape[0]):
        a, b, c = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        if screen[a, 2] < NEAR or screen[b, 2] < NEAR or screen[c, 2] < NEAR:
            continue
        ax, ay = screen[a, 0], screen[a, 1]
        bx, by = screen[b, 0], screen[b, 1]
        cx, cy = screen[c, 0], screen[c, 1]
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        if area == 0.0:
            continue
        x0 = max(int(np.ceil(min(ax, bx, cx) - 0.5)), 0)
        x1 = min(int(np.floor(max(ax, bx, cx) - 0.5)), width - 1)
        y0 = max(int(np.ceil(min(ay, by, cy) - 0.5)), 0)
        y1 = min(int(np.floor(max(ay, by, cy) - 0.5)), height - 1)
        inv_area = 1.0 / area
        for py in range(y0, y1 + 1):
            sy = py + 0.5
            for px in range(x0, x1 + 1):
                sx = px + 0.5
                wa = ((cx - bx) * (sy - by) - (cy - by) * (sx - bx)) * inv_area
                wb = ((ax - cx) * (sy - cy) - (ay - cy) * (sx - cx)) * inv_area
                if wa >= 0.0 and wb >= 0.0 and wa + wb <= 1.0:
                    mask[py, px] = 1.0


@njit(cache=True)
def _shade_table(mask, table, image, blur, strength):
    """Darken table pixels by the box-blurred shadow mask (a soft edge), inside the
    mask's bounding box only."""
    height, width = mask.shape
    y0, y1, x0, x1 = height, -1, width, -1
    for py in range(height):
        for px in range(width):
            if mask[py, px] > 0.0:
                y0, y1, x0, x1 = min(y0, py), max(y1, py), min(x0, px), max(x1, px)
    if y1 < 0:
        return
    y0, y1 = max(y0 - blur, 0), min(y1 + blur, height - 1)
    x0, x1 = max(x0 - blur, 0), min(x1 + blur, width - 1)
    rows = np.zeros((y1 - y0 + 1, x1 - x0 + 1))
    for py in range(y0, y1 + 1):
        for px in range(x0, x1 + 1):
            s = 0.0
            for q in range(max(px - blur, 0), min(px + blur, width - 1) + 1):
                s += mask[py, q]
            rows[py - y0, px - x0] = s
    norm = 1.0 / (2 * blur + 1) ** 2
    for py in range(y0, y1 + 1):
        for px in range(x0, x1 + 1):
            if not table[py, px]:
                continue
            s = 0.0
            for q in range(max(py - blur, y0), min(py + blur, y1) + 1):
                s += rows[q - y0, px - x0]
            keep = 1.0 - strength * s * norm
            if keep < 1.0:
                for k in range(3):
                    image[py, px, k] = int(image[py, px, k] * keep + 0.5)


@njit(cache=True)
def _draw_goal(table_xy, table, image, gx, gy, radius, ring, colour, fill_alpha):
    """A goal disc on the table: a solid ring of width ``ring`` and a translucent fill."""
    height, width = table.shape
    outer2 = radius * radius
    inner = max(radius - ring, 0.0)
    inner2 = inner * inner
    for py in range(height):
        for px in range(width):
            if not table[py, px]:
                continue
            dx = table_xy[py, px, 0] - gx
            dy = table_xy[py, px, 1] - gy
            d2 = dx * dx + dy * dy
            if d2 > outer2:
                continue
            if d2 >= inner2:
                for k in range(3):
                    image[py, px, k] = colour[k]
            else:
                for k in range(3):
                    mixed = (1.0 - fill_alpha) * image[py, px, k] + fill_alpha * colour[k]
                    image[py, px, k] = int(mixed + 0.5)


@njit(cache=True)
def _blend_target(target_z, target_rgb, zbuf, image, alpha, outline, margin):
    """Overlay the target's nearest surface where it is in front of the scene by more
    than ``margin`` (so a target that coincides with the body does not flicker through
    it), and its outline (the edge of its coverage) everywhere, so it shows through."""
    height, width = zbuf.shape
    for py in range(height):
        for px in range(width):
            tz = target_z[py, px]
            if not np.isfinite(tz):
                continue
            edge = False
            for qy, qx in ((py - 1, px), (py + 1, px), (py, px - 1), (py, px + 1)):
                if qy < 0 or qy >= height or qx < 0 or qx >= width or not np.isfinite(target_z[qy, qx]):
                    edge = True
            if edge:
                for k in range(3):
                    image[py, px, k] = outline[k]
            elif tz < zbuf[py, px] - margin:
                for k in range(3):
                    mixed = (1.0 - alpha) * image[py, px, k] + alpha * target_rgb[py, px, k]
                    image[py, px, k] = int(mixed + 0.5)


# --------------------------------------------------------------------------- renderer


def _positive_int(value, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _positive_float(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) or not (
        np.isfinite(value) and value > 0
    ):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


class FrameRenderer3D:
    """Draws a 3D scene on the table into ``(H, W, 3) uint8`` frames and depth images.

    Args:
        width, height: frame size in pixels (>= 16).
        camera: ``None``, a preset name, a :class:`Camera` or a dict (module docstring).
        arena_half: the table square is ``[-arena_half, arena_half]^2``.
        light_direction: the direction *towards* the light (normalised here); it also
            casts the shadows, so its z must be > 0.
        ambient: the share of light every surface gets, in [0, 1].
        cylinder_height: height of the cylinder manipulator unless a draw call gives one
            (default ``0.3 * arena_half``).
        smoothing: passes of neighbour averaging of the body's vertex normals (0: the
            plain area-weighted normals), so a voxel surface shades like a smooth body.

    Constant work is done once: the table (colour, depth and the world point seen by
    each pixel) is intersected per pixel at construction, the sphere and cylinder are
    tessellated once, a target voxel grid is turned into a surface when it changes,
    and the caption is rasterised by Pillow when its text changes.
    """

    def __init__(
        self,
        width: int = 256,
        height: int = 256,
        camera=None,
        arena_half: float = 1.0,
        light_direction=(-0.35, -0.5, 1.0),
        ambient: float = 0.35,
        cylinder_height: float | None = None,
        smoothing: int = 3,
    ):
        self.width = _positive_int(width, "render width", 16)
        self.height = _positive_int(height, "render height", 16)
        self.arena_half = _positive_float(arena_half, "arena_half")
        self.camera = camera_from(camera, self.arena_half, self.width / self.height)
        light = np.asarray(light_direction, dtype=np.float64)
        if light.shape != (3,) or not np.all(np.isfinite(light)) or light[2] <= 0:
            raise ValueError(f"light_direction must be 3 finite numbers with z > 0, got {light_direction!r}")
        self.light = light / np.linalg.norm(light)
        if isinstance(ambient, bool) or not isinstance(ambient, (int, float, np.number)) or not (
                0.0 <= ambient <= 1.0):
            raise ValueError(f"ambient must be a number in [0, 1], got {ambient!r}")
        self.ambient = float(ambient)
        self.smoothing = _positive_int(smoothing, "smoothing", 0)
        self.cylinder_height = (0.3 * self.arena_half if cylinder_height is None
                                else _positive_float(cylinder_height, "cylinder_height"))

        right, up, forward = self.camera.axes()
        self._eye = np.asarray(self.camera.eye, dtype=np.float64)
        self._axes = (right, up, forward)
        self._focal = (self.height / 2.0) / math.tan(math.radians(self.camera.fov_deg) / 2.0)
        self._centre = (self.width / 2.0, self.height / 2.0)
        self._build_table()
        self._triangles_seen = None  # the last body triangles checked, by identity ...
        self._triangles_seen_for = -1  # ... for this many vertices
        self._target_cache = None
        self._text_cache = None

    # ----------------------------------------------------------------- geometry

    def rays(self) -> np.ndarray:
        """Per-pixel view rays ``(H, W, 3)``, scaled so that ``ray . forward = 1``
        (a point at depth d along the ray is ``eye + d * ray``)."""
        right, up, forward = self._axes
        cols = (np.arange(self.width) + 0.5 - self._centre[0]) / self._focal
        rows = (np.arange(self.height) + 0.5 - self._centre[1]) / self._focal
        return (forward[None, None, :] + cols[None, :, None] * right[None, None, :]
                - rows[:, None, None] * up[None, None, :])

    def to_pixels(self, points) -> tuple[np.ndarray, np.ndarray]:
        """World points ``(N, 3)`` to pixel coordinates ``(N, 2)`` as (column, row), and
        their depth ``(N,)`` (-1 for points behind the eye or nearer than ``NEAR``)."""
        points = np.array(np.atleast_2d(points), dtype=np.float64, order="C")
        out = np.empty((len(points), 3))
        _project(points, self._eye, *self._axes, self._focal, *self._centre, out)
        return out[:, :2], out[:, 2]

    def table_point(self, column: float, row: float):
        """The table point ``(x, y)`` seen at pixel coordinates ``(column, row)`` (e.g. a
        mouse position), or ``None`` if that ray misses the plane ``z = 0``."""
        right, up, forward = self._axes
        ray = (forward + (column - self._centre[0]) / self._focal * right
               - (row - self._centre[1]) / self._focal * up)
        if ray[2] == 0 or -self._eye[2] / ray[2] <= 0:
            return None
        hit = self._eye - self._eye[2] / ray[2] * ray
        return float(hit[0]), float(hit[1])

    def _build_table(self):
        rays = self.rays()
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = -self._eye[2] / rays[..., 2]
        hit = self._eye + np.where(np.isfinite(depth), depth, 0.0)[..., None] * rays
        half = self.arena_half
        table = (np.isfinite(depth) & (depth > NEAR) & (np.abs(hit[..., 0]) <= half)
                 & (np.abs(hit[..., 1]) <= half))
        squares = np.floor((hit[..., :2] + half) / (half / 4.0)).astype(np.int64).sum(axis=-1) % 2
        shade = self.ambient + (1.0 - self.ambient) * max(self.light[2], 0.0)
        light_rgb = np.array(ARENA, dtype=np.float64) * shade
        dark_rgb = np.array(TABLE_DARK, dtype=np.float64) * shade
        colour = np.where(squares[..., None] == 1, dark_rgb, light_rgb)
        image = np.empty((self.height, self.width, 3), dtype=np.uint8)
        image[:] = BACKGROUND
        image[table] = np.round(colour[table]).astype(np.uint8)
        self._table = table
        self._table_depth = np.where(table, depth, np.inf)
        self._table_xy = np.ascontiguousarray(np.where(table[..., None], hit[..., :2], np.nan))
        self._table_image = image

    # ----------------------------------------------------------------- inputs

    def _body(self, positions, triangles):
        # A fresh array (a few microseconds): numba compiles a read-only array (a mesh's
        # rest positions) as another type, so kernels see one kind only.
        positions = np.array(positions, dtype=np.float64, order="C")
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise ValueError(f"positions must have shape (V, 3), got {positions.shape}")
        if triangles is not self._triangles_seen or len(positions) != self._triangles_seen_for:
            tris = np.asarray(triangles)
            if tris.ndim != 2 or tris.shape[1] != 3 or not np.issubdtype(tris.dtype, np.integer):
                raise ValueError(
                    f"triangles must be an integer array of shape (T, 3), got {tris.dtype} {tris.shape}")
            if tris.size and (tris.min() < 0 or tris.max() >= len(positions)):
                raise ValueError(
                    f"triangles index vertices 0..{len(positions) - 1}, got {tris.min()}..{tris.max()}")
            self._triangles = np.array(tris, dtype=np.int64, order="C")
            self._triangles_seen, self._triangles_seen_for = triangles, len(positions)
        return positions, self._triangles

    def _manipulator(self, manipulator):
        """``(vertices, triangles, normals)`` of the manipulator in the world, or None."""
        if manipulator is None:
            return None
        if not isinstance(manipulator, (tuple, list)) or len(manipulator) not in (3, 4):
            raise ValueError(
                "manipulator must be None or (kind, centre (3,), radius[, height]) with kind "
                f"'cylinder' or 'sphere', got {manipulator!r}")
        kind, centre, radius = manipulator[:3]
        centre = np.asarray(centre, dtype=np.float64)
        if centre.shape not in ((2,), (3,)) or not np.all(np.isfinite(centre)):
            raise ValueError(f"manipulator centre must be 2 or 3 finite numbers, got {centre!r}")
        radius = _positive_float(radius, "manipulator radius")
        if kind == "sphere":
            if centre.shape != (3,):
                raise ValueError(f"a sphere's centre needs 3 numbers, got {centre!r}")
            unit, tris = unit_sphere()
            return centre + radius * unit, tris, unit
        if kind == "cylinder":
            height = self.cylinder_height if len(manipulator) == 3 else _positive_float(
                manipulator[3], "cylinder height")
            unit, tris, normals = unit_cylinder()
            # It stands on the table: the centre's z (if any) is ignored.
            return unit * [radius, radius, height] + [centre[0], centre[1], 0.0], tris, normals
        raise ValueError(f"manipulator kind must be 'cylinder' or 'sphere', got {kind!r}")

    def _target(self, target):
        """``(positions, triangles, colours, margin)`` of the target surface, or None; a
        voxel grid is turned into its boundary surface once per distinct grid. Where
        the target is nearer than the scene by less than ``margin`` it is not tinted
        (half a voxel for a grid: the body's own voxels coincide with it at rest)."""
        if target is None:
            return None
        if not isinstance(target, dict):
            raise ValueError("target must be None, {'grid', 'origin', 'voxel_size'} or "
                             f"{{'positions', 'triangles'}}, got {type(target).__name__}")
        cache = self._target_cache
        if set(target) == {"grid", "origin", "voxel_size"}:
            grid = np.asarray(target["grid"])
            key = (tuple(np.asarray(target["origin"], dtype=np.float64).ravel()), float(target["voxel_size"]))
            if cache is not None and cache[0] == "grid" and cache[1] == key and cache[2].shape == grid.shape \
                    and np.array_equal(cache[2], grid):
                return cache[3]
            positions, triangles = voxel_surface(grid, target["origin"], target["voxel_size"])
            result = self._lit_target(positions, triangles) + (0.5 * key[1],)
            self._target_cache = ("grid", key, grid.copy(), result)
            return result
        if set(target) == {"positions", "triangles"}:
            positions = np.asarray(target["positions"])
            if cache is not None and cache[0] == "mesh" and cache[1] is target["triangles"] \
                    and cache[2].shape == positions.shape and np.array_equal(cache[2], positions):
                return cache[3]
            checked_positions, triangles = self._check_mesh(positions, target["triangles"], "target")
            result = self._lit_target(checked_positions, triangles) + (1e-3 * self.arena_half,)
            self._target_cache = ("mesh", target["triangles"], positions.copy(), result)
            return result
        raise ValueError("target dict must have the keys {'grid', 'origin', 'voxel_size'} or "
                         f"{{'positions', 'triangles'}}, got {sorted(target)}")

    @staticmethod
    def _check_mesh(positions, triangles, name):
        positions = np.array(positions, dtype=np.float64, order="C")
        tris = np.asarray(triangles)
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise ValueError(f"{name} positions must have shape (V, 3), got {positions.shape}")
        if tris.ndim != 2 or tris.shape[1] != 3 or not np.issubdtype(tris.dtype, np.integer) or (
                tris.size and (tris.min() < 0 or tris.max() >= len(positions))):
            raise ValueError(f"{name} triangles must be integers (T, 3) indexing the positions")
        return positions, np.array(tris, dtype=np.int64, order="C")

    def _lit_target(self, positions, triangles):
        # One flat colour: a voxel target's staircase in and out of the smooth body
        # would read as stripes if it were lit; its outline carries the shape.
        colours = np.tile(np.array(GOAL, dtype=np.float64), (len(positions), 1))
        return positions, triangles, colours

    def _caption(self, text):
        """Pixel rows, columns and coverage of ``text`` in the top-left corner."""
        if self._text_cache is None or self._text_cache[0] != text:
            mask = Image.new("L", (self.width, self.height), 0)
            ImageDraw.Draw(mask).text((6, 4), text, fill=255)
            coverage = np.asarray(mask, dtype=np.float64) / 255.0
            rows, cols = np.nonzero(coverage)
            self._text_cache = (text, rows, cols, coverage[rows, cols, None])
        return self._text_cache[1:]

    # ----------------------------------------------------------------- drawing

    def _scene_depth(self, positions, triangles, manipulator):
        """The depth buffer (float64, inf where nothing) of table, body, manipulator."""
        zbuf = self._table_depth.copy()
        no_image = np.empty((1, 1, 3), dtype=np.uint8)
        no_colours = np.empty((1, 3))
        surfaces = [(positions, triangles)] + ([manipulator[:2]] if manipulator is not None else [])
        for points, tris in surfaces:
            screen = np.empty((len(points), 3))
            _project(points, self._eye, *self._axes, self._focal, *self._centre, screen)
            _rasterise(screen, tris, no_colours, True, zbuf, no_image, False)
        return zbuf

    def depth(self, positions, triangles, manipulator=None) -> np.ndarray:
        """The depth image ``(H, W) float32`` of the table, the body and the manipulator
        (same arguments as :meth:`draw`); :data:`BACKGROUND_DEPTH` where nothing is seen."""
        positions, triangles = self._body(positions, triangles)
        zbuf = self._scene_depth(positions, triangles, self._manipulator(manipulator))
        return zbuf.astype(np.float32)

    def draw(
        self,
        positions,
        triangles,
        vertex_strain=None,
        manipulator=None,
        goal_point=None,
        goal_radius: float = 0.0,
        target=None,
        text: str | None = None,
    ) -> np.ndarray:
        """The frame ``(H, W, 3) uint8``.

        Args:
            positions, triangles: the body's surface, ``(V, 3)`` and ``(T, 3)``.
            vertex_strain: ``(V,)`` per-vertex strain, clipped to [0, 1]; None = 0.
            manipulator: None, ``("cylinder", centre, radius[, height])`` (standing on
                the table at ``centre``'s x, y) or ``("sphere", centre (3,), radius)``.
            goal_point: None or the goal's ``(x, y[, z])``; drawn as a disc on the table.
            goal_radius: the disc's radius (at least 4% of ``arena_half``, to be seen).
            target: None, ``{"grid": bool (nx, ny, nz), "origin": (3,), "voxel_size": s}``
                (occupancy conventions) or ``{"positions": (V, 3), "triangles": (T, 3)}``,
                drawn translucent in front of the scene with its outline on top.
            text: a caption in the top-left corner, e.g. element and sub-step counts.
        """
        positions, triangles = self._body(positions, triangles)
        n = len(positions)
        if vertex_strain is None:
            strain = np.zeros(n)
        else:
            strain = np.asarray(vertex_strain, dtype=np.float64)
            if strain.shape != (n,):
                raise ValueError(f"vertex_strain must have shape ({n},), got {strain.shape}")
            strain = np.clip(np.nan_to_num(strain), 0.0, 1.0)
        manip = self._manipulator(manipulator)
        target_mesh = self._target(target)
        project_args = (self._eye, *self._axes, self._focal, *self._centre)

        image = self._table_image.copy()
        zbuf = self._table_depth.copy()
        if goal_point is not None:
            goal = np.asarray(goal_point, dtype=np.float64).ravel()
            if goal.shape not in ((2,), (3,)) or not np.all(np.isfinite(goal)):
                raise ValueError(f"goal_point must be None or 2 or 3 finite numbers, got {goal_point!r}")
            if isinstance(goal_radius, bool) or not isinstance(goal_radius, (int, float, np.number)) or not (
                    np.isfinite(goal_radius) and goal_radius >= 0):
                raise ValueError(f"goal_radius must be a finite number >= 0, got {goal_radius!r}")
            radius = max(float(goal_radius), 0.04 * self.arena_half)
            _draw_goal(self._table_xy, self._table, image, goal[0], goal[1], radius, 0.25 * radius,
                       np.array(GOAL, dtype=np.int64), 0.3)

        # Shadows: every caster flattened onto the table along the light, then covered.
        mask = np.zeros((self.height, self.width))
        casters = [(positions, triangles)] + ([manip[:2]] if manip else [])
        for points, tris in casters:
            flat = points - (points[:, 2:3] / self.light[2]) * self.light
            flat[:, 2] = 0.0
            screen = np.empty((len(flat), 3))
            _project(flat, *project_args, screen)
            _cover(screen, tris, mask)
        _shade_table(mask, self._table, image, SHADOW_BLUR, SHADOW_STRENGTH)

        normals = np.empty_like(positions)
        _vertex_normals(positions, triangles, normals)
        if self.smoothing:
            _smooth_normals(triangles, normals, self.smoothing, np.empty_like(normals))
        base = RELAXED[None, :] + strain[:, None] * (STRAINED - RELAXED)[None, :]
        colours = np.empty_like(positions)
        _lit_colours(normals, base, self.light, self.ambient, colours)
        screen = np.empty((n, 3))
        _project(positions, *project_args, screen)
        _rasterise(screen, triangles, colours, True, zbuf, image, True)

        if manip is not None:
            points, tris, manip_normals = manip
            colours = np.empty_like(points)
            _lit_colours(manip_normals, np.tile(np.array(MANIPULATOR, dtype=np.float64), (len(points), 1)),
                         self.light, self.ambient, colours)
            screen = np.empty((len(points), 3))
            _project(np.ascontiguousarray(points), *project_args, screen)
            _rasterise(screen, tris, colours, True, zbuf, image, True)

        if target_mesh is not None:
            points, tris, colours, margin = target_mesh
            target_z = np.full((self.height, self.width), np.inf)
            target_rgb = np.zeros((self.height, self.width, 3), dtype=np.uint8)
            screen = np.empty((len(points), 3))
            _project(points, *project_args, screen)
            _rasterise(screen, tris, colours, False, target_z, target_rgb, True)
            _blend_target(target_z, target_rgb, zbuf, image, TARGET_ALPHA,
                          np.array([int(0.6 * c) for c in GOAL], dtype=np.int64), margin)

        if text:
            rows, cols, coverage = self._caption(text)
            image[rows, cols] = np.round((1.0 - coverage) * image[rows, cols] + coverage * np.array(TEXT))
        return image
