"""Layer 3: the apparatus in perspective: ground, column, arm, pendulum, shadows and the torque arc."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rip_gym.envs.render.camera import Camera
from rip_gym.envs.render.draw import Canvas
from rip_gym.envs.render.geometry import arm_tip, pendulum_tip, ring_points

__all__ = ["Scene"]

Span = tuple[float, float]  # (start, stop) as fractions of the pendulum rod


class Scene:
    """Draws the apparatus of links `l1`, `l2` through `camera` on `canvas`, in the
    colours of `palette` (an object with the renderer's ``*_COLOR`` attributes).

    The motor column reaches from the ground up to the arm's plane (z = 0); the ground
    lies at `z_ground`, below the lowest point the pendulum can reach.
    """

    def __init__(
        self,
        l1: float,
        l2: float,
        z_ground: float,
        camera: Camera,
        canvas: Canvas,
        palette: Any,
        azimuth_deg: float,
    ) -> None:
        self.l1, self.l2, self.z_ground = l1, l2, z_ground
        self.camera, self.canvas, self.palette = camera, canvas, palette
        self._azimuth = math.radians(azimuth_deg)
        # Widths are in metres so that perspective thins far parts; the pendulum rod
        # is drawn thicker than the arm so that it stands out, as the figure needs.
        reach = math.hypot(l1, l2)
        self._column_radius = 0.1 * reach
        self._arm_width = 0.042 * reach
        self._pendulum_width = 0.062 * reach
        self._bob_radius = 0.06 * reach
        self._arc_radius = 2.4 * self._column_radius
        self._arc_band = 0.45 * self._column_radius
        self.background = self._draw_background()

    def _draw_background(self) -> Any:
        c, pal, zg = self.canvas, self.palette, self.z_ground
        bg = c.new_surface()
        bg.fill(pal.BACKGROUND_COLOR)
        c.polygon(bg, self.camera.project(ring_points(self.camera.ground_radius, zg, n=96)), pal.GROUND_COLOR)
        # The arm tip's circle, dropped to the ground: where the pendulum's pivot can be.
        c.outline(bg, self.camera.project(ring_points(self.l1, zg, n=96)), pal.SWEEP_COLOR)
        c.polygon(bg, self.camera.project(ring_points(2.0 * self._column_radius, zg, n=48)), pal.BASE_COLOR)
        # The column never moves, so its outline is projected once. Its silhouette
        # edges lie on the camera's horizontal right vector through the axis.
        rc, side = self._column_radius, self._column_radius * self.camera.right
        quad = np.array([[0, 0, zg] + side, [0, 0, 0] + side, [0, 0, 0] - side, [0, 0, zg] - side])
        self._column_polys = [
            (np.rint(self.camera.project(pts)).astype(np.intp).tolist(), color)
            for pts, color in (
                (ring_points(rc, zg, n=32), pal.COLUMN_COLOR),
                (quad, pal.COLUMN_COLOR),
                (ring_points(rc, 0.0, n=32), pal.COLUMN_TOP_COLOR),
            )
        ]
        return bg

    def draw(self, surf: Any, theta1: float, theta2: float, u: float) -> None:
        """Draw the moving parts at angles (θ1, θ2) with normalized torque u over the background."""
        pivot = arm_tip(theta1, self.l1)
        tip = pendulum_tip(theta1, theta2, self.l1, self.l2)
        origin = np.zeros(3)
        # Ground-level marks first: everything else is above the ground.
        self._draw_shadows(surf, origin, pivot, tip)
        self._draw_torque_arc(surf, u)
        # Visibility without a general depth sort. The camera is above the arm's
        # plane z = 0, and along a ray that descends from it lower points are
        # farther, so: the arm hides whatever is below z = 0 and is hidden by
        # whatever is above it; the column is below z = 0. The pendulum lies wholly
        # on one side of the plane (its height is s·l2·sin θ2), so only a hanging
        # pendulum needs ordering against the column, by which side of the column's
        # axis (along the horizontal view direction) each part is on.
        if math.sin(theta2) >= 0.0:
            self._draw_column(surf)
            self._draw_arm(surf, origin, pivot)
            self._draw_pendulum(surf, [(0.0, 1.0)], pivot, tip, bob=True)
        else:
            behind, front, bob_behind = self._split_behind_column(pivot, tip)
            self._draw_pendulum(surf, behind, pivot, tip, bob=bob_behind)
            self._draw_column(surf)
            self._draw_pendulum(surf, front, pivot, tip, bob=not bob_behind)
            self._draw_arm(surf, origin, pivot)

    def _split_behind_column(self, pivot: np.ndarray, tip: np.ndarray) -> tuple[list[Span], list[Span], bool]:
        """Parameter intervals of the rod behind and in front of the column's axis, and
        whether the bob is behind it."""
        hp = float(pivot @ self.camera.view_horizontal)
        ht = float(tip @ self.camera.view_horizontal)
        bob_behind = ht > 0.0
        if (hp > 0.0) == (ht > 0.0):
            whole = [(0.0, 1.0)]
            return (whole, [], bob_behind) if hp > 0.0 else ([], whole, bob_behind)
        s = hp / (hp - ht)
        first, second = [(0.0, s)], [(s, 1.0)]
        return (first, second, bob_behind) if hp > 0.0 else (second, first, bob_behind)

    def _world_rod(
        self, surf: Any, a: np.ndarray, b: np.ndarray, width: float, color: tuple[int, int, int]
    ) -> None:
        (pa, pb), (da, db) = self.camera.screen(np.stack([a, b]))
        px = self.camera.pixels
        self.canvas.rod(surf, pa, pb, 0.5 * px(width, da), 0.5 * px(width, db), color)

    def _draw_pendulum(
        self, surf: Any, spans: list[Span], pivot: np.ndarray, tip: np.ndarray, bob: bool
    ) -> None:
        d = tip - pivot
        bob_screen, bob_depth = self.camera.screen(tip[None])
        # Rod and bob are ordered by depth: the rod passes in front of the bob when
        # it points from the bob towards the camera.
        pivot_depth = self.camera.screen(pivot[None])[1][0]
        rod_first = pivot_depth > bob_depth[0]
        bob_px = self.camera.pixels(self._bob_radius, bob_depth[0])
        if bob and not rod_first:
            self.canvas.disc(surf, bob_screen[0], bob_px, self.palette.BOB_COLOR)
        for s0, s1 in spans:
            self._world_rod(
                surf, pivot + s0 * d, pivot + s1 * d, self._pendulum_width, self.palette.PENDULUM_COLOR
            )
        if bob and rod_first:
            self.canvas.disc(surf, bob_screen[0], bob_px, self.palette.BOB_COLOR)

    def _draw_arm(self, surf: Any, origin: np.ndarray, pivot: np.ndarray) -> None:
        self._world_rod(surf, origin, pivot, self._arm_width, self.palette.ARM_COLOR)
        # Hub on the motor shaft: makes the arm's rotation centre readable.
        centre, depth = self.camera.screen(origin[None])
        self.canvas.disc(
            surf, centre[0], 0.9 * self.camera.pixels(self._arm_width, depth[0]), self.palette.ARM_COLOR
        )

    def _draw_column(self, surf: Any) -> None:
        for pts, color in self._column_polys:
            self.canvas.polygon(surf, pts, color)

    def _draw_shadows(self, surf: Any, origin: np.ndarray, pivot: np.ndarray, tip: np.ndarray) -> None:
        # Vertical drop shadows on the ground: they give away the height of the
        # pendulum tip, which a single perspective view hides.
        pts = np.array([origin, pivot, tip]) * [1.0, 1.0, 0.0] + [0.0, 0.0, self.z_ground]
        screen, depth = self.camera.screen(pts)
        w_arm = 0.5 * self.camera.pixels(self._arm_width, depth[1])
        w_pend = 0.5 * self.camera.pixels(self._pendulum_width, depth[2])
        self.canvas.rod(surf, screen[0], screen[1], w_arm, w_arm, self.palette.SHADOW_COLOR)
        self.canvas.rod(surf, screen[1], screen[2], w_arm, w_pend, self.palette.SHADOW_COLOR)

    def _draw_torque_arc(self, surf: Any, u: float) -> None:
        if abs(u) < 1e-3:
            return
        # Centred on the side of the base facing the camera, sweeping up to 270° in
        # the direction of the torque, with the arrowhead at the leading end.
        sweep = u * 1.5 * math.pi
        start, stop = self._azimuth - 0.5 * sweep, self._azimuth + 0.5 * sweep
        head = math.copysign(min(0.45, abs(sweep) * 0.5), sweep)
        z = self.z_ground
        r, b = self._arc_radius, 0.5 * self._arc_band
        n = max(4, int(abs(sweep) * 16))
        outer = ring_points(r + b, z, start, stop - head, n)
        inner = ring_points(r - b, z, start, stop - head, n)
        color = self.palette.TORQUE_COLOR
        self.canvas.polygon(surf, self.camera.project(np.concatenate([outer, inner[::-1]])), color)
        a = stop - head
        arrow = np.array(
            [
                [(r + 2.2 * b) * math.cos(a), (r + 2.2 * b) * math.sin(a), z],
                [r * math.cos(stop), r * math.sin(stop), z],
                [(r - 2.2 * b) * math.cos(a), (r - 2.2 * b) * math.sin(a), z],
            ]
        )
        self.canvas.polygon(surf, self.camera.project(arrow), color)
