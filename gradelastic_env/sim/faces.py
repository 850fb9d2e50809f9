"""Every boundary face of every element of a 3D mesh, as triangles (DESIGN.md §4, §5).

The 3D counterpart of :func:`gradelastic_env.sim.contact.element_sides`: a 3D
element is a union of level-``L`` cells (``2**L`` voxels a side, ``mesh.element_level``),
so its boundary is made of cell faces. Each such face (a square whose four corners are
vertices of the element) is split into two triangles along its first diagonal, as
:func:`~gradelastic_env.sim.contact.surface_triangles` splits the surface quads, and
oriented counter-clockwise seen from outside *its* element (outward normal
``(b - a) x (c - a)``).

The body's own surface lies on level-0 elements only (a coarser cell is made only of
units none of whose voxels faces the outside), so its triangles are exactly
``surface_triangles(mesh.surface_faces)``, in that order; they come first. Then come
the interior faces, once per element on each side of them: where a coarse element
meets finer ones, the coarse side has one large face and the fine side several small
ones (whose corners are the coarse face's hanging vertices). The hanging vertices of a
coarse face are not corners of its two triangles.

Built once per mesh, in Python (construction, not stepping).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .contact import surface_triangles
from .mesh import Mesh

__all__ = ["ElementFaces", "element_faces", "surface_triangles"]  # (the last from contact)


@dataclass(frozen=True)
class ElementFaces:
    """The triangles bounding each element of a 3D mesh.

    * ``triangles (F, 3) int64`` — vertex ids, counter-clockwise seen from outside the
      element in ``element`` (its outward normal is ``(b - a) x (c - a)``); the first
      ``n_surface`` are the body's surface (``surface_triangles(mesh.surface_faces)``);
    * ``element (F,) int64`` — the element each triangle bounds;
    * ``element_triangle_offsets (E+1,)``, ``element_triangles (F,) int64`` — CSR
      element -> its triangles (indices into ``triangles``), surface ones included.
    """

    triangles: np.ndarray
    element: np.ndarray
    n_surface: int
    element_triangle_offsets: np.ndarray
    element_triangles: np.ndarray


# The six face directions of a cell: (axis, +1/-1).
_DIRECTIONS = tuple((a, s) for a in range(3) for s in (1, -1))


def _quad(base: np.ndarray, size: int, axis: int, sign: int) -> np.ndarray:
    """Lattice corners ``(4, 3)`` of the face of the cell at ``base`` (its lowest corner,
    ``size`` voxels a side) across ``axis`` on the ``sign`` side, in right-hand order
    around the outward normal ``sign * e_axis``."""
    b, c = (axis + 1) % 3, (axis + 2) % 3
    p0 = base.copy()
    if sign > 0:
        p0[axis] += size
    eb = np.zeros(3, dtype=np.int64)
    ec = np.zeros(3, dtype=np.int64)
    eb[b] = size
    ec[c] = size
    quad = np.stack([p0, p0 + eb, p0 + eb + ec, p0 + ec])  # e_b x e_c = +e_axis
    return quad if sign > 0 else quad[[0, 3, 2, 1]]


def element_faces(mesh: Mesh) -> ElementFaces:
    """The :class:`ElementFaces` of a 3D ``mesh`` (``ValueError`` for a 2D one)."""
    if mesh.dim != 3:
        raise ValueError(f"element_faces needs a 3D mesh, got dim={mesh.dim}")
    labels = np.asarray(mesh.voxel_element)
    shape = np.array(labels.shape)
    lattice = np.rint(np.asarray(mesh.rest_positions) / mesh.voxel_size).astype(np.int64)
    surface = surface_triangles(mesh.surface_faces)
    # each surface triangle bounds the voxel just inside its quad
    quads = np.asarray(mesh.surface_faces, dtype=np.int64)
    corners = lattice[quads]  # (F, 4, 3)
    centre2 = corners[:, 0] + corners[:, 2]  # twice the quad's centre
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    inside = (centre2 - np.sign(normal)) // 2  # the voxel behind the face
    surface_element = labels[inside[:, 0], inside[:, 1], inside[:, 2]]
    if np.any(surface_element < 0):
        raise AssertionError("a surface face has no element behind it")
    tris = [surface]
    owner = [np.repeat(surface_element, 2)]
    offsets = np.asarray(mesh.element_offsets)
    verts = np.asarray(mesh.element_vertices)
    levels = np.asarray(mesh.element_level)
    voxels_of = _voxels_by_element(labels, mesh.n_elements)
    for e in range(mesh.n_elements):
        size = 1 << int(levels[e])
        ids = verts[offsets[e]:offsets[e + 1]]
        vertex_at = {tuple(p): int(i) for p, i in zip(lattice[ids].tolist(), ids)}
        cells = {tuple(v) for v in (voxels_of[e] // size).tolist()}
        found = []
        for cell in sorted(cells):
            base = np.array(cell, dtype=np.int64) * size
            for axis, sign in _DIRECTIONS:
                nb = list(cell)
                nb[axis] += sign
                if tuple(nb) in cells:
                    continue  # a face between two cells of the element
                # the voxel just across the face: empty means the body's surface
                probe = base.copy()
                probe[axis] = base[axis] + size if sign > 0 else base[axis] - 1
                if (np.any(probe < 0) or np.any(probe >= shape)
                        or labels[probe[0], probe[1], probe[2]] < 0):
                    continue
                q = [vertex_at[tuple(p)] for p in _quad(base, size, axis, sign).tolist()]
                found.append((q[0], q[1], q[2]))
                found.append((q[0], q[2], q[3]))
        if found:
            tris.append(np.array(found, dtype=np.int64))
            owner.append(np.full(len(found), e, dtype=np.int64))
    triangles = np.ascontiguousarray(np.concatenate(tris), dtype=np.int64)
    element = np.concatenate(owner).astype(np.int64)
    order = np.argsort(element, kind="stable").astype(np.int64)
    counts = np.bincount(element, minlength=mesh.n_elements)
    tri_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return ElementFaces(triangles, element, len(surface), tri_offsets, order)


def _voxels_by_element(labels: np.ndarray, n_elements: int) -> list[np.ndarray]:
    """The voxel indices ``(n, 3)`` of each element."""
    idx = np.argwhere(labels >= 0)
    lab = labels[labels >= 0]
    order = np.argsort(lab, kind="stable")
    idx, lab = idx[order], lab[order]
    bounds = np.searchsorted(lab, np.arange(n_elements + 1))
    return [idx[bounds[e]:bounds[e + 1]] for e in range(n_elements)]
