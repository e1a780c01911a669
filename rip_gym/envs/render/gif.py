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
        uint8 RGB arrays, all of one shape (height, width, 3); read by index, once
        each (and a few twice, for the palette), so a lazy sequence that draws a
        frame when asked for it keeps only one RGB frame in memory at a time.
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

    if len(frames) == 0:
        raise ValueError("save_gif needs at least one frame, got an empty sequence")
    if not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive finite number, got {fps!r}")
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    picked = range(0, len(frames), max(1, len(frames) // 8))[:8]
    sample = [frames[i] for i in picked]
    shape = np.shape(sample[0])
    sample = [_checked(frame, i, shape) for i, frame in zip(picked, sample)]
    palette_source = Image.fromarray(np.concatenate(sample, axis=0))
    # The enums are Pillow >= 9.1; the plain 0s are their values in older releases.
    mediancut = getattr(getattr(Image, "Quantize", None), "MEDIANCUT", 0)
    no_dither = getattr(getattr(Image, "Dither", None), "NONE", 0)
    palette = palette_source.quantize(colors=256, method=mediancut)
    # One frame at a time, each kept only as its 1-byte-a-pixel palette image: a lazy
    # sequence of frames (rendered on access) never has its RGB frames all in memory.
    images = [
        Image.fromarray(_checked(frames[i], i, shape)).quantize(palette=palette, dither=no_dither)
        for i in range(len(frames))
    ]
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


def _checked(frame: np.ndarray, i: int, shape: tuple[int, ...]) -> np.ndarray:
    check_frame(frame, f"frames[{i}]")
    if frame.shape != shape:
        raise ValueError(f"all frames must have the same shape; frames[0] is {shape}, frames[{i}] is {frame.shape}")
    return frame
