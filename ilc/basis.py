"""Plugin ilc, layer 1: basis functions of the open-loop input, ``u = Ψ λ`` (eq. 2-3, Appendix A).

A [`Basis`][ilc.basis.Basis] turns a horizon of M samples into the matrix ``Ψ`` (M, N) whose
column n is the n-th basis function sampled at k = 0 … M−1, so that the input is
``u_k = Ψ_k λ`` with N coefficients λ.

[`LaguerreBasis`][ilc.basis.LaguerreBasis]
    The discrete Laguerre functions of Appendix A, by the recursion
    ``L_{k+1} = Ω L_k``, ``L_0 = √(1−a²) (1, a, …, a^{N−1})``, Ω lower triangular with
    a on the diagonal and ``Ω_ij = a^{i−j−1} (a² − 1)`` below it. The set is
    orthonormal over k = 0 … ∞ (the square root is lost in the printed text; the lost
    root scales every function alike, which changes λ but not the solved input).
    ``hold=k`` advances the recursion once every k samples (ψ_k = L_{⌊k/hold⌋}/√hold),
    one reading of the paper's time scale (``experiments/ilc_paper.py``).
    Function i (from 0) is the impulse response, from k = 0, of
    ``(−1)^i √(1−a²)/(1 − a z⁻¹) · ((z⁻¹ − a)/(1 − a z⁻¹))^i``: the paper's
    ``L_i(z) = √(1−a²)/(z − a) · ((a z − 1)/(z − a))^{i−1}`` (i from 1) without its
    one-sample delay, whose inner factor is ``−(z⁻¹ − a)/(1 − a z⁻¹)``; the sign does
    not change the span. The functions decay like ``a^k``, so the input fades out
    towards the end of the horizon: function n has 99 % of its energy within about
    20 (n + 1) samples at a = 0.9, 43 (n + 1) at a = 0.95.
[`FourierBasis`][ilc.basis.FourierBasis]
    ``1, cos(2πk/M), sin(2πk/M), cos(4πk/M), …`` (the first N of them), scaled to be
    orthonormal over the horizon. It does not decay: the paper's alternative, which it
    found worse ("Laguerre functions decay exponentially toward the end of the horizon
    ... avoiding control peaking at the end of the horizon").
[`ContinuousLaguerreBasis`][ilc.basis.ContinuousLaguerreBasis]
    The continuous-time Laguerre functions of Appendix A (eq. 17-18),
    ``f_i(t) = √(2p) e^{−pt} L_{i−1}(2pt)`` with the Laguerre polynomial L_{i−1} and pole
    p (1/s), sampled at t_k = k ts and scaled by √ts so that the sampled set is
    orthonormal as ts → 0. With ``p = −ln(a)/τ`` it decays by the paper's a once per
    time unit τ, another reading of a = 0.9 (``experiments/ilc_paper.py``).
"""

from __future__ import annotations

import abc
import dataclasses
import functools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from rip_gym.model import linalg
from rip_gym.model.elementary import cos_array, exp_array, log, sin_array

__all__ = ["BASES", "Basis", "ContinuousLaguerreBasis", "FourierBasis", "LaguerreBasis", "make_basis"]


class Basis(abc.ABC):
    """N basis functions, sampled over a horizon by [`matrix`][ilc.basis.Basis.matrix]."""

    kind: str = ""

    @property
    @abc.abstractmethod
    def n_functions(self) -> int:
        """Number N of functions (coefficients)."""

    @abc.abstractmethod
    def matrix(self, M: int) -> np.ndarray:
        """Ψ (M, N): column n is function n at k = 0 … M−1 (read-only)."""

    def settings(self) -> dict[str, Any]:
        """JSON-able description; [`make_basis`][ilc.basis.make_basis] rebuilds the basis from it."""
        return {"kind": self.kind, **dataclasses.asdict(self)}  # type: ignore[call-overload]


def _check_count(n_functions: int) -> None:
    if not (isinstance(n_functions, (int, np.integer)) and n_functions >= 1):
        raise ValueError(f"n_functions must be an integer >= 1, got {n_functions!r}")


def _check_horizon(M: int) -> int:
    if not (isinstance(M, (int, np.integer)) and M >= 1):
        raise ValueError(f"the horizon M must be an integer >= 1, got {M!r}")
    return int(M)


@dataclasses.dataclass(frozen=True)
class LaguerreBasis(Basis):
    """Discrete Laguerre functions of Appendix A.

    Parameters
    ----------
    n_functions : int
        N, the number of functions (paper: 10).
    pole : float
        Laguerre pole a in (0, 1), the decay factor (paper: 0.9).
    hold : int
        Samples per step of the recursion (1: the paper's, once per sample). With
        ``hold=k`` each L_j is held for k samples and divided by √k, so the sampled set
        stays orthonormal.
    """

    n_functions: int = 10
    pole: float = 0.9
    hold: int = 1
    kind = "laguerre"

    def __post_init__(self) -> None:
        _check_count(self.n_functions)
        if not (isinstance(self.pole, (int, float)) and 0.0 < self.pole < 1.0):
            raise ValueError(f"the Laguerre pole must lie in (0, 1), got {self.pole!r}")
        if not (isinstance(self.hold, (int, np.integer)) and self.hold >= 1):
            raise ValueError(f"hold must be an integer >= 1 (samples per recursion step), got {self.hold!r}")

    def omega(self) -> np.ndarray:
        """Ω (N, N): a on the diagonal, ``a^{i−j−1} (a² − 1)`` below it."""
        a, n = float(self.pole), self.n_functions
        i, j = np.indices((n, n))
        below = np.where(i > j, linalg.power_series(a, n)[np.maximum(i - j - 1, 0)] * (a * a - 1.0), 0.0)
        return below + a * np.eye(n)

    def initial(self) -> np.ndarray:
        """L_0 = √(1 − a²) (1, a, …, a^{N−1})."""
        a = float(self.pole)
        return math.sqrt(1.0 - a * a) * linalg.power_series(a, self.n_functions)

    def matrix(self, M: int) -> np.ndarray:
        return _laguerre_matrix(self.n_functions, float(self.pole), int(self.hold), _check_horizon(M))


@functools.lru_cache(maxsize=64)
def _laguerre_matrix(n: int, a: float, hold: int, M: int) -> np.ndarray:
    basis = LaguerreBasis(n, a)
    omega, L = basis.omega(), basis.initial()
    steps = np.empty((-(-M // hold), n))
    for k in range(len(steps)):
        steps[k] = L
        L = linalg.matmul(omega, L)
    out = np.repeat(steps, hold, axis=0)[:M] / math.sqrt(hold)
    out.flags.writeable = False  # shared by the cache
    return out


@dataclasses.dataclass(frozen=True)
class ContinuousLaguerreBasis(Basis):
    """Continuous-time Laguerre functions of Appendix A (eq. 17), sampled.

    Parameters
    ----------
    n_functions : int
        N, the number of functions.
    pole : float
        Laguerre pole p (1/s), > 0; the functions decay like e^{−pt}. Default
        −ln(0.9)/5 ms = 21.07 1/s, the paper's a = 0.9 per 5 ms sample.
    sample_time : float
        ts (s), the spacing of the samples (the ILC's dt; default 5 ms, the paper's).
    """

    n_functions: int = 10
    pole: float = -log(0.9) / 0.005
    sample_time: float = 0.005
    kind = "laguerre-continuous"

    def __post_init__(self) -> None:
        _check_count(self.n_functions)
        for name in ("pole", "sample_time"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")

    def matrix(self, M: int) -> np.ndarray:
        return _continuous_laguerre_matrix(
            self.n_functions, float(self.pole), float(self.sample_time), _check_horizon(M)
        )


@functools.lru_cache(maxsize=64)
def _continuous_laguerre_matrix(n: int, p: float, ts: float, M: int) -> np.ndarray:
    t = np.arange(M) * ts
    decay = math.sqrt(2.0 * p * ts) * exp_array(-p * t)
    out = decay[:, None] * _laguerre_polynomials(n, 2.0 * p * t)
    out.flags.writeable = False
    return out


def _laguerre_polynomials(n: int, x: np.ndarray) -> np.ndarray:
    """(len(x), n): the Laguerre polynomials L_0 … L_{n−1} at x, by their three-term recurrence
    ``(i + 1) L_{i+1} = (2i + 1 − x) L_i − i L_{i−1}``."""
    out = np.empty((len(x), n))
    out[:, 0] = 1.0
    if n > 1:
        out[:, 1] = 1.0 - x
    for i in range(1, n - 1):
        out[:, i + 1] = ((2 * i + 1 - x) * out[:, i] - i * out[:, i - 1]) / (i + 1)
    return out


@dataclasses.dataclass(frozen=True)
class FourierBasis(Basis):
    """The first N of ``1, cos(2πk/M), sin(2πk/M), cos(4πk/M), sin(4πk/M), …``, orthonormal.

    Parameters
    ----------
    n_functions : int
        N, the number of functions. The period is the horizon M, so N must not exceed
        M (beyond that the sampled functions are no longer independent).
    """

    n_functions: int = 10
    kind = "fourier"

    def __post_init__(self) -> None:
        _check_count(self.n_functions)

    def matrix(self, M: int) -> np.ndarray:
        M = _check_horizon(M)
        if self.n_functions > M:
            raise ValueError(
                f"a Fourier basis of {self.n_functions} functions needs a horizon M >= N, got {M}"
            )
        return _fourier_matrix(self.n_functions, M)


@functools.lru_cache(maxsize=64)
def _fourier_matrix(n: int, M: int) -> np.ndarray:
    k = np.arange(M)
    columns = [np.full(M, 1.0 / math.sqrt(M))]
    for j in range(1, n):
        harmonic = (j + 1) // 2
        trig = cos_array if j % 2 else sin_array
        column = trig(2.0 * np.pi * harmonic * k / M)
        columns.append(column / linalg.norm(column))  # √(2/M), but exact also at the Nyquist harmonic
    out = np.stack(columns, axis=1)
    out.flags.writeable = False
    return out


#: Basis classes by their ``kind``.
BASES: dict[str, type[Basis]] = {
    "laguerre": LaguerreBasis,
    "laguerre-continuous": ContinuousLaguerreBasis,
    "fourier": FourierBasis,
}


def make_basis(spec: Basis | Mapping[str, Any]) -> Basis:
    """A basis from itself or from [`Basis.settings`][ilc.basis.Basis.settings] (``{"kind": ..., **fields}``).

    Raises
    ------
    ValueError
        For an unknown kind or invalid fields.
    """
    if isinstance(spec, Basis):
        return spec
    fields = dict(spec)
    kind = fields.pop("kind", "laguerre")
    if kind not in BASES:
        raise ValueError(f"unknown basis kind {kind!r}; allowed: {sorted(BASES)}")
    try:
        return BASES[kind](**fields)
    except TypeError as err:
        raise ValueError(f"invalid fields for a {kind} basis: {err}") from None
