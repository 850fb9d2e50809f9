"""Frames of a 2D scene as ``(H, W, 3) uint8`` arrays, drawn with Pillow.

Elements are filled and shaded by their strain (the relative distance of their
vertices from the goal shape), the surface loops drawn over them, then the rigid
circle, the goal point or target outline, and the arena walls. Headless: nothing
here opens a window; ``gradelastic_env.envs.viewer`` shows these frames in a pygame
window for ``render_mode="human"``. Imported only when a render mode asks for it.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from ..sim.mesh import Mesh

__all__ = ["FrameRenderer", "element_strain_2d"]

BACKGROUND = (238, 236, 228)
ARENA = (250, 249, 245)
WALL = (60, 60, 60)
SURFACE = (40, 40, 60)
MANIPULATOR = (200, 60, 50)
GOAL = (40, 150, 70)
# Strain colour ramp: relaxed blue-grey to stretched orange-red.
RELAXED = np.array([110, 150, 200], dtype=np.float64)
STRAINED = np.array([240, 120, 40], dtype=np.float64)


def element_strain_2d(mesh: Mesh, x: np.ndarray) -> np.ndarray:
    """Per-element strain ``sqrt(sum |p_i - R q_i|^2 / sum |q_i|^2)`` in 2D.

    ``R`` is the element's best rotation (the model's closed form), so a rigid
    motion has zero strain. Vectorised NumPy: a frame costs a few bincounts.
    """
    entry = mesh.entry_element
    n = mesh.n_elements
    counts = np.diff(mesh.element_offsets)
    xe = x[mesh.element_vertices]
    centre = np.stack(
        [np.bincount(entry, weights=xe[:, k], minlength=n) for k in range(2)], axis=1
    ) / counts[:, None]
    p = xe - centre[entry]
    q = mesh.element_rest_offsets
    s = np.bincount(entry, weights=p[:, 1] * q[:, 0] - p[:, 0] * q[:, 1], minlength=n)
    c = np.bincount(entry, weights=p[:, 0] * q[:, 0] + p[:, 1] * q[:, 1], minlength=n)
    theta = np.arctan2(s, c)
    cos, sin = np.cos(theta)[entry], np.sin(theta)[entry]
    gx = cos * q[:, 0] - sin * q[:, 1]
    gy = sin * q[:, 0] + cos * q[:, 1]
    residual = np.bincount(entry, weights=(p[:, 0] - gx) ** 2 + (p[:, 1] - gy) ** 2, minlength=n)
    rest = np.bincount(entry, weights=(q**2).sum(axis=1), minlength=n)
    return np.sqrt(residual / rest)


class FrameRenderer:
    """Draws a 2D scene into an RGB array.

    Args:
        mesh: the body's 2D mesh (element lists and surface loops).
        bounds: ``(xmin, xmax, ymin, ymax)`` of the arena in world units.
        width, height: frame size in pixels.
        strain_scale: strain that gets the full "strained" colour.
    """

    def __init__(
        self,
        mesh: Mesh,
        bounds: tuple[float, float, float, float],
        width: int = 400,
        height: int = 400,
        strain_scale: float = 0.25,
    ):
        if mesh.dim != 2:
            raise ValueError(f"frames are drawn for 2D meshes, got dim={mesh.dim}")
        for name, value in (("width", width), ("height", height)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 16:
                raise ValueError(f"render {name} must be an integer >= 16, got {value!r}")
        self.mesh = mesh
        self.bounds = tuple(float(b) for b in bounds)
        self.width, self.height = int(width), int(height)
        self.strain_scale = float(strain_scale)
        xmin, xmax, ymin, ymax = self.bounds
        # One scale for both axes keeps circles round; the arena is centred.
        self.scale = min((self.width - 4) / (xmax - xmin), (self.height - 4) / (ymax - ymin))
        self.offset = np.array(
            [
                (self.width - self.scale * (xmax - xmin)) / 2 - self.scale * xmin,
                (self.height + self.scale * (ymax - ymin)) / 2 + self.scale * ymin,
            ]
        )
        # Each loop closed by repeating its first vertex, for a polyline.
        self._closed_loops = [np.append(loop, loop[0]) for loop in mesh.surface_loops()]
        offsets = mesh.element_offsets.tolist()
        self._element_bounds = list(zip(offsets[:-1], offsets[1:]))
        self._static = None

    def to_pixels(self, points: np.ndarray) -> np.ndarray:
        """World coordinates ``(n, 2)`` to pixel coordinates (y down)."""
        points = np.asarray(points, dtype=np.float64)
        return np.stack(
            [self.offset[0] + self.scale * points[..., 0], self.offset[1] - self.scale * points[..., 1]],
            axis=-1,
        )

    def to_world(self, pixels: np.ndarray) -> np.ndarray:
        """Pixel coordinates (y down) back to world coordinates."""
        pixels = np.asarray(pixels, dtype=np.float64)
        return np.stack(
            [(pixels[..., 0] - self.offset[0]) / self.scale, (self.offset[1] - pixels[..., 1]) / self.scale],
            axis=-1,
        )

    def draw(
        self,
        x: np.ndarray,
        manipulator: np.ndarray,
        radius: float,
        goal: np.ndarray | None = None,
        goal_radius: float = 0.0,
        target_outline: np.ndarray | None = None,
        text: str | None = None,
    ) -> np.ndarray:
        """The frame for vertex positions ``x (V, 2)`` as ``(H, W, 3) uint8``."""
        img = self._background(text).copy()
        draw = ImageDraw.Draw(img)
        if target_outline is not None:
            pts = self.to_pixels(target_outline)
            draw.polygon(pts.ravel().tolist(), outline=GOAL, width=2)
        if goal is not None:
            c = self.to_pixels(goal)
            r = max(goal_radius * self.scale, 3.0)
            draw.ellipse([c[0] - r, c[1] - r, c[0] + r, c[1] + r], outline=GOAL, width=2)
            draw.line([c[0] - 4, c[1], c[0] + 4, c[1]], fill=GOAL, width=2)
            draw.line([c[0], c[1] - 4, c[0], c[1] + 4], fill=GOAL, width=2)

        pixels = self.to_pixels(x)
        strain = element_strain_2d(self.mesh, x)
        shade = np.clip(strain / self.strain_scale, 0.0, 1.0)[:, None]
        colours = ((1.0 - shade) * RELAXED + shade * STRAINED).astype(np.uint8)
        vertices = self.mesh.element_vertices
        edge = tuple(int(v) for v in (0.75 * RELAXED).astype(np.uint8))
        flat = pixels[vertices].ravel().tolist()  # x0, y0, x1, y1, ... per entry
        fills = [tuple(c) for c in colours.tolist()]
        for e, (start, stop) in enumerate(self._element_bounds):
            draw.polygon(flat[2 * start : 2 * stop], fill=fills[e], outline=edge)
        for loop in self._closed_loops:
            draw.line(pixels[loop].ravel().tolist(), fill=SURFACE, width=2)

        c = self.to_pixels(manipulator)
        r = radius * self.scale
        draw.ellipse([c[0] - r, c[1] - r, c[0] + r, c[1] + r], fill=MANIPULATOR, outline=WALL)
        return np.asarray(img, dtype=np.uint8)

    def _background(self, text: str | None) -> Image.Image:
        """The arena, walls and caption: static, so drawn once per caption."""
        if self._static is None or self._static[0] != text:
            img = Image.new("RGB", (self.width, self.height), BACKGROUND)
            draw = ImageDraw.Draw(img)
            xmin, xmax, ymin, ymax = self.bounds
            corners = self.to_pixels(np.array([[xmin, ymax], [xmax, ymin]]))
            draw.rectangle([tuple(corners[0]), tuple(corners[1])], fill=ARENA, outline=WALL, width=2)
            if text:
                draw.text((6, 4), text, fill=(20, 20, 20))
            self._static = (text, img)
        return self._static[1]
