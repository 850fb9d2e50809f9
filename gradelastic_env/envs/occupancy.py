"""Voxel occupancy of a closed triangle surface, and the IoU of two voxel grids.

Used by the 3D shaping task to compare a deformed body with its target shape, and by
the 3D renderer to draw a target voxel grid as a surface.

Conventions:

- A grid is a ``bool`` array of shape ``(nx, ny, nz)``; axis 0 is world x, axis 1 is
  y, axis 2 is z (the same layout as the voxel grids in ``gradelastic_env.sim``).
  ``origin (3,)`` is the grid's lowest corner and ``voxel_size`` the edge of a cell:
  cell ``(i, j, k)`` spans ``origin + [i, i+1] * voxel_size`` (and so on per axis), and
  its centre is ``origin + (i + 0.5, j + 0.5, k + 0.5) * voxel_size``.
- A surface is ``positions (V, 3) float`` with ``triangles (T, 3) int``, closed and
  oriented outward (counter-clockwise seen from outside), as
  ``gradelastic_env.sim.contact.surface_triangles`` gives for a mesh.

:func:`occupancy` marks the cells whose *centre* lies inside the surface. It casts one
ray along +z per ``(i, j)`` column and counts signed crossings (entering through a
face whose outward normal points down: +1, leaving through one that points up: -1);
a prefix sum along z gives each centre's winding number, and inside is ``> 0``. For a
closed surface without self-intersections that is the crossing parity; where a
deformed body overlaps itself it still counts the overlap once. A column that passes
exactly through an edge or a vertex is counted once: the in-triangle test uses a
top-left rule with the edge functions evaluated in one canonical vertex order, so two
triangles sharing an edge agree bit for bit on which of them owns it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["occupancy", "grid_iou", "voxel_surface"]


@njit(cache=True)
def _edge(ax, ay, bx, by, px, py):
    """Twice the signed area of (a, b, p): > 0 when p is left of a -> b."""
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


@njit(cache=True)
def _edge_canonical(ia, ib, xy, px, py):
    """``_edge`` of the directed edge ia -> ib, always evaluated from the lower vertex
    index so that both triangles sharing the edge get the same number (negated)."""
    if ia < ib:
        return _edge(xy[ia, 0], xy[ia, 1], xy[ib, 0], xy[ib, 1], px, py)
    return -_edge(xy[ib, 0], xy[ib, 1], xy[ia, 0], xy[ia, 1], px, py)


@njit(cache=True)
def _owns(ia, ib, xy):
    """Top-left rule for a point exactly on edge ia -> ib of a counter-clockwise
    triangle: antisymmetric in the edge's direction, so exactly one of the two
    triangles sharing an edge (which traverse it in opposite directions) owns it."""
    dy = xy[ib, 1] - xy[ia, 1]
    if dy != 0.0:
        return dy < 0.0
    return xy[ib, 0] > xy[ia, 0]


@njit(cache=True)
def _winding_crossings(positions, triangles, origin, voxel_size, nx, ny, nz, crossings):
    """Add each triangle's signed crossing to ``crossings[i, j, k]`` at the first cell
    ``k`` whose centre lies above it (clamped to 0; crossings above the grid dropped)."""
    xy = positions[:, :2]
    ox, oy, oz = origin[0], origin[1], origin[2]
    for t in range(triangles.shape[0]):
        a, b, c = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        if not (np.isfinite(positions[a, 0] + positions[a, 1] + positions[a, 2])
                and np.isfinite(positions[b, 0] + positions[b, 1] + positions[b, 2])
                and np.isfinite(positions[c, 0] + positions[c, 1] + positions[c, 2])):
            continue  # a diverged vertex: its triangles are dropped, not cast as garbage
        area = _edge(xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1])
        if area == 0.0:
            continue  # vertical in z: a ray along z does not cross it
        # Outward normal up (area > 0 seen from above) means the ray leaves the body.
        sign = -1 if area > 0.0 else 1
        if area < 0.0:
            b, c = c, b  # counter-clockwise from here on; the edges keep their identity
            area = -area
        xmin = min(xy[a, 0], xy[b, 0], xy[c, 0])
        xmax = max(xy[a, 0], xy[b, 0], xy[c, 0])
        ymin = min(xy[a, 1], xy[b, 1], xy[c, 1])
        ymax = max(xy[a, 1], xy[b, 1], xy[c, 1])
        i0 = max(int(np.ceil((xmin - ox) / voxel_size - 0.5)), 0)
        i1 = min(int(np.floor((xmax - ox) / voxel_size - 0.5)), nx - 1)
        j0 = max(int(np.ceil((ymin - oy) / voxel_size - 0.5)), 0)
        j1 = min(int(np.floor((ymax - oy) / voxel_size - 0.5)), ny - 1)
        for i in range(i0, i1 + 1):
            px = ox + (i + 0.5) * voxel_size
            for j in range(j0, j1 + 1):
                py = oy + (j + 0.5) * voxel_size
                wa = _edge_canonical(b, c, xy, px, py)
                if wa < 0.0 or (wa == 0.0 and not _owns(b, c, xy)):
                    continue
                wb = _edge_canonical(c, a, xy, px, py)
                if wb < 0.0 or (wb == 0.0 and not _owns(c, a, xy)):
                    continue
                wc = _edge_canonical(a, b, xy, px, py)
                if wc < 0.0 or (wc == 0.0 and not _owns(a, b, xy)):
                    continue
                z = (wa * positions[a, 2] + wb * positions[b, 2] + wc * positions[c, 2]) / area
                k = int(np.floor((z - oz) / voxel_size - 0.5)) + 1
                if k < 0:
                    k = 0
                if k < nz:
                    crossings[i, j, k] += sign


@njit(cache=True)
def _inside_from_crossings(crossings, out):
    nx, ny, nz = crossings.shape
    for i in range(nx):
        for j in range(ny):
            winding = 0
            for k in range(nz):
                winding += crossings[i, j, k]
                out[i, j, k] = winding > 0


def _check_surface(positions, triangles):
    # Fresh arrays: numba compiles a read-only array (a mesh's rest positions) as
    # another type; a copy of a body's surface costs microseconds.
    positions = np.array(positions, dtype=np.float64, order="C")
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions must have shape (V, 3), got {positions.shape}")
    tris = np.asarray(triangles)
    if tris.ndim != 2 or tris.shape[1] != 3 or not np.issubdtype(tris.dtype, np.integer):
        raise ValueError(f"triangles must be an integer array of shape (T, 3), got {tris.dtype} {tris.shape}")
    if tris.size and (tris.min() < 0 or tris.max() >= len(positions)):
        raise ValueError(f"triangles index vertices 0..{len(positions) - 1}, got {tris.min()}..{tris.max()}")
    return positions, np.array(tris, dtype=np.int64, order="C")


def _check_grid_frame(origin, voxel_size, shape):
    origin = np.asarray(origin, dtype=np.float64)
    if origin.shape != (3,) or not np.all(np.isfinite(origin)):
        raise ValueError(f"origin must be 3 finite numbers, got {origin!r}")
    if not np.isfinite(voxel_size) or voxel_size <= 0:
        raise ValueError(f"voxel_size must be a finite number > 0, got {voxel_size!r}")
    shape = tuple(shape)
    if len(shape) != 3 or not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1
                                  for n in shape):
        raise ValueError(f"shape must be 3 integers >= 1 (nx, ny, nz), got {shape!r}")
    return origin, float(voxel_size), tuple(int(n) for n in shape)


def occupancy(positions, triangles, origin, voxel_size: float, shape) -> np.ndarray:
    """Which cell centres of the grid ``(origin, voxel_size, shape)`` lie inside the
    closed outward surface ``(positions (V, 3), triangles (T, 3))``: ``bool (nx, ny, nz)``.

    Cost: one pass over the triangles (each visits the columns under it) plus one over
    the grid. A sampled centre decides a cell, so a cell the surface cuts counts as full
    or empty by its centre; the volume error is of order surface area x voxel_size / 2
    at worst and averages out on curved surfaces.
    """
    positions, tris = _check_surface(positions, triangles)
    origin, voxel_size, (nx, ny, nz) = _check_grid_frame(origin, voxel_size, shape)
    crossings = np.zeros((nx, ny, nz), dtype=np.int32)
    _winding_crossings(positions, tris, origin, voxel_size, nx, ny, nz, crossings)
    out = np.empty((nx, ny, nz), dtype=np.bool_)
    _inside_from_crossings(crossings, out)
    return out


def grid_iou(a, b) -> float:
    """Intersection over union of two ``bool`` grids of the same shape, in [0, 1].

    Two empty grids are identical and get 1.0.
    """
    a = np.asarray(a)
    b = np.asarray(b)
    if a.shape != b.shape:
        raise ValueError(f"grid_iou needs grids of the same shape, got {a.shape} and {b.shape}")
    if a.dtype != np.bool_ or b.dtype != np.bool_:
        raise ValueError(f"grid_iou needs bool grids, got {a.dtype} and {b.dtype}")
    union = np.count_nonzero(a | b)
    if union == 0:
        return 1.0
    return np.count_nonzero(a & b) / union


# The four corners of the face of a cell on its +axis side, counter-clockwise seen
# from outside (from +axis); the -axis face is the same square at offset 0, reversed.
_FACE_CORNERS = {
    0: np.array([[1, 0, 0], [1, 1, 0], [1, 1, 1], [1, 0, 1]]),
    1: np.array([[0, 1, 0], [0, 1, 1], [1, 1, 1], [1, 1, 0]]),
    2: np.array([[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]),
}


def voxel_surface(grid, origin, voxel_size: float) -> tuple[np.ndarray, np.ndarray]:
    """The boundary of a ``bool (nx, ny, nz)`` grid as ``(positions (V, 3) float64,
    triangles (T, 3) int64)``: two triangles per face between a filled cell and an empty
    one (or the outside), outward and counter-clockwise seen from outside; corners are
    shared, so the surface is closed and ``occupancy`` of it on the same grid frame gives
    the grid back. NumPy; call it once per target, not per frame."""
    grid = np.asarray(grid)
    if grid.ndim != 3 or grid.dtype != np.bool_:
        raise ValueError(f"grid must be a 3D bool array, got {grid.dtype} with shape {grid.shape}")
    origin, voxel_size, _ = _check_grid_frame(origin, voxel_size, grid.shape)
    padded = np.pad(grid, 1)
    quads = []
    for axis in range(3):
        # Cells (in padded indices) whose +axis neighbour differs: a face at their +axis side.
        lo = np.take(padded, np.arange(padded.shape[axis] - 1), axis=axis)
        hi = np.take(padded, np.arange(1, padded.shape[axis]), axis=axis)
        corners = _FACE_CORNERS[axis]
        for filled, order in ((lo & ~hi, corners), (hi & ~lo, corners[::-1])):
            cells = np.argwhere(filled) - 1  # back to grid indices; the face is at cell + 1 on axis
            quads.append(cells[:, None, :] + order[None, :, :])
    lattice = np.concatenate(quads).reshape(-1, 3)
    if len(lattice) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    corners, index = np.unique(lattice, axis=0, return_inverse=True)
    quad_index = index.reshape(-1, 4)
    triangles = np.empty((2 * len(quad_index), 3), dtype=np.int64)
    triangles[0::2] = quad_index[:, [0, 1, 2]]
    triangles[1::2] = quad_index[:, [0, 2, 3]]
    return origin + corners * voxel_size, triangles
