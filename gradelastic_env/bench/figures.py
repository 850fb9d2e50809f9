"""Pictures of 2D meshes (matplotlib, headless): elements coloured by level, the
surface loops drawn over them, vertices dotted. Imported only when a picture is
asked for."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..extras import require
from ..sim.mesh import Mesh


def save_mesh_png(mesh: Mesh, path: str | Path, dpi: int = 150) -> Path:
    """Draw a 2D mesh into a PNG file and return its path."""
    if mesh.dim != 2:
        raise ValueError(f"a mesh picture needs a 2D mesh, got dim={mesh.dim}")
    matplotlib = require("matplotlib", "a mesh picture")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection, PolyCollection

    x = mesh.rest_positions
    polygons = [x[mesh.element(e)] for e in range(mesh.n_elements)]
    levels = mesh.element_level
    cmap = plt.get_cmap("viridis", max(int(levels.max()) + 1, 2))
    extent = np.ptp(x, axis=0).max()
    size = float(np.clip(extent / 12.0, 4.0, 14.0))
    fig, ax = plt.subplots(figsize=(size, size))
    ax.add_collection(
        PolyCollection(polygons, facecolors=cmap(levels), edgecolors="0.15", linewidths=0.6)
    )
    loops = [np.vstack([x[loop], x[loop[:1]]]) for loop in mesh.surface_loops()]
    ax.add_collection(LineCollection(loops, colors="crimson", linewidths=1.6))
    ax.plot(x[:, 0], x[:, 1], ".", color="black", markersize=max(1.0, 6.0 - extent / 20.0))
    for level in range(int(levels.max()) + 1):
        count = int((levels == level).sum())
        ax.plot([], [], "s", color=cmap(level), label=f"level {level}: {count} elements")
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    s = mesh.summary()
    ax.set_title(
        f"{s['voxels']} voxels -> {s['elements']} elements, {s['vertices']} vertices "
        f"(grade {mesh.grade}, max level {mesh.max_level})"
    )
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.margins(0.03)
    path = Path(path)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path
