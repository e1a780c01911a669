"""Layer 3: frames written as an animated GIF."""

from __future__ import annotations

import math
import os
import pathlib
from collections.abc import Sequence

import numpy as np

from rip_gym.envs.render.draw import check_frame
from rip_gym.files import atomic_open

__all__ = ["save_gif"]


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
        check_frame(f, f"frames[{i}]")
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
