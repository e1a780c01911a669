"""Layer 1: small dense linear algebra in a fixed order of operations: the same bits on every CPU.

LAPACK and BLAS pick kernels for the CPU they run on (OpenBLAS's for Haswell, for
SkylakeX, for Zen), and those sum in different orders: a balancer's gain from SciPy or
python-control moves in its 13th digit from one machine to the next, and with it every
episode the balancer takes part in. These kernels are the textbook algorithms in plain
loops, compiled without fast-math, so that each operation happens in the written order
and rounds as IEEE-754 prescribes. They are meant for the few matrices of a controller's
design (4 × 4, 5 × 5) and for ILC's basis products (a few hundred × 30), not for
large ones. ``tests/test_linalg.py`` holds each against NumPy's and SciPy's.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "cholesky_k", "cholesky_solve_k", "dare", "expm", "lqr_gain", "matmul", "matmul_k", "norm", "power_series", "solve",
]  # fmt: skip

_EXPM_TERMS = 18  # Taylor terms after scaling to ‖A‖₁ ≤ ½: a remainder below 2⁻⁷⁰
_DARE_ITERATIONS = 64  # doubling steps at most (each squares the convergence factor)


@numba.njit(cache=True)
def matmul_k(a, b):
    """``a @ b`` (2-D float arrays), each entry summed over the inner index in increasing order."""
    n, m = a.shape[0], b.shape[1]
    out = np.zeros((n, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for k in range(a.shape[1]):
                acc += a[i, k] * b[k, j]
            out[i, j] = acc
    return out


@numba.njit(cache=True)
def cholesky_k(a, n, L):
    """L[:n, :n] ← the lower Cholesky factor of the symmetric ``a[:n, :n]``; False if it is not
    positive definite (or not finite), L then unfinished."""
    for j in range(n):
        acc = a[j, j]
        for m in range(j):
            acc -= L[j, m] * L[j, m]
        if not acc > 0.0:  # also catches NaN
            return False
        L[j, j] = math.sqrt(acc)
        for i in range(j + 1, n):
            acc = a[i, j]
            for m in range(j):
                acc -= L[i, m] * L[j, m]
            L[i, j] = acc / L[j, j]
    return True


@numba.njit(cache=True)
def cholesky_solve_k(L, n, r, y):
    """y[:n] ← the solution of L Lᵀ y = r[:n], L from [`cholesky_k`][rip_gym.model.linalg.cholesky_k] (y may be r)."""
    for i in range(n):  # L w = r
        acc = r[i]
        for m in range(i):
            acc -= L[i, m] * y[m]
        y[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):  # Lᵀ y = w
        acc = y[i]
        for m in range(i + 1, n):
            acc -= L[m, i] * y[m]
        y[i] = acc / L[i, i]


@numba.njit(cache=True)
def solve(a, b):
    """x with ``a x = b`` (a square, b 2-D): Gaussian elimination with partial pivoting.

    The pivot is the entry of largest magnitude in its column, the first of equals.
    A singular ``a`` gives infinite or NaN entries (the caller checks).
    """
    n = a.shape[0]
    lu, x = a.astype(np.float64), b.astype(np.float64)
    for j in range(n):
        p = j
        for i in range(j + 1, n):
            if abs(lu[i, j]) > abs(lu[p, j]):
                p = i
        if p != j:
            for c in range(n):
                lu[j, c], lu[p, c] = lu[p, c], lu[j, c]
            for c in range(x.shape[1]):
                x[j, c], x[p, c] = x[p, c], x[j, c]
        for i in range(j + 1, n):
            f = lu[i, j] / lu[j, j]
            for c in range(j + 1, n):
                lu[i, c] -= f * lu[j, c]
            for c in range(x.shape[1]):
                x[i, c] -= f * x[j, c]
    for i in range(n - 1, -1, -1):
        for c in range(x.shape[1]):
            acc = x[i, c]
            for k in range(i + 1, n):
                acc -= lu[i, k] * x[k, c]
            x[i, c] = acc / lu[i, i]
    return x


@numba.njit(cache=True)
def expm(a):
    """The matrix exponential of a square ``a``: Taylor series after scaling, then squaring."""
    n = a.shape[0]
    norm = 0.0
    for j in range(n):
        col = 0.0
        for i in range(n):
            col += abs(a[i, j])
        norm = max(norm, col)
    squarings = 0
    scale = 1.0
    while norm * scale > 0.5:
        scale *= 0.5
        squarings += 1
    s = a * scale
    out = np.eye(n)
    term = np.eye(n)
    for k in range(1, _EXPM_TERMS + 1):
        term = matmul_k(term, s) / k
        out += term
    for _ in range(squarings):
        out = matmul_k(out, out)
    return out


@numba.njit(cache=True)
def dare(A, B, Q, R):
    """Stabilizing solution X of ``X = Aᵀ X A − Aᵀ X B (R + Bᵀ X B)⁻¹ Bᵀ X A + Q``.

    The structured doubling algorithm (Chu, Fan, Lin & Wang 2004): from A₀ = A,
    G₀ = B R⁻¹ Bᵀ, H₀ = Q, with W = I + G H,
    ``A ← A W⁻¹ A``, ``G ← G + A W⁻¹ G Aᵀ``, ``H ← H + Aᵀ H W⁻¹ A``;
    H converges quadratically to X. It stops when H no longer changes in the 1-norm
    beyond 1e-15 of its size, after at most 64 steps. Returns NaNs where no step gives
    a finite W⁻¹ (no stabilizing solution).
    """
    n = A.shape[0]
    Ak, Hk = A.astype(np.float64), Q.astype(np.float64)
    Gk = matmul_k(B, matmul_k(solve(R, np.eye(R.shape[0])), B.T))
    eye = np.eye(n)
    for _ in range(_DARE_ITERATIONS):
        W = eye + matmul_k(Gk, Hk)
        WA, WG = solve(W, Ak), solve(W, Gk)
        G_next = Gk + matmul_k(Ak, matmul_k(WG, Ak.T))
        H_next = Hk + matmul_k(Ak.T, matmul_k(Hk, WA))
        A_next = matmul_k(Ak, WA)
        G_next, H_next = 0.5 * (G_next + G_next.T), 0.5 * (H_next + H_next.T)
        change, size = np.abs(H_next - Hk).sum(axis=0).max(), np.abs(H_next).sum(axis=0).max()
        Ak, Gk, Hk = A_next, G_next, H_next
        if not np.isfinite(size):
            return np.full((n, n), np.nan)
        if change <= 1e-15 * size:
            break
    return Hk


def lqr_gain(
    Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete LQR: ``K, S, E = lqr_gain(Ad, Bd, Q, R)``.

    Minimizes ``Σ x[k]ᵀ Q x[k] + u[k]ᵀ R u[k]`` for ``x[k+1] = Ad x[k] + Bd u[k]``
    with ``u = −K x``.

    Returns
    -------
    K : (1, 4) ndarray
        State feedback gain.
    S : (4, 4) ndarray
        Solution of the discrete algebraic Riccati equation.
    E : (4,) ndarray
        Closed-loop eigenvalues, of ``Ad − Bd K`` (from LAPACK, for reading only).

    Notes
    -----
    ``control.dlqr``'s result, computed in a fixed order of operations
    (this module's kernels) so that K has the same bits on every CPU.
    """
    Ad, Bd, Q, R = (np.asarray(m, dtype=float) for m in (Ad, Bd, Q, R))
    S = dare(Ad, Bd, Q, R)
    BtS = matmul(Bd.T, S)
    K = solve(R + matmul(BtS, Bd), matmul(BtS, Ad))
    # portable: the poles are for reading
    return K, S, np.linalg.eigvals(Ad - matmul(Bd, K))


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` for 1-D and 2-D float arrays, as [`matmul_k`][rip_gym.model.linalg.matmul_k] sums (NumPy's shapes)."""
    a2, b2 = np.atleast_2d(np.asarray(a, dtype=np.float64)), np.asarray(b, dtype=np.float64)
    b2 = b2.reshape(-1, 1) if b2.ndim == 1 else b2
    out = matmul_k(np.ascontiguousarray(a2), np.ascontiguousarray(b2))
    if np.ndim(b) == 1:
        out = out[:, 0]
    return out[0] if np.ndim(a) == 1 else out


def norm(v: np.ndarray) -> float:
    """The Euclidean norm of a vector, its squares summed in increasing index."""
    v = np.ravel(np.asarray(v, dtype=np.float64))
    return math.sqrt(float(matmul_k(v.reshape(1, -1), v.reshape(-1, 1))[0, 0]))


def power_series(a: float, n: int) -> np.ndarray:
    """(1, a, a², …, a^{n−1}) by repeated multiplication (``a ** k`` calls the C library's pow)."""
    out = np.empty(n)
    x = 1.0
    for i in range(n):
        out[i] = x
        x *= a
    return out
