"""The loop container, its closed loops and stability tests, frequency responses and the frequency grid.

Part of the margin engine :mod:`l1sym.analysis.allmargin` (methods and references there)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ...errors import ConfigError, DimensionError, LoopTypeError
from .constants import (
    ALPHA_TWO_TOL,
    BOUNDARY_GAP,
    BOUNDARY_SCATTER,
    BOUNDARY_TOL,
    DEDUPE_RTOL,
    GRID_CLUSTER,
    GRID_PER_DECADE,
    GRID_SPAN,
    GRID_UNIFORM,
    POLE_GROUP_TOL,
    STABLE_TOL,
)
from .results import DiskMargin
from .scalar import brentq, minimize_bounded


# -- the loop ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Loop:
    """A loop ``L = C (xI - A)^-1 B + D`` for negative unity feedback; ``dt = 0`` continuous, ``dt > 0`` discrete.

    Gains ``k`` scale the loop at its input: ``L k`` (a number, complex allowed, or m per-channel values).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float

    @property
    def continuous(self) -> bool:
        return self.dt == 0

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    @cached_property
    def boundary(self) -> tuple[list[tuple[float, float]], int, np.ndarray]:
        """:func:`_boundary_groups` of this loop, once per loop (the grid and the boundary frequencies both read it)."""
        groups, unstable, rest = _boundary_groups(self)
        return tuple(groups), unstable, rest  # type: ignore[return-value]  # read-only: a tuple

    @cached_property
    def schur(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(T, Q^H B, C Q)`` of the complex Schur form ``A = Q T Q^H`` (T upper triangular), once per loop."""
        import scipy.linalg as sla  # here: 0.25-0.6 s to import, paid only where it computes

        T, Q = sla.schur(self.A.astype(complex), output="complex")
        return T, Q.conj().T @ self.B, self.C @ Q

    # closed loops -----------------------------------------------------------------------------------------------
    def closed(self, k: Any = 1.0) -> np.ndarray:
        """State matrix of the closed loop ``u = -L k u``: ``A - B K (I + D K)^-1 C``, ``K = diag(k)``."""
        K = np.diag(np.broadcast_to(np.asarray(k), (self.m,)).astype(complex if np.iscomplexobj(k) else float))
        return self.A - self.B @ K @ np.linalg.solve(np.eye(self.m) + self.D @ K, self.C)

    def closed_poles(self, k: Any = 1.0) -> np.ndarray:
        """Closed-loop poles with the loop scaled by ``k``; for a single-input loop and ``|k| > 1`` the ``n``
        finite generalised eigenvalues of ``[[A, B], [-C, -(D + 1/k)]] - s [[I, 0], [0, 0]]`` (no ``k`` is
        multiplied into the matrix, so a large gain is decided as accurately as a small one)."""
        import scipy.linalg as sla  # here: 0.25-0.6 s to import, paid only where it computes

        if self.n == 0:
            return np.zeros(0)
        if self.m == 1 and np.ndim(k) == 0 and abs(k) > 1.0:
            n = self.n
            M = np.block([[self.A, self.B], [-self.C, -(self.D + 1.0 / k)]])
            N = np.zeros_like(M, dtype=float)
            N[:n, :n] = np.eye(n)
            alpha, beta = sla.eigvals(M, N, homogeneous_eigvals=True)
            return _finite_first(alpha, beta, n)
        Ik = np.eye(self.m) + self.D @ np.diag(np.broadcast_to(np.asarray(k), (self.m,)))
        if np.linalg.cond(Ik) > 1.0 / np.finfo(float).eps:
            return np.array([np.inf])  # ill-posed: I + D K singular
        return np.linalg.eigvals(self.closed(k))

    def closed_poles_explicit(self, k: Any = 1.0) -> np.ndarray:
        """Closed-loop poles from the explicit state matrix ``A - B K (I + D K)^-1 C`` (LAPACK's balanced QR), for
        every gain: a second computation beside :meth:`closed_poles` (whose large gains go through the QZ
        algorithm on a pencil), used by the verification."""
        if self.n == 0:
            return np.zeros(0)
        Ik = np.eye(self.m) + self.D @ np.diag(np.broadcast_to(np.asarray(k), (self.m,)))
        if np.linalg.cond(Ik) > 1.0 / np.finfo(float).eps:
            return np.array([np.inf])
        return np.linalg.eigvals(self.closed(k))

    def balanced(self) -> Loop:
        """The same loop in diagonally scaled state coordinates: ``D^-1 A D``, ``D^-1 B``, ``C D`` with ``D`` the
        powers of two that balance the rows and columns of ``[[A, B], [C, 0]]`` (LAPACK's gebal, as MATLAB's
        ``ssbal`` / SLICOT's TB01ID); a single-input loop also trades a power of two between ``B`` and ``C``.
        Exact in floating point (powers of two), so ``L`` is unchanged to the last bit of each product, while a
        realisation with coefficients spanning decades (the canonical form of ``3e8 / (s + 1e4)^2``) gets
        eigenvalues and pencils that are decided to rounding instead of to ``eps ||A||``."""
        import scipy.linalg as sla  # here: 0.25-0.6 s to import, paid only where it computes

        n, m = self.n, self.m
        if n == 0:
            return self
        S = np.block([[self.A, self.B], [self.C, np.zeros((self.C.shape[0], m))]])
        _, (scale, _) = sla.matrix_balance(S, permute=False, separate=True)
        d = scale[:n]
        io = float(scale[n]) if m == 1 else 1.0
        return Loop(
            self.A / d[:, None] * d[None, :], self.B / d[:, None] * io, self.C * d[None, :] / io, self.D, self.dt
        )

    def stability(self, k: Any = 1.0) -> float:
        """Spectral radius (discrete) or largest real part (continuous) of the closed loop."""
        return stability_measure(self.closed_poles(k), self.dt)

    def stable(self, k: Any = 1.0) -> bool:
        return is_stable(self.closed_poles(k), self.dt)

    # responses --------------------------------------------------------------------------------------------------
    def response(self, omega) -> np.ndarray:
        """``L`` at each ``omega`` (rad/s), shape (k, m, m); ``omega = inf`` (continuous) gives ``D``."""
        return freqresp(self, omega)

    def channel(self, i: int) -> Loop:
        """The loop seen at channel ``i`` with every other channel closed (loop-at-a-time)."""
        if self.m == 1:
            return self
        o = [j for j in range(self.m) if j != i]
        A, B, C, D = self.A, self.B, self.C, self.D
        I_oo = np.eye(len(o)) + D[np.ix_(o, o)]
        if np.linalg.cond(I_oo) > 1.0 / np.finfo(float).eps:
            raise ConfigError(
                f"the loop at channel {i} with the other channels closed is ill-posed: I + D of the other "
                "channels is singular (their feedback has no solution at infinite frequency)"
            )
        W = np.linalg.inv(I_oo)
        Bo, Co = B[:, o], C[o]
        return Loop(
            A - Bo @ W @ Co,
            B[:, [i]] - Bo @ W @ D[np.ix_(o, [i])],
            C[[i]] - D[np.ix_([i], o)] @ W @ Co,
            D[np.ix_([i], [i])] - D[np.ix_([i], o)] @ W @ D[np.ix_(o, [i])],
            self.dt,
        )

    def with_sample_delay(self, d: int) -> Loop:
        """``L z^-d`` (discrete, single input): ``d`` whole samples of delay at the input, as a shift register."""
        if d == 0:
            return self
        n, m = self.n, self.m
        N = n + d * m
        A = np.zeros((N, N))
        A[:n, :n] = self.A
        A[:n, n + (d - 1) * m :] = self.B
        for i in range(1, d):
            A[n + i * m : n + (i + 1) * m, n + (i - 1) * m : n + i * m] = np.eye(m)
        B = np.zeros((N, m))
        B[n : n + m] = np.eye(m)
        C = np.hstack([self.C, np.zeros((self.C.shape[0], (d - 1) * m)), self.D])
        return Loop(A, B, C, np.zeros_like(self.D), self.dt)


def _finite_first(alpha: np.ndarray, beta: np.ndarray, n: int) -> np.ndarray:
    """The ``n`` eigenvalues ``alpha / beta`` of a pencil nearest 0.  ``beta = 0`` is an infinite eigenvalue; a
    finite one whose ratio overflows (a pole beyond 1.8e308: a loop gain of 1e300 times a gain of 1e9) keeps its
    direction at the largest float, so its half-plane is still decided (it was an inf, read as unstable)."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        w = alpha / np.where(beta == 0, 1.0, beta)
        huge = (beta != 0) & ~np.isfinite(w)
        w = np.where(huge, np.exp(1j * np.angle(alpha * np.conj(beta))) * np.finfo(float).max, w)
    w = np.where((beta == 0) | ~np.isfinite(w), np.inf, w)
    return w[np.argsort(np.abs(w), kind="stable")[:n]]


def stability_measure(poles: np.ndarray, dt: float) -> float:
    """Spectral radius (``dt > 0``) or largest real part (``dt = 0``) of ``poles`` (0 / -inf if none)."""
    if poles.size == 0:
        return 0.0 if dt else -math.inf
    if not np.all(np.isfinite(poles)):
        return math.inf
    return float(np.max(np.abs(poles))) if dt else float(np.max(poles.real))


def is_stable(poles: np.ndarray, dt: float) -> bool:
    """Every pole inside the boundary by STABLE_TOL (see the constant)."""
    if poles.size == 0:
        return True
    if not np.all(np.isfinite(poles)):
        return False
    if dt:
        return bool(np.max(np.abs(poles)) < 1.0 - STABLE_TOL)
    return bool(np.all(poles.real < -STABLE_TOL * np.maximum(1.0, np.abs(poles))))


def is_unstable(poles: np.ndarray, dt: float) -> bool:
    """Some pole clearly outside the boundary (by STABLE_TOL): not stable *and* not marginal."""
    if poles.size == 0:
        return False
    if not np.all(np.isfinite(poles)):
        return True
    if dt:
        return bool(np.max(np.abs(poles)) > 1.0 + STABLE_TOL)
    return bool(np.any(poles.real > STABLE_TOL * np.maximum(1.0, np.abs(poles))))


def as_loop(L) -> Loop:
    """A :class:`Loop` from a python-control ``StateSpace`` / ``TransferFunction`` or an ``(A, B, C, D, dt)`` tuple,
    checked once here (the engine trusts it afterwards).

    Raises
    ------
    LoopTypeError
        ``L`` is none of those, or a part of it is not real numbers (a string, complex entries, a boolean or
        complex ``dt``).
    ConfigError
        ``dt`` is negative or not finite, or ``True`` (python-control's "discrete, sampling time unspecified");
        a transfer function has a zero denominator; an entry is not finite.
    DimensionError
        The matrices do not fit together, the loop is not square (m inputs, m outputs), or a transfer function
        is improper.
    """
    if isinstance(L, Loop):
        return L
    if isinstance(L, tuple):
        if len(L) != 5:
            raise LoopTypeError(f"a loop tuple L must be (A, B, C, D, dt); got a tuple of {len(L)} items")
        A, B, C, D, dt = L
    else:
        try:
            import control as ct
        except ImportError:  # pragma: no cover - python-control is a dependency
            ct = None
        if ct is not None and isinstance(L, ct.TransferFunction):
            _check_transfer_function(L)
            if L.ninputs == 1 and L.noutputs == 1:
                return _canonical(np.asarray(L.num[0][0], float), np.asarray(L.den[0][0], float), L.dt)
            try:
                L = ct.ss(L)
            except (ValueError, ZeroDivisionError, np.linalg.LinAlgError) as exc:
                raise DimensionError(f"the loop L (a transfer function) has no state-space realisation: {exc}") from exc
        if ct is None or not isinstance(L, ct.StateSpace):
            raise LoopTypeError(
                "the loop L must be a control.StateSpace, control.TransferFunction or an "
                f"(A, B, C, D, dt) tuple; got {type(L).__name__}"
            )
        A, B, C, D, dt = L.A, L.B, L.C, L.D, L.dt
    dt = _sampling_time(dt)
    A = _real_matrix(A, "A")
    D = np.atleast_2d(_real_matrix(D, "D"))
    if D.ndim != 2:
        raise DimensionError(f"the loop's D must be a matrix (outputs x inputs); got shape {D.shape}")
    p, m = D.shape
    if A.size == 0:
        A = np.zeros((0, 0))
    A = np.atleast_2d(A)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise DimensionError(f"the loop's A must be square; got shape {A.shape}")
    n = A.shape[0]
    B = _fitted(_real_matrix(B, "B"), (n, m), "B", f"to match A {A.shape} and D {D.shape}")
    C = _fitted(_real_matrix(C, "C"), (p, n), "C", f"to match A {A.shape} and D {D.shape}")
    if p != m:
        raise DimensionError(
            f"the loop must be square (as many outputs as inputs, for unity feedback); got {p} outputs and {m} inputs"
        )
    for name, M in (("A", A), ("B", B), ("C", C), ("D", D)):
        if not np.all(np.isfinite(M)):
            raise ConfigError(f"the loop's {name} must be finite; got non-finite entries")
    return Loop(A, B, C, D, dt)


def _sampling_time(dt) -> float:
    """``dt`` of a loop as a float: ``None`` is continuous; booleans (python-control's ``True``), strings and
    complex numbers are refused."""
    if dt is None:
        return 0.0
    if isinstance(dt, (bool, np.bool_)):
        raise ConfigError(
            f"the loop's dt must be 0 (continuous) or a sampling time > 0; got dt = {bool(dt)} (a boolean: "
            "python-control's True is 'discrete with unspecified sampling time'): give the sampling time"
        )
    if not isinstance(dt, (int, float, np.integer, np.floating)):
        raise LoopTypeError(f"the loop's dt must be a real number of seconds; got {type(dt).__name__} {dt!r}")
    dt = float(dt)
    if not math.isfinite(dt) or dt < 0:
        raise ConfigError(f"the loop's dt must be 0 (continuous) or a finite sampling time > 0; got {dt!r}")
    return dt


def _real_matrix(M, name: str) -> np.ndarray:
    """``M`` as a float array; strings, objects and complex entries refused (not silently made real)."""
    if isinstance(M, (str, bytes)):
        raise LoopTypeError(f"the loop's {name} must be a real matrix; got the string {M!r}")
    try:
        arr = np.asarray(M)
    except (ValueError, TypeError) as exc:  # ragged nested lists
        raise LoopTypeError(f"the loop's {name} must be a real matrix; got {type(M).__name__} ({exc})") from exc
    if np.iscomplexobj(arr):
        raise LoopTypeError(
            f"the loop's {name} must be real; got complex entries (a loop with complex coefficients has no "
            "real feedback interpretation)"
        )
    if arr.dtype.kind not in "iuf":
        raise LoopTypeError(f"the loop's {name} must be a real matrix; got entries of type {arr.dtype}")
    return arr.astype(float)


def _fitted(M: np.ndarray, shape: tuple[int, int], name: str, why: str) -> np.ndarray:
    """``M`` of exactly ``shape`` (a vector is taken as the one column or row it must be)."""
    if shape[0] * shape[1] == 0:
        return np.zeros(shape)
    if M.ndim == 1 and M.size == shape[0] * shape[1] and 1 in shape:
        return M.reshape(shape)
    if M.ndim == 0 and shape == (1, 1):
        return M.reshape(shape)
    if M.shape != shape:
        raise DimensionError(f"the loop's {name} must be {shape} {why}; got {M.shape}")
    return M


def _check_transfer_function(L) -> None:
    """Real, finite coefficients, no zero denominator and proper entries: the state-space conversions would
    otherwise fail with NumPy's or python-control's words (or divide by zero)."""
    for i in range(L.noutputs):
        for j in range(L.ninputs):
            where = "" if L.ninputs == L.noutputs == 1 else f" (output {i}, input {j})"
            num, den = (np.asarray(v) for v in (L.num[i][j], L.den[i][j]))
            if np.iscomplexobj(num) or np.iscomplexobj(den):
                raise LoopTypeError(f"the loop L's transfer function{where} must have real coefficients")
            num, den = np.trim_zeros(num.astype(float).ravel(), "f"), np.trim_zeros(den.astype(float).ravel(), "f")
            if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
                raise ConfigError(f"the loop L's transfer function{where} must have finite coefficients")
            if den.size == 0:
                raise ConfigError(f"the loop L's transfer function{where} has a zero denominator")
            if num.size > den.size:
                raise DimensionError(
                    f"the loop L's transfer function{where} must be proper (deg num <= deg den); got degrees "
                    f"{num.size - 1} and {den.size - 1}"
                )


def require_well_posed(loop: Loop) -> None:
    """The nominal closed loop ``u = -L u`` is defined: ``I + D`` (``D = L`` at infinite frequency, or at
    ``z = inf``) is invertible.  ``L = -1`` is not a loop that can be closed."""
    if loop.m and np.linalg.cond(np.eye(loop.m) + loop.D) > 1.0 / np.finfo(float).eps:
        raise ConfigError(
            f"the loop L cannot be closed: I + D is singular (D = {np.array2string(loop.D, precision=6)}, L at "
            "infinite frequency), so the feedback u = -L u is ill-posed"
        )


def _canonical(num: np.ndarray, den: np.ndarray, dt) -> Loop:
    """Controllable canonical form of ``num / den``: the coefficients are copied, not computed from (a minimal
    realisation by orthogonal transformations adds rounding that an ill-conditioned polynomial, such as a ZOH
    model with poles clustered at z = 1, amplifies to 1e-8 and more).  Common factors stay as hidden modes.
    The canonical form is badly scaled for coefficients spanning decades (``3e8 / (s + 1e4)^2``): the engine
    works on :meth:`Loop.balanced`."""
    num, den = np.trim_zeros(num, "f"), np.trim_zeros(den, "f")
    n = den.size - 1
    b = np.concatenate([np.zeros(n + 1 - num.size), num]) / den[0]
    a = den / den[0]
    A, B = np.zeros((n, n)), np.zeros((n, 1))
    if n:  # a static gain has no states
        A[0] = -a[1:]
        A[1:, :-1] = np.eye(n - 1)
        B[0, 0] = 1.0
    C = (b[1:] - b[0] * a[1:]).reshape(1, n)
    return as_loop((A, B, C, np.array([[b[0]]]), dt))


# -- frequency responses and grids ------------------------------------------------------------------------------------
#: Loops with more states than this evaluate L on the Schur form (O(k n^2) per grid); smaller ones by LU per
#: point, which measured more accurate near clustered boundary poles (1e-10 against 1e-8 on a ZOH triple
#: integrator).
SCHUR_MIN_STATES = 40
#: Below this many points the per-point LU is used at any size (a refinement step evaluates one or two).
SCHUR_MIN_POINTS = 16


def _points(loop: Loop, omega: np.ndarray) -> np.ndarray:
    return 1j * omega if loop.continuous else np.exp(1j * omega * loop.dt)


def freqresp(loop: Loop, omega, *, fast: bool = False, schur: bool = False) -> np.ndarray:
    """``L`` at each frequency ``omega`` (rad/s), shape (k, m, m), by backward-stable solves: an LU of ``xI - A``
    per point for small loops, a triangular solve on ``A``'s Schur form beyond ``SCHUR_MIN_STATES`` states
    (one factorisation for all points: the LU route made a 150-state loop's margins take 3.8 GB and 28 s).

    ``fast`` uses one eigendecomposition of ``A`` instead when its eigenvectors are well conditioned (grids);
    ``schur`` takes the Schur route at any size (a grid of more than ``SCHUR_MIN_POINTS`` points whose values
    only bracket roots refined point by point: one factorisation instead of an LU per point, 10x faster on a
    9-state loop, equally backward stable); ``omega = inf`` of a continuous loop gives ``D``.
    """
    loop = as_loop(loop)
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    out = np.empty((omega.size, *loop.D.shape), dtype=complex)
    out[:] = loop.D
    fin = np.isfinite(omega) if loop.continuous else np.ones(omega.size, bool)
    if loop.n == 0 or not fin.any():
        return out
    x = _points(loop, omega[fin])
    A, B, C = loop.A, loop.B, loop.C
    if fast:
        w, V = np.linalg.eig(A)
        if np.linalg.cond(V) < 1e4:  # error ~ eps cond(V): 2e-12, below PHASE_NOISE
            CV, VB = C @ V, np.linalg.solve(V, B)
            with np.errstate(divide="ignore", invalid="ignore"):
                R = 1.0 / (x[:, None] - w[None, :])
            out[fin] += np.einsum("pi,ki,im->kpm", CV, R, VB)
            return out
    if (loop.n <= SCHUR_MIN_STATES and not schur) or x.size <= SCHUR_MIN_POINTS:
        # LU of (xI - A) for each point, in blocks of at most ~32 MB (and for the few points of a refinement,
        # where the Schur route's row-by-row sweep costs more than the solves)
        out[fin] += _lu_response(A, B, C, x)
        return out
    # (xI - A)^-1 B = Q (xI - T)^-1 Q^H B: one Schur form, then a triangular solve for every point at once,
    # row by row from the bottom (backward stable; O(k n^2 m) work and O(k n m) memory)
    T, QhB, CQ = loop.schur
    n = loop.n
    diag = np.diag(T)
    Y = np.zeros((x.size, n, B.shape[1]), dtype=complex)
    with np.errstate(all="ignore"):
        for i in range(n - 1, -1, -1):
            rhs = QhB[i][None, :] + np.einsum("j,kjm->km", T[i, i + 1 :], Y[:, i + 1 :])
            Y[:, i] = rhs / (x - diag[i])[:, None]
    Y[~np.isfinite(Y)] = np.inf
    out[fin] += np.einsum("pi,kim->kpm", CQ, Y)
    return out


def point_response(loop: Loop) -> Callable[[float], complex]:
    """``one(omega) -> L(omega)`` of a single-input loop at one frequency, each frequency computed once: the value
    of ``complex(freqresp(loop, [omega])[0, 0, 0])`` to the last bit (the same LU solve per point, the same sums),
    without the per-call set-up of :func:`freqresp` -- a root search evaluates ``L`` a thousand times per margin
    (the exact delay margin's crossover searches)."""
    loop = as_loop(loop)
    if loop.m != 1 or loop.D.shape != (1, 1):
        raise DimensionError(f"point_response needs a single-input loop; got {loop.m} inputs")
    A3, B3, C, D, dt, n = loop.A[None], loop.B[None], loop.C, loop.D, loop.dt, loop.n
    eye = np.eye(n)[None]
    d = complex(D[0, 0])
    memo: dict[float, complex] = {}

    def one(omega: float) -> complex:
        omega = float(omega)
        v = memo.get(omega)
        if v is not None:
            return v
        if n == 0 or (not dt and not math.isfinite(omega)):
            v = d
        else:
            w = np.array([omega])
            x = 1j * w if not dt else np.exp(1j * w * dt)
            M = x[:, None, None] * eye - A3
            with np.errstate(all="ignore"):
                try:
                    X = np.linalg.solve(M, B3)
                except np.linalg.LinAlgError:  # exactly on a pole (as _lu_response: inf there)
                    X = np.full((1, n, 1), np.inf, dtype=complex)
            out = np.empty((1, 1, 1), dtype=complex)
            out[:] = D
            out += np.einsum("pi,kim->kpm", C, X)
            v = complex(out[0, 0, 0])
        memo[omega] = v
        return v

    return one


def _lu_response(A: np.ndarray, B: np.ndarray, C: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``C (xI - A)^-1 B`` by one LU solve per point (batched, in blocks); a point exactly on a pole gives inf."""
    n = A.shape[0]
    block = max(1, (32 * 1024**2) // (16 * n * n))
    out = np.empty((x.size, C.shape[0], B.shape[1]), dtype=complex)
    for s in range(0, x.size, block):
        xs = x[s : s + block]
        M = xs[:, None, None] * np.eye(n)[None] - A[None]
        with np.errstate(all="ignore"):
            try:
                X = np.linalg.solve(M, np.broadcast_to(B, (xs.size, *B.shape)))
            except np.linalg.LinAlgError:  # a point exactly on a pole: one at a time, inf there
                X = np.empty((xs.size, *B.shape), dtype=complex)
                for i in range(xs.size):
                    try:
                        X[i] = np.linalg.solve(M[i], B)
                    except np.linalg.LinAlgError:
                        X[i] = np.inf
        out[s : s + block] = np.einsum("pi,kim->kpm", C, X)
    return out


def _pole_groups(p: np.ndarray) -> list[tuple[complex, int]]:
    """Eigenvalues grouped as multiple poles (POLE_GROUP_TOL): (mean, multiplicity).

    Each eigenvalue joins the first group whose running mean is within the tolerance, else starts one; the
    distances to every group's mean are one array operation per eigenvalue (a 100-state loop's 100 eigenvalues
    were 5,000 Python comparisons per grid, 76 grids per exact delay margin)."""
    groups: list[list[complex]] = []
    sums: list[complex] = []  # each group's running sum: its mean without re-averaging the members per test
    means = np.empty(len(p), dtype=complex)  # sums[i] / len(groups[i])
    reach = np.empty(len(p))  # POLE_GROUP_TOL max(1, |mean|)
    for v in p:
        k = len(groups)
        near = np.flatnonzero(np.abs(v - means[:k]) <= reach[:k]) if k else np.empty(0, dtype=np.intp)
        if len(near):
            i = int(near[0])
            groups[i].append(v)
            sums[i] += v
        else:
            i = k
            groups.append([v])
            sums.append(v)
        c = sums[i] / len(groups[i])
        means[i], reach[i] = c, POLE_GROUP_TOL * max(1.0, abs(c))
    return [(complex(np.mean(g)), len(g)) for g in groups]


def _distance_to_boundary(p: complex, dt: float) -> float:
    """Signed: > 0 outside (unstable side), relative as in BOUNDARY_TOL."""
    return (abs(p) - 1.0) if dt else p.real / max(1.0, abs(p))


def _boundary_groups(loop: Loop) -> tuple[list[tuple[float, float]], int, np.ndarray]:
    """Open-loop poles on the stability boundary as (frequency rad/s >= 0, scatter radius rad/s) per group, the
    number of poles strictly outside it, and the poles that are *not* on it."""
    if loop.n == 0:
        return [], 0, np.zeros(0)
    p = np.linalg.eigvals(loop.A)
    scale = max(1.0, float(np.linalg.norm(loop.A, 1)))
    groups: list[tuple[float, float]] = []
    rest: list[complex] = []
    unstable = 0
    for c, k in _pole_groups(p):
        d = _distance_to_boundary(c, loop.dt)
        members = p[np.abs(p - c) <= POLE_GROUP_TOL * max(1.0, abs(c))]
        if abs(d) <= BOUNDARY_TOL:
            # the scatter of the computed copies, or the (eps ||A||)^(1/k) a k-fold pole resolves to in double
            # precision if eig happened to return the copies exactly
            radius = max(
                float(np.max(np.abs(members - c), initial=0.0)),
                (np.finfo(float).eps * scale) ** (1.0 / k) if k > 1 else 0.0,
            )
            if loop.continuous:
                f = abs(c.imag) if abs(c.imag) > BOUNDARY_TOL * max(1.0, abs(c)) else 0.0
            else:
                phi = abs(np.angle(c))
                f = 0.0 if phi <= BOUNDARY_TOL else (math.pi if phi >= math.pi - BOUNDARY_TOL else phi) / loop.dt
                radius /= loop.dt
            groups.append((f, radius))
        else:
            rest.extend(members)
            if d > 0:
                unstable += k
    merged: list[tuple[float, float]] = []
    for f, r in sorted(groups):
        if merged and f - merged[-1][0] <= DEDUPE_RTOL * max(f, 1e-300):
            merged[-1] = (merged[-1][0], max(merged[-1][1], r))
        else:
            merged.append((f, r))
    return merged, unstable, np.array(rest)


def boundary_frequencies(loop: Loop) -> tuple[np.ndarray, int]:
    """Frequencies (rad/s, >= 0) of the open-loop poles on the stability boundary, and the number of open-loop
    poles strictly outside it (multiplicities counted)."""
    groups, unstable, _ = as_loop(loop).boundary
    return np.array([f for f, _ in groups], dtype=float), unstable


def _zeros(loop: Loop) -> np.ndarray:
    """Finite invariant zeros of a square loop (generalised eigenvalues of the Rosenbrock pencil)."""
    import scipy.linalg as sla  # here: 0.25-0.6 s to import, paid only where it computes

    n = loop.n
    if n == 0:
        return np.zeros(0)
    M = np.block([[loop.A, loop.B], [loop.C, loop.D]])
    N = np.zeros_like(M)
    N[:n, :n] = np.eye(n)
    with np.errstate(all="ignore"):
        z = sla.eigvals(M, N)
    return z[np.isfinite(z) & (np.abs(z) < 1e12 * max(1.0, float(np.linalg.norm(loop.A, 1))))]


def frequency_grid(loop: Loop, *, per_decade: int = GRID_PER_DECADE) -> np.ndarray:
    """Frequencies (rad/s) to evaluate ``L`` on: logarithmic over the loop's characteristic frequencies (open- and
    closed-loop poles, zeros), uniform (discrete), clustered at every lightly damped pole and zero, with ``0`` and
    (discrete) ``pi / dt`` unless a boundary pole sits there, and no point nearer a boundary pole than BOUNDARY_GAP.
    ``omega = inf`` of a continuous loop is not in the grid (see :func:`freqresp`)."""
    loop = as_loop(loop)
    dt = loop.dt
    groups, _, poles = loop.boundary  # a boundary group counts once, at its mean, not as its scatter
    poles = np.concatenate([poles, [1j * f if not dt else np.exp(1j * f * dt) for f, _ in groups if f > 0]])
    try:
        cl = np.linalg.eigvals(loop.closed(1.0)) if loop.n else np.zeros(0)
    except np.linalg.LinAlgError:
        cl = np.zeros(0)
    feats = np.concatenate([poles, _zeros(loop), cl])
    if dt:  # equivalent continuous frequencies s = log(z) / dt of the nonzero features
        nz = feats[np.abs(feats) > 1e-300]
        s = np.log(nz.astype(complex)) / dt
    else:
        s = feats
    mags = np.abs(s[np.isfinite(s)])
    mags = mags[mags > 1e-12 * max(1.0, mags.max(initial=0.0))]
    w_top = math.pi / dt if dt else math.inf  # the Nyquist frequency; used only when dt
    if mags.size:
        lo, hi = mags.min() / GRID_SPAN, mags.max() * GRID_SPAN
    else:
        lo, hi = 1e-3, 1e3
    if dt:
        lo, hi = min(lo, 1e-3 * w_top), w_top
        lo = max(lo, 1e-12 * w_top)
    decades = max(math.log10(hi / lo), 1.0)
    parts = [np.logspace(math.log10(lo), math.log10(hi), int(per_decade * decades) + 1)]
    if dt:
        parts.append(np.linspace(0.0, w_top, GRID_UNIFORM + 1))
    else:
        parts.append(np.zeros(1))
    for p in s[np.isfinite(s)]:  # clusters at lightly damped features
        w0, sig = abs(p.imag), abs(p.real)
        if w0 == 0.0 and sig == 0.0:
            continue
        if sig < 0.5 * max(abs(p), 1e-300):
            width = max(sig, BOUNDARY_GAP * max(w0, lo))
            off = width * np.logspace(-2, 2.5, GRID_CLUSTER)
            parts.append(np.concatenate([w0 - off, w0 + off, [w0]]))
    w = np.concatenate(parts)
    w = np.unique(w[(w >= 0.0) & (w <= (w_top if dt else np.inf))])
    if groups:
        keep = np.ones(w.size, bool)
        gaps = []
        for f, radius in groups:
            gap = max(BOUNDARY_GAP * (f if f > 0 else lo), BOUNDARY_SCATTER * radius)
            gaps.append(gap)
            keep &= np.abs(w - f) > gap
        extra = [
            f + s_ * gap * np.logspace(0.3, math.log10(max(0.1 * f / gap, 4.0)), GRID_CLUSTER)
            for (f, _), gap in zip(groups, gaps)
            for s_ in ((-1, 1) if f > 0 else (1,))
        ]
        w = np.unique(np.concatenate([w[keep]] + extra))
        w = w[(w >= 0.0) & (w <= (w_top if dt else np.inf))]
    return w


def _segment_ids(w: np.ndarray, bf: np.ndarray) -> np.ndarray:
    """Label of the segment between boundary poles each grid point lies in (no bracket spans two labels)."""
    return np.searchsorted(np.sort(bf), w, side="left") * 2 + np.isin(w, bf)


# -- root and peak search on the grid ---------------------------------------------------------------------------------
def _sign_roots(
    f: Callable[[float], float], w: np.ndarray, vals: np.ndarray, seg: np.ndarray, noise: np.ndarray
) -> list[float]:
    """Roots of ``f`` from its sign changes on ``w`` (values at noise level skipped), refined by Brent's method;
    never across a segment boundary."""
    s = np.where(np.abs(vals) <= noise, 0, np.sign(vals))
    idx = np.flatnonzero(s != 0)
    left, right = idx[:-1], idx[1:]  # neighbours among the values above noise
    change = (s[left] * s[right] < 0) & (seg[left] == seg[right])
    out = []
    for a, b in zip(left[change].tolist(), right[change].tolist()):
        lo, hi = float(w[a]), float(w[b])
        fa, fb = f(lo), f(hi)
        if not (np.isfinite(fa) and np.isfinite(fb)) or fa * fb > 0:
            continue
        if fa == 0:
            out.append(lo)
            continue
        if fb == 0:
            out.append(hi)
            continue
        try:
            out.append(float(brentq(f, lo, hi, xtol=1e-300, rtol=4 * np.finfo(float).eps, maxiter=200)))
        except ValueError:  # L not finite inside the bracket (numerically on a pole): no root to report
            continue
    return _dedupe(out)


def _dedupe(values, rtol: float = DEDUPE_RTOL) -> list[float]:
    out: list[float] = []
    for v in sorted(values):
        if not out or v - out[-1] > rtol * max(1e-300, abs(v)):
            out.append(v)
    return out


def _refine_peak(
    f: Callable[[float], float],
    w: np.ndarray,
    vals: np.ndarray,
    seg: np.ndarray,
    extra: Sequence[tuple[float, float]] = (),
) -> tuple[float, float]:
    """Maximum of ``f`` over the grid (NaN and inf ignored) refined between the neighbouring grid points of the
    same segment; ``extra`` are exact (frequency, value) pairs (the ends) that compete as they are."""
    good = np.isfinite(vals)
    best_w, best_v = math.nan, -math.inf
    if good.any():
        k = int(np.flatnonzero(good)[np.argmax(vals[good])])
        best_w, best_v = float(w[k]), float(vals[k])
        for lo_i, hi_i in ((k - 1, k), (k, k + 1)):
            if lo_i < 0 or hi_i >= w.size or seg[lo_i] != seg[hi_i]:
                continue
            lo, hi = float(w[lo_i]), float(w[hi_i])
            if hi <= lo:
                continue
            with np.errstate(over="ignore", invalid="ignore"):  # its steps near 1e300 rad/s overflow harmlessly
                x, fun = minimize_bounded(lambda t: -f(t), lo, hi, xatol=1e-14 * max(hi, 1e-300))
            if np.isfinite(fun) and -fun > best_v:
                best_w, best_v = float(x), float(-fun)
    for we, ve in extra:  # an exact end wins a tie with a refined interior point next to it
        if np.isfinite(ve) and ve >= best_v * (1 - 1e-12):
            best_w, best_v = we, max(ve, best_v)
    return best_w, best_v


def _wrap_deg(a: float) -> float:
    """Angle in degrees wrapped to (-180, 180]."""
    a = math.fmod(a + 180.0, 360.0)
    if a <= 0:
        a += 360.0
    return a - 180.0


def disk_from_alpha(alpha: float, *, rad_s: float | None = None) -> DiskMargin:
    """Balanced disk: gain range ``[(2 - a)/(2 + a), (2 + a)/(2 - a)]`` and phase ``2 atan(a/2)`` (MATLAB's
    diskmargin ``GainMargin`` and ``PhaseMargin``; ``inf`` for an unbounded end)."""
    alpha = float(alpha)
    if not math.isfinite(alpha):
        return DiskMargin(alpha=math.inf, gain_range=(0.0, math.inf), phase_deg=90.0, rad_s=rad_s)
    if abs(alpha - 2.0) <= ALPHA_TWO_TOL:
        alpha = 2.0
    lo = (2.0 - alpha) / (2.0 + alpha)
    hi = (2.0 + alpha) / (2.0 - alpha) if alpha < 2.0 else math.inf
    return DiskMargin(
        alpha=alpha,
        gain_range=(max(lo, 0.0), hi),
        phase_deg=math.degrees(2.0 * math.atan(alpha / 2.0)) if alpha < 2.0 else 90.0,
        rad_s=rad_s,
    )
