"""Gradational resolution mesh from a voxel grid (DESIGN.md §4, the paper's §3).

Construction, level by level (level ``L`` has cells of ``2**L`` voxels a side):

* group the level's cells into aligned 2x2 (2x2x2) *units*;
* a unit is a *surface unit* when one of its filled cells has an empty face
  neighbour (cells cleared at earlier levels count as empty); with ``grade = g``
  a full unit within ``g`` units (Chebyshev distance) of one is a surface unit too;
* every surface unit becomes one element per face-connected piece of its filled
  cells; the remaining full units become the next level's cells.

``max_level = M`` allows ``M`` levels of units: at level ``M - 1`` every unit
becomes an element, and ``M = 0`` keeps every voxel as its own element (the
full-resolution reference mesh).

Vertices sit on the voxel-corner lattice. A lattice point is a mesh vertex when it
is a corner of some element's cells and lies on that element's boundary; every
element then lists *all* mesh vertices on its boundary (own corners, merged-cell
mid-points and the hanging corners of finer neighbours), so the mesh is conforming
without transition elements. Where voxels meet only at an edge or a corner, the
lattice point gets one vertex per face-connected group of the voxels around it, so
the mesh's connectivity follows the voxels' face connectivity exactly and the
surface is manifold.

Array layout (all arrays read-only, ``E`` elements, ``V`` vertices, ``d`` dims):

* ``voxels`` — the input grid; ``voxel_element`` — the element of every voxel
  (``-1`` outside), same shape;
* ``rest_positions (V, d)`` — vertex positions at rest (``voxel_size`` units);
* ``element_offsets (E+1,)``, ``element_vertices (nnz,)`` — CSR element → vertex
  lists; in 2D each list runs counter-clockwise around the element;
* ``element_rest_offsets (nnz, d)`` — ``q_i = X_i - C_e`` with ``C_e`` the mean of
  the element's vertices (uniform weights, as in the force model);
* ``vertex_incidence_offsets (V+1,)``, ``vertex_incidence (nnz,)`` — CSR vertex →
  *entries* of ``element_vertices`` (so per-entry forces gather without races);
  ``entry_element (nnz,)`` maps an entry back to its element;
* ``element_level``, ``element_volume``, ``element_stiffness``, ``element_body``
  ``(E,)``; ``vertex_mass``, ``vertex_body`` ``(V,)``;
* 2D surface: ``surface_loop_offsets``, ``surface_loop_vertices`` (closed loops,
  outer counter-clockwise, holes clockwise) and ``surface_edges (S, 2)``;
  3D surface: ``surface_faces (F, 4)`` (voxel-resolution quads, outward normal by
  the right-hand rule); both: ``surface_vertices`` (sorted ids).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cache

import numpy as np
from scipy import ndimage

from .voxels import face_components, validate_voxels

__all__ = ["Mesh", "build_mesh", "STIFFNESS_MODES", "unit_components"]

STIFFNESS_MODES = ("material", "per_element")


@cache
def unit_components(dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Face-connected pieces of every fill pattern of a 2x2 (2x2x2) block.

    Slot ``s`` of the block has offset bit ``k`` of ``s`` along axis ``k``; two slots
    share a face when they differ in exactly one bit. Returns ``(labels, counts)``:
    ``labels[pattern, slot]`` is the piece index of a filled slot (``-1`` if empty)
    and ``counts[pattern]`` the number of pieces. The same table splits a surface
    unit into elements and splits a lattice point into one vertex per group of
    face-connected voxels around it.
    """
    slots = 1 << dim
    patterns = 1 << slots
    labels = np.full((patterns, slots), -1, dtype=np.int64)
    counts = np.zeros(patterns, dtype=np.int64)
    for pattern in range(patterns):
        for slot in range(slots):
            if not (pattern >> slot) & 1 or labels[pattern, slot] >= 0:
                continue
            piece = counts[pattern]
            stack = [slot]
            labels[pattern, slot] = piece
            while stack:
                s = stack.pop()
                for k in range(dim):
                    t = s ^ (1 << k)
                    if (pattern >> t) & 1 and labels[pattern, t] < 0:
                        labels[pattern, t] = piece
                        stack.append(t)
            counts[pattern] += 1
    labels.flags.writeable = False
    counts.flags.writeable = False
    return labels, counts


def _block_view(arr: np.ndarray) -> np.ndarray:
    """View an even-shaped array as ``(n0, 2, n1, 2, ...)`` blocks of 2 per axis."""
    shape = []
    for n in arr.shape:
        shape += [n // 2, 2]
    return arr.reshape(shape)


def _block_slots(arr: np.ndarray) -> list[np.ndarray]:
    """The 2**d slots of every aligned 2-block, each as a ``(n0, n1, ...)`` array."""
    dim = arr.ndim
    out = []
    for slot in range(1 << dim):
        index = tuple(slice((slot >> k) & 1, None, 2) for k in range(dim))
        out.append(arr[index])
    return out


def _pad_even(arr: np.ndarray, fill) -> np.ndarray:
    pad = [(0, n % 2) for n in arr.shape]
    return np.pad(arr, pad, constant_values=fill)


def _has_empty_face_neighbour(cells: np.ndarray) -> np.ndarray:
    """Filled cells with at least one empty face neighbour (outside is empty)."""
    padded = np.pad(cells, 1, constant_values=False)
    inner = tuple(slice(1, -1) for _ in range(cells.ndim))
    all_full = np.ones(cells.shape, dtype=bool)
    for k in range(cells.ndim):
        for shift in (-1, 1):
            index = list(inner)
            index[k] = slice(1 + shift, padded.shape[k] - 1 + shift)
            all_full &= padded[tuple(index)]
    return cells & ~all_full


def _label_elements(
    grid: np.ndarray, grade: int, max_level: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """Assign every filled voxel its element id; returns (voxel labels, element levels)."""
    dim = grid.ndim
    comp_labels, comp_counts = unit_components(dim)
    labels = np.full(grid.shape, -1, dtype=np.int64)
    levels: list[np.ndarray] = []
    n_elements = 0
    cells = grid
    level = 0
    while cells.any():
        side = 1 << level
        if max_level is not None and level >= max_level:
            # No units allowed at this level: each remaining cell is an element.
            cell_element = np.full(cells.shape, -1, dtype=np.int64)
            count = int(cells.sum())
            cell_element[cells] = np.arange(n_elements, n_elements + count)
            next_cells = None
        else:
            cells = _pad_even(cells, False)
            unit_filled = _block_view(cells).any(axis=tuple(range(1, 2 * dim, 2)))
            unit_full = _block_view(cells).all(axis=tuple(range(1, 2 * dim, 2)))
            boundary = _has_empty_face_neighbour(cells)
            surface = _block_view(boundary).any(axis=tuple(range(1, 2 * dim, 2)))
            if grade > 0:
                reach = np.ones((2 * grade + 1,) * dim, dtype=bool)
                surface |= ndimage.binary_dilation(surface, structure=reach) & unit_full
            if max_level is not None and level == max_level - 1:
                surface = unit_filled  # last allowed level: every unit is an element
            pattern = np.zeros(unit_filled.shape, dtype=np.int64)
            for slot, occupied in enumerate(_block_slots(cells)):
                pattern |= occupied.astype(np.int64) << slot
            pattern[~surface] = 0
            pieces = comp_counts[pattern]
            first = n_elements + (np.cumsum(pieces) - pieces.ravel()).reshape(pieces.shape)
            count = int(pieces.sum())
            cell_element = np.full(cells.shape, -1, dtype=np.int64)
            for slot in range(1 << dim):
                index = tuple(slice((slot >> k) & 1, None, 2) for k in range(dim))
                piece = comp_labels[pattern, slot]
                cell_element[index] = np.where(piece >= 0, first + piece, -1)
            next_cells = unit_full & ~surface
        # Paint the new elements onto the voxels their cells cover.
        painted = cell_element
        for k in range(dim):
            painted = np.repeat(painted, side, axis=k)
        painted = painted[tuple(slice(0, n) for n in grid.shape)]
        mask = painted >= 0
        labels[mask] = painted[mask]
        levels.append(np.full(count, level, dtype=np.int64))
        n_elements += count
        if next_cells is None:
            break
        cells = next_cells
        level += 1
    return labels, np.concatenate(levels) if levels else np.zeros(0, dtype=np.int64)


def _sorted_unique(values: np.ndarray) -> np.ndarray:
    """Sorted distinct values (sort + neighbour test: much faster than a hash
    ``np.unique`` on millions of large keys)."""
    values = np.sort(values, kind="stable")
    if values.size == 0:
        return values
    keep = np.empty(values.size, dtype=bool)
    keep[0] = True
    np.not_equal(values[1:], values[:-1], out=keep[1:])
    return values[keep]


def _trailing_zeros(values: np.ndarray, cap: int) -> np.ndarray:
    """Number of trailing zero bits of non-negative ints, ``cap`` for zero."""
    out = np.full(values.shape, cap, dtype=np.int64)
    nonzero = values != 0
    v = values[nonzero]
    out[nonzero] = np.log2(v & -v).round().astype(np.int64)
    return out


@dataclass(frozen=True, eq=False)
class Mesh:
    """An immutable gradational mesh; see the module docstring for the layout."""

    dim: int
    voxel_size: float
    grade: int
    max_level: int | None
    voxels: np.ndarray
    voxel_element: np.ndarray
    rest_positions: np.ndarray
    lattice_points: np.ndarray
    element_offsets: np.ndarray
    element_vertices: np.ndarray
    entry_element: np.ndarray
    element_rest_offsets: np.ndarray
    element_level: np.ndarray
    element_volume: np.ndarray
    element_centroid: np.ndarray
    element_body: np.ndarray
    vertex_incidence_offsets: np.ndarray
    vertex_incidence: np.ndarray
    vertex_body: np.ndarray
    bodies: int
    surface_vertices: np.ndarray
    surface_loop_offsets: np.ndarray
    surface_loop_vertices: np.ndarray
    surface_edges: np.ndarray
    surface_faces: np.ndarray
    density: float
    stiffness: float
    stiffness_mode: str
    vertex_mass: np.ndarray
    element_stiffness: np.ndarray

    @property
    def n_elements(self) -> int:
        return len(self.element_offsets) - 1

    @property
    def n_vertices(self) -> int:
        return len(self.rest_positions)

    @property
    def n_voxels(self) -> int:
        return int(self.voxels.sum())

    def element(self, e: int) -> np.ndarray:
        """Vertex ids of element ``e`` (counter-clockwise in 2D)."""
        return self.element_vertices[self.element_offsets[e] : self.element_offsets[e + 1]]

    def surface_loops(self) -> list[np.ndarray]:
        """2D: the closed surface loops as vertex-id arrays."""
        o = self.surface_loop_offsets
        return [self.surface_loop_vertices[o[i] : o[i + 1]] for i in range(len(o) - 1)]

    def elements_per_level(self) -> list[int]:
        if self.n_elements == 0:
            return []
        return np.bincount(self.element_level).tolist()

    def summary(self) -> dict:
        """The figures the command line prints."""
        return {
            "dim": self.dim,
            "voxels": self.n_voxels,
            "elements": self.n_elements,
            "vertices": self.n_vertices,
            "surface_vertices": int(len(self.surface_vertices)),
            "elements_per_level": self.elements_per_level(),
            "bodies": self.bodies,
            "grade": self.grade,
            "max_level": self.max_level,
        }

    def with_material(
        self,
        density: float | None = None,
        stiffness: float | None = None,
        stiffness_mode: str | None = None,
    ) -> Mesh:
        """The same geometry with other masses and element stiffnesses."""
        density = self.density if density is None else density
        stiffness = self.stiffness if stiffness is None else stiffness
        stiffness_mode = self.stiffness_mode if stiffness_mode is None else stiffness_mode
        mass, k = _material_arrays(self, density, stiffness, stiffness_mode)
        return dataclasses.replace(
            self,
            density=float(density),
            stiffness=float(stiffness),
            stiffness_mode=stiffness_mode,
            vertex_mass=mass,
            element_stiffness=k,
        )

    def __repr__(self) -> str:
        s = self.summary()
        return (
            f"Mesh(dim={s['dim']}, voxels={s['voxels']}, elements={s['elements']}, "
            f"vertices={s['vertices']}, surface_vertices={s['surface_vertices']}, "
            f"elements_per_level={s['elements_per_level']}, grade={self.grade}, "
            f"max_level={self.max_level})"
        )


def _check_material(density: float, stiffness: float, stiffness_mode: str) -> None:
    if stiffness_mode not in STIFFNESS_MODES:
        raise ValueError(
            f"stiffness_mode must be one of {', '.join(STIFFNESS_MODES)}, got {stiffness_mode!r}"
        )
    for name, value in (("density", density), ("stiffness", stiffness)):
        if not isinstance(value, (int, float, np.floating, np.integer)) or isinstance(value, bool):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")


def _material_arrays(
    mesh: Mesh, density: float, stiffness: float, stiffness_mode: str
) -> tuple[np.ndarray, np.ndarray]:
    """Lumped vertex masses and per-element stiffness (DESIGN.md §2).

    ``material``: ``k_e = E V_e / sum_i |q_i|^2``, so a uniform stretch stores the
    same energy per unit area (volume) whatever the element's size or vertex count.
    ``per_element``: the paper's plain constant, ``k_e = stiffness``.
    """
    _check_material(density, stiffness, stiffness_mode)
    counts = np.diff(mesh.element_offsets)
    share = density * mesh.element_volume / counts
    mass = np.bincount(
        mesh.element_vertices, weights=share[mesh.entry_element], minlength=mesh.n_vertices
    )
    if stiffness_mode == "material":
        q2 = np.bincount(
            mesh.entry_element,
            weights=(mesh.element_rest_offsets**2).sum(axis=1),
            minlength=mesh.n_elements,
        )
        k = stiffness * mesh.element_volume / q2
    else:
        k = np.full(mesh.n_elements, float(stiffness))
    mass.flags.writeable = False
    k.flags.writeable = False
    return mass, k


def _check_int(name: str, value, minimum: int, allow_none: bool = False) -> None:
    if allow_none and value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        extra = " or None (no cap)" if allow_none else ""
        raise ValueError(f"{name} must be an integer >= {minimum}{extra}, got {value!r}")


def build_mesh(
    voxels,
    grade: int = 0,
    max_level: int | None = None,
    voxel_size: float = 1.0,
    density: float = 1.0,
    stiffness: float = 1.0,
    stiffness_mode: str = "material",
) -> Mesh:
    """Build the gradational mesh of a voxel grid.

    Args:
        voxels: 2D or 3D boolean (or 0/1) grid indexed ``[x, y(, z)]``.
        grade: width, in units, of the band of fine units kept beside the surface
            at every level (0 is the paper's rule).
        max_level: number of levels of units allowed (``None``: no cap; ``0``: one
            element per voxel, the full-resolution reference).
        voxel_size: edge length of a voxel in world units.
        density: mass per unit area (2D) or volume (3D), lumped onto vertices.
        stiffness: Young-like material value (``material`` mode) or the plain
            per-element constant ``k`` (``per_element`` mode).
        stiffness_mode: ``"material"`` or ``"per_element"``.
    """
    grid = validate_voxels(voxels)
    _check_int("grade", grade, 0)
    _check_int("max_level", max_level, 0, allow_none=True)
    if not np.isfinite(voxel_size) or voxel_size <= 0:
        raise ValueError(f"voxel_size must be a positive finite number, got {voxel_size!r}")
    _check_material(density, stiffness, stiffness_mode)
    dim = grid.ndim
    labels, element_level = _label_elements(grid, int(grade), max_level)
    n_elements = len(element_level)
    comp_labels, comp_counts = unit_components(dim)

    # --- the 2**d voxels around every lattice point ------------------------------
    lattice_shape = tuple(n + 1 for n in grid.shape)
    padded = np.pad(labels, 1, constant_values=-1)
    slot_labels = np.empty((1 << dim,) + lattice_shape, dtype=np.int64)
    for slot in range(1 << dim):
        index = tuple(
            slice((slot >> k) & 1, ((slot >> k) & 1) + lattice_shape[k]) for k in range(dim)
        )
        slot_labels[slot] = padded[index]
    slot_labels = slot_labels.reshape(1 << dim, -1)
    filled = slot_labels >= 0
    pattern = (filled.astype(np.int64) << np.arange(1 << dim)[:, None]).sum(axis=0)

    # A lattice point is a corner of an element's cells when it is aligned to the
    # element's cell size; it is a vertex when it is such a corner and not interior
    # to one element.
    coords = np.indices(lattice_shape).reshape(dim, -1)
    cap = 64
    alignment = np.min([_trailing_zeros(c, cap) for c in coords], axis=0)
    slot_level = np.where(filled, element_level[np.where(filled, slot_labels, 0)], cap + 1)
    is_corner = (slot_level <= alignment[None, :]).any(axis=0)
    interior = filled.all(axis=0) & (slot_labels == slot_labels[:1]).all(axis=0)
    is_vertex_point = is_corner & ~interior

    points = np.flatnonzero(is_vertex_point)
    groups = comp_counts[pattern[points]]
    point_base = np.full(pattern.shape, -1, dtype=np.int64)
    point_base[points] = np.cumsum(groups) - groups
    n_vertices = int(groups.sum())
    vertex_point = np.repeat(points, groups)
    vertex_lattice = coords[:, vertex_point].T.copy()
    rest_positions = vertex_lattice.astype(np.float64) * voxel_size

    # --- element → vertex lists: every element touching a vertex point lists it --
    pair_element = slot_labels[:, points]
    pair_vertex = point_base[points][None, :] + comp_labels[pattern[points]].T
    keep = pair_element >= 0
    keys = _sorted_unique(pair_element[keep] * n_vertices + pair_vertex[keep])
    entry_element = keys // n_vertices
    element_vertices = keys % n_vertices

    counts_per_element = np.bincount(entry_element, minlength=n_elements)
    element_offsets = np.zeros(n_elements + 1, dtype=np.int64)
    np.cumsum(counts_per_element, out=element_offsets[1:])

    voxel_counts = np.bincount(labels[labels >= 0], minlength=n_elements)
    element_volume = voxel_counts.astype(np.float64) * voxel_size**dim
    voxel_centres = (np.indices(grid.shape).reshape(dim, -1) + 0.5) * voxel_size
    flat_labels = labels.reshape(-1)
    inside = flat_labels >= 0
    element_centroid = np.stack(
        [
            np.bincount(flat_labels[inside], weights=c[inside], minlength=n_elements)
            for c in voxel_centres
        ],
        axis=1,
    ) / voxel_counts[:, None]

    if dim == 2:
        # Counter-clockwise order around the area centroid: every element shape a
        # 2x2 unit can give (cell, bar, L, square) is star-shaped from it.
        rel = rest_positions[element_vertices] - element_centroid[entry_element]
        angle = np.arctan2(rel[:, 1], rel[:, 0])
        order = np.lexsort((angle, entry_element))
        element_vertices = element_vertices[order]

    centre = np.stack(
        [
            np.bincount(entry_element, weights=rest_positions[element_vertices, k],
                        minlength=n_elements)
            for k in range(dim)
        ],
        axis=1,
    ) / counts_per_element[:, None]
    element_rest_offsets = rest_positions[element_vertices] - centre[entry_element]

    order = np.argsort(element_vertices, kind="stable")
    vertex_incidence = order.astype(np.int64)
    vertex_incidence_offsets = np.zeros(n_vertices + 1, dtype=np.int64)
    np.cumsum(np.bincount(element_vertices, minlength=n_vertices), out=vertex_incidence_offsets[1:])

    # --- bodies: face-connected pieces of the voxels -----------------------------
    body_labels, bodies = face_components(grid)
    first_voxel = np.full(n_elements, -1, dtype=np.int64)
    idx = np.flatnonzero(inside)
    first_voxel[flat_labels[idx]] = idx  # any voxel of the element names its body
    element_body = body_labels.reshape(-1)[first_voxel]
    vertex_body = np.empty(n_vertices, dtype=np.int64)
    vertex_body[element_vertices] = element_body[entry_element]

    # --- surface ------------------------------------------------------------------
    def vertex_of(lattice_index: np.ndarray, slot: int | np.ndarray) -> np.ndarray:
        """Vertex id of the voxel in ``slot`` around each lattice point."""
        base = point_base[lattice_index]
        if np.any(base < 0):
            raise AssertionError("surface lattice point without a vertex")
        return base + comp_labels[pattern[lattice_index], slot]

    strides = np.array([int(np.prod(lattice_shape[k + 1 :])) for k in range(dim)])
    boundary_faces = []  # (voxel index array (n, d), axis, side)
    padded_grid = np.pad(grid, 1, constant_values=False)
    for k in range(dim):
        for side in (0, 1):
            index = [slice(1, -1)] * dim
            index[k] = slice(1 + (2 * side - 1), padded_grid.shape[k] - 1 + (2 * side - 1))
            open_face = grid & ~padded_grid[tuple(index)]
            boundary_faces.append((np.argwhere(open_face), k, side))

    def corner_vertices(vox: np.ndarray, corner_offsets: list[tuple[int, ...]]) -> np.ndarray:
        """Vertex ids at the given corners (offsets in {0,1}^d) of each voxel."""
        cols = []
        for off in corner_offsets:
            off = np.array(off)
            lattice = ((vox + off) * strides).sum(axis=1)
            # The voxel sits in slot (1 - off) around the lattice point vox + off.
            slot = int(sum((1 - off[k]) << k for k in range(dim)))
            cols.append(vertex_of(lattice, slot))
        return np.stack(cols, axis=1)

    if dim == 2:
        # Directed edges with the material on the left: outer loops CCW, holes CW.
        edge_corners = {
            (1, 0): [(0, 0), (1, 0)],  # bottom face (y side 0)
            (0, 1): [(1, 0), (1, 1)],  # right face (x side 1)
            (1, 1): [(1, 1), (0, 1)],  # top face (y side 1)
            (0, 0): [(0, 1), (0, 0)],  # left face (x side 0)
        }
        edges = [corner_vertices(vox, edge_corners[(k, side)]) for vox, k, side in boundary_faces]
        surface_edges = np.concatenate(edges).astype(np.int64)
        loop_offsets, loop_vertices = _chain_loops(surface_edges, n_vertices)
        surface_edges = np.stack([loop_vertices, _next_in_loops(loop_offsets, loop_vertices)], 1)
        surface_faces = np.zeros((0, 4), dtype=np.int64)
        surface_vertices = _sorted_unique(loop_vertices)
    else:
        faces = []
        for vox, k, side in boundary_faces:
            u, v = (k + 1) % 3, (k + 2) % 3
            quad = []
            for a, b in ((0, 0), (1, 0), (1, 1), (0, 1)):
                off = [0, 0, 0]
                off[k], off[u], off[v] = side, a, b
                quad.append(tuple(off))
            if side == 0:
                quad = quad[::-1]  # keep the normal pointing out of the voxel
            faces.append(corner_vertices(vox, quad))
        surface_faces = np.concatenate(faces).astype(np.int64)
        surface_edges = np.zeros((0, 2), dtype=np.int64)
        loop_offsets = np.zeros(1, dtype=np.int64)
        loop_vertices = np.zeros(0, dtype=np.int64)
        surface_vertices = _sorted_unique(surface_faces.ravel())

    arrays = dict(
        voxels=grid,
        voxel_element=labels,
        rest_positions=rest_positions,
        lattice_points=vertex_lattice,
        element_offsets=element_offsets,
        element_vertices=element_vertices,
        entry_element=entry_element,
        element_rest_offsets=element_rest_offsets,
        element_level=element_level,
        element_volume=element_volume,
        element_centroid=element_centroid,
        element_body=element_body,
        vertex_incidence_offsets=vertex_incidence_offsets,
        vertex_incidence=vertex_incidence,
        vertex_body=vertex_body,
        surface_vertices=surface_vertices,
        surface_loop_offsets=loop_offsets,
        surface_loop_vertices=loop_vertices,
        surface_edges=surface_edges,
        surface_faces=surface_faces,
    )
    for value in arrays.values():
        value.flags.writeable = False
    empty = np.zeros(0)
    mesh = Mesh(
        dim=dim,
        voxel_size=float(voxel_size),
        grade=int(grade),
        max_level=None if max_level is None else int(max_level),
        bodies=bodies,
        density=float(density),
        stiffness=float(stiffness),
        stiffness_mode=stiffness_mode,
        vertex_mass=empty,
        element_stiffness=empty,
        **arrays,
    )
    return mesh.with_material()


def _chain_loops(edges: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Chain directed surface edges into closed loops (CSR), each starting at its
    smallest vertex id, loops in order of that id."""
    nxt = np.full(n_vertices, -1, dtype=np.int64)
    if _sorted_unique(edges[:, 0]).size != len(edges):
        raise AssertionError("a surface vertex has two outgoing edges")
    nxt[edges[:, 0]] = edges[:, 1]
    seen = np.zeros(n_vertices, dtype=bool)
    offsets = [0]
    loops = []
    for start in np.sort(edges[:, 0]):
        if seen[start]:
            continue
        loop = [start]
        seen[start] = True
        v = nxt[start]
        while v != start:
            if v < 0 or seen[v]:
                raise AssertionError("surface edges do not close into loops")
            seen[v] = True
            loop.append(v)
            v = nxt[v]
        loops.append(np.array(loop, dtype=np.int64))
        offsets.append(offsets[-1] + len(loop))
    return np.array(offsets, dtype=np.int64), np.concatenate(loops)


def _next_in_loops(offsets: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """For every loop entry, the vertex that follows it (wrapping at the loop end)."""
    nxt = np.roll(vertices, -1)
    nxt[offsets[1:] - 1] = vertices[offsets[:-1]]
    return nxt


def loop_signed_area(positions: np.ndarray, loop: np.ndarray) -> float:
    """Shoelace area of a closed loop: positive when counter-clockwise."""
    p = positions[loop]
    q = np.roll(p, -1, axis=0)
    return 0.5 * float(np.sum(p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]))

