"""Discretisations of the true plant's one expression, with one sample-count and one delay-split rule.

Two ways from ``x' = F(t, x, v, r, d)`` (``v`` the controller's held output after the input delay,
``r`` the held reference, ``d`` an additive disturbance along ``B``) to one sample:

* the **exact delayed zero-order hold** (:func:`delayed_zoh`) of a plant that is affine in
  ``(x, v, r, d)`` with constant coefficients: the Jacobians of ``F`` and one augmented matrix
  exponential per delay segment, batched over draws; the forcing ``F(t, 0, 0, 0, 0)`` enters as
  ``Phi(Ts) g`` when constant, else by :func:`forcing_samples` (Gauss-Legendre over the sample);
* a **CasADi integrator** (:func:`integrator_step`, RK4 with fixed substeps or CVODES) for every
  other plant (state-dependent nonlinear uncertainty, a time-varying gain, a scheduled LTV plant, a
  nonlinear model).

The simulator, the sweep, the linearisation (at an operating point, through the same
:func:`delayed_zoh`) and the desired response all come through here.

The delay ``tau = d Ts + delta`` (:func:`split_delay`): the plant receives ``v_{k-d-1}`` on
``[t_k, t_k + delta)`` and ``v_{k-d}`` on ``[t_k + delta, t_{k+1})`` -- exact, whole number of samples
or not.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..config.values import check_choice
from ..errors import ConfigError
from ..tolerances import DELAY_SPLIT_RTOL, SAMPLE_COUNT_RTOL
from ..zoh import zoh_matrices

__all__ = [
    "sample_count",
    "split_delay",
    "delay_lags",
    "DelayedZOH",
    "delayed_zoh",
    "PlantMatrices",
    "plant_matrices",
    "whole_sample",
    "forcing_samples",
    "integrator_step",
    "default_substeps",
    "GAUSS_NODES",
]

#: Gauss-Legendre nodes per sample for a time-varying forcing: exact for polynomials of degree 15 in t
#: over the sample (for a smooth f at Ts |d/dt| << 1 the error is far below rounding; a jump of f
#: inside a sample is integrated to O(Ts) of the jump, as by any fixed-step method).
GAUSS_NODES = 8


def sample_count(t_final: float, Ts: float) -> int:
    """Samples ``t_k = k Ts`` in ``[0, t_final]``: ``floor(t_final / Ts) + 1`` (rounding forgiven)."""
    return int(np.floor(t_final / Ts + SAMPLE_COUNT_RTOL)) + 1


def split_delay(tau: float, Ts: float) -> tuple[int, float]:
    """``tau = d Ts + delta`` with whole ``d`` and ``0 <= delta < Ts``."""
    d = int(np.floor(tau / Ts + DELAY_SPLIT_RTOL))
    delta = tau - d * Ts
    if delta < DELAY_SPLIT_RTOL * Ts:
        delta = 0.0
    return d, float(delta)


def delay_lags(tau: float, Ts: float) -> int:
    """Past samples of ``v`` the delay line must keep."""
    d, delta = split_delay(tau, Ts)
    return d + (1 if delta > 0 else 0)


@dataclass(frozen=True, kw_only=True)
class DelayedZOH:
    """One sample of an affine plant with a delayed held input, for a batch of ``N`` plants.

    ``x_{k+1} = Ad x_k + Br r_k + Bd d_k + Ga v_{k-d-1} + Gb v_{k-d} + c``, with ``Phi = Phi(Ts)``
    kept for the forcing.  Arrays have a leading batch dimension; ``d``, ``delta`` one entry per plant.
    """

    Ad: np.ndarray
    Br: np.ndarray
    Bd: np.ndarray
    Ga: np.ndarray
    Gb: np.ndarray
    Phi: np.ndarray
    d: np.ndarray
    delta: np.ndarray
    Ts: float

    @property
    def lags(self) -> int:
        """Delay-line length serving every plant of the batch."""
        return int(np.max(self.d + (self.delta > 0))) if self.d.size else 0

    def weights(self, lags: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One-hot ``(w_a, w_b)`` (N x (lags + 1)): which past input feeds ``Ga`` and ``Gb``."""
        H = (self.lags if lags is None else lags) + 1
        N = self.d.size
        wa, wb = np.zeros((N, H)), np.zeros((N, H))
        wb[np.arange(N), self.d] = 1.0
        frac = self.delta > 0
        wa[np.arange(N)[frac], self.d[frac] + 1] = 1.0
        return wa, wb


def delayed_zoh(A, B_v, B_r, B_d, Ts: float, tau, *, whole=None) -> DelayedZOH:
    """Exact ZOH of ``x' = A x + B_v v(t - tau) + B_r r + B_d d`` (batched; see :class:`DelayedZOH`).

    ``Ga = e^{A (Ts - delta)} Phi(delta) B_v`` carries ``v_{k-d-1}`` over ``[0, delta)``,
    ``Gb = Phi(Ts - delta) B_v`` carries ``v_{k-d}`` over the rest of the sample.  ``whole``: the
    ``(e^{A Ts}, Phi(Ts))`` of this ``A`` if the caller has them (they do not depend on the delay).
    Plants without a fractional delay need no exponential beyond the whole sample's.
    """
    A = np.asarray(A, dtype=float)
    single = A.ndim == 2
    A, B_v, B_r, B_d = (
        np.asarray(M, dtype=float)[None] if single else np.asarray(M, dtype=float) for M in (A, B_v, B_r, B_d)
    )
    N = A.shape[0]
    tau = np.broadcast_to(np.asarray(tau, dtype=float), (N,))
    split = [split_delay(float(t), Ts) for t in tau]
    d = np.array([s[0] for s in split], dtype=int)
    delta = np.array([s[1] for s in split])
    Ad, Phi = zoh_matrices(A, Ts) if whole is None else (np.broadcast_to(M, A.shape) for M in whole)
    Gb = Phi @ B_v
    Ga = np.zeros_like(Gb)
    frac = np.flatnonzero(delta > 0)
    if frac.size:
        E_rest, Phi_rest = zoh_matrices(A[frac], Ts - delta[frac])
        _, Phi_delta = zoh_matrices(A[frac], delta[frac])
        Ga[frac] = E_rest @ Phi_delta @ B_v[frac]
        Gb[frac] = Phi_rest @ B_v[frac]
    return DelayedZOH(Ad=Ad, Br=Phi @ B_r, Bd=Phi @ B_d, Ga=Ga, Gb=Gb, Phi=Phi, d=d, delta=delta, Ts=Ts)


@dataclass(frozen=True, kw_only=True)
class PlantMatrices:
    """One sampled plant with its delay line as a state, ``s = [x; v_{k-1}; ...; v_{k-L}]``.

    ``s+ = A s + B_u v_k + B_r r_k + B_f d_k``, ``x_k = C_x s_k``.
    """

    A: np.ndarray
    B_u: np.ndarray
    B_r: np.ndarray
    B_f: np.ndarray
    C_x: np.ndarray
    lags: int
    Ts: float


def plant_matrices(A, B_v, B_r, B_d, Ts: float, tau=0.0, *, measured: int | None = None, whole=None) -> PlantMatrices:
    """One sampled plant with its delay line as states (the linearisation's form), a delay per input channel.

    Parameters
    ----------
    A, B_v, B_r, B_d : the continuous plant ``x' = A x + B_v v(t - tau) + B_r r + B_d d``
    tau : float or (m,) array
        Input delay, s: one for every channel, or one per channel (channel ``j`` of ``v`` delayed by
        ``tau[j]``); the line holds every channel for the longest.  Each group of channels with the same
        delay is discretised by :func:`delayed_zoh`.
    measured : int, optional
        The leading states ``C_x`` selects (default all): the plant's own, when actuator states follow them.
    whole : (Ad, Phi), optional
        ``(e^{A Ts}, Phi(Ts))`` of this ``A`` and ``Ts`` if the caller has them (:func:`whole_sample`: they do not
        depend on the delay; the exact delay margin rebuilds one plant for dozens of delays).
    """
    A, B_v, B_r, B_d = (np.asarray(M, dtype=float) for M in (A, B_v, B_r, B_d))
    n, m = B_v.shape
    taus = np.broadcast_to(np.asarray(tau, dtype=float), (m,))
    splits = [split_delay(float(x), Ts) for x in taus]
    L = max(d + (1 if delta > 0 else 0) for d, delta in splits) if m else 0
    N = n + L * m
    Ad, Phi = whole_sample(A, Ts) if whole is None else whole
    P = np.zeros((N, N))
    P[:n, :n] = Ad
    B_u = np.zeros((N, m))
    for d, delta in sorted(set(splits)):  # the channels that share one delay share its ZOH terms
        cols = [j for j in range(m) if splits[j] == (d, delta)]
        z = delayed_zoh(A, B_v[:, cols], B_r, B_d, Ts, d * Ts + delta, whole=(Ad, Phi))
        for lag, G in ((d, z.Gb[0]), (d + 1, z.Ga[0])):
            if lag == 0:
                B_u[:n, cols] += G
            elif lag <= L:
                P[:n, [n + (lag - 1) * m + j for j in cols]] += G
    if L:
        B_u[n : n + m] = np.eye(m)  # the line shifts: [v_k; v_{k-1}; ...; v_{k-L+1}]
        for i in range(1, L):
            P[n + i * m : n + (i + 1) * m, n + (i - 1) * m : n + i * m] = np.eye(m)
    B_rd = np.zeros((N, B_r.shape[1]))
    B_rd[:n] = Phi @ B_r
    B_fd = np.zeros((N, B_d.shape[1]))
    B_fd[:n] = Phi @ B_d
    C_x = np.hstack([np.eye(n), np.zeros((n, L * m))])[: n if measured is None else measured]
    return PlantMatrices(A=P, B_u=B_u, B_r=B_rd, B_f=B_fd, C_x=C_x, lags=L, Ts=Ts)


def whole_sample(A, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """``(e^{A Ts}, Phi(Ts))`` of one plant, as :func:`plant_matrices` computes them (its ``whole``)."""
    Ad, Phi = zoh_matrices(np.asarray(A, dtype=float)[None], Ts)
    return Ad[0], Phi[0]


def forcing_samples(A: np.ndarray, g: ca.Function, t: np.ndarray, Ts: float, *, nodes: int = GAUSS_NODES) -> np.ndarray:
    """``c_k = int_0^Ts e^{A (Ts - s)} g(t_k + s) ds`` at every sample (k x n), by Gauss-Legendre.

    ``g`` maps t (1 x N row) to the forcing (n x N).
    """
    s, w = np.polynomial.legendre.leggauss(nodes)
    s = 0.5 * Ts * (s + 1.0)
    w = 0.5 * Ts * w
    E = zoh_matrices(np.broadcast_to(A, (nodes,) + A.shape), Ts - s)[0]  # e^{A (Ts - s_j)}
    times = (t[:, None] + s[None, :]).reshape(1, -1)
    G = np.asarray(g.map(times.shape[1])(times)).reshape(A.shape[0], t.size, nodes)
    return np.einsum("j,jab,bkj->ka", w, E, G)


#: ``|lambda|_max h`` of an RK4 substep: 0.02 for a smooth plant (local error ~ 3e-11); 0.002 for a plant with
#: actuator limits, whose right-hand side has kinks where a limit engages or releases: RK4 is only second order
#: across one (measured, tests/test_actuator.py: the state's error against solve_ivp with the kinks as events
#: fell 40x for 4x the substeps), and at 0.002 it was 7.1e-8 of the state's peak on a rate-limited case (60 substeps).
SUBSTEP_SCALE = 0.02
SUBSTEP_SCALE_LIMITED = 0.002


def default_substeps(A: np.ndarray, Ts: float, *, limited: bool = False) -> int:
    """RK4 steps per sample so that ``|lambda|_max h <= SUBSTEP_SCALE`` (``SUBSTEP_SCALE_LIMITED`` for a plant
    with actuator limits, ``limited``), at least 2."""
    fastest = float(np.max(np.abs(np.linalg.eigvals(A)))) if np.size(A) else 0.0
    if not np.isfinite(fastest):
        raise ConfigError("the plant's Jacobian is not finite at the nominal point: cannot size the integrator")
    return max(2, int(np.ceil(fastest * Ts / (SUBSTEP_SCALE_LIMITED if limited else SUBSTEP_SCALE))))


INTEGRATORS = ("rk4", "cvodes")


def integrator_step(rhs: ca.Function, *, integrator: str = "rk4", substeps: int = 2) -> ca.Function:
    """``F(x0, t0, h, r, v, theta) -> xf``: the plant state at ``t0 + h`` with ``r``, ``v`` held (``d = 0``).

    ``rhs(t, x, v, r, d, theta)`` is the plant's one expression.  The ODE is written in normalised time
    ``s = (t - t0) / h``, so one integrator serves every span (the two parts of a fractionally delayed
    sample included; ``h = 0`` leaves the state where it is).
    """
    check_choice(integrator, "integrator", INTEGRATORS, parameter=True)
    n, m, n_theta = rhs.size1_in(1), rhs.size1_in(2), rhs.size1_in(5)
    x, s, t0, h = ca.SX.sym("x", n), ca.SX.sym("s"), ca.SX.sym("t0"), ca.SX.sym("h")
    r, v, th = ca.SX.sym("r", m), ca.SX.sym("v", m), ca.SX.sym("theta", n_theta)
    xdot = rhs(t0 + s * h, x, v, r, ca.SX.zeros(rhs.size1_in(4)), th)
    p = ca.vertcat(t0, h, r, v, th)
    dae = {"x": x, "p": p, "t": s, "ode": h * xdot}
    if integrator == "rk4":
        F = ca.integrator(
            "plant", "rk", dae, 0.0, 1.0, {"number_of_finite_elements": int(substeps), "simplify": True}
        ).expand()
    else:
        F = ca.integrator("plant", "cvodes", dae, 0.0, 1.0, {"abstol": 1e-13, "reltol": 1e-12})
    X0, T0, H = ca.MX.sym("x0", n), ca.MX.sym("t0"), ca.MX.sym("h")
    R, V, TH = ca.MX.sym("r", m), ca.MX.sym("v", m), ca.MX.sym("theta", n_theta)
    xf = F(x0=X0, p=ca.vertcat(T0, H, R, V, TH))["xf"]
    G = ca.Function("plant_step", [X0, T0, H, R, V, TH], [xf], ["x0", "t0", "h", "r", "v", "theta"], ["xf"])
    return G.expand() if integrator == "rk4" else G
