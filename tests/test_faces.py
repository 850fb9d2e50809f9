"""The boundary triangles of every 3D element (gradelastic_env.sim.faces)."""

import numpy as np
import pytest

from gradelastic_env.sim.contact import surface_triangles
from gradelastic_env.sim.faces import element_faces
from gradelastic_env.sim.mesh import build_mesh
from gradelastic_env.sim.voxels import make_shape


def _signed_volumes(x, tris):
    a, b, c = x[tris[:, 0]], x[tris[:, 1]], x[tris[:, 2]]
    return np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0


@pytest.mark.parametrize("shape,size,grade,max_level", [
    ("ball", 8, 0, None), ("ball", 12, 1, None), ("box", 8, 0, None), ("ball", 6, 0, 0),
])
def test_each_element_is_closed_by_its_outward_triangles(shape, size, grade, max_level):
    mesh = build_mesh(make_shape(shape, 3, size), grade=grade, max_level=max_level,
                      voxel_size=0.1)
    faces = element_faces(mesh)
    x = np.asarray(mesh.rest_positions)
    # divergence theorem: the outward triangles of an element enclose its volume
    vol = np.zeros(mesh.n_elements)
    np.add.at(vol, faces.element, _signed_volumes(x, faces.triangles))
    np.testing.assert_allclose(vol, mesh.element_volume, rtol=1e-12, atol=1e-15)
    # the surface comes first, as the contact kernels order it
    np.testing.assert_array_equal(faces.triangles[:faces.n_surface],
                                  surface_triangles(mesh.surface_faces))
    # every triangle's corners are vertices of its element
    for t, e in zip(faces.triangles, faces.element):
        ids = mesh.element_vertices[mesh.element_offsets[e]:mesh.element_offsets[e + 1]]
        assert set(t.tolist()) <= set(ids.tolist())
    # the CSR lists every triangle once, under its element
    assert sorted(faces.element_triangles.tolist()) == list(range(len(faces.triangles)))
    for e in range(mesh.n_elements):
        own = faces.element_triangles[faces.element_triangle_offsets[e]:
                                      faces.element_triangle_offsets[e + 1]]
        assert np.all(faces.element[own] == e)


def test_coarse_elements_have_interior_faces_on_both_sides():
    mesh = build_mesh(make_shape("ball", 3, 8), voxel_size=0.1)
    faces = element_faces(mesh)
    assert (mesh.element_level > 0).any()
    interior = faces.triangles[faces.n_surface:]
    assert len(interior) > 0
    # a coarse element is bounded by interior faces alone, of its own cell size
    x = np.asarray(mesh.rest_positions)
    for e in np.flatnonzero(mesh.element_level > 0):
        own = faces.triangles[faces.element == e]
        area = 0.5 * np.linalg.norm(np.cross(x[own[:, 1]] - x[own[:, 0]],
                                             x[own[:, 2]] - x[own[:, 0]]), axis=1)
        np.testing.assert_allclose(area, 0.5 * (0.1 * 2 ** mesh.element_level[e]) ** 2)


def test_2d_mesh_is_refused():
    mesh = build_mesh(make_shape("ball", 2, 8), voxel_size=0.1)
    with pytest.raises(ValueError, match="3D mesh"):
        element_faces(mesh)
