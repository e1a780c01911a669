"""Layer 3: frames and animations of the rotary inverted (Furuta) pendulum.

[`Renderer`][rip_gym.envs.render.renderer.Renderer] draws a 3-D perspective view of the apparatus into an RGB array
(headless, on an off-screen pygame Surface) and can show such frames in a window;
[`save_gif`][rip_gym.envs.render.gif.save_gif] writes a sequence of frames as an animated GIF.

Geometry (SI units, radians): the arm of length ``l1`` turns about the vertical z axis
by θ1, so its tip is at ``l1 (cos θ1, sin θ1, 0)``. The pendulum of length ``l2``
hangs from the tip and swings in the plane of the arm's tangent
``t = (-sin θ1, cos θ1, 0)`` and ``z``: its tip is at
``arm_tip + l2 (cos θ2 t + sin θ2 z)``. θ2 = -π/2 hangs straight down, θ2 = +π/2 is
upright.

The modules, by job: [`geometry`][rip_gym.envs.render.geometry] (where the parts are),
[`camera`][rip_gym.envs.render.camera] (world to pixels), [`draw`][rip_gym.envs.render.draw]
(primitives on a Surface, and its pixels as an array), [`scene`][rip_gym.envs.render.scene]
(the apparatus), [`hud`][rip_gym.envs.render.hud] (torque bar and clock),
[`window`][rip_gym.envs.render.window] and [`gif`][rip_gym.envs.render.gif];
[`renderer`][rip_gym.envs.render.renderer] puts them together.

pygame is imported only when a [`Renderer`][rip_gym.envs.render.renderer.Renderer] is made, so importing this package
needs neither pygame nor a display; drawing frames needs pygame but no display.
"""

from rip_gym.envs.render.geometry import arm_tip, pendulum_tip
from rip_gym.envs.render.gif import save_gif
from rip_gym.envs.render.renderer import Renderer

__all__ = ["Renderer", "save_gif", "arm_tip", "pendulum_tip"]
