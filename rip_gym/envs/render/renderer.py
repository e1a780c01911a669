"""Layer 3: the renderer: the scene, the torque strip and the clock in one frame, and its window."""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
import numpy.typing as npt

from rip_gym.envs.render.camera import Camera
from rip_gym.envs.render.draw import RGB, Canvas
from rip_gym.envs.render.hud import Hud, strip_height
from rip_gym.envs.render.scene import Scene
from rip_gym.envs.render.window import Window

__all__ = ["Renderer"]


class Renderer:
    """Draws the Furuta pendulum in perspective and optionally shows it in a window.

    Parameters
    ----------
    l1, l2 : float
        Arm and pendulum lengths (m), e.g. 0.169 and 0.162.
    torque_limit : float
        Torque (N·m) drawn as a full-length indicator; larger torques are clipped.
    width, height : int, default 500
        Frame size in pixels.

    Raises
    ------
    ValueError
        If a length or the torque limit is not a positive finite number, or the frame
        is smaller than 64×64 pixels.
    ImportError
        If pygame is not installed.

    Notes
    -----
    The camera is fixed, above the arm's plane and to its side, looking down
    `CAMERA_ELEVATION_DEG` degrees; the scene is scaled to fill the frame above
    a strip at the bottom that holds the torque bar. The colours are class
    attributes so that tests and overlays can find the parts in a frame: the
    interiors of the parts are filled with exactly these colours.
    """

    BACKGROUND_COLOR: RGB = (250, 250, 250)
    GROUND_COLOR: RGB = (232, 233, 236)
    SWEEP_COLOR: RGB = (190, 192, 200)
    SHADOW_COLOR: RGB = (212, 213, 218)
    BASE_COLOR: RGB = (70, 72, 80)
    COLUMN_COLOR: RGB = (105, 108, 118)
    COLUMN_TOP_COLOR: RGB = (150, 153, 163)
    ARM_COLOR: RGB = (31, 119, 180)
    PENDULUM_COLOR: RGB = (214, 39, 40)
    BOB_COLOR: RGB = (140, 20, 24)
    TORQUE_COLOR: RGB = (255, 127, 14)
    HUD_COLOR: RGB = (150, 150, 150)
    TEXT_COLOR: RGB = (40, 40, 40)

    CAMERA_ELEVATION_DEG: float = 25.0
    # Seen from this azimuth the arm at θ1 = 0 points right and slightly away from
    # the viewer, and the positive θ1 direction (counter-clockwise from above)
    # moves right at the front of the base, as the torque bar does.
    CAMERA_AZIMUTH_DEG: float = -60.0

    def __init__(
        self, l1: float, l2: float, torque_limit: float, width: int = 500, height: int = 500
    ) -> None:
        for name, value in (("l1", l1), ("l2", l2), ("torque_limit", torque_limit)):
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        for name, value in (("width", width), ("height", height)):
            if not isinstance(value, (int, np.integer)) or value < 64:
                raise ValueError(f"{name} must be an integer >= 64, got {value!r}")
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame
        import pygame.gfxdraw  # noqa: F401  (Canvas draws with it)

        self.l1, self.l2, self.torque_limit = float(l1), float(l2), float(torque_limit)
        self.width, self.height = int(width), int(height)
        # The pendulum swings in the arm's tangent plane, so no part gets farther
        # than hypot(l1, l2) from the axis; the ground lies below the lowest point the
        # pendulum can reach.
        z_ground = -1.25 * self.l2
        self._camera = Camera(
            self.l1, self.l2, z_ground, (self.width, self.height), strip_height(self.height),
            self.CAMERA_ELEVATION_DEG, self.CAMERA_AZIMUTH_DEG,
        )  # fmt: skip
        self._canvas = Canvas(pygame, self.width, self.height)
        self._scene = Scene(
            self.l1, self.l2, z_ground, self._camera, self._canvas, self, self.CAMERA_AZIMUTH_DEG
        )
        self._hud = Hud(pygame, self.width, self.height, self)
        self._window = Window(pygame)

    def __getstate__(self) -> dict[str, Any]:
        # pygame's modules, Surfaces and fonts neither copy nor pickle: a copy is made
        # anew from the arguments (without the window, which it opens on first show).
        return {"args": (self.l1, self.l2, self.torque_limit, self.width, self.height)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(*state["args"])

    def project(self, points: npt.ArrayLike) -> np.ndarray:
        """Pixel coordinates of world points.

        Parameters
        ----------
        points : array_like
            World coordinates (m), shape (..., 3).

        Returns
        -------
        np.ndarray
            Shape (..., 2): column (x, rightwards) and row (y, downwards) in pixels,
            as floats, in the frames this renderer makes.
        """
        return self._camera.project(points)

    def frame(self, theta1: float, theta2: float, torque: float, time: float | None = None) -> np.ndarray:
        """Draw one frame.

        Parameters
        ----------
        theta1, theta2 : float
            Arm and pendulum angles (rad); θ2 = +π/2 is upright, -π/2 hanging.
        torque : float
            Motor torque (N·m); shown as ``torque / torque_limit`` clipped to ±1 by a
            bar at the bottom (rightwards is positive) and an arc arrow around the
            base (counter-clockwise from above is positive, the direction of θ1).
        time : float, optional
            If given, printed as ``t = ... s`` in the top-left corner.

        Returns
        -------
        np.ndarray
            uint8 RGB array of shape (height, width, 3).

        Raises
        ------
        ValueError
            If an angle, the torque or the time is not finite.
        """
        values = {"theta1": theta1, "theta2": theta2, "torque": torque}
        if time is not None:
            values["time"] = time
        for name, value in values.items():
            if not math.isfinite(float(value)):
                raise ValueError(f"{name} must be finite, got {value!r}")
        theta1, theta2, torque = float(theta1), float(theta2), float(torque)
        surf = self._canvas.surface
        surf.blit(self._scene.background, (0, 0))
        u = max(-1.0, min(1.0, torque / self.torque_limit))
        self._scene.draw(surf, theta1, theta2, u)
        self._hud.draw(surf, torque, u, time)
        return self._canvas.to_array()

    def show(self, frame: np.ndarray, fps: float) -> None:
        """Show a frame (from [`frame`][rip_gym.envs.render.renderer.Renderer.frame]) in a window; see [`Window.show`][rip_gym.envs.render.window.Window.show]."""
        self._window.show(frame, fps)

    def close(self) -> None:
        """Close the window, if one is open; frames can still be drawn after."""
        self._window.close()
