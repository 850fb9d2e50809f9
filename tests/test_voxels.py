"""Voxel primitives, loaders and their error messages."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from gradelastic_env.sim.voxels import (
    SHAPES,
    VoxelError,
    load_npy,
    load_png,
    load_voxels,
    make_shape,
    validate_voxels,
)


def test_ball_of_size_10_has_552_voxels():
    assert make_shape("ball", 3, 10).sum() == 552
    disk = make_shape("ball", 2, 10)
    assert disk.shape == (10, 10) and disk[5, 5] and not disk[0, 0]


@pytest.mark.parametrize("name", sorted(SHAPES))
@pytest.mark.parametrize("dim", [2, 3])
def test_primitives_are_boolean_and_filled(name, dim):
    if name == "star" and dim == 3:
        with pytest.raises(VoxelError, match="2D only"):
            make_shape(name, dim, 12)
        return
    grid = make_shape(name, dim, 12)
    assert grid.dtype == bool and grid.ndim == dim and grid.any()
    assert grid.shape[0] == 12


def test_shape_details():
    ring = make_shape("ring", 2, 20)
    assert not ring[10, 10] and ring[10, 1]  # a hole in the middle
    torus = make_shape("ring", 3, 24)
    assert not torus[12, 12].any() and torus.any(axis=2)[12, 2]
    l2 = make_shape("lshape", 2, 8)
    assert l2.sum() == 64 - 16 and not l2[7, 7] and l2[0, 7]
    assert make_shape("box", 3, 4).sum() == 64
    star = make_shape("star", 2, 40)
    assert star[20, 38] and not star[38, 38]


@pytest.mark.parametrize(
    "args,match",
    [
        (("blob", 2, 8), "unknown shape 'blob'; allowed: ball, box, lshape, ring, star"),
        (("ball", 4, 8), "dim must be 2 or 3"),
        (("ball", 2, 1), "size must be an integer >= 2"),
        (("ball", 2, 2.5), "size must be an integer >= 2"),
    ],
)
def test_make_shape_errors(args, match):
    with pytest.raises(VoxelError, match=match):
        make_shape(*args)


@pytest.mark.parametrize(
    "grid,kwargs,match",
    [
        (np.zeros((4, 4), bool), {}, "no filled voxel"),
        (np.ones(5, bool), {}, "2 or 3 dimensions"),
        (np.ones((2, 2, 2, 2), bool), {}, "2 or 3 dimensions"),
        (np.ones((0, 3), bool), {}, "empty"),
        (np.full((3, 3), 0.5), {}, "not binary"),
        (np.array([["a", "b"]]), {}, "boolean or numeric"),
        (np.ones((2, 2), bool), {"threshold": 0.5}, "already boolean"),
        (np.ones((2, 2)), {"threshold": float("nan")}, "finite"),
    ],
)
def test_validate_errors(grid, kwargs, match):
    with pytest.raises(VoxelError, match=match):
        validate_voxels(grid, **kwargs)


def test_validate_accepts_binary_numbers_and_thresholds():
    assert validate_voxels(np.array([[0, 1], [1, 1]])).sum() == 3
    ct = np.linspace(0, 1, 27).reshape(3, 3, 3)
    assert validate_voxels(ct, threshold=0.5).sum() == int((ct >= 0.5).sum())


def test_png_grey_and_alpha(tmp_path):
    grey = np.zeros((4, 6), dtype=np.uint8)  # rows = y from the top, cols = x
    grey[0, :2] = 200  # top-left corner
    grey[3, 5] = 127  # below the cut: empty
    Image.fromarray(grey).save(tmp_path / "g.png")
    mask = load_png(tmp_path / "g.png")
    assert mask.shape == (6, 4)  # [x, y]
    assert mask[0, 3] and mask[1, 3] and mask.sum() == 2  # top row has the largest y
    rgba = np.zeros((3, 3, 4), dtype=np.uint8)
    rgba[..., :3] = 255  # white everywhere, material only where opaque
    rgba[1, 1, 3] = 255
    Image.fromarray(rgba).save(tmp_path / "a.png")
    assert load_voxels(tmp_path / "a.png").sum() == 1


def test_npy_binary_and_threshold(tmp_path):
    arr = np.zeros((4, 4, 4))
    arr[1:3, 1:3, 1:3] = 1
    np.save(tmp_path / "b.npy", arr)
    assert load_npy(tmp_path / "b.npy").sum() == 8
    ct = np.random.default_rng(0).normal(size=(5, 5, 5))
    np.save(tmp_path / "ct.npy", ct)
    with pytest.raises(VoxelError, match="threshold=T"):
        load_voxels(tmp_path / "ct.npy")
    assert load_voxels(tmp_path / "ct.npy", threshold=0.0).sum() == int((ct >= 0).sum())


def test_loader_errors(tmp_path):
    with pytest.raises(VoxelError, match="not found"):
        load_voxels(tmp_path / "missing.npy")
    (tmp_path / "junk.png").write_bytes(b"not a png at all")
    with pytest.raises(VoxelError, match="cannot read PNG"):
        load_voxels(tmp_path / "junk.png")
    (tmp_path / "junk.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(VoxelError, match="cannot read .npy"):
        load_voxels(tmp_path / "junk.npy")
    with pytest.raises(VoxelError, match="allowed suffixes: .png, .npy"):
        load_voxels(tmp_path / "shape.stl")
    np.save(tmp_path / "empty.npy", np.zeros((3, 3)))
    with pytest.raises(VoxelError, match="no filled voxel"):
        load_voxels(tmp_path / "empty.npy")
    with pytest.raises(VoxelError, match="not to PNG"):
        load_voxels(tmp_path / "junk.png", threshold=1.0)
