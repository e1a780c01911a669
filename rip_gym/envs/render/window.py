"""Layer 3: a window that shows frames at a given rate."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rip_gym.envs.render.draw import check_frame

__all__ = ["Window"]


class Window:
    """Shows frames in a window made on first use; `pg` is the pygame module."""

    def __init__(self, pg: Any) -> None:
        self.pg = pg
        self._window: Any = None
        self._clock: Any = None
        self._closed_by_user = False

    def show(self, frame: np.ndarray, fps: float) -> None:
        """Show a frame in a window, paced to at most ``fps`` frames per second.

        The window is made on first use (and re-made if the frame size changes).
        Once the user closes it, further calls do nothing until [`close`][rip_gym.envs.render.window.Window.close].

        Parameters
        ----------
        frame : np.ndarray
            uint8 RGB array of shape (height, width, 3).
        fps : float
            Target frame rate (> 0).

        Raises
        ------
        ValueError
            If the frame is not a uint8 (h, w, 3) array or fps is not positive.
        """
        check_frame(frame, "frame")
        if not math.isfinite(fps) or fps <= 0:
            raise ValueError(f"fps must be a positive finite number, got {fps!r}")
        if self._closed_by_user:
            return
        pg = self.pg
        h, w = frame.shape[:2]
        if self._window is None or self._window.get_size() != (w, h):
            pg.display.init()
            self._window = pg.display.set_mode((w, h))
            pg.display.set_caption("rip-gym: rotary inverted pendulum")
            self._clock = pg.time.Clock()
        image = pg.image.frombuffer(np.ascontiguousarray(frame), (w, h), "RGB")
        self._window.blit(image, (0, 0))
        pg.display.flip()
        # Handling events keeps the window responsive and lets the user close it.
        if pg.event.get(pg.QUIT):
            self.close()
            self._closed_by_user = True
            return
        self._clock.tick(fps)

    def close(self) -> None:
        """Close the window, if one is open; frames can still be drawn after."""
        if self._window is not None:
            # display.quit, not pygame.quit: the latter would also shut the font
            # module that off-screen frames still use.
            self.pg.display.quit()
        self._window = None
        self._clock = None
        self._closed_by_user = False
