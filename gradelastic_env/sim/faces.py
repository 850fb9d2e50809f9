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

# (surface_triangles is contact's, named here for the layers above the kernels)
__all__ = ["ElementFaces", "element_faces", "conforming_faces", "surface_triangles"]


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


def conforming_faces(mesh: Mesh) -> ElementFaces:
    """:func:`element_faces` with every coarse interior face that finer elements meet
    replaced by those elements' triangles of it, reversed (so still outward from the
    coarse element): every vertex that lies on an interior face is then a corner of
    triangles of that face on both sides.

    What the manipulator's contact needs (:func:`~gradelastic_env.sim.contact.sphere_contact_faces`):
    a coarse face's two triangles leave its hanging vertices out, so a vertex in the
    middle of it would be held only by the fine side's triangles, which face away from
    a manipulator coming from the coarse side, and it could be pushed through. At rest
    the replacement covers the same square, so each element is still closed by its
    triangles; the surface triangles are the same, first."""
    faces = element_faces(mesh)
    ns = faces.n_surface
    tris = faces.triangles[ns:]
    owner = faces.element[ns:]
    lattice = np.rint(np.asarray(mesh.rest_positions) / mesh.voxel_size).astype(np.int64)
    # interior triangles come in pairs, one square each: (q0 q1 q2), (q0 q2 q3)
    t0, t1 = tris[0::2], tris[1::2]
    corners = lattice[np.stack([t0[:, 0], t0[:, 1], t0[:, 2], t1[:, 2]], axis=1)]
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    axis = np.argmin(hi - lo, axis=1)
    rows = np.arange(len(t0))
    sign = np.sign(np.cross(corners[:, 1] - corners[:, 0],
                            corners[:, 2] - corners[:, 0])[rows, axis])
    size = (hi - lo).max(axis=1)
    plane = lo[rows, axis]
    finer: dict[int, np.ndarray] = {}
    groups: dict[tuple[int, int], list[int]] = {}
    for k in range(len(t0)):
        groups.setdefault((int(axis[k]), int(plane[k])), []).append(k)
    for members in groups.values():
        idx = np.asarray(members)
        if len(np.unique(size[idx])) < 2:
            continue  # one size in this plane: nothing hangs
        for k in idx:
            other = idx[(sign[idx] == -sign[k]) & (size[idx] < size[k])]
            if not len(other):
                continue
            inside = np.all((lo[other] >= lo[k]) & (hi[other] <= hi[k]), axis=1)
            if inside.any():
                finer[int(k)] = other[inside]
    out_tris = [faces.triangles[:ns]]
    out_owner = [faces.element[:ns]]
    for k in range(len(t0)):
        if k in finer:
            fine = np.concatenate([t0[finer[k]], t1[finer[k]]])
            out_tris.append(fine[:, [0, 2, 1]])  # reversed: outward from the coarse side
            out_owner.append(np.full(len(fine), owner[2 * k]))
        else:
            out_tris.append(tris[2 * k:2 * k + 2])
            out_owner.append(owner[2 * k:2 * k + 2])
    triangles = np.ascontiguousarray(np.concatenate(out_tris), dtype=np.int64)
    element = np.concatenate(out_owner).astype(np.int64)
    order = np.argsort(element, kind="stable").astype(np.int64)
    counts = np.bincount(element, minlength=mesh.n_elements)
    tri_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return ElementFaces(triangles, element, ns, tri_offsets, order)
