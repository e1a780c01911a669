"""What users see: the simulate summary, the animation's cost, the plots' reference lines and bars."""

import numpy as np

from rip_gym.cli.main import main
from rip_gym.envs import render
from rip_gym.envs.make import make_env
from rip_gym.evaluation.compare import success_figure
from rip_gym.evaluation.episodes import run_episode
from rip_gym.plotting import _references
from rip_gym.policies.registry import make_policy


def test_simulate_reports_the_arm_range_not_its_net_travel(tmp_path, capsys):
    assert main(["simulate", "--no-gif", "--out", str(tmp_path)]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("pendulum angle"))
    arm_min, arm_max = (float(v.rstrip("°")) for v in line.split("arm angle: min ")[1].split(", max "))
    env = make_env()
    states = np.degrees(run_episode(env, make_policy("nmpc", env), seed=0).states[:, 0])
    assert (arm_min, arm_max) == (round(states.min(), 1), round(states.max(), 1))
    # NMPC swings the arm out by about 120° and brings it back: the net travel is a few degrees
    assert arm_max - arm_min > 100.0 and abs(states[-1] - states[0]) < 20.0


def test_simulate_draws_only_the_frames_of_the_animation(tmp_path, monkeypatch):
    drawn = []
    frame = render.Renderer.frame
    monkeypatch.setattr(render.Renderer, "frame", lambda self, *a, **k: drawn.append(1) or frame(self, *a, **k))
    assert main(["simulate", "--policy", "zero", "--out", str(tmp_path), "--gif-fps", "25"]) == 0
    assert len(drawn) == 125 + 8  # 1000 steps of 5 ms at 25 frames/s: every 8th (not all 1000), and 8 for the palette


def test_the_pendulum_panel_marks_every_upright_and_hanging_angle_in_range():
    assert _references(-280.0, -80.0) == [(-270.0, "-"), (-90.0, "--")]
    assert _references(-100.0, 100.0) == [(-90.0, "--"), (90.0, "-")]
    assert (450.0, "-") in _references(-100.0, 460.0) and (270.0, "--") in _references(-100.0, 460.0)


def test_the_success_chart_labels_every_bar_with_its_value():
    results = [
        {"policy": p, "scenario": s, "status": "ok", "aggregate": {"swung_up_rate": r}}
        for p, r in (("good", 1.0), ("none", 0.0))
        for s in ("a", "b")
    ]
    ax = success_figure(results).axes[0]
    labels = sorted(t.get_text() for t in ax.texts)
    assert labels == ["0", "0", "100", "100"]
    assert np.allclose(sorted(b.get_height() for b in ax.patches), [0, 0, 100, 100])


def test_the_success_chart_gives_each_of_eleven_policies_its_own_colour():
    results = [{"policy": f"p{k}", "scenario": "a", "status": "ok", "aggregate": {"swung_up_rate": 1.0}}
               for k in range(11)]  # fmt: skip
    ax = success_figure(results).axes[0]
    assert len({tuple(b.get_facecolor()) for b in ax.patches}) == 11
