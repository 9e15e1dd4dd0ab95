"""One sample of the closed loop -- true plant, delay line, controller step -- as one CasADi Function.

``loop(z, t, r[, c]) -> (z_next, row)`` with ``z = [x; x_a; q; s; v_{k-1}; ...; v_{k-L}]`` (``x_a`` the actuators'
states, :mod:`l1sym.plant.actuator`, none without ``[actuator]``; a sweep appends each
run's own plant data, see :func:`loop_function`) and ``row = [x_k; u_a,k; sigma_hat_k; u_k; y_k]``.  ``v`` is
what the plant receives: ``u_a`` with the paper's continuous baseline, the whole command with a digital one
(:attr:`l1sym.step.builder.Controller.plant_input`); ``u_k`` in the row is the plant's actuator input.

How the plant crosses the sample is chosen from its expression (:func:`choose_integrator`):
``exact-zoh`` when it is affine in ``(x, v, r)`` with constant coefficients (the common case: an LTI
plant with constant, t-dependent or x-affine uncertainty), else ``rk4`` (fixed substeps, compiled), or
``cvodes`` when asked (a variable-step check).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..config.values import check_delay_line
from ..errors import ConfigError
from ..plant.sampling import default_substeps, delay_lags, delayed_zoh, integrator_step, split_delay
from ..plant.sensor import SensorModel
from ..plant.true_plant import TruePlant
from ..step.builder import Controller

__all__ = [
    "MODES",
    "LoopPlan",
    "choose_integrator",
    "loop_function",
    "plant_jacobians_at",
    "affine_plant_matrices",
    "exact_data",
    "row_layout",
    "per_run_data",
    "run_data",
]

#: How the plant is carried across a sample (``auto`` picks one of the others).
MODES = ("auto", "exact-zoh", "rk4", "cvodes")


@dataclass(frozen=True, kw_only=True)
class LoopPlan:
    """What :func:`loop_function` built, for the run's ``info``."""

    integrator: str
    reason: str
    substeps: int | None
    lags: int
    forcing: str
    """``none``, ``constant`` (inside the loop) or ``samples`` (the loop's fourth input, per sample)."""
    n_z: int
    per_run: int = 0
    """Entries of per-run plant data at the end of ``z`` (sweeps), else 0."""
    n_sensor: int = 0
    """Loop states of the sensor model (after the controller's ``q``), else 0."""
    n_noise: int = 0
    """Noise entries the ``r`` input carries after the reference (a noisy sensor), else 0."""


def row_layout(n: int, m: int) -> dict[str, slice]:
    """Where ``x``, ``u_a``, ``sigma_hat``, ``u`` and ``y`` sit in a loop's row."""
    return {
        "x": slice(0, n),
        "u_a": slice(n, n + m),
        "sigma_hat": slice(n + m, 2 * n + m),
        "u": slice(2 * n + m, 2 * n + 2 * m),
        "y": slice(2 * n + 2 * m, 2 * n + 3 * m),
    }


def choose_integrator(plant: TruePlant, requested: str = "auto") -> tuple[str, str]:
    """The integrator for ``plant`` and why (``auto``: exact when the plant is affine with constant
    coefficients, RK4 otherwise); ``requested`` is one of :data:`MODES`."""
    affine = plant.affine
    if requested == "exact-zoh" and not affine:
        raise ConfigError(
            "simulation.integrator 'exact-zoh' needs a plant affine in x and u with constant "
            "coefficients; this one is not (state-dependent nonlinear uncertainty, a time-varying "
            "gain or a schedule): use 'rk4' or 'auto'"
        )
    if requested != "auto":
        return requested, "asked for in the config"
    if affine:
        return "exact-zoh", "the plant is affine in (x, u) with constant coefficients: its sampled loop is exact"
    why = "scheduled (LTV)" if plant.scheduled else "not affine in (x, u) with constant coefficients"
    return "rk4", f"the plant is {why}: fixed-step RK4"


def plant_jacobians_at(plant: TruePlant, t: float = 0.0, x=None, v=None, r=None, theta=None) -> dict[str, np.ndarray]:
    """``A = dF/dx``, ``B_v``, ``B_r``, ``B_d`` and ``F`` of the plant at a point (default: trim, zero input)."""
    n, m = plant.n, plant.m
    point = [
        t,
        plant.full_trim if x is None else x,
        np.zeros(m) if v is None else v,
        np.zeros(m) if r is None else r,
        np.zeros(n),
        plant.theta0 if theta is None else theta,
    ]
    return {
        k: np.asarray(M, dtype=float).reshape(plant.jacobians().size_out(i))
        for i, (k, M) in enumerate(zip(("A", "B_v", "B_r", "B_d", "F"), plant.jacobians()(*point)))
    }


def affine_plant_matrices(plant: TruePlant, theta=None) -> dict[str, np.ndarray]:
    """``A = dF/dx``, ``B_v``, ``B_r``, ``B_d`` and ``F(0, 0, 0, 0, 0)`` of an affine plant (:attr:`TruePlant.affine`),
    read off its right-hand side numerically: the value at zero and, minus that, at each unit vector of
    ``(x, v, r, d)`` -- one mapped evaluation, where the symbolic Jacobian of a 64-state plant took 0.3-1.2 s."""
    n, m = plant.n, plant.m
    widths = (plant.n_x, m, m, n)
    K = sum(widths) + 1
    unit = np.hstack([np.eye(K - 1), np.zeros((K - 1, 1))])
    parts = np.split(unit, np.cumsum(widths)[:-1], axis=0)
    th = plant.theta0 if theta is None else np.asarray(theta, dtype=float)
    value = np.asarray(plant.rhs.map(K)(np.zeros((1, K)), *parts, np.tile(th.reshape(-1, 1), (1, K))), dtype=float)
    F = value[:, -1]
    J = np.split(value[:, :-1] - F[:, None], np.cumsum(widths)[:-1], axis=1)
    return {"A": J[0], "B_v": J[1], "B_r": J[2], "B_d": J[3], "F": F.reshape(plant.n_x, 1)}


def exact_data(plant: TruePlant, Ts: float, theta=None, tau=None):
    """The :class:`~l1sym.plant.sampling.DelayedZOH` of an affine plant (one plant: batch of one)."""
    J = affine_plant_matrices(plant, theta=theta)
    return delayed_zoh(J["A"], J["B_v"], J["B_r"], J["B_d"], Ts, plant.tau if tau is None else tau)


def _select(weights, history, m):
    """``sum_j w_j v_{k-j}``."""
    out = ca.SX.zeros(m)
    for j, h in enumerate(history):
        out = out + weights[j] * h
    return out


def loop_function(
    controller: Controller,
    plant: TruePlant,
    *,
    integrator: str = "auto",
    substeps: int | None = None,
    lags: int | None = None,
    per_run: bool = False,
    external: bool = False,
    sensor: SensorModel | None = None,
) -> tuple[ca.Function, LoopPlan]:
    """Build one sample of the closed loop.

    Parameters
    ----------
    controller : Controller
    plant : TruePlant
    integrator : one of :data:`MODES`
    substeps : RK4 steps per sample (default from the plant's fastest mode)
    lags : delay-line length (default: what the plant's delay needs); a sweep passes the longest
    per_run : bool
        Put the plant's discretisation data (exact: ``Ad, Br, Ga, Gb, c, w_a, w_b``; integrated:
        ``theta, delta, w_a, w_b``) at the end of ``z`` instead of into the graph as constants, so that
        a ``map`` over runs gives every run its own plant.
    external : bool
        The plant and delay line alone, the controller stepped outside the graph (the generated C in the loop,
        :mod:`l1sym.simulate.external`): ``z`` has no ``q``, and the step's outputs ``w = [u_a; sigma_hat; u]``
        of the sample are the loop's last input.
    sensor : SensorModel, optional
        What the controller reads (:mod:`l1sym.plant.sensor`): its states follow ``q`` in ``z``
        (``z = [x; x_a; q; sensor; v_{k-1} ...]``), and with noise the ``r`` input is ``[r_k; w_k]``, the sample's
        noise after the reference.  None: the controller reads ``x_k`` itself.

    Returns
    -------
    loop : casadi.Function
        ``loop(z, t, r) -> (z_next, row)``, with a fourth input ``c`` (n) when the forcing of an exact
        loop varies in t (see :func:`l1sym.plant.sampling.forcing_samples`), and ``w`` last when ``external``.
    plan : LoopPlan
    """
    if not isinstance(controller, Controller) or not isinstance(plant, TruePlant):
        raise TypeError(
            f"loop_function(controller, plant) takes a Controller and a TruePlant, in that order (as linearize); "
            f"got {type(controller).__name__} and {type(plant).__name__}"
        )
    n, m, Ts = plant.n, plant.m, controller.Ts
    nx = plant.n_x  # the plant's states and its actuators' (the controller reads the first n)
    nq = 0 if external else controller.n_q
    if sensor is not None and external:
        raise ConfigError(
            "a [sensor] model with the controller stepped outside the loop (external: the generated C in the loop) "
            "is not supported: the C step would need the measured state from the loop; run the Python step or "
            "drop the [sensor]"
        )
    if sensor is not None and (sensor.n != n or abs(sensor.Ts - Ts) > 1e-12 * Ts):
        raise ConfigError(
            f"the sensor model is for n = {sensor.n}, Ts = {sensor.Ts:g}; the loop has n = {n}, Ts = {Ts:g}"
        )
    ns = 0 if sensor is None else sensor.n_state
    nw = 0 if sensor is None else sensor.n_noise
    if plant.baseline != controller.baseline:
        raise ConfigError(
            f"the controller's baseline is {controller.baseline!r} and the plant's {plant.baseline!r}: "
            "a loop needs both the same (build them from one config)"
        )
    mode, reason = choose_integrator(plant, integrator)
    if per_run and mode == "exact-zoh" and plant.forcing_varies:  # a run's data hold a constant forcing only
        mode, reason = "rk4", "the forcing varies in t, and each run's exact data hold a constant one: fixed-step RK4"
    check_delay_line(float(np.max(plant.tau)), Ts, "the plant's input delay")
    L = delay_lags(plant.tau, Ts) if lags is None else int(lags)
    H = L + 1
    forcing, F = "none", None
    # the loop is built in SX, or in MX for CVODES: the symbols and the run data are either
    omega: Any  # the run data: numbers (a DM), or a slice of z when each run brings its own
    theta: Any
    if mode == "exact-zoh":
        size, substeps = nx * nx + 3 * nx * m + nx + 2 * H, None
        if not per_run:
            omega, forcing = _exact_data(plant, Ts, L)
    else:
        size = plant.n_theta + 1 + 2 * H
        if not per_run:
            omega = ca.DM(np.concatenate([plant.theta0, *_integrated_data(plant.tau, Ts, H)]))
        if substeps is None:
            limited = plant.actuator is not None and plant.actuator.limited
            substeps = default_substeps(plant_jacobians_at(plant)["A"], Ts, limited=limited)
        F = integrator_step(plant.rhs, integrator=mode, substeps=substeps)
    sym: Any = ca.SX if mode != "cvodes" else ca.MX
    n_extra = size if per_run else 0
    z = sym.sym("z", nx + nq + ns + L * m + n_extra)
    t, r_in = sym.sym("t"), sym.sym("r", m + nw)
    r = r_in[:m] if nw else r_in
    if per_run:
        omega = z[nx + nq + ns + L * m :]
    elif mode == "cvodes":
        omega = ca.MX(omega)
    x, q = z[:nx], z[nx : nx + nq]
    x_p = x[:n] if nx > n else x  # what the sensors measure and the output reads
    h0 = nx + nq + ns  # the input delay line
    past = [z[h0 + i * m : h0 + (i + 1) * m] for i in range(L)]  # v_{k-1}, ..., v_{k-L}
    if sensor is not None:
        x_read, s_next = sensor.measure(x_p, z[nx + nq : h0], r_in[m:] if nw else None)
    else:
        x_read, s_next = x_p, sym(0, 1)
    if external:  # the step's outputs come in from outside the graph
        w = sym.sym("w", 2 * m + n)
        q_next, u_a, sigma_hat, u_cmd = sym(0, 1), w[:m], w[m : m + n], w[m + n :]
    else:
        args = [q, x_read - plant.trim, r]
        if controller.scheduled:
            assert plant.p_of_t is not None  # the plant of a scheduled controller carries p(t)
            args.append(plant.p_of_t(t))
        q_next, u_a, sigma_hat, u_cmd = controller.step(*args)
    u_a = ca.densify(u_a)
    v_k = u_a if controller.plant_input == "u_a" else ca.densify(u_cmd)  # what the plant receives
    history = [v_k] + past  # history[j] = v_{k-j}
    inputs = [z, t, r_in]
    if mode == "exact-zoh":
        x_next, va, vb, delta_pos = _exact_crossing(omega, x, r, history, nx, m, H)
        if forcing == "samples":
            inputs.append(sym.sym("c", nx))
            x_next = x_next + inputs[-1]
        theta = plant.theta0
    else:
        theta = omega[: plant.n_theta]
        x_next, va, vb, delta_pos = _integrated_crossing(
            F, omega[plant.n_theta :], x, t, r, theta, history, Ts, m, H, sym
        )
    v_now = ca.if_else(delta_pos, va, vb)  # the input acting at t_k
    u = plant.command(t, x, v_now, r, theta)
    z_next = ca.vertcat(x_next, q_next, s_next, *history[:L], *([omega] if per_run else []))
    row = ca.vertcat(x_p, u_a, sigma_hat, u, plant.output(t, x_p))
    names = ["z", "t", "r"] + (["c"] if len(inputs) == 4 else [])
    if external:
        inputs, names = inputs + [w], names + ["w"]
    loop = ca.Function("loop", inputs, [z_next, row], names, ["z_next", "row"])
    return loop, LoopPlan(
        integrator=mode,
        reason=reason,
        substeps=substeps,
        lags=L,
        forcing=forcing,
        n_z=int(z.numel()),
        per_run=n_extra,
        n_sensor=ns,
        n_noise=nw,
    )


def _exact_data(plant: TruePlant, Ts: float, L: int) -> tuple[ca.DM, str]:
    """One run's exact data ``[Ad, Br, Ga, Gb, c0, w_a, w_b]`` (column-major) and how its forcing enters:
    ``constant`` (in ``c0``) or ``samples`` (the loop's fourth input)."""
    zd = exact_data(plant, Ts)
    wa, wb = zd.weights(L)
    forcing = "samples" if plant.forcing_varies else "constant"
    c0 = zd.Phi[0] @ np.asarray(plant.forcing()(0.0)).reshape(-1) if forcing == "constant" else np.zeros(plant.n_x)
    omega = ca.DM(
        np.concatenate(
            [zd.Ad[0].ravel("F"), zd.Br[0].ravel("F"), zd.Ga[0].ravel("F"), zd.Gb[0].ravel("F"), c0, wa[0], wb[0]]
        )
    )
    return omega, forcing


def _integrated_data(tau: float, Ts: float, H: int) -> tuple[list[float], np.ndarray, np.ndarray]:
    """``([delta], w_a, w_b)`` of an integrated loop: the fractional delay and which past inputs act before and
    after it."""
    d, delta = split_delay(tau, Ts)
    wa, wb = np.zeros(H), np.zeros(H)
    wb[d] = 1.0
    if delta > 0:
        wa[d + 1] = 1.0
    return [delta], wa, wb


def _exact_crossing(omega, x, r, history, n: int, m: int, H: int):
    """``x_{k+1}`` by the exact data in ``omega``, the inputs acting before / after the fractional delay, and
    whether there is one."""
    k = 0

    def take(count, rows=None, cols=None):
        nonlocal k
        block = omega[k : k + count]
        k += count
        return ca.reshape(block, rows, cols) if rows else block

    Ad, Br, Ga, Gb = take(n * n, n, n), take(n * m, n, m), take(n * m, n, m), take(n * m, n, m)
    c0, wa, wb = take(n), take(H), take(H)
    va, vb = _select(wa, history, m), _select(wb, history, m)
    x_next = ca.mtimes(Ad, x) + ca.mtimes(Br, r) + ca.mtimes(Ga, va) + ca.mtimes(Gb, vb) + c0
    return x_next, va, vb, ca.sum1(wa) > 0


def _integrated_crossing(F, data, x, t, r, theta, history, Ts: float, m: int, H: int, sym):
    """``x_{k+1}`` by the integrator ``F`` over ``[t, t + delta)`` and ``[t + delta, t + Ts)``; ``data`` is
    ``[delta, w_a, w_b]``."""
    delta, wa, wb = data[0], data[1 : 1 + H], data[1 + H :]
    va = sum((wa[j] * history[j] for j in range(H)), sym.zeros(m))
    vb = sum((wb[j] * history[j] for j in range(H)), sym.zeros(m))
    x_mid = F(x, t, delta, r, va, theta)
    return F(x_mid, t + delta, Ts - delta, r, vb, theta), va, vb, delta > 0


def per_run_data(plant: TruePlant, plan: LoopPlan, theta: np.ndarray, tau: np.ndarray, Ts: float) -> np.ndarray:
    """Each run's plant data for a ``per_run`` loop (runs x ``plan.per_run``), in :func:`loop_function`'s layout.

    ``theta`` (runs x n_theta) and ``tau`` (runs) are the draws.  For an exact loop the whole batch is
    discretised in one call: the plant's Jacobians mapped over the draws, then one stacked matrix
    exponential per delay segment (:func:`l1sym.plant.sampling.delayed_zoh`).
    """
    return run_data(plant.jacobians(), plant.n, plant.m, plan, theta, tau, Ts, n_x=plant.n_x)


def run_data(
    jacobians: ca.Function,
    n: int,
    m: int,
    plan: LoopPlan,
    theta,
    tau,
    Ts: float,
    *,
    n_x: int | None = None,
    mapped: ca.Function | None = None,
) -> np.ndarray:
    """:func:`per_run_data` from the plant's Jacobians Function (:meth:`TruePlant.jacobians`) and its sizes alone:
    what a sweep's worker process holds of the plant (``n_x``: the integrated state with the actuators', default
    ``n``; ``mapped``: ``jacobians.map(runs)`` when the caller keeps one, else it is made here)."""
    n_x = n if n_x is None else n_x
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    N = theta.shape[0]
    tau = np.broadcast_to(np.asarray(tau, dtype=float), (N,))
    H = plan.lags + 1
    if plan.integrator == "exact-zoh":
        J = jacobians.map(N) if mapped is None else mapped
        out = J(np.zeros((1, N)), np.zeros((n_x, N)), np.zeros((m, N)), np.zeros((m, N)), np.zeros((n, N)), theta.T)
        A, B_v, B_r, B_d = (np.asarray(M, dtype=float).reshape(M.shape[0], N, -1).transpose(1, 0, 2) for M in out[:4])
        g = np.asarray(out[4], dtype=float).T  # the forcing at x = 0: constant per run
        zd = delayed_zoh(A, B_v, B_r, B_d, Ts, tau)
        if zd.lags > plan.lags:
            raise ConfigError(f"an input delay of {tau.max():g} s needs {zd.lags} lags; the loop has {plan.lags}")
        wa, wb = zd.weights(plan.lags)
        c0 = np.einsum("kab,kb->ka", zd.Phi, g)
        flat = lambda M: M.transpose(0, 2, 1).reshape(N, -1)  # noqa: E731  (column-major per run)
        return np.hstack([flat(zd.Ad), flat(zd.Br), flat(zd.Ga), flat(zd.Gb), c0, wa, wb])
    split = [split_delay(float(x), Ts) for x in tau]
    d = np.array([s[0] for s in split], dtype=int)
    delta = np.array([s[1] for s in split])
    if np.any(d + (delta > 0) > plan.lags):
        raise ConfigError(f"an input delay of {tau.max():g} s needs more lags than the loop's {plan.lags}")
    wa, wb = np.zeros((N, H)), np.zeros((N, H))
    wb[np.arange(N), d] = 1.0
    frac = delta > 0
    wa[np.arange(N)[frac], d[frac] + 1] = 1.0
    return np.hstack([theta, delta[:, None], wa, wb])
