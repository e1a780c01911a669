"""Layer 3: frames and animations of the rotary inverted (Furuta) pendulum.

:class:`Renderer` draws a 3-D perspective view of the apparatus into an RGB array
(headless, on an off-screen pygame Surface) and can show such frames in a window;
:func:`save_gif` writes a sequence of frames as an animated GIF.

Geometry (SI units, radians): the arm of length ``l1`` turns about the vertical z axis
by θ1, so its tip is at ``l1 (cos θ1, sin θ1, 0)``. The pendulum of length ``l2``
hangs from the tip and swings in the plane of the arm's tangent
``t = (-sin θ1, cos θ1, 0)`` and ``z``: its tip is at
``arm_tip + l2 (cos θ2 t + sin θ2 z)``. θ2 = -π/2 hangs straight down, θ2 = +π/2 is
upright.

pygame is imported only when a :class:`Renderer` is made, so importing this module
needs neither pygame nor a display; drawing frames needs pygame but no display.
"""

from __future__ import annotations

import math
import os
import pathlib
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from rip_gym.files import atomic_open

__all__ = ["Renderer", "save_gif", "arm_tip", "pendulum_tip"]

RGB = tuple[int, int, int]
Span = tuple[float, float]  # (start, stop) as fractions of the pendulum rod


def arm_tip(theta1: float, l1: float) -> np.ndarray:
    """World position (m) of the arm tip, i.e. the pendulum pivot.

    Parameters
    ----------
    theta1 : float
        Arm angle (rad) about the vertical axis.
    l1 : float
        Arm length (m).

    Returns
    -------
    np.ndarray
        Shape (3,).
    """
    return np.array([l1 * math.cos(theta1), l1 * math.sin(theta1), 0.0])


def pendulum_tip(theta1: float, theta2: float, l1: float, l2: float) -> np.ndarray:
    """World position (m) of the pendulum tip.

    Parameters
    ----------
    theta1, theta2 : float
        Arm and pendulum angles (rad); θ2 = +π/2 is upright.
    l1, l2 : float
        Arm and pendulum lengths (m).

    Returns
    -------
    np.ndarray
        Shape (3,).
    """
    tangent = np.array([-math.sin(theta1), math.cos(theta1), 0.0])
    vertical = np.array([0.0, 0.0, 1.0])
    return arm_tip(theta1, l1) + l2 * (math.cos(theta2) * tangent + math.sin(theta2) * vertical)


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
    :attr:`CAMERA_ELEVATION_DEG` degrees; the scene is scaled to fill the frame above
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
        self,
        l1: float,
        l2: float,
        torque_limit: float,
        width: int = 500,
        height: int = 500,
    ) -> None:
        for name, value in (("l1", l1), ("l2", l2), ("torque_limit", torque_limit)):
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        for name, value in (("width", width), ("height", height)):
            if not isinstance(value, (int, np.integer)) or value < 64:
                raise ValueError(f"{name} must be an integer >= 64, got {value!r}")
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame
        import pygame.gfxdraw

        self._pg = pygame
        self._gfx = pygame.gfxdraw
        self.l1 = float(l1)
        self.l2 = float(l2)
        self.torque_limit = float(torque_limit)
        self.width = int(width)
        self.height = int(height)

        self._window: Any = None
        self._clock: Any = None
        self._window_closed_by_user = False

        # The pendulum swings in the arm's tangent plane, so the farthest any part
        # gets from the axis is hypot(l1, l2), not l1 + l2. The motor column reaches
        # from the ground up to the arm's plane (z = 0); the ground lies below the
        # lowest point the pendulum can reach.
        reach = math.hypot(self.l1, self.l2)
        self._z_ground = -1.25 * self.l2
        self._column_radius = 0.1 * reach
        self._setup_camera(reach)
        self._setup_sizes(reach)

        # An off-screen Surface needs no display and no pygame.init(): drawing works
        # with SDL's video subsystem never started. 24-bit with R, G, B in memory
        # order makes the frame a plain copy of the pixel buffer, and blitting the
        # background between two such Surfaces a memcpy (together ~0.05 ms, against
        # ~1.3 ms for the default 32-bit format).
        self._surface = self._new_surface()
        self._background = self._draw_background()
        self._setup_output_layout()
        self._font = self._load_font(max(12, round(0.042 * min(self.width, self.height))))
        self._small_font = self._load_font(max(10, round(0.034 * min(self.width, self.height))))

    # ------------------------------------------------------------------ camera

    def _setup_camera(self, reach: float) -> None:
        self._ground_radius = 1.12 * reach
        el = math.radians(self.CAMERA_ELEVATION_DEG)
        az = math.radians(self.CAMERA_AZIMUTH_DEG)
        target = np.array([0.0, 0.0, 0.5 * (self._z_ground + self.l2)])
        # About 4.5 reaches away: far enough for mild, natural-looking perspective,
        # near enough that depth still reads from the foreshortening.
        distance = 4.5 * reach
        direction = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        self._cam_pos = target + distance * direction
        if not 0.0 < self.CAMERA_ELEVATION_DEG < 90.0 or self._cam_pos[2] <= 0.0:
            # frame()'s visibility rules assume the camera looks down on the arm's plane.
            raise ValueError(
                f"CAMERA_ELEVATION_DEG={self.CAMERA_ELEVATION_DEG} must put the camera above the arm's plane"
            )
        forward = -direction
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        self._cam_rot = np.stack([right, up, forward])  # rows: camera x, y, depth axes
        self._cam_right = right
        # Horizontal viewing direction: a point below the arm's plane is behind the
        # column exactly when it is farther along this than the column's axis.
        self._view_horizontal = np.array([forward[0], forward[1], 0.0])
        self._view_horizontal /= np.linalg.norm(self._view_horizontal)

        # Fit the ground disc and every place the pendulum can reach (a surface of
        # revolution: height l2 sin φ at radius hypot(l1, l2 cos φ)) into the frame
        # above the torque strip.
        self._hud_height = max(26, round(0.085 * self.height))
        rings = [self._ring_points(self._ground_radius, self._z_ground, n=73)]
        for phi in np.linspace(-0.5 * math.pi, 0.5 * math.pi, 13):
            radius = math.hypot(self.l1, self.l2 * math.cos(phi)) + 0.08 * reach
            rings.append(self._ring_points(radius, self.l2 * math.sin(phi) + 0.08 * reach, n=73))
        points = np.concatenate(rings)
        cam = (points - self._cam_pos) @ self._cam_rot.T
        u = cam[:, 0] / cam[:, 2]
        v = -cam[:, 1] / cam[:, 2]
        margin = 0.04 * min(self.width, self.height)
        avail_w = self.width - 2 * margin
        avail_h = self.height - self._hud_height - 2 * margin
        self._scale = min(avail_w / np.ptp(u), avail_h / np.ptp(v))
        self._offset = np.array(
            [
                0.5 * self.width - self._scale * 0.5 * (u.min() + u.max()),
                margin + 0.5 * avail_h - self._scale * 0.5 * (v.min() + v.max()),
            ]
        )

    def _setup_sizes(self, reach: float) -> None:
        # Widths are in metres so that perspective thins far parts; the pendulum rod
        # is drawn thicker than the arm so that it stands out, as the figure needs.
        self._arm_width = 0.042 * reach
        self._pendulum_width = 0.062 * reach
        self._bob_radius = 0.06 * reach
        self._arc_radius = 2.4 * self._column_radius
        self._arc_band = 0.45 * self._column_radius

    def _camera(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cam = (np.asarray(points, dtype=float) - self._cam_pos) @ self._cam_rot.T
        depth = cam[..., 2]
        screen = np.empty(cam.shape[:-1] + (2,))
        screen[..., 0] = self._offset[0] + self._scale * cam[..., 0] / depth
        screen[..., 1] = self._offset[1] - self._scale * cam[..., 1] / depth
        return screen, depth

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
        pts = np.asarray(points, dtype=float)
        if pts.shape[-1:] != (3,):
            raise ValueError(f"points must have shape (..., 3), got {pts.shape}")
        return self._camera(pts)[0]

    def _pixels(self, world_width: float, depth: float) -> float:
        return self._scale * world_width / depth

    # ------------------------------------------------------------- primitives

    def _new_surface(self) -> Any:
        little = sys.byteorder == "little"
        masks = (0xFF, 0xFF00, 0xFF0000, 0) if little else (0xFF0000, 0xFF00, 0xFF, 0)
        return self._pg.Surface((self.width, self.height), 0, 24, masks)

    def _polygon(self, surf: Any, pts: np.ndarray | list[list[int]], color: RGB) -> None:
        ipts = np.rint(pts).astype(np.intp).tolist()
        # Anti-aliased outline under the fill: the fill keeps the interior exactly
        # `color`, the outline's fringe smooths the edge.
        self._gfx.aapolygon(surf, ipts, color)
        self._gfx.filled_polygon(surf, ipts, color)

    def _disc(self, surf: Any, centre: np.ndarray, radius: float, color: RGB) -> None:
        x, y, r = int(round(centre[0])), int(round(centre[1])), max(1, int(round(radius)))
        self._gfx.aacircle(surf, x, y, r, color)
        self._gfx.filled_circle(surf, x, y, r, color)

    def _rod(self, surf: Any, p: np.ndarray, q: np.ndarray, wp: float, wq: float, color: RGB) -> None:
        """Tapered thick segment with round ends, from screen p (half-width wp) to q."""
        d = q - p
        length = math.hypot(d[0], d[1])
        if length > 1e-6:
            n = np.array([-d[1], d[0]]) / length
            self._polygon(surf, np.array([p + wp * n, q + wq * n, q - wq * n, p - wp * n]), color)
        self._disc(surf, p, wp, color)
        self._disc(surf, q, wq, color)

    def _world_rod(self, surf: Any, a: np.ndarray, b: np.ndarray, width: float, color: RGB) -> None:
        (pa, pb), (da, db) = self._camera(np.stack([a, b]))
        self._rod(surf, pa, pb, 0.5 * self._pixels(width, da), 0.5 * self._pixels(width, db), color)

    def _ring_points(
        self, radius: float, z: float, start: float = 0.0, stop: float = 2 * math.pi, n: int = 48
    ) -> np.ndarray:
        ang = np.linspace(start, stop, n)
        return np.stack([radius * np.cos(ang), radius * np.sin(ang), np.full_like(ang, z)], axis=1)

    def _load_font(self, size: int) -> Any:
        try:
            self._pg.font.init()
            return self._pg.font.Font(None, size)
        except Exception:  # pygame built without SDL_ttf: frames simply carry no text
            return None

    # -------------------------------------------------------------- static parts

    def _draw_background(self) -> Any:
        bg = self._new_surface()
        bg.fill(self.BACKGROUND_COLOR)
        zg = self._z_ground
        self._polygon(bg, self.project(self._ring_points(self._ground_radius, zg, n=96)), self.GROUND_COLOR)
        # The arm tip's circle, dropped to the ground: where the pendulum's pivot can be.
        sweep = self.project(self._ring_points(self.l1, zg, n=96))
        # gfxdraw, not pygame.draw.aalines: the latter blends wrongly on 24-bit Surfaces.
        self._gfx.aapolygon(bg, np.rint(sweep).astype(np.intp).tolist(), self.SWEEP_COLOR)
        base = self.project(self._ring_points(2.0 * self._column_radius, zg, n=48))
        self._polygon(bg, base, self.BASE_COLOR)

        # The column never moves, so its outline is projected once. Its silhouette
        # edges lie on the camera's horizontal right vector through the axis.
        rc, side = self._column_radius, self._column_radius * self._cam_right
        quad = np.array([[0, 0, zg] + side, [0, 0, 0] + side, [0, 0, 0] - side, [0, 0, zg] - side])
        self._column_polys = [
            (np.rint(self.project(pts)).astype(np.intp).tolist(), color)
            for pts, color in (
                (self._ring_points(rc, zg, n=32), self.COLUMN_COLOR),
                (quad, self.COLUMN_COLOR),
                (self._ring_points(rc, 0.0, n=32), self.COLUMN_TOP_COLOR),
            )
        ]
        return bg

    def _setup_output_layout(self) -> None:
        fmt = self._surface
        # Where each colour sits in a pixel's bytes. SDL may not honour the requested
        # masks on every build; a gather of the planes then still gives RGB.
        shifts = fmt.get_shifts()[:3]
        step = fmt.get_bytesize()
        if sys.byteorder == "little":
            self._plane_index = [s // 8 for s in shifts]
        else:
            self._plane_index = [step - 1 - s // 8 for s in shifts]
        self._bytes_per_pixel = step
        self._rgb_in_order = step == 3 and self._plane_index == [0, 1, 2]

    def _to_array(self) -> np.ndarray:
        surf = self._surface
        h, w = self.height, self.width
        buf = surf.get_buffer()
        raw = np.frombuffer(buf, dtype=np.uint8).reshape(h, surf.get_pitch())
        px = raw[:, : w * self._bytes_per_pixel].reshape(h, w, self._bytes_per_pixel)
        if self._rgb_in_order:
            out = px.copy()
        else:
            out = np.empty((h, w, 3), dtype=np.uint8)
            for c, idx in enumerate(self._plane_index):
                out[..., c] = px[..., idx]
        # The buffer locks the Surface; drop every view of it before the next frame draws.
        del px, raw, buf
        return out

    # ------------------------------------------------------------------- frame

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
        surf = self._surface
        surf.blit(self._background, (0, 0))

        pivot = arm_tip(theta1, self.l1)
        tip = pendulum_tip(theta1, theta2, self.l1, self.l2)
        origin = np.zeros(3)
        u = max(-1.0, min(1.0, torque / self.torque_limit))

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

        self._draw_hud(surf, torque, u, time)
        return self._to_array()

    def _split_behind_column(self, pivot: np.ndarray, tip: np.ndarray) -> tuple[list[Span], list[Span], bool]:
        """Parameter intervals of the rod behind and in front of the column's axis, and
        whether the bob is behind it."""
        hp = float(pivot @ self._view_horizontal)
        ht = float(tip @ self._view_horizontal)
        bob_behind = ht > 0.0
        if (hp > 0.0) == (ht > 0.0):
            whole = [(0.0, 1.0)]
            return (whole, [], bob_behind) if hp > 0.0 else ([], whole, bob_behind)
        s = hp / (hp - ht)
        first, second = [(0.0, s)], [(s, 1.0)]
        return (first, second, bob_behind) if hp > 0.0 else (second, first, bob_behind)

    def _draw_pendulum(
        self, surf: Any, spans: list[Span], pivot: np.ndarray, tip: np.ndarray, bob: bool
    ) -> None:
        d = tip - pivot
        bob_screen, bob_depth = self._camera(tip[None])
        # Rod and bob are ordered by depth: the rod passes in front of the bob when
        # it points from the bob towards the camera.
        pivot_depth = self._camera(pivot[None])[1][0]
        rod_first = pivot_depth > bob_depth[0]
        if bob and not rod_first:
            self._disc(surf, bob_screen[0], self._pixels(self._bob_radius, bob_depth[0]), self.BOB_COLOR)
        for s0, s1 in spans:
            self._world_rod(surf, pivot + s0 * d, pivot + s1 * d, self._pendulum_width, self.PENDULUM_COLOR)
        if bob and rod_first:
            self._disc(surf, bob_screen[0], self._pixels(self._bob_radius, bob_depth[0]), self.BOB_COLOR)

    def _draw_arm(self, surf: Any, origin: np.ndarray, pivot: np.ndarray) -> None:
        self._world_rod(surf, origin, pivot, self._arm_width, self.ARM_COLOR)
        # Hub on the motor shaft: makes the arm's rotation centre readable.
        centre, depth = self._camera(origin[None])
        self._disc(surf, centre[0], 0.9 * self._pixels(self._arm_width, depth[0]), self.ARM_COLOR)

    def _draw_column(self, surf: Any) -> None:
        for pts, color in self._column_polys:
            self._polygon(surf, pts, color)

    def _draw_shadows(self, surf: Any, origin: np.ndarray, pivot: np.ndarray, tip: np.ndarray) -> None:
        # Vertical drop shadows on the ground: they give away the height of the
        # pendulum tip, which a single perspective view hides.
        zg = self._z_ground
        pts = np.array([origin, pivot, tip]) * [1.0, 1.0, 0.0] + [0.0, 0.0, zg]
        screen, depth = self._camera(pts)
        w_arm = 0.5 * self._pixels(self._arm_width, depth[1])
        w_pend = 0.5 * self._pixels(self._pendulum_width, depth[2])
        self._rod(surf, screen[0], screen[1], w_arm, w_arm, self.SHADOW_COLOR)
        self._rod(surf, screen[1], screen[2], w_arm, w_pend, self.SHADOW_COLOR)

    def _draw_torque_arc(self, surf: Any, u: float) -> None:
        if abs(u) < 1e-3:
            return
        # Centred on the side of the base facing the camera, sweeping up to 270° in
        # the direction of the torque, with the arrowhead at the leading end.
        az = math.radians(self.CAMERA_AZIMUTH_DEG)
        sweep = u * 1.5 * math.pi
        start, stop = az - 0.5 * sweep, az + 0.5 * sweep
        head = math.copysign(min(0.45, abs(sweep) * 0.5), sweep)
        z = self._z_ground
        r, b = self._arc_radius, 0.5 * self._arc_band
        n = max(4, int(abs(sweep) * 16))
        outer = self._ring_points(r + b, z, start, stop - head, n)
        inner = self._ring_points(r - b, z, start, stop - head, n)
        self._polygon(surf, self.project(np.concatenate([outer, inner[::-1]])), self.TORQUE_COLOR)
        a = stop - head
        arrow = np.array(
            [
                [(r + 2.2 * b) * math.cos(a), (r + 2.2 * b) * math.sin(a), z],
                [r * math.cos(stop), r * math.sin(stop), z],
                [(r - 2.2 * b) * math.cos(a), (r - 2.2 * b) * math.sin(a), z],
            ]
        )
        self._polygon(surf, self.project(arrow), self.TORQUE_COLOR)

    def _draw_hud(self, surf: Any, torque: float, u: float, time: float | None) -> None:
        w, h, hud = self.width, self.height, self._hud_height
        bar_h = max(6, round(0.3 * hud))
        top = h - hud + (hud - bar_h) // 2
        left, right = round(0.34 * w), round(0.95 * w)
        centre = (left + right) // 2
        half = (right - left) // 2
        length = round(u * half)
        if length:
            x0, x1 = (centre, centre + length) if length > 0 else (centre + length, centre)
            self._pg.draw.rect(surf, self.TORQUE_COLOR, (x0, top, x1 - x0, bar_h))
        self._pg.draw.rect(surf, self.HUD_COLOR, (left, top, right - left, bar_h), 1)
        self._pg.draw.line(surf, self.TEXT_COLOR, (centre, top - 3), (centre, top + bar_h + 2), 1)
        if self._small_font is not None:
            label = self._small_font.render(
                f"u {torque:+.3f} N-m", True, self.TEXT_COLOR, self.BACKGROUND_COLOR
            )
            surf.blit(label, (round(0.03 * w), top + bar_h // 2 - label.get_height() // 2))
        if time is not None and self._font is not None:
            text = self._font.render(f"t = {float(time):.2f} s", True, self.TEXT_COLOR, self.BACKGROUND_COLOR)
            surf.blit(text, (round(0.03 * w), round(0.03 * h)))

    # ------------------------------------------------------------------ window

    def show(self, frame: np.ndarray, fps: float) -> None:
        """Show a frame in a window, paced to at most ``fps`` frames per second.

        The window is made on first use (and re-made if the frame size changes).
        Once the user closes it, further calls do nothing until :meth:`close`.

        Parameters
        ----------
        frame : np.ndarray
            uint8 RGB array of shape (height, width, 3), e.g. from :meth:`frame`.
        fps : float
            Target frame rate (> 0).

        Raises
        ------
        ValueError
            If the frame is not a uint8 (h, w, 3) array or fps is not positive.
        """
        _check_frame(frame, "frame")
        if not math.isfinite(fps) or fps <= 0:
            raise ValueError(f"fps must be a positive finite number, got {fps!r}")
        if self._window_closed_by_user:
            return
        pg = self._pg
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
            self._window_closed_by_user = True
            return
        self._clock.tick(fps)

    def close(self) -> None:
        """Close the window, if one is open; frames can still be drawn after."""
        if self._window is not None:
            # display.quit, not pygame.quit: the latter would also shut the font
            # module that off-screen frames still use.
            self._pg.display.quit()
        self._window = None
        self._clock = None
        self._window_closed_by_user = False


def _check_frame(frame: Any, name: str) -> None:
    if not isinstance(frame, np.ndarray):
        raise ValueError(f"{name} must be a numpy array, got {type(frame).__name__}")
    if frame.dtype != np.uint8:
        raise ValueError(f"{name} must have dtype uint8, got {frame.dtype}")
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.shape[0] == 0 or frame.shape[1] == 0:
        raise ValueError(f"{name} must have shape (height, width, 3), got {frame.shape}")


def save_gif(frames: Sequence[np.ndarray], path: str | os.PathLike[str], fps: float) -> pathlib.Path:
    """Write frames as a looping animated GIF, atomically.

    Parameters
    ----------
    frames : sequence of np.ndarray
        uint8 RGB arrays, all of one shape (height, width, 3).
    path : str or os.PathLike
        Output file; missing parent folders are made.
    fps : float
        Playback rate (> 0). GIF stores frame delays in hundredths of a second, so
        the delay is rounded to 10 ms (25 fps plays at 40 ms, 30 fps at 30 ms).

    Returns
    -------
    pathlib.Path
        The written path.

    Raises
    ------
    ValueError
        If there are no frames, a frame is not a uint8 (h, w, 3) array, the frames'
        shapes differ, or fps is not positive.

    Notes
    -----
    All frames share one 256-colour palette, taken from a sample of the frames:
    the renderer's frames are mostly flat colours, and one palette is much faster
    than quantising every frame and avoids colour flicker between frames.
    Pillow merges identical consecutive frames into one frame of the summed delay,
    so a GIF of a motionless stretch holds fewer frames but plays just as long.
    """
    from PIL import Image

    frames = list(frames)
    if not frames:
        raise ValueError("save_gif needs at least one frame, got an empty sequence")
    for i, f in enumerate(frames):
        _check_frame(f, f"frames[{i}]")
        if f.shape != frames[0].shape:
            raise ValueError(
                f"all frames must have the same shape; frames[0] is {frames[0].shape}, "
                f"frames[{i}] is {f.shape}"
            )
    if not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive finite number, got {fps!r}")
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    sample = frames[:: max(1, len(frames) // 8)][:8]
    palette_source = Image.fromarray(np.concatenate(sample, axis=0))
    # The enums are Pillow >= 9.1; the plain 0s are their values in older releases.
    mediancut = getattr(getattr(Image, "Quantize", None), "MEDIANCUT", 0)
    no_dither = getattr(getattr(Image, "Dither", None), "NONE", 0)
    palette = palette_source.quantize(colors=256, method=mediancut)
    images = [Image.fromarray(f).quantize(palette=palette, dither=no_dither) for f in frames]
    duration = max(10, round(100.0 / fps) * 10)
    with atomic_open(path) as fh:
        images[0].save(
            fh,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=duration,
            loop=0,
            disposal=1,
        )
    return path
