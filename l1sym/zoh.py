"""The exact zero-order hold, ``e^{A Ts}`` and ``Phi(Ts) = int_0^Ts e^{A t} dt``: numeric and symbolic.

:func:`zoh_matrices` computes them numerically (batched over leading dimensions) from one augmented
matrix exponential; :func:`zoh_sx` as CasADi expressions of a symbolic ``A``; :func:`zoh` picks the
numeric one for a fixed matrix and the symbolic one for an expression.  Every discretisation in
l1sym (the controller's states, the sampled plant, the L1-norm integration) goes through here.

The symbolic form:

For a scheduled (LTV) design every matrix depends on the scheduling signal p, and the controller
recomputes what is derived from them at each sample (SPEC §1: "every time step A_s is taken as a
constant").  The simulator, the linearisation and the C code all need that recomputation inside
the one CasADi graph, so the matrix exponential has to be made of CasADi operations with a fixed
operation count (no data-dependent branches, so that it generates plain C).

:func:`zoh_sx` evaluates ``expm([[A, I], [0, 0]] Ts)`` (SPEC §2: never ``A^-1 (e^{A Ts} - I)``) by
scaling and squaring: ``M = [[A, I], [0, 0]] Ts / 2^s``, a Taylor polynomial of degree ``q`` in
Horner form, then ``s`` squarings.  ``s`` and ``q`` are chosen at build time from a bound
``rho >= ||A Ts||_1`` over the schedule, so that the truncation error is below ``tol`` relative
(:func:`zoh_parameters` states the bound used).
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

__all__ = ["zoh_matrices", "expm_stack", "zoh", "zoh_parameters", "zoh_sx", "expm_sx"]


def zoh_matrices(A, Ts) -> tuple[np.ndarray, np.ndarray]:
    """``e^{A Ts}`` and ``Phi(Ts) = int_0^Ts e^{A t} dt`` from one matrix exponential.

    Parameters
    ----------
    A : (..., n, n) array
        One matrix, or a stack of them (every leading index is one matrix).
    Ts : float or array broadcastable to ``A.shape[:-2]``

    Returns
    -------
    Ad, Phi : (..., n, n) arrays

    Notes
    -----
    ``expm([[A, I], [0, 0]] Ts) = [[e^{A Ts}, Phi(Ts)], [0, I]]``.  Unlike
    ``A^{-1}(e^{A Ts} - I)`` this holds for singular or ill-conditioned ``A`` (SPEC §2).  A stack is
    one call of :func:`expm_stack` (scipy's ``expm``, the same doubles, less Python per matrix).

    Examples
    --------
    >>> import numpy as np
    >>> import l1sym
    >>> Ad, Phi = l1sym.zoh_matrices(np.array([[-2.0]]), 0.1)
    >>> bool(np.isclose(Ad[0, 0], np.exp(-0.2))), bool(np.isclose(Phi[0, 0], (1 - np.exp(-0.2)) / 2))
    (True, True)
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[-1]
    lead = A.shape[:-2]
    T = np.broadcast_to(np.asarray(Ts, dtype=float), lead)[..., None, None]
    M = np.zeros(lead + (2 * n, 2 * n))
    M[..., :n, :n] = A * T
    M[..., :n, n:] = np.eye(n) * T
    E = expm_stack(M) if n else M
    return E[..., :n, :n], E[..., :n, n:]


#: Stacks of at least this many matrices go through :func:`expm_stack`'s own loop; fewer, through scipy's.
STACK_MIN = 8


def expm_stack(M: np.ndarray) -> np.ndarray:
    """:func:`scipy.linalg.expm` of ``M`` (..., k, k), the same doubles, with less Python per matrix.

    scipy's ``expm`` takes a stack but loops over it in Python, with an array-API dispatch and a bandwidth call per
    matrix: ~40 us a matrix, 0.1 s of the 3,000 small exponentials of a 1,000-draw sweep with drawn delays, more
    than the exponentials themselves.  Here, for a stack of :data:`STACK_MIN` or more, the matrices that are full
    (entries both above and below the diagonal: scipy's generic branch) go through scipy's own compiled steps --
    ``pick_pade_structure``, ``pade_UV_calc`` and the ``s`` squarings, in scipy's order -- in one loop; any other
    matrix (diagonal or triangular: scipy's special branches), any step that reports a failure, and any scipy
    without those steps get :func:`scipy.linalg.expm` itself (tests/test_symbolic_zoh.py: bit for bit equal)."""
    import scipy.linalg  # here: 0.25-0.6 s to import, paid only where it computes

    M = np.asarray(M, dtype=float)
    k = M.shape[-1]
    flat = M.reshape(-1, k, k)
    steps = _pade_steps() if flat.shape[0] >= STACK_MIN and k >= 2 else None
    if steps is None:
        return scipy.linalg.expm(M)
    pick, uv = steps
    below = np.tril(np.ones((k, k), dtype=bool), -1)
    nonzero = flat != 0
    full = (nonzero & below).any(axis=(1, 2)) & (nonzero & below.T).any(axis=(1, 2))
    out = np.empty_like(flat)
    work = np.empty((5, k, k))
    for i in range(flat.shape[0]):
        if full[i]:
            work[0] = flat[i]
            m, s = pick(work)
            if m >= 0 and uv(work, m) == 0:
                e = work[0]
                for _ in range(s):
                    e = e @ e
                out[i] = e
                continue
        out[i] = scipy.linalg.expm(flat[i])  # scipy's special branches, or its own error
    return out.reshape(M.shape)


@functools.cache
def _pade_steps():
    """scipy's compiled steps of ``expm`` (``pick_pade_structure``, ``pade_UV_calc(Am, m)``, as scipy 1.13 on has
    them), or None where they are not there or do not give scipy's own ``expm`` bit for bit on a probe."""
    import scipy.linalg  # here: 0.25-0.6 s to import, paid only where it computes

    try:
        from scipy.linalg._matfuncs_expm import pade_UV_calc, pick_pade_structure

        probe = np.array([[-0.3, 1.2, 0.1], [-2.0, -0.7, 0.4], [0.5, 0.2, -1.1]]) * 3.0  # squared twice
        work = np.empty((5, 3, 3))
        work[0] = probe
        m, s = pick_pade_structure(work)
        if m < 0 or pade_UV_calc(work, m) != 0:
            return None
        e = work[0]
        for _ in range(s):
            e = e @ e
        if s < 1 or not np.array_equal(e, scipy.linalg.expm(probe)):
            return None
    except Exception:  # noqa: BLE001  (another scipy: its own expm then)
        return None
    return pick_pade_structure, pade_UV_calc


def zoh(A, Ts: float, rho: float | None = None):
    """``(e^{A Ts}, Phi(Ts))``: numeric (:func:`zoh_matrices`) for an array, symbolic (:func:`zoh_sx`, valid
    while ``||A||_1 Ts <= rho``) for a CasADi expression."""
    if isinstance(A, (ca.SX, ca.MX)):
        if rho is None:
            raise ValueError("zoh of a symbolic matrix needs rho, a bound on ||A||_1 Ts over its values")
        return zoh_sx(A, Ts, rho)
    return zoh_matrices(np.asarray(A, dtype=float), Ts)


def zoh_parameters(rho: float, *, tol: float = 1e-15) -> tuple[int, int]:
    """Squarings ``s`` and Taylor degree ``q`` for ``||M||_1 <= rho``.

    After scaling, ``||M / 2^s|| <= 1/2``; the Taylor remainder of degree ``q`` is then at most
    ``(1/2)^(q+1) / (q+1)! * e^(1/2)`` relative, and squaring ``s`` times multiplies a relative
    error by at most ``2^s`` for the well-conditioned, stable exponentials met here.  ``q`` is
    raised until ``2^s`` times that remainder is below ``tol``.
    """
    if not np.isfinite(rho) or rho < 0:
        raise ValueError(f"rho must be a finite bound >= 0; got {rho!r}")
    s = max(0, math.ceil(math.log2(max(rho, 1e-300) / 0.5))) if rho > 0.5 else 0
    q = 1
    while (2.0**s) * (0.5 ** (q + 1)) / math.factorial(q + 1) * math.exp(0.5) > tol:
        q += 1
    return s, q


def expm_sx(M, s: int, q: int):
    """``e^M`` of a square CasADi expression by ``s`` squarings of a degree-``q`` Taylor polynomial."""
    n = M.shape[0]
    X = M / (2.0**s)
    eye = ca.DM.eye(n)
    E = eye + X / q
    for k in range(q - 1, 0, -1):  # Horner: I + X (I + X/2 (I + X/3 (...)))
        E = eye + ca.mtimes(X, E) / k
    for _ in range(s):
        E = ca.mtimes(E, E)
    return E


def zoh_sx(A, Ts, rho: float, *, tol: float = 1e-15, Ts_max: float | None = None):
    """``(e^{A Ts}, Phi(Ts))`` of a symbolic ``A`` (n x n SX/MX), valid while ``||A Ts||_1 <= rho``.

    Parameters
    ----------
    A : casadi.SX or casadi.MX
    Ts : float, or a CasADi expression (with ``Ts_max``)
    rho : float
        A bound on ``||A||_1 Ts`` over every value ``A`` (and ``Ts``) will take (e.g. over a schedule's table).
    tol : float
        Relative truncation error aimed at.
    Ts_max : float, optional
        The largest value of a symbolic ``Ts`` (the augmented matrix's norm needs it).

    Returns
    -------
    Ad, Phi : expressions

    Notes
    -----
    ``expm([[A, I], [0, 0]] Ts) = [[e^{A Ts}, Phi(Ts)], [0, I]]``; the augmented matrix has
    ``||.||_1 <= ||A Ts||_1 + Ts``, which is what the parameters are chosen for.
    """
    n = A.shape[0]
    zero = ca.DM.zeros(n, n)
    M = ca.vertcat(ca.horzcat(A * Ts, ca.DM.eye(n) * Ts), ca.horzcat(zero, zero))
    s, q = zoh_parameters(rho + (Ts if Ts_max is None else Ts_max), tol=tol)
    E = expm_sx(M, s, q)
    return E[:n, :n], E[:n, n:]
