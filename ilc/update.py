"""Plugin ilc, layer 1: the learning's update from a trial on the plant (Section 2.2, step 3).

The Newton step of Section 2.1 ([`ilc.openloop`][]) with the *measured* end-point
error and the gradient of the model linearized along the *measured* trajectory and
the *applied* (saturated) input: the measured (θ, θ̇) are turned into the model's
Hamiltonian state with the model's M(θ2), and the step Jacobians A_k, B_k are
evaluated there ([`jacobians_along`][ilc.update.jacobians_along]), not along the model's own rollout. The
penalty row is that of the commanded input Ψλ.
"""

from __future__ import annotations

import numba
import numpy as np

from ilc.openloop import ILCSettings, endpoint_error, gradient, newton_direction_lambda
from rip_gym.model.discrete import METHODS, rollout_k
from rip_gym.model.dynamics import momenta

__all__ = ["jacobians_along", "jacobians_along_k", "learning_direction"]


@numba.njit(cache=True)
def jacobians_along_k(k, X, u, dt, method, A, B):
    """A[t], B[t] of the model's step from the given states X[t] (not its own rollout)."""
    out = np.empty((2, 4))
    for t in range(u.shape[0]):
        rollout_k(k, X[t], u[t : t + 1], dt, method, out, A[t : t + 1], B[t : t + 1])


def jacobians_along(
    X: np.ndarray, u: np.ndarray, k: np.ndarray, dt: float, method: str = "euler"
) -> tuple[np.ndarray, np.ndarray]:
    """Step Jacobians of the model at given states and inputs.

    Parameters
    ----------
    X : (M, 4) or (M+1, 4) array
        Hamiltonian states (θ1, θ2, p1, p2), e.g. a measured trajectory.
    u : (M,) array
        Inputs (N·m) applied at those states.
    k : (13,) array
        Packed model parameters.
    dt : float
        Sample time (s).
    method : {"euler", "rk4"}

    Returns
    -------
    A : (M, 4, 4) ndarray
        ∂F/∂x at (X[t], u[t]).
    B : (M, 4) ndarray
        ∂F/∂u at (X[t], u[t]).
    """
    u = np.ascontiguousarray(u, dtype=float).reshape(-1)
    X = np.ascontiguousarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != 4 or X.shape[0] < len(u):
        raise ValueError(f"X must have shape (M, 4) or (M+1, 4) for {len(u)} inputs, got {X.shape}")
    A, B = np.empty((len(u), 4, 4)), np.empty((len(u), 4))
    jacobians_along_k(np.asarray(k, float), X, u, float(dt), METHODS[method], A, B)
    return A, B


def learning_direction(
    coefficients: np.ndarray, measured: np.ndarray, applied: np.ndarray, settings: ILCSettings
) -> tuple[np.ndarray, np.ndarray, float]:
    """The update direction of one trial (step 3 of Section 2.2).

    Parameters
    ----------
    coefficients : (N,) array
        λ of the trial.
    measured : (M+1, 4) array
        Measured (θ1, θ2, θ̇1, θ̇2), angles unwrapped, at samples 0 … M.
    applied : (M,) array
        The torque the plant received (N·m), saturated.
    settings : ILCSettings

    Returns
    -------
    d : (N,) ndarray
        Minimum-norm solution of ``[L; G] d = −[e; z]`` (the update is λ + η d).
    e : (4,) ndarray
        The measured end-point error.
    z : float
        Penalty of the commanded input Ψλ.
    """
    M = settings.steps
    Y = np.asarray(measured, dtype=float)[: M + 1]
    if Y.shape != (M + 1, 4):
        raise ValueError(f"measured must hold the M+1 = {M + 1} samples of the horizon, got {Y.shape}")
    X = momenta(Y, settings.packed)
    A, B = jacobians_along(X, applied[:M], settings.packed, settings.dt, settings.method)
    psi = settings.psi()
    e = endpoint_error(Y[M], settings)
    d, z = newton_direction_lambda(gradient(A, B, X[M], psi, settings), e, coefficients, psi, settings)
    return d, e, z
