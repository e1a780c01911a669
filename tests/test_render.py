"""Tests of rip_gym.envs.render (frames, window, GIFs) and rip_gym.plotting.

They check the picture's geometry through the renderer's own projection and part
colours (the parts' interiors are filled with exactly those colours), not merely
that drawing runs. No display is needed: SDL's dummy video driver stands in for one.
"""

from __future__ import annotations

import math
import os
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from PIL import Image  # noqa: E402

from rip_gym.envs.render import Renderer, arm_tip, pendulum_tip, save_gif  # noqa: E402
from rip_gym.plotting import DPI, FIGSIZE, plot_trajectory  # noqa: E402

L1, L2, U_MAX = 0.169, 0.162, 0.45
W, H = 500, 500
UP, DOWN = math.pi / 2, -math.pi / 2


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    r = Renderer(L1, L2, U_MAX, width=W, height=H)
    yield r
    r.close()


def mask(frame: np.ndarray, color: tuple[int, int, int]) -> np.ndarray:
    return np.all(frame == np.array(color, dtype=np.uint8), axis=-1)


def toward_camera() -> float:
    """θ1 that points the arm straight at the camera (horizontally)."""
    return math.radians(Renderer.CAMERA_AZIMUTH_DEG)


# ---------------------------------------------------------------------- frames


def test_frame_shape_dtype_and_not_blank(renderer: Renderer) -> None:
    f = renderer.frame(0.3, -1.0, 0.1, time=1.25)
    assert f.shape == (H, W, 3)
    assert f.dtype == np.uint8
    assert f.flags.writeable and f.flags.c_contiguous
    assert len(np.unique(f.reshape(-1, 3), axis=0)) > 20
    for color in (Renderer.ARM_COLOR, Renderer.PENDULUM_COLOR, Renderer.BOB_COLOR, Renderer.COLUMN_COLOR):
        assert mask(f, color).sum() > 30, color


def test_frame_size_follows_arguments() -> None:
    r = Renderer(L1, L2, U_MAX, width=320, height=200)
    assert r.frame(0.0, 0.0, 0.0).shape == (200, 320, 3)


def test_frame_changes_with_theta2(renderer: Renderer) -> None:
    a = renderer.frame(0.4, -1.2, 0.0)
    b = renderer.frame(0.4, 0.8, 0.0)
    assert (a != b).any(axis=-1).sum() > 500
    # Same state, same picture: frames depend on nothing else.
    assert np.array_equal(a, renderer.frame(0.4, -1.2, 0.0))


def test_time_text_is_drawn(renderer: Renderer) -> None:
    a = renderer.frame(0.0, 0.0, 0.0)
    b = renderer.frame(0.0, 0.0, 0.0, time=12.5)
    top_left = (slice(0, H // 8), slice(0, W // 3))
    assert not np.array_equal(a[top_left], b[top_left])
    assert np.array_equal(a[H // 8 :], b[H // 8 :])


@pytest.mark.parametrize("theta1", [0.0, -1.0, 3.5])
def test_pendulum_is_above_pivot_upright_and_below_hanging(renderer: Renderer, theta1: float) -> None:
    pivot_x, pivot_y = renderer.project(arm_tip(theta1, L1))
    for theta2, sign in ((UP, -1), (DOWN, +1)):  # image rows grow downwards
        f = renderer.frame(theta1, theta2, 0.0)
        rows, cols = np.nonzero(mask(f, Renderer.PENDULUM_COLOR) | mask(f, Renderer.BOB_COLOR))
        assert rows.size > 200
        # All but the round joint at the pivot lies on the expected side.
        assert np.mean(sign * (rows - pivot_y) > 0) > 0.9
        # The bob sits at the projected pendulum tip, a good way from the pivot.
        bob_rows, bob_cols = np.nonzero(mask(f, Renderer.BOB_COLOR))
        tip_x, tip_y = renderer.project(pendulum_tip(theta1, theta2, L1, L2))
        assert abs(bob_rows.mean() - tip_y) < 3 and abs(bob_cols.mean() - tip_x) < 3
        assert sign * (tip_y - pivot_y) > 50
        # A vertical pendulum projects to a nearly vertical stroke through the pivot.
        assert np.abs(np.median(cols) - pivot_x) < 8


def test_pendulum_tip_geometry() -> None:
    np.testing.assert_allclose(arm_tip(0.0, L1), [L1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(pendulum_tip(0.0, UP, L1, L2), [L1, 0, L2], atol=1e-15)
    np.testing.assert_allclose(pendulum_tip(0.0, DOWN, L1, L2), [L1, 0, -L2], atol=1e-15)
    # θ2 = 0: horizontal, along the arm's tangent (-sin θ1, cos θ1, 0).
    np.testing.assert_allclose(pendulum_tip(math.pi / 2, 0.0, L1, L2), [-L2, L1, 0], atol=1e-15)


def test_pendulum_above_arm_plane_is_drawn_over_the_arm(renderer: Renderer) -> None:
    # Arm pointing at the camera, pendulum upright: on screen the pendulum runs up
    # from the arm tip over the whole arm, and it is nearer the camera.
    th1 = toward_camera()
    arm_mid = renderer.project(arm_tip(th1, L1) / 2)
    col, row = np.rint(arm_mid).astype(int)
    up = renderer.frame(th1, UP, 0.0)
    assert tuple(up[row, col]) == Renderer.PENDULUM_COLOR
    assert mask(up, Renderer.ARM_COLOR).sum() < 20
    # Hanging instead, the arm is visible again.
    down = renderer.frame(th1, DOWN, 0.0)
    assert tuple(down[row, col]) == Renderer.ARM_COLOR


def test_pendulum_below_arm_plane_is_hidden_by_arm_and_column(renderer: Renderer) -> None:
    # Arm pointing away, pendulum hanging: it is behind both the arm and the column.
    away = toward_camera() + math.pi
    arm_mid = renderer.project(arm_tip(away, L1) / 2)
    col, row = np.rint(arm_mid).astype(int)
    behind = renderer.frame(away, DOWN, 0.0)
    assert tuple(behind[row, col]) == Renderer.ARM_COLOR
    front = renderer.frame(toward_camera(), DOWN, 0.0)
    n_behind = mask(behind, Renderer.PENDULUM_COLOR).sum()
    n_front = mask(front, Renderer.PENDULUM_COLOR).sum()
    assert n_behind < 0.2 * n_front
    # Swung upright from the same place, it is in full view above the column.
    assert mask(renderer.frame(away, UP, 0.0), Renderer.PENDULUM_COLOR).sum() > 0.5 * n_front


def torque_bar(frame: np.ndarray) -> np.ndarray:
    """Torque-coloured pixels of the bar in the strip at the bottom of the frame."""
    strip = frame[int(0.9 * frame.shape[0]) :]
    return mask(strip, Renderer.TORQUE_COLOR)


def test_torque_indicator_follows_sign_magnitude_and_clips(renderer: Renderer) -> None:
    zero = renderer.frame(0.0, 0.0, 0.0)
    pos = renderer.frame(0.0, 0.0, 0.5 * U_MAX)
    neg = renderer.frame(0.0, 0.0, -0.5 * U_MAX)
    assert torque_bar(zero).sum() == 0
    assert mask(zero, Renderer.TORQUE_COLOR).sum() == 0  # no arc either
    cols_pos = np.nonzero(torque_bar(pos))[1]
    cols_neg = np.nonzero(torque_bar(neg))[1]
    assert cols_pos.size > 100 and cols_neg.size > 100
    # Opposite signs extend to opposite sides of a common centre.
    assert cols_pos.min() > cols_neg.max() - 3
    assert abs(cols_pos.size - cols_neg.size) < 0.05 * cols_pos.size
    # The arc arrow around the base (above the strip) differs with the sign too.
    scene = slice(0, int(0.9 * H))
    arc_pos, arc_neg = mask(pos[scene], Renderer.TORQUE_COLOR), mask(neg[scene], Renderer.TORQUE_COLOR)
    assert arc_pos.sum() > 50 and (arc_pos != arc_neg).sum() > 50
    # Twice the torque, about twice the bar; beyond the limit it is clipped.
    full = torque_bar(renderer.frame(0.0, 0.0, U_MAX)).sum()
    assert 1.8 < full / cols_pos.size < 2.2
    assert torque_bar(renderer.frame(0.0, 0.0, 10 * U_MAX)).sum() == full


def test_frame_is_fast(renderer: Renderer) -> None:
    # A loose guard against falling off the fast paths (about 1 ms here; the target
    # is 3 ms), not a benchmark. The process's own CPU time, which other processes on a
    # loaded machine do not lengthen as they do the wall clock's.
    times = []
    for i in range(30):
        start = time.process_time()
        renderer.frame(0.1 * i, 0.2 * i, 0.01 * i, time=0.01 * i)
        times.append(time.process_time() - start)
    assert np.median(times) < 0.015


@pytest.mark.parametrize(
    "kwargs",
    [
        {"l1": 0.0},
        {"l2": -0.1},
        {"torque_limit": 0.0},
        {"torque_limit": math.inf},
        {"width": 10},
        {"height": 100.5},
    ],
)
def test_renderer_rejects_bad_parameters(kwargs: dict[str, float]) -> None:
    args = {"l1": L1, "l2": L2, "torque_limit": U_MAX} | kwargs
    with pytest.raises(ValueError):
        Renderer(**args)


@pytest.mark.parametrize(
    "state",
    [
        (math.nan, 0.0, 0.0, None),
        (0.0, math.inf, 0.0, None),
        (0.0, 0.0, math.nan, None),
        (0.0, 0.0, 0.0, math.nan),
    ],
)
def test_frame_rejects_non_finite_input(renderer: Renderer, state: tuple) -> None:
    with pytest.raises(ValueError):
        renderer.frame(*state)


def test_show_and_close_without_a_display(renderer: Renderer) -> None:
    f = renderer.frame(0.0, 0.0, 0.0)
    renderer.show(f, fps=1000.0)
    renderer.show(f, fps=1000.0)
    renderer.close()
    renderer.close()  # closing twice is harmless
    with pytest.raises(ValueError):
        renderer.show(f, fps=0.0)
    with pytest.raises(ValueError):
        renderer.show(f.astype(np.float32), fps=30.0)
    # Frames still draw after the window is gone.
    assert renderer.frame(0.0, 0.0, 0.0).shape == (H, W, 3)


# ------------------------------------------------------------------------ GIFs


def test_save_gif_roundtrip(renderer: Renderer, tmp_path) -> None:
    frames = [renderer.frame(0.2 * i, -math.pi / 2 + 0.3 * i, 0.1 * (i - 3), time=0.04 * i) for i in range(7)]
    out = save_gif(frames, tmp_path / "anim" / "run.gif", fps=25)
    assert out == tmp_path / "anim" / "run.gif"
    assert os.listdir(out.parent) == ["run.gif"]  # no temporary file left behind
    with Image.open(out) as im:
        assert im.format == "GIF"
        assert im.n_frames == 7
        assert im.size == (W, H)
        assert im.info["duration"] == 40
        im.seek(3)
        third = np.asarray(im.convert("RGB"))
    # The palette keeps the parts' colours close.
    assert np.abs(third.astype(int) - frames[3].astype(int)).mean() < 3
    # Overwriting works, atomically replacing the old file.
    save_gif(frames[:2], out, fps=10)
    with Image.open(out) as im:
        assert im.n_frames == 2


@pytest.mark.parametrize(
    "frames",
    [
        [],
        [np.zeros((20, 30, 3), dtype=np.float64)],
        [np.zeros((20, 30), dtype=np.uint8)],
        [np.zeros((20, 30, 4), dtype=np.uint8)],
        [np.zeros((20, 30, 3), dtype=np.uint8), np.zeros((20, 31, 3), dtype=np.uint8)],
        ["not an array"],
    ],
)
def test_save_gif_rejects_bad_frames(tmp_path, frames) -> None:
    with pytest.raises(ValueError):
        save_gif(frames, tmp_path / "bad.gif", fps=10)
    assert not any(tmp_path.iterdir())


def test_save_gif_rejects_bad_fps(tmp_path) -> None:
    with pytest.raises(ValueError, match="fps"):
        save_gif([np.zeros((8, 8, 3), dtype=np.uint8)], tmp_path / "bad.gif", fps=0)


# -------------------------------------------------------------------- plotting


def _run(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2.0, n)
    states = np.stack([np.sin(t), -math.pi / 2 + t, np.cos(t), rng.normal(size=n)], axis=1)
    return t, states, 0.45 * np.sin(3 * t)


def test_plot_trajectory_writes_png(tmp_path) -> None:
    t, x, u = _run(200)
    overlay = ("experiment", *_run(150, seed=1))
    out = plot_trajectory(t, x, u, tmp_path / "figs" / "run.png", title="swing-up", overlays=[overlay])
    assert out == tmp_path / "figs" / "run.png"
    assert os.listdir(out.parent) == ["run.png"]
    with Image.open(out) as im:
        assert im.format == "PNG"
        assert im.size == (round(FIGSIZE[0] * DPI), round(FIGSIZE[1] * DPI))
        assert len(np.unique(np.asarray(im.convert("RGB")).reshape(-1, 3), axis=0)) > 10


def test_plot_trajectory_leaves_global_matplotlib_state_alone(tmp_path) -> None:
    import sys

    import matplotlib

    # The raw entry: reading rcParams["backend"] would itself resolve a backend.
    before = dict.__getitem__(matplotlib.rcParams, "backend")
    had_pyplot = "matplotlib.pyplot" in sys.modules
    plot_trajectory(*_run(20), tmp_path / "a.png")
    assert dict.__getitem__(matplotlib.rcParams, "backend") == before
    assert ("matplotlib.pyplot" in sys.modules) == had_pyplot


@pytest.mark.parametrize(
    "t, x, u",
    [
        (np.zeros(10), np.zeros((9, 4)), np.zeros(10)),
        (np.zeros(10), np.zeros((10, 3)), np.zeros(10)),
        (np.zeros(10), np.zeros((10, 4)), np.zeros((10, 1))),
        (np.zeros((10, 1)), np.zeros((10, 4)), np.zeros(10)),
        (np.zeros(0), np.zeros((0, 4)), np.zeros(0)),
    ],
)
def test_plot_trajectory_rejects_shape_mismatch(tmp_path, t, x, u) -> None:
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        plot_trajectory(t, x, u, tmp_path / "bad.png")
    assert not (tmp_path / "bad.png").exists()


def test_plot_trajectory_rejects_bad_overlay(tmp_path) -> None:
    t, x, u = _run(20)
    with pytest.raises(ValueError, match="overlays\\[0\\]"):
        plot_trajectory(t, x, u, tmp_path / "bad.png", overlays=[("exp", t, x[:-1], u)])
