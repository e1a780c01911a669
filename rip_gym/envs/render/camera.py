"""Layer 3: the fixed perspective camera, from world points (m) to pixels."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from rip_gym.envs.render.geometry import ring_points

__all__ = ["Camera"]


class Camera:
    """A camera above the arm's plane and to its side, scaled so that the ground disc
    and every place the pendulum can reach fill the frame above a strip of
    `strip_height` pixels at the bottom.

    Raises
    ------
    ValueError
        If `elevation_deg` does not put the camera above the arm's plane.
    """

    def __init__(
        self,
        l1: float,
        l2: float,
        z_ground: float,
        size: tuple[int, int],
        strip_height: int,
        elevation_deg: float,
        azimuth_deg: float,
    ) -> None:
        reach = math.hypot(l1, l2)
        self.ground_radius = 1.12 * reach
        el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
        target = np.array([0.0, 0.0, 0.5 * (z_ground + l2)])
        # About 4.5 reaches away: far enough for mild, natural-looking perspective,
        # near enough that depth still reads from the foreshortening.
        distance = 4.5 * reach
        direction = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        self.position = target + distance * direction
        if not 0.0 < elevation_deg < 90.0 or self.position[2] <= 0.0:
            # The scene's visibility rules assume the camera looks down on the arm's plane.
            raise ValueError(
                f"CAMERA_ELEVATION_DEG={elevation_deg} must put the camera above the arm's plane"
            )
        forward = -direction
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        self.rotation = np.stack([right, up, forward])  # rows: camera x, y, depth axes
        self.right = right
        # Horizontal viewing direction: a point below the arm's plane is behind the
        # column exactly when it is farther along this than the column's axis.
        self.view_horizontal = np.array([forward[0], forward[1], 0.0])
        self.view_horizontal /= np.linalg.norm(self.view_horizontal)
        self._fit(l1, l2, z_ground, reach, size, strip_height)

    def _fit(
        self, l1: float, l2: float, z_ground: float, reach: float, size: tuple[int, int], strip: int
    ) -> None:
        # The places the pendulum can reach form a surface of revolution: height
        # l2 sin φ at radius hypot(l1, l2 cos φ).
        width, height = size
        rings = [ring_points(self.ground_radius, z_ground, n=73)]
        for phi in np.linspace(-0.5 * math.pi, 0.5 * math.pi, 13):
            radius = math.hypot(l1, l2 * math.cos(phi)) + 0.08 * reach
            rings.append(ring_points(radius, l2 * math.sin(phi) + 0.08 * reach, n=73))
        points = np.concatenate(rings)
        cam = (points - self.position) @ self.rotation.T
        u = cam[:, 0] / cam[:, 2]
        v = -cam[:, 1] / cam[:, 2]
        margin = 0.04 * min(width, height)
        avail_w = width - 2 * margin
        avail_h = height - strip - 2 * margin
        self.scale = min(avail_w / np.ptp(u), avail_h / np.ptp(v))
        self.offset = np.array(
            [
                0.5 * width - self.scale * 0.5 * (u.min() + u.max()),
                margin + 0.5 * avail_h - self.scale * 0.5 * (v.min() + v.max()),
            ]
        )

    def screen(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (..., 2) and depths (...) of world points (..., 3)."""
        cam = (np.asarray(points, dtype=float) - self.position) @ self.rotation.T
        depth = cam[..., 2]
        screen = np.empty(cam.shape[:-1] + (2,))
        screen[..., 0] = self.offset[0] + self.scale * cam[..., 0] / depth
        screen[..., 1] = self.offset[1] - self.scale * cam[..., 1] / depth
        return screen, depth

    def project(self, points: npt.ArrayLike) -> np.ndarray:
        """Pixel coordinates (..., 2), column then row, of world points (..., 3)."""
        pts = np.asarray(points, dtype=float)
        if pts.shape[-1:] != (3,):
            raise ValueError(f"points must have shape (..., 3), got {pts.shape}")
        return self.screen(pts)[0]

    def pixels(self, world_width: float, depth: float) -> float:
        """On-screen size (px) of a width (m) at a depth (m)."""
        return self.scale * world_width / depth
