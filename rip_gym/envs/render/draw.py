"""Layer 3: drawing primitives on an off-screen pygame Surface, and its pixels as an RGB array.

pygame is handed in by the caller (the renderer imports it when it is made), so that
importing this module needs no pygame.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

__all__ = ["RGB", "Canvas", "check_frame"]

RGB = tuple[int, int, int]


class Canvas:
    """A `width` × `height` RGB Surface (``surface``) with anti-aliased fills.

    An off-screen Surface needs no display and no pygame.init(): drawing works with
    SDL's video subsystem never started. 24-bit with R, G, B in memory order makes the
    frame a plain copy of the pixel buffer, and blitting a background between two such
    Surfaces a memcpy (together ~0.05 ms, against ~1.3 ms for the default 32-bit format).
    """

    def __init__(self, pg: Any, width: int, height: int) -> None:
        self.pg = pg
        self.gfx = pg.gfxdraw  # the caller has imported pygame.gfxdraw
        self.width, self.height = width, height
        self.surface = self.new_surface()
        # Where each colour sits in a pixel's bytes. SDL may not honour the requested
        # masks on every build; a gather of the planes then still gives RGB.
        shifts = self.surface.get_shifts()[:3]
        step = self.surface.get_bytesize()
        if sys.byteorder == "little":
            self._plane_index = [s // 8 for s in shifts]
        else:
            self._plane_index = [step - 1 - s // 8 for s in shifts]
        self._bytes_per_pixel = step
        self._rgb_in_order = step == 3 and self._plane_index == [0, 1, 2]

    def new_surface(self) -> Any:
        """A Surface of the canvas's size and pixel format."""
        little = sys.byteorder == "little"
        masks = (0xFF, 0xFF00, 0xFF0000, 0) if little else (0xFF0000, 0xFF00, 0xFF, 0)
        return self.pg.Surface((self.width, self.height), 0, 24, masks)

    def polygon(self, surf: Any, pts: np.ndarray | list[list[int]], color: RGB) -> None:
        """A filled polygon of screen points with an anti-aliased edge."""
        ipts = np.rint(pts).astype(np.intp).tolist()
        # Anti-aliased outline under the fill: the fill keeps the interior exactly
        # `color`, the outline's fringe smooths the edge.
        self.gfx.aapolygon(surf, ipts, color)
        self.gfx.filled_polygon(surf, ipts, color)

    def outline(self, surf: Any, pts: np.ndarray, color: RGB) -> None:
        """An anti-aliased closed outline of screen points."""
        # gfxdraw, not pygame.draw.aalines: the latter blends wrongly on 24-bit Surfaces.
        self.gfx.aapolygon(surf, np.rint(pts).astype(np.intp).tolist(), color)

    def disc(self, surf: Any, centre: np.ndarray, radius: float, color: RGB) -> None:
        """A filled disc with an anti-aliased edge."""
        x, y, r = int(round(centre[0])), int(round(centre[1])), max(1, int(round(radius)))
        self.gfx.aacircle(surf, x, y, r, color)
        self.gfx.filled_circle(surf, x, y, r, color)

    def rod(self, surf: Any, p: np.ndarray, q: np.ndarray, wp: float, wq: float, color: RGB) -> None:
        """Tapered thick segment with round ends, from screen p (half-width wp) to q."""
        d = q - p
        length = math.hypot(d[0], d[1])
        if length > 1e-6:
            n = np.array([-d[1], d[0]]) / length
            self.polygon(surf, np.array([p + wp * n, q + wq * n, q - wq * n, p - wp * n]), color)
        self.disc(surf, p, wp, color)
        self.disc(surf, q, wq, color)

    def to_array(self) -> np.ndarray:
        """The canvas's pixels as a new uint8 (height, width, 3) RGB array."""
        surf = self.surface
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


def check_frame(frame: Any, name: str) -> None:
    """Raise ValueError unless `frame` is a uint8 (height, width, 3) array."""
    if not isinstance(frame, np.ndarray):
        raise ValueError(f"{name} must be a numpy array, got {type(frame).__name__}")
    if frame.dtype != np.uint8:
        raise ValueError(f"{name} must have dtype uint8, got {frame.dtype}")
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.shape[0] == 0 or frame.shape[1] == 0:
        raise ValueError(f"{name} must have shape (height, width, 3), got {frame.shape}")
