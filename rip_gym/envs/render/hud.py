"""Layer 3: the strip at the bottom of a frame (the torque bar and its label) and the clock."""

from __future__ import annotations

from typing import Any

__all__ = ["Hud", "strip_height"]


def strip_height(height: int) -> int:
    """Pixels of the torque strip at the bottom of a frame `height` pixels high."""
    return max(26, round(0.085 * height))


def _load_font(pg: Any, size: int) -> Any:
    try:
        pg.font.init()
        return pg.font.Font(None, size)
    except Exception:  # pygame built without SDL_ttf: frames simply carry no text
        return None


class Hud:
    """Draws the torque bar (rightwards is positive), its label in N·m and the time,
    in the colours of `palette` (an object with the renderer's ``*_COLOR`` attributes)."""

    def __init__(self, pg: Any, width: int, height: int, palette: Any) -> None:
        self.pg, self.width, self.height, self.palette = pg, width, height, palette
        self.strip = strip_height(height)
        self._font = _load_font(pg, max(12, round(0.042 * min(width, height))))
        self._small_font = _load_font(pg, max(10, round(0.034 * min(width, height))))

    def draw(self, surf: Any, torque: float, u: float, time: float | None) -> None:
        """Draw the bar for normalized torque u (in [-1, 1]), the label for `torque`
        (N·m) and, if given, the time (s)."""
        w, h, hud, pal = self.width, self.height, self.strip, self.palette
        bar_h = max(6, round(0.3 * hud))
        top = h - hud + (hud - bar_h) // 2
        left, right = round(0.34 * w), round(0.95 * w)
        centre = (left + right) // 2
        half = (right - left) // 2
        length = round(u * half)
        if length:
            x0, x1 = (centre, centre + length) if length > 0 else (centre + length, centre)
            self.pg.draw.rect(surf, pal.TORQUE_COLOR, (x0, top, x1 - x0, bar_h))
        self.pg.draw.rect(surf, pal.HUD_COLOR, (left, top, right - left, bar_h), 1)
        self.pg.draw.line(surf, pal.TEXT_COLOR, (centre, top - 3), (centre, top + bar_h + 2), 1)
        if self._small_font is not None:
            label = self._small_font.render(
                f"u {torque:+.3f} N-m", True, pal.TEXT_COLOR, pal.BACKGROUND_COLOR
            )
            surf.blit(label, (round(0.03 * w), top + bar_h // 2 - label.get_height() // 2))
        if time is not None and self._font is not None:
            text = self._font.render(f"t = {float(time):.2f} s", True, pal.TEXT_COLOR, pal.BACKGROUND_COLOR)
            surf.blit(text, (round(0.03 * w), round(0.03 * h)))
