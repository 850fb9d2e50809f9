"""Invariants of the gradational mesh builder (DESIGN.md §4), checked against
brute-force recomputations from the voxels."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from gradelastic_env.sim.mesh import build_mesh, loop_signed_area, unit_components
from gradelastic_env.sim.voxels import face_components, make_shape

SHAPES_2D = ["ball", "box", "ring", "lshape", "star"]
SHAPES_3D = ["ball", "box", "ring", "lshape"]
SETTINGS = [(0, None), (1, None), (2, None), (0, 0), (0, 1), (0, 2), (1, 2)]


def _cases():
    for name in SHAPES_2D:
        for size in (12, 23):
            yield 2, name, size
    for name in SHAPES_3D:
        yield 3, name, 10


CASES = list(_cases())


def _corner_offsets(dim):
    return [np.array(o) for o in itertools.product((0, 1), repeat=dim)]


def _expected_boundary_points(mesh, e):
    """Lattice points on the closed boundary of element ``e``, computed from its voxels."""
    dim = mesh.dim
    own = np.argwhere(mesh.voxel_element == e)
    touched = {tuple(v + o) for v in own for o in _corner_offsets(dim)}
    labels = np.pad(mesh.voxel_element, 1, constant_values=-1)
    boundary = set()
    for p in touched:
        around = [labels[tuple(np.array(p) + o)] for o in _corner_offsets(dim)]
        if not all(a == e for a in around):
            boundary.add(p)
    return boundary


@pytest.mark.parametrize("dim,name,size", CASES)
@pytest.mark.parametrize("grade,max_level", SETTINGS)
def test_volumes_sum_to_voxel_count(dim, name, size, grade, max_level):
    grid = make_shape(name, dim, size)
    mesh = build_mesh(grid, grade=grade, max_level=max_level)
    assert mesh.element_volume.sum() == pytest.approx(grid.sum())
    assert np.all(mesh.element_volume > 0)
    # every voxel belongs to exactly one element, and only filled voxels do
    assert np.array_equal(mesh.voxel_element >= 0, grid)
    counts = np.bincount(mesh.voxel_element[grid], minlength=mesh.n_elements)
    assert np.array_equal(counts, mesh.element_volume.astype(int))
    # masses lump the whole body
    assert mesh.vertex_mass.sum() == pytest.approx(mesh.density * grid.sum())


@pytest.mark.parametrize("dim,name,size", CASES)
@pytest.mark.parametrize("grade,max_level", [(0, None), (2, None), (0, 1)])
def test_every_element_lists_exactly_the_vertices_on_its_boundary(dim, name, size, grade, max_level):
    mesh = build_mesh(make_shape(name, dim, size), grade=grade, max_level=max_level)
    vertex_points = {tuple(p) for p in mesh.lattice_points}
    for e in range(mesh.n_elements):
        listed = [tuple(mesh.lattice_points[v]) for v in mesh.element(e)]
        assert len(listed) == len(set(listed)), f"element {e} lists a point twice"
        expected = _expected_boundary_points(mesh, e) & vertex_points
        assert set(listed) == expected, f"element {e}"
    # no vertex is unused
    assert np.all(np.diff(mesh.vertex_incidence_offsets) > 0)


@pytest.mark.parametrize("dim,name,size", [(2, "ball", 32), (2, "box", 12), (3, "ball", 16)])
def test_hanging_vertices_sit_on_coarse_elements(dim, name, size):
    mesh = build_mesh(make_shape(name, dim, size))
    hanging = 0
    for e in np.flatnonzero(mesh.element_level >= 1):
        spacing = 1 << int(mesh.element_level[e])
        points = mesh.lattice_points[mesh.element(e)]
        off_grid = np.any(points % spacing != 0, axis=1)
        hanging += int(off_grid.sum())
        # a hanging vertex is a corner of a finer neighbour that lists it too
        for v in mesh.element(e)[off_grid]:
            entries = mesh.vertex_incidence[
                mesh.vertex_incidence_offsets[v] : mesh.vertex_incidence_offsets[v + 1]
            ]
            assert mesh.element_level[mesh.entry_element[entries]].min() < mesh.element_level[e]
    assert hanging > 0


def test_incidence_and_rest_offsets_are_consistent():
    mesh = build_mesh(make_shape("star", 2, 40), grade=1)
    entries = mesh.vertex_incidence
    owner = np.repeat(np.arange(mesh.n_vertices), np.diff(mesh.vertex_incidence_offsets))
    assert np.array_equal(mesh.element_vertices[entries], owner)
    assert np.array_equal(np.sort(entries), np.arange(len(entries)))
    assert np.array_equal(
        mesh.entry_element, np.repeat(np.arange(mesh.n_elements), np.diff(mesh.element_offsets))
    )
    sums = np.zeros((mesh.n_elements, 2))
    np.add.at(sums, mesh.entry_element, mesh.element_rest_offsets)
    assert np.allclose(sums, 0.0)
    assert np.allclose(
        mesh.rest_positions[mesh.element_vertices] - mesh.element_rest_offsets,
        np.repeat(
            np.stack([mesh.rest_positions[mesh.element(e)].mean(0) for e in range(mesh.n_elements)]),
            np.diff(mesh.element_offsets),
            axis=0,
        ),
    )


@pytest.mark.parametrize("grade,max_level", SETTINGS)
def test_2d_elements_are_counter_clockwise_polygons_of_their_area(grade, max_level):
    mesh = build_mesh(make_shape("ring", 2, 37), grade=grade, max_level=max_level)
    for e in range(mesh.n_elements):
        area = loop_signed_area(mesh.rest_positions, mesh.element(e))
        assert area == pytest.approx(mesh.element_volume[e]), f"element {e}"


def _element_graph_components(mesh):
    rows = mesh.entry_element
    cols = mesh.element_vertices + mesh.n_elements
    n = mesh.n_elements + mesh.n_vertices
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    count, labels = connected_components(graph, directed=False)
    return count, labels[: mesh.n_elements]


@pytest.mark.parametrize(
    "grid",
    [
        make_shape("ring", 2, 30),
        make_shape("lshape", 3, 12),
        # two squares touching only at a corner: two bodies, no shared vertex
        np.array([[1, 1, 0, 0], [1, 1, 0, 0], [0, 0, 1, 1], [0, 0, 1, 1]], dtype=bool),
        # two cubes touching only along an edge
        np.pad(np.ones((2, 2, 2), bool), ((0, 2), (0, 2), (0, 0)))
        | np.pad(np.ones((2, 2, 2), bool), ((2, 0), (2, 0), (0, 0))),
        # a diagonal chain and a separate blob in 2D
        np.eye(6, dtype=bool) | np.pad(np.ones((2, 2), bool), ((0, 4), (4, 0))),
    ],
    ids=["ring2d", "lshape3d", "corner-touch-2d", "edge-touch-3d", "diagonal-chain"],
)
@pytest.mark.parametrize("max_level", [None, 0, 1])
def test_connectivity_follows_face_connected_voxels(grid, max_level):
    mesh = build_mesh(grid, max_level=max_level)
    voxel_bodies, count = face_components(grid)
    assert mesh.bodies == count
    n, element_components = _element_graph_components(mesh)
    assert n == count
    # same partition: element components map one to one onto voxel bodies
    body_of_element = np.array(
        [voxel_bodies[tuple(np.argwhere(mesh.voxel_element == e)[0])] for e in range(mesh.n_elements)]
    )
    assert np.array_equal(mesh.element_body, body_of_element)
    pairs = set(zip(element_components.tolist(), body_of_element.tolist()))
    assert len(pairs) == count


@pytest.mark.parametrize("name,size", [(n, s) for n in SHAPES_2D for s in (9, 24)])
@pytest.mark.parametrize("grade,max_level", [(0, None), (1, 1), (0, 0)])
def test_surface_loops_closed_oriented_voxel_spaced(name, size, grade, max_level):
    grid = make_shape(name, 2, size)
    mesh = build_mesh(grid, grade=grade, max_level=max_level)
    x = mesh.rest_positions
    loops = mesh.surface_loops()
    areas = [loop_signed_area(x, loop) for loop in loops]
    # signed areas add up to the body's area: outer loops CCW (+), holes CW (-)
    assert sum(areas) == pytest.approx(grid.sum())
    holes = sum(a < 0 for a in areas)
    assert holes == (1 if name == "ring" else 0)
    for loop in loops:
        step = np.linalg.norm(x[np.roll(loop, -1)] - x[loop], axis=1)
        assert np.allclose(step, mesh.voxel_size)
        assert len(set(loop.tolist())) == len(loop)
    # material on the left of every directed edge, empty space on the right
    a, b = x[mesh.surface_edges[:, 0]], x[mesh.surface_edges[:, 1]]
    mid, d = (a + b) / 2, b - a
    left = np.floor(mid + 0.5 * np.stack([-d[:, 1], d[:, 0]], 1)).astype(int)
    right = np.floor(mid + 0.5 * np.stack([d[:, 1], -d[:, 0]], 1)).astype(int)
    padded = np.pad(grid, 1)
    assert padded[left[:, 0] + 1, left[:, 1] + 1].all()
    assert not padded[right[:, 0] + 1, right[:, 1] + 1].any()
    assert set(mesh.surface_vertices.tolist()) == set(np.concatenate(loops).tolist())


@pytest.mark.parametrize("name", SHAPES_3D)
def test_3d_surface_faces_close_and_point_outward(name):
    grid = make_shape(name, 3, 10)
    mesh = build_mesh(grid)
    x = mesh.rest_positions
    f = mesh.surface_faces
    # every face is a unit square
    for k in range(4):
        assert np.allclose(np.linalg.norm(x[f[:, (k + 1) % 4]] - x[f[:, k]], axis=1), 1.0)
    # divergence theorem: sum of (centroid . normal * area) / 3 = volume
    c = x[f].mean(axis=1)
    n = np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 1]])
    assert np.sum(c * n) / 3.0 == pytest.approx(grid.sum())
    # closed, manifold surface: every directed edge has its reverse exactly once
    edges = np.stack([f, np.roll(f, -1, axis=1)], axis=-1).reshape(-1, 2)
    forward = {tuple(e) for e in edges.tolist()}
    assert len(forward) == len(edges)
    assert all((b, a) in forward for a, b in forward)
    # outward: the point just outside each face's centre is empty
    outside = np.floor(c + 0.5 * n).astype(int) + 1
    assert not np.pad(grid, 1)[tuple(outside.T)].any()


def test_paper_ball_reduces_to_74_elements():
    grid = make_shape("ball", 3, 10)
    assert grid.sum() == 552
    mesh = build_mesh(grid)
    assert mesh.n_elements == 74
    assert mesh.elements_per_level() == [66, 8]


def test_full_unit_element_has_26_vertices():
    mesh = build_mesh(np.ones((2, 2, 2), dtype=bool), max_level=1)
    assert mesh.n_elements == 1
    assert len(mesh.element(0)) == 26
    square = build_mesh(np.ones((2, 2), dtype=bool), max_level=1)
    assert len(square.element(0)) == 8


def test_cube_elements_grow_with_the_surface_not_the_volume():
    sizes = (8, 16, 32, 64)
    meshes = [build_mesh(make_shape("box", 3, n)) for n in sizes]
    elements = np.array([m.n_elements for m in meshes], dtype=float)
    vertices = np.array([m.n_vertices for m in meshes], dtype=float)
    n2 = np.array(sizes, dtype=float) ** 2
    # bounded multiples of n^2: shells of units, each level a quarter of the last
    assert np.all(elements / n2 < 2.0) and np.all(vertices / n2 < 26.0)
    # a doubling of n multiplies the count by ~4 (n^2), never by ~8 (n^3)
    ratios = elements[1:] / elements[:-1]
    assert np.all(ratios < 6.0) and 3.5 < ratios[-1] < 4.8
    assert np.all(np.diff(ratios) < 0)  # and the ratio settles toward 4
    assert elements[-1] < 64**3 / 30


@pytest.mark.parametrize("dim,name,size", [(2, "ball", 48), (2, "star", 40), (3, "ball", 16)])
def test_grade_and_max_level_order_the_element_count(dim, name, size):
    grid = make_shape(name, dim, size)
    by_grade = [build_mesh(grid, grade=g).n_elements for g in (0, 1, 2, 3)]
    assert by_grade == sorted(by_grade) and by_grade[0] < by_grade[-1]
    assert build_mesh(grid, max_level=0).n_elements == grid.sum()
    by_level = [build_mesh(grid, max_level=m).n_elements for m in (0, 1, 2, 3)]
    assert by_level == sorted(by_level, reverse=True) and by_level[0] > by_level[-1]
    reference = build_mesh(grid, max_level=0)
    assert np.all(reference.element_volume == 1)
    assert reference.elements_per_level() == [int(grid.sum())]


def test_unit_component_table():
    labels, counts = unit_components(2)
    assert counts[0b1111] == 1 and counts[0b1001] == 2 and counts[0b0110] == 2
    assert counts[0b0111] == 1 and counts[0] == 0
    labels3, counts3 = unit_components(3)
    # four voxels with no shared face (a tetrahedral pattern): four pieces
    assert counts3[0b10010110] == 4
    assert counts3.max() == 4 and counts3[0xFF] == 1


def _reference_energy(mesh, x):
    """Elastic-element energy with rotations from an SVD with the sign fix."""
    energy = 0.0
    for e in range(mesh.n_elements):
        idx = mesh.element(e)
        sl = slice(mesh.element_offsets[e], mesh.element_offsets[e + 1])
        q = mesh.element_rest_offsets[sl]
        p = x[idx] - x[idx].mean(axis=0)
        u, _, vt = np.linalg.svd(p.T @ q)
        fix = np.eye(mesh.dim)
        fix[-1, -1] = np.sign(np.linalg.det(u @ vt))
        rot = u @ fix @ vt
        energy += 0.5 * mesh.element_stiffness[e] * np.sum((p - q @ rot.T) ** 2)
    return energy


@pytest.mark.parametrize("dim,name,size", [(2, "ball", 32), (2, "lshape", 20), (3, "ball", 10)])
@pytest.mark.parametrize("grade", [0, 1])
def test_patch_test_uniform_stretch_energy_matches_reference(dim, name, size, grade):
    grid = make_shape(name, dim, size)
    reduced = build_mesh(grid, grade=grade, stiffness=3.0)
    reference = build_mesh(grid, max_level=0, stiffness=3.0)
    rng = np.random.default_rng(0)
    rot = np.linalg.qr(rng.normal(size=(dim, dim)))[0]
    rot[:, 0] *= np.sign(np.linalg.det(rot))  # a proper rotation
    for stretch in (1.01, 1.1, 0.9):
        deform = stretch * rot
        e_red = _reference_energy(reduced, reduced.rest_positions @ deform.T + 0.3)
        e_ref = _reference_energy(reference, reference.rest_positions @ deform.T + 0.3)
        # a uniform stretch by s stores E (s - 1)^2 / 2 per unit area (volume)
        expected = 3.0 * grid.sum() * (stretch - 1) ** 2 / 2
        assert e_ref == pytest.approx(expected, rel=1e-9)
        assert e_red == pytest.approx(e_ref, rel=1e-9)
    assert reduced.n_elements < reference.n_elements


def test_stiffness_scaling_with_element_size():
    for side in (1, 2, 4):
        sq = build_mesh(np.ones((1, 1), bool), voxel_size=float(side), stiffness=2.0)
        assert sq.element_stiffness[0] == pytest.approx(1.0)  # E/2, independent of size
        cube = build_mesh(np.ones((1, 1, 1), bool), voxel_size=float(side), stiffness=6.0)
        assert cube.element_stiffness[0] == pytest.approx(side)  # E h / 6, grows with h
    plain = build_mesh(make_shape("ball", 3, 10), stiffness=10000.0, stiffness_mode="per_element")
    assert np.all(plain.element_stiffness == 10000.0)


def test_mesh_is_immutable_and_with_material_rescales():
    mesh = build_mesh(make_shape("ball", 2, 16))
    with pytest.raises(ValueError):
        mesh.rest_positions[0, 0] = 5.0
    with pytest.raises(AttributeError):
        mesh.dim = 3
    heavy = mesh.with_material(density=2.0, stiffness=4.0)
    assert np.allclose(heavy.vertex_mass, 2 * mesh.vertex_mass)
    assert np.allclose(heavy.element_stiffness, 4 * mesh.element_stiffness)
    assert heavy.rest_positions is mesh.rest_positions


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"grade": -1}, "grade"),
        ({"grade": 1.5}, "grade"),
        ({"max_level": -2}, "max_level"),
        ({"density": 0.0}, "density"),
        ({"stiffness": float("nan")}, "stiffness"),
        ({"stiffness_mode": "spring"}, "stiffness_mode"),
        ({"voxel_size": -1.0}, "voxel_size"),
    ],
)
def test_bad_builder_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        build_mesh(make_shape("box", 2, 4), **kwargs)


def test_summary_keys():
    s = build_mesh(make_shape("ball", 3, 10)).summary()
    for key in ("dim", "voxels", "elements", "vertices", "surface_vertices", "elements_per_level"):
        assert key in s
    assert s["voxels"] == 552 and s["elements"] == 74
