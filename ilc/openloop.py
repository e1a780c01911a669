"""Plugin ilc, layer 1: the open-loop swing-up on the model, Newton-Raphson on the basis coefficients.

Section 2.1, from the parts of [`rip_gym.model.shooting`][]. The discrete model
``x_{k+1} = F(x_k, u_k)`` ([`rip_gym.model.discrete`][], Hamiltonian state
x = (θ1, θ2, p1, p2), viscous friction only) runs M = T/dt steps from x0 under
``u = Ψ λ`` ([`ilc.basis`][]). With ``φ_M(x0, u)`` its end state:

End-point error
    ``e = (e_arm, θ2 − π/2, θ̇1, θ̇2)`` at step M, in velocity coordinates (those of
    the plant's measurements, which the learning of [`ilc.learning`][] feeds in; at
    the target, upright at rest, zero velocity and zero momentum coincide, so the
    solutions are the same as for the Hamiltonian state). **The arm angle is free by
    default** (``arm_target=None``, e_arm = 0): the balancer holds the arm wherever it
    catches the pendulum (its reference is the arm angle at capture), so the arm's end
    angle does not matter for the capture, and one condition less leaves the input
    bound more room. With ``arm_target=θ`` the arm's error is ``wrap(θ1 − θ)``, so any
    turn of the arm will do. The pendulum's error is not wrapped by default
    (``wrap_pendulum=False``): the target is θ2 = +π/2 on the branch of the start
    (−π/2), so the solver does not drift to inputs that spin the pendulum over the
    top before stopping it ([`rip_gym.model.shooting.endpoint_error_k`][]).
Gradient
    ``L(λ) = C (∂φ_M/∂u) Ψ`` (4, N) from the step Jacobians along the trajectory
    ([`rip_gym.model.discrete.rollout`][], [`rip_gym.model.discrete.terminal_sensitivity`][]);
    ``C = ∂(θ, θ̇)/∂(θ, p)`` at x_M turns it into the error's coordinates. Its arm
    row is zero when the arm is free.
Penalty
    ``h(u) = γ (|u| − u_max)²`` beyond u_max, ``z = Σ_k h(u_k)``,
    ``G = ∂z/∂λ = Ψᵀ ∂z/∂u`` ([`rip_gym.model.shooting.penalty`][], whose gradient is with
    respect to the pulse inputs u).
Newton direction
    ``d``, the minimum-norm solution of ``[L; G] d = −[e; z]``
    ([`rip_gym.model.shooting.newton_direction`][]: row-equilibrated, zero rows such as the
    free arm's or G inside the bound dropped); the update is ``λ ← λ + η d``, the
    paper's ``λ − η v`` with ``v = −d``.
Armijo rule
    η halves from 1 until the merit ``‖D e‖² + z`` decreases, down to ``min_step``
    ([`rip_gym.model.shooting.armijo_rule`][]);
    ``D = diag(1, 1, τ, τ)`` with τ = ``velocity_weight`` (s) weighs a velocity error
    like the angle it makes in τ. For a full-rank ``[L; G]`` the direction is one of
    descent for any such D (the derivative along d is ``−2‖D e‖² − z``). If no step
    down to ``min_step`` decreases the merit, the solver stops and says so (taking the
    smallest step anyway, another reading of the paper's rule, only wanders).

Beyond the paper, ``max_input_step`` (N·m; off by default) caps the first trial step
so that the input changes by at most that much in one iteration: from rest the Newton
step is computed from the hanging linearization and may ask for several N·m, far
outside the region where the linearization holds (with the default basis the solve
converges without it; with fewer functions it sometimes helps).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from ilc.basis import Basis, LaguerreBasis, make_basis
from rip_gym.model import linalg
from rip_gym.model.discrete import METHODS, rollout, terminal_sensitivity
from rip_gym.model.dynamics import momenta, rhs_jacobian_k, velocities
from rip_gym.model.params import PendulumParams, get_params
from rip_gym.model.shooting import (
    armijo_rule,
    check_input_cap,
    endpoint_error_k,
    first_step,
    horizon_steps,
    newton_direction,
    penalty,
    positive,
)

__all__ = [
    "DEFAULT_BASIS",
    "DEFAULT_PARAMS",
    "HANGING",
    "ILCSettings",
    "OpenLoopResult",
    "endpoint_error",
    "error_jacobian",
    "gradient",
    "model_trajectory",
    "newton_direction_lambda",
    "solve_open_loop",
    "weighted_norm",
]

#: Hanging at rest, (θ1, θ2, θ̇1, θ̇2): the start of the swing-up.
HANGING = np.array([0.0, -np.pi / 2, 0.0, 0.0])
#: The default basis (see [`ILCSettings`][ilc.openloop.ILCSettings]) and model.
DEFAULT_BASIS = LaguerreBasis(30, 0.9)
DEFAULT_PARAMS = get_params("default")
_UPRIGHT_ANGLE = np.pi / 2


@dataclasses.dataclass(frozen=True)
class ILCSettings:
    """Everything that defines the open-loop problem and its solver.

    The defaults are the paper's (Section 5.1) except where noted.

    Attributes
    ----------
    horizon : float
        T (s); M = round(T / dt) steps. Paper: 1.5 s.
    dt : float
        Sample time ts (s), also the plant's control period. Paper: 5 ms.
    basis : Basis or mapping
        Paper: Laguerre, N = 10, a = 0.9. **N = 30, not 10** (a as the paper's): at
        a = 0.9 ten functions carry 99 % of their energy within the first 1.0 s of the
        1.5 s horizon, and on our model (``"default"``, Fv1 = 0.01) the solve does not
        converge, neither from rest nor from any of 20 random starts, and learning from
        its last iterate captures in none of 50 runs. From N = 18 on the solve
        converges from rest in about ten iterations; which of its solutions the learning
        starts from then matters: with N = 20 the learning captures within three
        iterations in 49 of 50 runs, but its learned inputs, replayed from new
        starts, capture in 70 % of the replays; with N = 30 in 50 of 50 runs (44
        after one iteration), and its learned inputs in 100 % of the replays
        (``experiments/ilc_bases.py`` varies N and a). The paper's trade-off ("large N
        means better approximation of u but it also increases the computation load")
        allows it: the solve takes milliseconds. (The Fourier basis with the paper's
        N = 10 does as well here: capture after one iteration in 50 of 50 runs.)
        The paper's N = 10 is the preset ``"paper"`` of `ilc.learning.PRESETS`;
        ``experiments/ilc_paper.py`` measures the readings of its time scale.
    gamma, u_max : float
        Penalty weight and threshold (N·m). Paper: 0.45, 0.45.
    method : {"euler", "rk4"}
        Discretization of the model: the paper's finite difference ("euler", the
        default) or RK4. The Euler map gains energy on the lightly damped pendulum (by
        a factor 1 + ω²dt² a step, 3.5 over the horizon), so its swing-up played on
        the plant without Coulomb friction, ideally sensed and started at rest, ends
        0.7 rad and 2.3 rad/s off the top, the RK4 map's less than 10⁻³ off; the
        learning removes either error.
    params : PendulumParams, str or mapping
        The model's parameters (``rip_gym.model.params.get_params``); Coulomb friction is not
        in the model.
    arm_target : float or None
        Arm angle (rad) to reach, wrapped; None leaves the arm free (the default, see
        the module docstring).
    wrap_pendulum : bool
        Aim at the nearest upright rather than θ2 = +π/2.
    velocity_weight : float
        τ (s) of the merit's weight D.
    tolerance : float
        Converged when ‖D e‖ ≤ tolerance ...
    input_tolerance : float
        ... and no input exceeds u_max by more than this (N·m).
    max_iterations : int
        Newton iterations at most.
    min_step : float
        Smallest Armijo step η.
    max_input_step : float or None
        Cap (N·m) on the largest input change of a trial step (beyond the paper; see
        the module docstring); None (default): the paper's uncapped η = 1.
    """

    horizon: float = 1.5
    dt: float = 0.005
    basis: Basis = DEFAULT_BASIS
    gamma: float = 0.45
    u_max: float = 0.45
    method: str = "euler"
    params: PendulumParams = DEFAULT_PARAMS
    arm_target: float | None = None
    wrap_pendulum: bool = False
    velocity_weight: float = 0.1
    tolerance: float = 1e-6
    input_tolerance: float = 1e-3
    max_iterations: int = 300
    min_step: float = 2.0**-10
    max_input_step: float | None = None

    def __post_init__(self) -> None:
        # Normalize what may come as names or mappings, then validate.
        object.__setattr__(self, "basis", make_basis(self.basis))
        object.__setattr__(self, "params", get_params(self.params))
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}; allowed: {sorted(METHODS)}")
        horizon_steps(self.horizon, self.dt)
        sampled = getattr(self.basis, "sample_time", self.dt)  # a basis of a continuous time
        if not math.isclose(sampled, self.dt, rel_tol=1e-9):
            raise ValueError(
                f"the basis is sampled every {sampled} s, the settings' dt is {self.dt} s; they must agree"
            )
        for name in ("gamma", "u_max", "velocity_weight", "tolerance", "input_tolerance"):
            positive(name, getattr(self, name))
        if not (0.0 < self.min_step <= 1.0):
            raise ValueError(f"min_step must lie in (0, 1], got {self.min_step!r}")
        if not (isinstance(self.max_iterations, int) and self.max_iterations >= 0):
            raise ValueError(f"max_iterations must be an integer >= 0, got {self.max_iterations!r}")
        check_input_cap("max_input_step", self.max_input_step)
        if self.arm_target is not None and not math.isfinite(self.arm_target):
            raise ValueError(f"arm_target must be a finite angle or None, got {self.arm_target!r}")

    @property
    def steps(self) -> int:
        """M, the horizon in samples."""
        return horizon_steps(self.horizon, self.dt)

    @property
    def packed(self) -> np.ndarray:
        """The model's packed parameters for the compiled kernels."""
        return self.params.packed()

    def psi(self) -> np.ndarray:
        """Ψ (M, N) of the basis over the horizon."""
        return self.basis.matrix(self.steps)

    def weights(self) -> np.ndarray:
        """Diagonal of D, the merit's weights of (e_arm, e_θ2, θ̇1, θ̇2)."""
        tau = self.velocity_weight
        return np.array([1.0, 1.0, tau, tau])

    def replace(self, **changes: Any) -> ILCSettings:
        """A validated copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form; [`from_dict`][ilc.openloop.ILCSettings.from_dict] inverts it."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["basis"] = self.basis.settings()
        out["params"] = self.params.as_dict()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ILCSettings:
        """Settings from [`to_dict`][ilc.openloop.ILCSettings.to_dict] (unknown keys raise ``ValueError``)."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown ILC settings {unknown}; allowed: {sorted(names)}")
        fields = dict(data)
        if "params" in fields:
            fields["params"] = PendulumParams(**fields["params"])
        return cls(**fields)


def endpoint_error(state: np.ndarray, settings: ILCSettings) -> np.ndarray:
    """e (4,) of an end state (θ1, θ2, θ̇1, θ̇2): arm, pendulum angle, the two rates."""
    free = settings.arm_target is None
    target = np.array([0.0 if free else settings.arm_target, _UPRIGHT_ANGLE, 0.0, 0.0])
    e = np.empty(4)
    endpoint_error_k(np.asarray(state, dtype=float), target, settings.wrap_pendulum, e)
    if free:
        e[0] = 0.0
    return e


def weighted_norm(e: np.ndarray, settings: ILCSettings) -> float:
    """‖D e‖, the size of an end-point error in rad (rates weighted by τ)."""
    return linalg.norm(settings.weights() * np.asarray(e, dtype=float))


def error_jacobian(x: np.ndarray, settings: ILCSettings) -> np.ndarray:
    """C (4, 4) = ∂e/∂x at the Hamiltonian end state x; zero arm row if the arm is free."""
    f, J = np.empty(4), np.empty((4, 4))
    rhs_jacobian_k(settings.packed, float(x[0]), float(x[1]), float(x[2]), float(x[3]), 0.0, f, J)
    C = np.zeros((4, 4))
    C[0, 0] = 0.0 if settings.arm_target is None else 1.0
    C[1, 1] = 1.0
    C[2:] = J[:2]  # rows 0, 1 of ∂ẋ/∂x are ∂θ̇/∂x
    return C


def gradient(
    A: np.ndarray, B: np.ndarray, x_end: np.ndarray, psi: np.ndarray, settings: ILCSettings
) -> np.ndarray:
    """L = C (∂φ_M/∂u) Ψ (4, N) from the step Jacobians A (M, 4, 4), B (M, 4) of a trajectory
    ending at the Hamiltonian state `x_end`."""
    return linalg.matmul(linalg.matmul(error_jacobian(x_end, settings), terminal_sensitivity(A, B)), psi)


def newton_direction_lambda(
    L: np.ndarray, e: np.ndarray, coefficients: np.ndarray, psi: np.ndarray, settings: ILCSettings
) -> tuple[np.ndarray, float]:
    """Minimum-norm d with ``[L; G] d = −[e; z]`` and the penalty z of ``u = Ψ λ``.

    Returns
    -------
    d : (N,) ndarray
        The direction in λ (zero if none is finite).
    z : float
        The penalty of the current input.
    """
    z, grad_u = penalty(linalg.matmul(psi, coefficients), settings.gamma, settings.u_max)
    d, _ = newton_direction(L, linalg.matmul(psi.T, grad_u), e, z)
    return d, z


def model_trajectory(coefficients: np.ndarray, settings: ILCSettings, x0: np.ndarray = HANGING) -> np.ndarray:
    """States (M+1, 4) (θ1, θ2, θ̇1, θ̇2) of the model under ``u = Ψ λ`` from x0 (velocity coordinates)."""
    X, _, _ = _rollout(np.asarray(coefficients, float), settings, _hamiltonian(x0, settings), jacobians=False)
    return velocities(X, settings.params)


@dataclasses.dataclass
class OpenLoopResult:
    """Outcome of [`solve_open_loop`][ilc.openloop.solve_open_loop].

    Attributes
    ----------
    coefficients : (N,) ndarray
        λ of the last accepted iterate (the best found).
    inputs : (M,) ndarray
        u = Ψ λ (N·m).
    converged : bool
        Whether the tolerances were met.
    message : str
        Why the solver stopped.
    errors : (n + 1, 4) ndarray
        End-point error e at the start and after each accepted iteration.
    error_norms : (n + 1,) ndarray
        ‖D e‖ of those.
    penalties : (n + 1,) ndarray
        z of those.
    steps : (n,) ndarray
        Accepted Armijo steps η.
    trajectory : (M+1, 4) ndarray
        Model states (θ1, θ2, θ̇1, θ̇2) under the final input.
    elapsed : float
        Wall time of the solve (s).
    """

    coefficients: np.ndarray
    inputs: np.ndarray
    converged: bool
    message: str
    errors: np.ndarray
    error_norms: np.ndarray
    penalties: np.ndarray
    steps: np.ndarray
    trajectory: np.ndarray
    elapsed: float

    @property
    def iterations(self) -> int:
        """Accepted Newton iterations."""
        return len(self.steps)

    def summary(self) -> dict[str, Any]:
        """JSON-able digest (no trajectory)."""
        return {
            "coefficients": self.coefficients.tolist(),
            "converged": self.converged,
            "message": self.message,
            "iterations": self.iterations,
            "end_error": self.errors[-1].tolist(),
            "error_norm": float(self.error_norms[-1]),
            "penalty": float(self.penalties[-1]),
            "max_abs_input": float(np.max(np.abs(self.inputs))),
            "elapsed": self.elapsed,
        }


def _hamiltonian(state: np.ndarray, settings: ILCSettings) -> np.ndarray:
    s = np.asarray(state, dtype=float)
    if s.shape != (4,) or not np.all(np.isfinite(s)):
        raise ValueError(f"x0 must be 4 finite numbers (θ1, θ2, θ̇1, θ̇2), got {state!r}")
    return momenta(s, settings.params)


def _rollout(
    coefficients: np.ndarray, settings: ILCSettings, x0: np.ndarray, jacobians: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return rollout(
        x0, linalg.matmul(settings.psi(), coefficients), settings.packed, settings.dt, settings.method, jacobians
    )


def _evaluate(
    coefficients: np.ndarray, settings: ILCSettings, x0: np.ndarray
) -> tuple[np.ndarray, float, float]:
    """(e, z, merit) of a trial λ, without Jacobians."""
    X, _, _ = _rollout(coefficients, settings, x0, jacobians=False)
    e = endpoint_error(velocities(X[-1], settings.params), settings)
    z, _ = penalty(linalg.matmul(settings.psi(), coefficients), settings.gamma, settings.u_max)
    return e, z, _merit(e, z, settings)


def _merit(e: np.ndarray, z: float, settings: ILCSettings) -> float:
    error = weighted_norm(e, settings)
    value = error * error + z
    return value if math.isfinite(value) else math.inf


def _converged(e: np.ndarray, coefficients: np.ndarray, settings: ILCSettings) -> bool:
    excess = float(np.max(np.abs(linalg.matmul(settings.psi(), coefficients)))) - settings.u_max
    return weighted_norm(e, settings) <= settings.tolerance and excess <= settings.input_tolerance


def solve_open_loop(
    settings: ILCSettings | None = None,
    x0: np.ndarray = HANGING,
    initial: np.ndarray | None = None,
) -> OpenLoopResult:
    """Newton-Raphson with Armijo halving for the open-loop swing-up on the model.

    Parameters
    ----------
    settings : ILCSettings or None
        The problem and the solver's settings (None: the defaults).
    x0 : (4,) array
        Initial state (θ1, θ2, θ̇1, θ̇2); default hanging at rest.
    initial : (N,) array or None
        Initial coefficients λ; None: zero (no input).

    Returns
    -------
    OpenLoopResult
        Also when the solver does not converge: then ``converged`` is False and
        ``message`` says why (iteration limit, no decrease at the smallest step, or a
        non-finite rollout at the start).
    """
    settings = settings or ILCSettings()
    start = time.perf_counter()
    x0_h = _hamiltonian(x0, settings)
    psi = settings.psi()
    lam = np.zeros(settings.basis.n_functions) if initial is None else np.array(initial, dtype=float)
    if lam.shape != (settings.basis.n_functions,):
        raise ValueError(f"initial must have shape ({settings.basis.n_functions},), got {lam.shape}")
    e, z, merit = _evaluate(lam, settings, x0_h)
    errors, penalties, steps = [e], [z], []
    message = ""
    while not message:
        if not math.isfinite(merit):
            message = "the rollout of the initial input is not finite"
        elif _converged(e, lam, settings):
            message = f"converged after {len(steps)} iterations"
        elif len(steps) >= settings.max_iterations:
            message = f"not converged within max_iterations={settings.max_iterations}"
        else:
            step, lam, e, z, merit = _iterate(lam, e, z, merit, psi, settings, x0_h)
            if step == 0.0:
                message = (
                    f"stalled after {len(steps)} iterations: no step down to min_step="
                    f"{settings.min_step:g} decreases the merit"
                )
            else:
                steps.append(step)
                errors.append(e)
                penalties.append(z)
    converged = message.startswith("converged")
    norms = np.array([weighted_norm(err, settings) for err in errors])
    message += f"; end-point error ‖De‖ = {norms[-1]:.3g}, penalty z = {penalties[-1]:.3g}"
    return OpenLoopResult(
        coefficients=lam,
        inputs=linalg.matmul(psi, lam),
        converged=converged,
        message=message,
        errors=np.array(errors),
        error_norms=norms,
        penalties=np.array(penalties),
        steps=np.array(steps),
        trajectory=model_trajectory(lam, settings, x0),
        elapsed=time.perf_counter() - start,
    )


def _iterate(
    lam: np.ndarray,
    e: np.ndarray,
    z: float,
    merit: float,
    psi: np.ndarray,
    settings: ILCSettings,
    x0_h: np.ndarray,
) -> tuple[float, np.ndarray, np.ndarray, float, float]:
    """One Newton iteration: (η, λ, e, z, merit) after it; η = 0 and λ kept if no decrease."""
    X, A, B = _rollout(lam, settings, x0_h, jacobians=True)
    d, _ = newton_direction_lambda(gradient(A, B, X[-1], psi, settings), e, lam, psi, settings)
    tried: dict[float, tuple[np.ndarray, float, float]] = {}

    def trial(eta: float, _: tuple[()]) -> float:
        tried[eta] = _evaluate(lam + eta * d, settings, x0_h)
        return tried[eta][2]

    first = first_step(linalg.matmul(psi, d), settings.max_input_step)
    eta, merit_t, _ = armijo_rule(trial)((), merit, first, settings.min_step)
    if eta == 0.0:
        return 0.0, lam, e, z, merit
    e_t, z_t, _ = tried[eta]
    return eta, lam + eta * d, e_t, z_t, merit_t
