"""A pygame window that shows rendered frames (``render_mode="human"``) and reads
the mouse (``gradelastic play``). Imported only when a window is asked for."""

from __future__ import annotations

import os

import numpy as np

from ..extras import require

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")


class Viewer:
    """A window of ``width x height`` pixels refreshed at most ``fps`` times a second."""

    def __init__(self, width: int, height: int, fps: int, title: str = "gradelastic_env"):
        pygame = require("pygame", "render_mode='human' (a window)")

        self._pygame = pygame
        pygame.init()
        pygame.display.init()
        self.screen = pygame.display.set_mode((width, height))
        pygame.display.set_caption(title)
        self.clock = pygame.time.Clock()
        self.fps = fps
        self.closed = False
        self.mouse_down = False
        self.wheel = 0  # notches the mouse wheel turned up (down: negative) in all

    def poll(self) -> None:
        """Handle window events: closing, mouse buttons, the mouse wheel."""
        pg = self._pygame
        for event in pg.event.get():
            if event.type == pg.QUIT or (event.type == pg.KEYDOWN and event.key == pg.K_ESCAPE):
                self.closed = True
            elif event.type == pg.MOUSEBUTTONDOWN:
                self.mouse_down = True
            elif event.type == pg.MOUSEBUTTONUP:
                self.mouse_down = False
            elif event.type == pg.MOUSEWHEEL:
                self.wheel += int(event.y)

    def mouse(self) -> np.ndarray:
        """Mouse position in window pixels ``(x, y)``, y down."""
        return np.array(self._pygame.mouse.get_pos(), dtype=np.float64)

    def show(self, frame: np.ndarray) -> None:
        """Draw an ``(H, W, 3) uint8`` frame and wait for the frame rate."""
        if self.closed:
            return
        self.poll()
        surface = self._pygame.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1)))
        self.screen.blit(surface, (0, 0))
        self._pygame.event.pump()
        self._pygame.display.flip()
        self.clock.tick(self.fps)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
        self._pygame.display.quit()
        self._pygame.quit()
