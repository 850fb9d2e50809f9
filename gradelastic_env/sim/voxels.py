"""Binary voxel grids: primitives, PNG / .npy loaders and validation.

Layout: a grid is a ``numpy.ndarray`` of ``bool`` with 2 or 3 axes, indexed
``grid[x, y]`` or ``grid[x, y, z]`` (x first, y up). Voxel ``(i, j)`` occupies the
unit square ``[i, i+1] x [j, j+1]``; its centre is ``(i + 0.5, j + 0.5)``.

Every function here raises :class:`VoxelError` (a ``ValueError``) with a message
that names the problem, so the command line can print it as one line.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import ndimage

__all__ = [
    "VoxelError",
    "SHAPES",
    "make_shape",
    "load_png",
    "load_npy",
    "load_voxels",
    "validate_voxels",
    "face_components",
]


class VoxelError(ValueError):
    """Invalid voxel input: the message says what is wrong and what is allowed."""


def _grid_centre(n: int) -> float:
    return n / 2.0


def _centres(size: int, dim: int) -> list[np.ndarray]:
    """Voxel-centre coordinates of a ``size**dim`` grid, broadcastable per axis."""
    axis = np.arange(size) + 0.5
    return np.meshgrid(*([axis] * dim), indexing="ij", sparse=True)


def ball(size: int, dim: int) -> np.ndarray:
    """Voxels whose centres lie within ``size/2`` of the grid centre."""
    c = _grid_centre(size)
    r2 = sum((a - c) ** 2 for a in _centres(size, dim))
    return r2 <= (size / 2.0) ** 2


def box(size: int, dim: int) -> np.ndarray:
    """A full ``size**dim`` block."""
    return np.ones((size,) * dim, dtype=bool)


def ring(size: int, dim: int) -> np.ndarray:
    """2D: an annulus of outer radius ``size/2`` and inner radius ``size/4``.

    3D: a torus in the x-y plane, tube radius ``size/8`` around a circle of radius
    ``3 size/8``, in a ``size x size x (size/4 + 2)`` grid so the tube fits.
    """
    c = _grid_centre(size)
    if dim == 2:
        x, y = _centres(size, 2)
        r2 = (x - c) ** 2 + (y - c) ** 2
        return (r2 <= (size / 2.0) ** 2) & (r2 > (size / 4.0) ** 2)
    tube = size / 8.0
    depth = max(2, int(np.ceil(2 * tube)) + 2)
    axis = np.arange(size) + 0.5
    x, y, z = np.meshgrid(axis, axis, np.arange(depth) + 0.5, indexing="ij", sparse=True)
    rho = np.sqrt((x - c) ** 2 + (y - c) ** 2)
    return (rho - 3.0 * size / 8.0) ** 2 + (z - depth / 2.0) ** 2 <= tube**2


def lshape(size: int, dim: int) -> np.ndarray:
    """A ``size``-wide block with one quadrant (octant pair in 3D) removed."""
    grid = np.ones((size,) * dim, dtype=bool)
    half = size // 2
    if dim == 2:
        grid[half:, half:] = False
    else:
        grid[half:, half:, :] = False
    return grid


def star(size: int, dim: int) -> np.ndarray:
    """A five-pointed star (2D only): radius ``size/2`` at the tips, ``size/5`` inside."""
    if dim != 2:
        raise VoxelError(f"shape 'star' exists in 2D only, got dim={dim}")
    c = _grid_centre(size)
    x, y = _centres(size, 2)
    dx, dy = x - c, y - c
    angle = np.arctan2(dy, dx) - np.pi / 2.0
    r = np.hypot(dx, dy)
    outer, inner = size / 2.0, size / 5.0
    # Distance to the star's edge along each ray: linear interpolation between tip
    # and notch in polar coordinates gives straight-ish arms.
    sector = 2.0 * np.pi / 5.0
    phase = np.abs(((angle + sector / 2.0) % sector) - sector / 2.0) / (sector / 2.0)
    edge = outer + (inner - outer) * phase
    return r <= edge


SHAPES = {"ball": ball, "box": box, "ring": ring, "lshape": lshape, "star": star}


def make_shape(name: str, dim: int, size: int) -> np.ndarray:
    """Voxels of the primitive ``name`` in ``dim`` dimensions, ``size`` voxels across."""
    if name not in SHAPES:
        raise VoxelError(f"unknown shape {name!r}; allowed: {', '.join(sorted(SHAPES))}")
    if dim not in (2, 3):
        raise VoxelError(f"dim must be 2 or 3, got {dim!r}")
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 2:
        raise VoxelError(f"size must be an integer >= 2, got {size!r}")
    grid = SHAPES[name](int(size), dim)
    return validate_voxels(grid)


def validate_voxels(grid, threshold: float | None = None) -> np.ndarray:
    """Check a grid and return it as a C-contiguous ``bool`` array.

    ``grid`` must have 2 or 3 axes, each of length >= 1, and at least one filled
    voxel. A ``bool`` grid, or a numeric grid of 0s and 1s, is taken as is; any
    other numeric grid needs ``threshold`` (material where ``value >= threshold``).
    """
    arr = np.asarray(grid)
    if arr.ndim not in (2, 3):
        raise VoxelError(f"voxel grid must have 2 or 3 dimensions, got {arr.ndim} (shape {arr.shape})")
    if min(arr.shape) < 1:
        raise VoxelError(f"voxel grid is empty (shape {arr.shape})")
    if arr.dtype == bool:
        if threshold is not None:
            raise VoxelError("threshold applies to scalar volumes, but the grid is already boolean")
        out = arr
    elif np.issubdtype(arr.dtype, np.number):
        if threshold is not None:
            if not np.isfinite(threshold):
                raise VoxelError(f"threshold must be a finite number, got {threshold!r}")
            out = arr >= threshold
        else:
            if not np.all(np.isin(arr, (0, 1))):
                raise VoxelError(
                    "voxel grid is not binary (values other than 0 and 1); "
                    "pass threshold=T (material where value >= T)"
                )
            out = arr != 0
    else:
        raise VoxelError(f"voxel grid must be boolean or numeric, got dtype {arr.dtype}")
    if not out.any():
        raise VoxelError("voxel grid has no filled voxel")
    return np.ascontiguousarray(out, dtype=bool)


def load_png(path: str | Path) -> np.ndarray:
    """A 2D mask from a PNG: material where the alpha channel (if any) or the grey
    value is >= 128. The image is flipped so that its top row has the largest y."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    try:
        with Image.open(path) as img:
            img.load()
            if "A" in img.getbands():
                values = np.asarray(img.getchannel("A"))
            else:
                values = np.asarray(img.convert("L"))
    except FileNotFoundError:
        raise VoxelError(f"voxel file not found: {path}") from None
    except (UnidentifiedImageError, OSError) as exc:
        raise VoxelError(f"cannot read PNG {path}: {exc}") from None
    mask = values >= 128
    # Image rows run top to bottom; the grid is indexed [x, y] with y up.
    return validate_voxels(np.ascontiguousarray(mask[::-1].T))


def load_npy(path: str | Path, threshold: float | None = None) -> np.ndarray:
    """A 2D or 3D grid from a ``.npy`` array, indexed ``[x, y(, z)]``: non-zero is
    material for a binary array, ``value >= threshold`` for a scalar volume."""
    path = Path(path)
    try:
        arr = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise VoxelError(f"voxel file not found: {path}") from None
    except (ValueError, OSError, EOFError) as exc:
        raise VoxelError(f"cannot read .npy {path}: {exc}") from None
    return validate_voxels(arr, threshold=threshold)


def load_voxels(path: str | Path, threshold: float | None = None) -> np.ndarray:
    """Load a ``.png`` mask or a ``.npy`` array, chosen by the file's suffix."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".png":
        if threshold is not None:
            raise VoxelError("threshold applies to .npy volumes, not to PNG masks")
        return load_png(path)
    if suffix == ".npy":
        return load_npy(path, threshold=threshold)
    raise VoxelError(f"unsupported voxel file {path.name!r}; allowed suffixes: .png, .npy")


def face_components(grid: np.ndarray) -> tuple[np.ndarray, int]:
    """Label the face-connected pieces of a grid: (labels from 0, -1 empty; count)."""
    structure = ndimage.generate_binary_structure(grid.ndim, 1)
    labels, count = ndimage.label(grid, structure=structure)
    return labels.astype(np.int64) - 1, int(count)
