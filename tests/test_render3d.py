"""3D frames and depth images (z-buffer order, camera, light, strain colour, presets,
argument checks, determinism) and the voxeliser (volumes, inside/outside, IoU)."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from gradelastic_env.envs.occupancy import grid_iou, occupancy, voxel_surface
from gradelastic_env.envs.render import MANIPULATOR, RELAXED, STRAINED
from gradelastic_env.envs.render3d import (
    BACKGROUND_DEPTH,
    CAMERA_PRESETS,
    Camera,
    FrameRenderer3D,
    camera_from,
    unit_sphere,
    vertex_strain_3d,
)
from gradelastic_env.sim.contact import surface_triangles
from gradelastic_env.sim.mesh import build_mesh
from gradelastic_env.sim.voxels import make_shape

VOXEL = 0.05


def body(shape: str, size: int = 8):
    """A real 3D mesh's surface, centred on the table's origin, resting on z = 0."""
    mesh = build_mesh(make_shape(shape, 3, size), voxel_size=VOXEL)
    x = mesh.rest_positions.copy()
    x[:, :2] -= x[:, :2].mean(axis=0)
    return x, surface_triangles(mesh.surface_faces)


def pixel(renderer, point):
    """(row, column) of the pixel that sees the world point."""
    cols_rows, _ = renderer.to_pixels(np.asarray(point, dtype=float))
    col, row = cols_rows[0]
    return int(row), int(col)


FRONT = {"eye": [0.0, -3.0, 0.2], "target": [0.0, 0.0, 0.2], "fov": 40}


def test_frame_shape_dtype_and_same_bits_for_same_input():
    x, tris = body("ball")
    strain = np.linspace(0, 1, len(x))
    kwargs = dict(vertex_strain=strain, manipulator=("cylinder", (0.4, 0.0, 0.0), 0.1),
                  goal_point=(-0.5, 0.5), goal_radius=0.1, text="74 elements  12 sub-steps")
    renderer = FrameRenderer3D(160, 120)
    frame = renderer.draw(x, tris, **kwargs)
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert np.array_equal(frame, renderer.draw(x, tris, **kwargs))
    assert np.array_equal(frame, FrameRenderer3D(160, 120).draw(x, tris, **kwargs))
    depth = renderer.depth(x, tris, manipulator=kwargs["manipulator"])
    assert depth.shape == (120, 160) and depth.dtype == np.float32
    assert np.array_equal(depth, renderer.depth(x, tris, manipulator=kwargs["manipulator"]))


def test_zbuffer_shows_the_nearest_surface_whatever_the_drawing_order():
    x, tris = body("box")  # a 0.4 cube on the table
    renderer = FrameRenderer3D(128, 128, camera=FRONT)
    centre = (0.0, -0.2, 0.2)  # the middle of the cube's face towards the eye
    row, col = pixel(renderer, centre)
    alone = renderer.draw(x, tris)
    assert alone[row, col, 2] > alone[row, col, 0]  # the body's blue-grey
    # The sphere is drawn after the body: in front it covers the body ...
    sphere_front = ("sphere", (0.0, -0.8, 0.2), 0.15)
    frame = renderer.draw(x, tris, manipulator=sphere_front)
    assert frame[row, col, 0] > 2 * frame[row, col, 2]  # the manipulator's red
    depth = renderer.depth(x, tris, manipulator=sphere_front)
    assert depth[row, col] == pytest.approx(3.0 - 0.8 - 0.15, abs=0.01)  # its nearest point
    # ... and behind, it is hidden by the body although drawn later.
    sphere_behind = ("sphere", (0.0, 0.6, 0.2), 0.15)
    assert np.array_equal(renderer.draw(x, tris, manipulator=sphere_behind)[row, col], alone[row, col])
    assert renderer.depth(x, tris, manipulator=sphere_behind)[row, col] == pytest.approx(3.0 - 0.2, abs=1e-3)


def test_depth_is_the_distance_along_the_view_direction():
    x, tris = body("box")
    top = FrameRenderer3D(96, 96, camera={"eye": [0, 0, 3], "target": [0, 0, 0], "up": [0, 1, 0]})
    depth = top.depth(x, tris)
    row, col = pixel(top, (0, 0, 0))
    assert depth[row, col] == pytest.approx(3.0 - 0.4, abs=1e-5)  # the cube's top
    table = top._table  # pixels that see the table
    assert np.allclose(depth[table & (depth > 2.9)], 3.0, atol=1e-5)  # a plane facing the eye
    assert np.all(depth[~table] == BACKGROUND_DEPTH) and BACKGROUND_DEPTH == np.inf

    slanted = FrameRenderer3D(96, 96)  # the default view, from the front and above
    empty = slanted.depth(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    near_row, col = pixel(slanted, (0.0, -0.9, 0.0))
    far_row, _ = pixel(slanted, (0.0, 0.9, 0.0))
    assert far_row < near_row  # the far edge is higher up the picture
    column = empty[far_row:near_row + 1, col]
    assert np.all(np.diff(column) < 0)  # depth grows up the picture, towards the far edge
    right, up, forward = slanted.camera.axes()
    for point in ((0.3, -0.5, 0.0), (-0.6, 0.7, 0.0)):
        r, c = pixel(slanted, point)
        _, d = slanted.to_pixels(np.array(point))
        assert d[0] == pytest.approx(np.dot(np.subtract(point, slanted.camera.eye), forward))
        assert empty[r, c] == pytest.approx(d[0], rel=0.02)
    assert empty[0, 0] == np.inf  # the top corner sees past the table


def test_faces_towards_the_light_are_brighter():
    x, tris = body("box")
    renderer = FrameRenderer3D(128, 128, camera="iso", light_direction=(0.0, 0.3, 1.0))
    frame = renderer.draw(x, tris).astype(int)
    top = frame[pixel(renderer, (0.0, 0.0, 0.4))]  # faces the light
    front = frame[pixel(renderer, (0.0, -0.2, 0.2))]  # its normal -y faces away from it
    assert top.sum() > front.sum() + 100
    ambient = renderer.ambient
    assert np.allclose(front, ambient * RELAXED, atol=2)  # no direct light, only ambient

    cam = FrameRenderer3D(128, 128, camera=FRONT, light_direction=(0.0, -1.0, 0.2))
    lit = cam.draw(x, tris)[pixel(cam, (0.0, -0.2, 0.2))].astype(int)
    away = FrameRenderer3D(128, 128, camera=FRONT, light_direction=(0.0, 1.0, 0.2))
    dark = away.draw(x, tris)[pixel(away, (0.0, -0.2, 0.2))].astype(int)
    assert lit.sum() > dark.sum() + 100


def test_strain_moves_the_colour_from_relaxed_to_strained():
    x, tris = body("box")
    renderer = FrameRenderer3D(128, 128, camera=FRONT, light_direction=(0.0, -1.0, 0.0001))
    at = pixel(renderer, (0.0, -0.2, 0.2))
    relaxed = renderer.draw(x, tris, vertex_strain=np.zeros(len(x)))[at].astype(float)
    strained = renderer.draw(x, tris, vertex_strain=np.full(len(x), 3.0))[at].astype(float)  # clipped to 1
    # The face looks straight at the light: full light, the colours themselves.
    assert np.allclose(relaxed, RELAXED, atol=2)
    assert np.allclose(strained, STRAINED, atol=2)
    half = renderer.draw(x, tris, vertex_strain=np.full(len(x), 0.5))[at].astype(float)
    assert np.allclose(half, (RELAXED + STRAINED) / 2, atol=2)


def test_soft_shadow_falls_away_from_the_light():
    x, tris = body("box")
    points = [(-0.4, 0.0, 0.0), (0.4, 0.0, 0.0)]
    frames = []
    for light in ((1.0, 0.0, 1.0), (-1.0, 0.0, 1.0)):  # the shadow reaches 0.4 beyond the side
        renderer = FrameRenderer3D(96, 96, camera="top", light_direction=light)
        frame = renderer.draw(x, tris).astype(int)
        frames.append([frame[pixel(renderer, p)].sum() for p in points])
    (left_shadowed, right_lit), (left_lit, right_shadowed) = frames
    assert left_shadowed < 0.7 * left_lit and right_shadowed < 0.7 * right_lit


def test_manipulators_goal_target_and_caption_are_drawn():
    x, tris = body("ball")
    renderer = FrameRenderer3D(128, 128, camera="top")
    plain = renderer.draw(x, tris)
    cylinder = renderer.draw(x, tris, manipulator=("cylinder", (0.6, 0.0, 0.0), 0.1, 0.2))
    top = pixel(renderer, (0.6, 0.0, 0.2))  # the middle of its top cap
    shade = renderer.ambient + (1 - renderer.ambient) * renderer.light[2]
    assert np.allclose(cylinder[top], np.array(MANIPULATOR) * shade, atol=2)
    sphere = renderer.draw(x, tris, manipulator=("sphere", (-0.6, 0.0, 0.1), 0.1))
    assert sphere[pixel(renderer, (-0.6, 0.0, 0.2))][0] > 150
    goal = renderer.draw(x, tris, goal_point=(0.5, 0.5, 0.0), goal_radius=0.1)
    ring = pixel(renderer, (0.5 + 0.09, 0.5, 0.0))
    assert tuple(goal[ring]) == (40, 150, 70)
    captioned = renderer.draw(x, tris, text="74 elements")
    assert np.any(captioned[:16, :80] != plain[:16, :80]) and np.array_equal(captioned[40:], plain[40:])

    grid = make_shape("box", 3, 6)
    target = {"grid": grid, "origin": (0.3, 0.3, 0.0), "voxel_size": VOXEL}
    hinted = renderer.draw(x, tris, target=target)
    changed = np.any(hinted != plain, axis=2)
    assert changed[pixel(renderer, (0.45, 0.45, 0.3))]
    assert not changed[pixel(renderer, (-0.6, -0.6, 0.0))]
    assert np.array_equal(renderer.draw(x, tris, target=target), hinted)  # the cached surface
    points, faces = voxel_surface(grid, target["origin"], VOXEL)
    assert np.array_equal(renderer.draw(x, tris, target={"positions": points, "triangles": faces}), hinted)


@pytest.mark.parametrize("preset", CAMERA_PRESETS)
@pytest.mark.parametrize("size", [(128, 128), (200, 120)])
def test_camera_presets_frame_the_whole_table(preset, size):
    renderer = FrameRenderer3D(*size, camera=preset, arena_half=0.8)
    corners = np.array([[x, y, 0.0] for x in (-0.8, 0.8) for y in (-0.8, 0.8)])
    pixels, depth = renderer.to_pixels(corners)
    assert np.all(depth > 0)
    assert np.all((pixels >= 0) & (pixels <= size)), pixels
    assert renderer._table.mean() > 0.15  # and it fills a fair part of the frame


def test_camera_forms_agree_and_none_is_the_default():
    x, tris = body("ball")
    as_dict = FrameRenderer3D(64, 64, camera={"eye": [1, -2, 2], "target": [0, 0, 0], "fov": 35})
    as_camera = FrameRenderer3D(64, 64, camera=Camera((1, -2, 2), (0, 0, 0), fov_deg=35))
    assert np.array_equal(as_dict.draw(x, tris), as_camera.draw(x, tris))
    assert camera_from(None) == camera_from("default")
    assert FrameRenderer3D(64, 64).camera == camera_from("default")
    frames = [FrameRenderer3D(64, 64, camera=p).draw(x, tris) for p in CAMERA_PRESETS]
    assert all(not np.array_equal(a, b) for i, a in enumerate(frames) for b in frames[i + 1:])


@pytest.mark.parametrize(
    "camera,match",
    [
        ("side", "preset 'side' is unknown"),
        (42, "type int"),
        ([0, 0, 3], "type list"),
        ({"eye": [0, 0, 1]}, "lacks"),
        ({"eye": [0, 0, 1], "target": [0, 0, 0], "zoom": 2}, "unknown keys"),
        ({"eye": [0, 0, 1], "target": [0, 0, 1]}, "differ"),
        ({"eye": [0, 0, 3], "target": [0, 0, 0]}, "parallel"),
        ({"eye": [0, 1], "target": [0, 0, 0]}, "eye must be 3 finite numbers"),
        ({"eye": [0, -1, 1], "target": [0, 0, np.nan]}, "target must be 3 finite"),
        ({"eye": [0, -1, 1], "target": [0, 0, 0], "fov": 0}, "fov"),
        ({"eye": [0, -1, 1], "target": [0, 0, 0], "fov": 179}, "fov"),
    ],
)
def test_bad_camera_values_name_camera_and_the_allowed_forms(camera, match):
    with pytest.raises(ValueError, match=match) as info:
        FrameRenderer3D(64, 64, camera=camera)
    message = str(info.value)
    assert message.startswith("camera") and "allowed" in message and "'top'" in message


@pytest.mark.parametrize(
    "call,match",
    [
        (lambda r, x, t: r.draw(x, t, manipulator=("cube", (0, 0, 0), 0.1)), "manipulator kind"),
        (lambda r, x, t: r.draw(x, t, manipulator=("sphere", (0, 0), 0.1)), "3 numbers"),
        (lambda r, x, t: r.draw(x, t, manipulator=("sphere", (0, 0, 0), -1)), "manipulator radius"),
        (lambda r, x, t: r.draw(x, t, vertex_strain=np.zeros(3)), "vertex_strain"),
        (lambda r, x, t: r.draw(x[:10], t), "triangles index"),
        (lambda r, x, t: r.draw(x[:, :2], t), "positions"),
        (lambda r, x, t: r.draw(x, t.astype(float)), "integer"),
        (lambda r, x, t: r.draw(x, t, goal_point=(0, 0, 0, 0)), "goal_point"),
        (lambda r, x, t: r.draw(x, t, goal_point=(0, 0), goal_radius="big"), "goal_radius"),
        (lambda r, x, t: r.draw(x, t, target={"grid": np.ones((2, 2, 2), bool)}), "target dict"),
    ],
)
def test_bad_draw_arguments(call, match):
    x, tris = body("ball")
    with pytest.raises(ValueError, match=match):
        call(FrameRenderer3D(32, 32), x, tris)


@pytest.mark.parametrize(
    "kwargs,match",
    [({"width": 8}, "width"), ({"height": 20.5}, "height"), ({"light_direction": (0, 0, -1)}, "light"),
     ({"ambient": 2.0}, "ambient"), ({"arena_half": 0}, "arena_half"), ({"smoothing": -1}, "smoothing")],
)
def test_bad_renderer_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FrameRenderer3D(**kwargs)


def test_pixels_and_table_points_round_trip_and_the_renderer_pickles():
    renderer = FrameRenderer3D(120, 90, camera="iso")
    for point in ((0.3, -0.4), (-0.7, 0.6)):
        (col, row), = renderer.to_pixels(np.array([*point, 0.0]))[0]
        assert renderer.table_point(col, row) == pytest.approx(point)
    assert renderer.table_point(0.0, -1000.0) is None  # far above the horizon
    x, tris = body("ball")
    copy = pickle.loads(pickle.dumps(renderer))
    assert np.array_equal(copy.draw(x, tris, text="a"), renderer.draw(x, tris, text="a"))


def test_non_finite_vertices_are_skipped_not_drawn_as_garbage():
    x, tris = body("ball")
    renderer = FrameRenderer3D(64, 64)
    broken = x.copy()
    broken[::7] = np.nan
    frame = renderer.draw(broken, tris, vertex_strain=np.full(len(x), np.nan))
    assert frame.shape == (64, 64, 3)


def test_vertex_strain_is_zero_under_rigid_motion_and_grows_with_stretch():
    mesh = build_mesh(make_shape("ball", 3, 8), voxel_size=VOXEL, grade=1)
    x = mesh.rest_positions
    axis, angle = np.array([1.0, 2.0, 2.0]) / 3.0, 0.8
    w, (qx, qy, qz) = math.cos(angle / 2), math.sin(angle / 2) * axis
    rotation = np.array([
        [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - w * qz), 2 * (qx * qz + w * qy)],
        [2 * (qx * qy + w * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - w * qx)],
        [2 * (qx * qz - w * qy), 2 * (qy * qz + w * qx), 1 - 2 * (qx * qx + qy * qy)],
    ])
    quaternions = np.tile([w, qx, qy, qz], (mesh.n_elements, 1))
    moved = x @ rotation.T + [0.3, -0.2, 0.1]
    assert np.allclose(vertex_strain_3d(mesh, moved, quaternions), 0.0, atol=1e-12)
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (mesh.n_elements, 1))
    small = vertex_strain_3d(mesh, x * [1.05, 1.0, 1.0], identity)
    large = vertex_strain_3d(mesh, x * [1.2, 1.0, 1.0], identity)
    assert small.shape == (mesh.n_vertices,)
    assert np.all(small > 0) and np.all(large > small)
    with pytest.raises(ValueError, match="rotations"):
        vertex_strain_3d(mesh, x, identity[:, :3])
    with pytest.raises(ValueError, match="3D mesh"):
        vertex_strain_3d(build_mesh(make_shape("ball", 2, 8)), x[:, :2], identity)


# --------------------------------------------------------------------------- voxeliser


def test_voxelising_a_mesh_on_its_own_voxel_grid_gives_the_voxels_back():
    for shape, size in (("ball", 8), ("ring", 10), ("lshape", 8), ("box", 5)):
        voxels = make_shape(shape, 3, size)
        mesh = build_mesh(voxels, voxel_size=VOXEL)
        grid = occupancy(mesh.rest_positions, surface_triangles(mesh.surface_faces), (0, 0, 0), VOXEL,
                         voxels.shape)
        assert np.array_equal(grid, voxels), shape
        points, faces = voxel_surface(voxels, (0.1, -0.2, 0.3), 0.02)
        assert np.array_equal(occupancy(points, faces, (0.1, -0.2, 0.3), 0.02, voxels.shape), voxels)
    # Random voxels: cavities, and cells that touch at an edge or a corner only.
    voxels = np.random.default_rng(0).random((9, 8, 7)) < 0.5
    points, faces = voxel_surface(voxels, (-0.3, 0.0, 0.0), 0.1)
    assert np.array_equal(occupancy(points, faces, (-0.3, 0.0, 0.0), 0.1, voxels.shape), voxels)


def test_unit_cube_fills_exactly_the_cells_whose_centre_it_holds():
    points, faces = voxel_surface(np.ones((1, 1, 1), bool), (0, 0, 0), 1.0)  # [0, 1]^3, 12 triangles
    assert faces.shape == (12, 3)
    origin, size, n = np.array([-0.2137, -0.1711, -0.1933]), 1.5 / 40, 40
    grid = occupancy(points, faces, origin, size, (n, n, n))
    centres = origin[:, None] + (np.arange(n) + 0.5) * size  # per axis
    inside = [np.count_nonzero((c > 0) & (c < 1)) for c in centres]
    assert grid.sum() == math.prod(inside)
    assert abs(grid.sum() * size**3 - 1.0) <= 3 * size  # each axis gains or loses < one cell


def test_columns_through_edges_and_vertices_count_once():
    # Cell centres on the lattice 0, 0.25, ..., 1: columns run through the cube's edges,
    # its corners and the diagonals its square faces are split along.
    points, faces = voxel_surface(np.ones((1, 1, 1), bool), (0, 0, 0), 1.0)
    grid = occupancy(points, faces, (-0.125, -0.125, -0.125), 0.25, (7, 7, 7))
    centres = -0.125 + (np.arange(7) + 0.5) * 0.25
    strictly_in = (centres > 0) & (centres < 1)
    strictly_out = (centres < 0) | (centres > 1)
    assert grid[np.ix_(strictly_in, strictly_in, strictly_in)].all()
    assert not grid[strictly_out].any() and not grid[:, strictly_out].any()
    assert not grid[:, :, strictly_out].any()
    # A column either holds the cube along its whole height or not at all: no leak.
    for i in range(7):
        for j in range(7):
            column = grid[i, j, strictly_in]
            assert column.all() or not column.any(), (i, j)


def test_overlapping_surfaces_count_their_union_and_non_finite_triangles_are_dropped():
    # Two closed cubes that overlap (as a body that has pushed into itself): the signed
    # crossings give winding 2 in the overlap, still inside, never a hole.
    first, faces = voxel_surface(np.ones((1, 1, 1), bool), (0, 0, 0), 1.0)
    points = np.concatenate([first, first + 0.5])
    both = np.concatenate([faces, faces + len(first)])
    frame = dict(origin=(-0.2, -0.2, -0.2), voxel_size=0.1, shape=(20, 20, 20))
    union = occupancy(first, faces, **frame) | occupancy(first + 0.5, faces, **frame)
    assert np.array_equal(occupancy(points, both, **frame), union)
    broken = points.copy()
    broken[len(first):] = np.nan  # the second cube diverged
    assert np.array_equal(occupancy(broken, both, **frame), occupancy(first, faces, **frame))


def test_triangulated_sphere_volume():
    radius = 0.5
    unit, faces = unit_sphere(3)
    points = radius * unit
    a, b, c = (points[faces[:, k]] for k in range(3))
    polyhedron = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6  # 0.86% under the sphere
    n = 48
    size = 1.2 / n
    grid = occupancy(points, faces, (-0.6 + 0.013, -0.6 + 0.007, -0.6 + 0.003), size, (n, n, n))
    volume = grid.sum() * size**3
    assert volume == pytest.approx(polyhedron, rel=1e-3)  # reached: 3e-4
    assert volume == pytest.approx(4 / 3 * math.pi * radius**3, rel=1.2e-2)  # reached: 8.9e-3


def test_points_inside_and_outside_a_ball():
    x, tris = body("ball", 10)  # 0.5 across, centred on (0, 0, 0.25)
    one_cell = dict(voxel_size=0.01, shape=(1, 1, 1))
    centre_of = lambda p: np.subtract(p, 0.005)  # noqa: E731 - the origin whose cell centre is p
    assert occupancy(x, tris, centre_of((0.0, 0.0, 0.25)), **one_cell)[0, 0, 0]
    assert occupancy(x, tris, centre_of((0.1, -0.1, 0.3)), **one_cell)[0, 0, 0]
    assert not occupancy(x, tris, centre_of((0.0, 0.0, 0.6)), **one_cell)[0, 0, 0]
    assert not occupancy(x, tris, centre_of((0.24, 0.24, 0.25)), **one_cell)[0, 0, 0]  # a corner


def test_grid_iou():
    a = np.zeros((4, 4, 4), bool)
    a[:2] = True
    b = np.zeros_like(a)
    b[1:3] = True
    assert grid_iou(a, a) == 1.0
    assert grid_iou(a, ~a) == 0.0
    assert grid_iou(a, b) == pytest.approx(1 / 3)
    assert grid_iou(np.zeros_like(a), np.zeros_like(a)) == 1.0
    with pytest.raises(ValueError, match="same shape"):
        grid_iou(a, a[:3])
    with pytest.raises(ValueError, match="bool"):
        grid_iou(a, a.astype(int))


@pytest.mark.parametrize(
    "kwargs,match",
    [({"voxel_size": 0.0}, "voxel_size"), ({"shape": (4, 4)}, "shape"), ({"shape": (4, 4, 0)}, "shape"),
     ({"origin": (0, 0)}, "origin"), ({"triangles": np.array([[0, 1, 99]])}, "triangles")],
)
def test_bad_occupancy_arguments(kwargs, match):
    points, faces = voxel_surface(np.ones((1, 1, 1), bool), (0, 0, 0), 1.0)
    args = dict(positions=points, triangles=faces, origin=(0, 0, 0), voxel_size=0.1, shape=(4, 4, 4))
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        occupancy(**args)
