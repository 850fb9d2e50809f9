"""Frame drawing: strain shading, coordinate transforms, argument checks."""

from __future__ import annotations

import numpy as np
import pytest

from gradelastic_env.envs.render import FrameRenderer, element_strain_2d
from gradelastic_env.sim.mesh import build_mesh
from gradelastic_env.sim.voxels import make_shape


def test_strain_is_zero_under_rigid_motion_and_grows_with_stretch():
    mesh = build_mesh(make_shape("star", 2, 24), grade=1)
    x = mesh.rest_positions
    c, s = np.cos(0.7), np.sin(0.7)
    moved = x @ np.array([[c, s], [-s, c]]) + np.array([3.0, -1.0])
    assert np.allclose(element_strain_2d(mesh, moved), 0.0, atol=1e-12)
    small = element_strain_2d(mesh, x * np.array([1.05, 1.0]))
    large = element_strain_2d(mesh, x * np.array([1.2, 1.0]))
    assert np.all(small > 0) and np.all(large > small)


def test_pixels_round_trip_and_arena_fits_the_frame():
    mesh = build_mesh(make_shape("ball", 2, 8), voxel_size=0.05)
    r = FrameRenderer(mesh, (-1, 1, -1, 1), 300, 200)
    pts = np.array([[-1.0, -1.0], [1.0, 1.0], [0.25, -0.5]])
    pix = r.to_pixels(pts)
    assert np.allclose(r.to_world(pix), pts)
    assert np.all(pix[:2, 0] >= 0) and np.all(pix[:2, 0] <= 300)
    assert np.all(pix[:2, 1] >= 0) and np.all(pix[:2, 1] <= 200)
    assert pix[1, 1] < pix[0, 1]  # y up in the world is up in the picture


def test_frame_shows_body_and_manipulator():
    mesh = build_mesh(make_shape("ball", 2, 16), voxel_size=0.025)
    r = FrameRenderer(mesh, (-1, 1, -1, 1), 128, 128)
    empty = r.draw(mesh.rest_positions + 5.0, np.array([5.0, 5.0]), 0.1)  # all off-frame
    frame = r.draw(mesh.rest_positions - 0.2, np.array([0.5, 0.5]), 0.1, goal=np.array([-0.5, 0.5]))
    assert frame.shape == (128, 128, 3) and frame.dtype == np.uint8
    changed = np.any(frame != empty, axis=2)
    assert changed.sum() > 200
    centre = r.to_pixels(np.array([0.5, 0.5])).astype(int)
    assert tuple(frame[centre[1], centre[0]]) == (200, 60, 50)  # the circle's colour


@pytest.mark.parametrize("kwargs,match", [({"width": 8}, "width"), ({"height": 2.5}, "height")])
def test_bad_frame_sizes(kwargs, match):
    mesh = build_mesh(make_shape("ball", 2, 8))
    with pytest.raises(ValueError, match=match):
        FrameRenderer(mesh, (-1, 1, -1, 1), **kwargs)
    with pytest.raises(ValueError, match="2D"):
        FrameRenderer(build_mesh(make_shape("ball", 3, 6)), (-1, 1, -1, 1))
